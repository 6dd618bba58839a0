//! The vehicle's EKF origin (GPS_GLOBAL_ORIGIN), for placing a lon/lat workspace in the
//! vehicle's local NED frame.
//!
//! ArduSub sends GPS_GLOBAL_ORIGIN once, when its EKF origin is set (and on request); a
//! GCS that connects later must ask with MAV_CMD_REQUEST_MESSAGE (id 49). A vehicle with
//! no origin (no position source yet, none set by SET_GPS_GLOBAL_ORIGIN) refuses the
//! request (MAV_RESULT_FAILED): then the workspace cannot be placed, and we say so.

use crate::link::{Link, LinkError};
use geodesy::GeoOrigin;
use mavlink::MessageData;
use mavlink::dialects::ardupilotmega::{GPS_GLOBAL_ORIGIN_DATA, MavCmd, MavMessage, MavResult};
use std::time::{Duration, Instant};

/// Why the origin is not known.
#[derive(Debug, thiserror::Error)]
pub enum OriginError {
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error(
        "the vehicle has no EKF origin (GPS_GLOBAL_ORIGIN) after {waited_s:.0} s (last answer to \
         MAV_CMD_REQUEST_MESSAGE: {last:?}): a lon/lat workspace cannot be placed in its local \
         frame. Give the vehicle a position source or set its origin (QGroundControl: \
         \"Set EKF origin here\"; MAVLink: SET_GPS_GLOBAL_ORIGIN), or use a workspace in local \
         metres (TOML)"
    )]
    NoOrigin {
        waited_s: f64,
        last: Option<MavResult>,
    },
}

/// Waits for the vehicle's GPS_GLOBAL_ORIGIN, asking for it every `ask_every`, up to
/// `timeout` (wall clock). The link must already have heard the vehicle.
pub async fn vehicle_origin(
    link: &mut Link,
    timeout: Duration,
    ask_every: Duration,
) -> Result<GeoOrigin, OriginError> {
    let start = Instant::now();
    let mut last = None;
    loop {
        // Listen first: the origin may already be on its way.
        let listen_end = Instant::now() + ask_every.min(timeout.saturating_sub(start.elapsed()));
        while let Some(left) = listen_end
            .checked_duration_since(Instant::now())
            .filter(|d| !d.is_zero())
        {
            if let Some((h, MavMessage::GPS_GLOBAL_ORIGIN(o))) = link.recv(left).await?
                && Some(h.system_id as u8) == link.vehicle.sysid
            {
                let origin = GeoOrigin::from_e7(o.latitude, o.longitude);
                tracing::info!(%origin, "vehicle EKF origin");
                return Ok(origin);
            }
        }
        if start.elapsed() >= timeout {
            return Err(OriginError::NoOrigin {
                waited_s: timeout.as_secs_f64(),
                last,
            });
        }
        let id = GPS_GLOBAL_ORIGIN_DATA::ID as f32;
        match link
            .command(
                MavCmd::MAV_CMD_REQUEST_MESSAGE,
                [id, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                2,
                Duration::from_millis(500),
            )
            .await
        {
            Ok(r) => last = Some(r),
            Err(LinkError::NoAck { .. }) => {}
            Err(e) => return Err(e.into()),
        }
    }
}

/// Whether a workspace file is in lon/lat (GeoJSON or a QGroundControl plan), as
/// `planner::workspace::load` decides it.
pub fn is_lonlat(path: &std::path::Path) -> bool {
    match path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .as_deref()
    {
        Some("geojson") | Some("json") | Some("plan") => true,
        Some("toml") => false,
        _ => std::fs::read_to_string(path).is_ok_and(|t| t.trim_start().starts_with('{')),
    }
}
