//! `companion upload PLAN`: a QGroundControl `.plan` of simple items sent to the vehicle
//! with the MAVLink mission protocol, then downloaded back and compared.
//!
//! The protocol as the MAVLink mission spec and ArduPilot's `MissionItemProtocol` run it:
//! upload = MISSION_COUNT, then one MISSION_ITEM_INT per MISSION_REQUEST_INT (or the
//! MISSION_REQUEST ArduPilot sends), ended by the vehicle's MISSION_ACK; download =
//! MISSION_REQUEST_LIST → MISSION_COUNT, then MISSION_REQUEST_INT → MISSION_ITEM_INT per
//! item, ended by our MISSION_ACK. Any step that gets no answer within
//! [`UploadOptions::wait_each`] is sent again, up to [`UploadOptions::attempts`] times.
//!
//! Item 0 is home, as QGroundControl uploads to ArduPilot: the plan's
//! `plannedHomePosition`. ArduPilot overwrites it with its own home, so a download gives
//! back the vehicle's home there; items 1… must come back unchanged.

// ArduPilot still sends MISSION_REQUEST and answers MISSION_ITEM / MISSION_SET_CURRENT,
// all deprecated in MAVLink in favour of the _INT forms and MAV_CMD_DO_SET_MISSION_CURRENT.
#![allow(deprecated)]
// `..Default::default()` stands for the MAVLink 2 extension fields (mission_type, opaque_id)
// that this mavlink build leaves out; with them, they must default to the mission type.
#![allow(clippy::needless_update)]

use crate::link::{Link, LinkError};
use mavlink::dialects::ardupilotmega::{
    MISSION_ACK_DATA, MISSION_COUNT_DATA, MISSION_ITEM_INT_DATA, MISSION_REQUEST_INT_DATA,
    MISSION_REQUEST_LIST_DATA, MavCmd, MavFrame, MavMessage, MavMissionResult,
};
use planner::workspace::qgc::PlanWaypoint;
use std::time::Duration;

/// Retries of the mission protocol.
#[derive(Debug, Clone, Copy)]
pub struct UploadOptions {
    /// Sends of one step (count, item, request) before giving up.
    pub attempts: u32,
    /// Wait for the answer to one send (wall clock).
    pub wait_each: Duration,
}

impl Default for UploadOptions {
    fn default() -> Self {
        // QGroundControl: 5 retries, 1.5 s each (PlanManager's _ackTimeoutMilliseconds).
        Self {
            attempts: 5,
            wait_each: Duration::from_millis(1500),
        }
    }
}

/// Why an upload or download failed.
#[derive(Debug, thiserror::Error)]
pub enum UploadError {
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error("the vehicle refused the mission: MISSION_ACK {0:?}")]
    Refused(MavMissionResult),
    #[error("no answer to {what} after {attempts} attempts")]
    NoAnswer { what: String, attempts: u32 },
    #[error("item {seq}: {detail}")]
    BadItem { seq: u16, detail: String },
}

/// The items to upload: item 0 home at `home` (lat, lon degrees), then one
/// MISSION_ITEM_INT per waypoint of the plan file.
pub fn items_from_plan(
    home: (f64, f64),
    wps: &[PlanWaypoint],
) -> Result<Vec<MISSION_ITEM_INT_DATA>, UploadError> {
    let e7 = |d: f64| geodesy::deg_to_e7(d);
    let mut items = vec![MISSION_ITEM_INT_DATA {
        seq: 0,
        x: e7(home.0),
        y: e7(home.1),
        z: 0.0,
        command: MavCmd::MAV_CMD_NAV_WAYPOINT,
        frame: MavFrame::MAV_FRAME_GLOBAL,
        autocontinue: 1,
        ..Default::default()
    }];
    for (k, w) in wps.iter().enumerate() {
        let seq = (k + 1) as u16;
        if w.command != planner::workspace::qgc::MAV_CMD_NAV_WAYPOINT {
            return Err(UploadError::BadItem {
                seq,
                detail: format!(
                    "command {} is not MAV_CMD_NAV_WAYPOINT (16), the only item uploaded",
                    w.command
                ),
            });
        }
        let command = MavCmd::MAV_CMD_NAV_WAYPOINT;
        // MISSION_ITEM_INT carries lat/lon as integers: the _INT frames.
        let frame = match w.frame {
            0 | 5 => MavFrame::MAV_FRAME_GLOBAL_INT,
            3 | 6 => MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            10 | 11 => MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
            f => {
                return Err(UploadError::BadItem {
                    seq,
                    detail: format!("frame {f} is not a global frame"),
                });
            }
        };
        items.push(MISSION_ITEM_INT_DATA {
            seq,
            x: e7(w.lat_deg),
            y: e7(w.lon_deg),
            z: w.alt_m as f32,
            command,
            frame,
            autocontinue: 1,
            param1: w.hold_s as f32,
            param2: w.acceptance_radius_m as f32,
            ..Default::default()
        });
    }
    Ok(items)
}

fn target(link: &Link) -> (u8, u8) {
    (
        link.vehicle.sysid.unwrap_or(1),
        link.vehicle.compid.unwrap_or(1),
    )
}

/// Waits for a message from the vehicle that `pick` accepts, up to `wait`.
async fn wait_for<T>(
    link: &mut Link,
    wait: Duration,
    mut pick: impl FnMut(&MavMessage) -> Option<T>,
) -> Result<Option<T>, UploadError> {
    let end = std::time::Instant::now() + wait;
    loop {
        let left = end.saturating_duration_since(std::time::Instant::now());
        if left.is_zero() {
            return Ok(None);
        }
        let Some((h, msg)) = link.recv(left).await? else {
            return Ok(None);
        };
        if Some(h.system_id as u8) != link.vehicle.sysid {
            continue;
        }
        if let Some(t) = pick(&msg) {
            return Ok(Some(t));
        }
    }
}

enum UpStep {
    Request(u16),
    Ack(MavMissionResult),
}

/// Uploads `items` (seq 0 … n−1), retrying unanswered steps.
pub async fn upload(
    link: &mut Link,
    items: &[MISSION_ITEM_INT_DATA],
    o: &UploadOptions,
) -> Result<(), UploadError> {
    let (ts, tc) = target(link);
    let count = MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: items.len() as u16,
        target_system: ts,
        target_component: tc,
        ..Default::default()
    });
    // What to send again when the vehicle is silent: the count, then the last item.
    let mut last_sent = count.clone();
    let mut what = "MISSION_COUNT".to_string();
    link.send(&count).await?;
    let mut silent = 0;
    loop {
        let step = wait_for(link, o.wait_each, |m| match m {
            MavMessage::MISSION_REQUEST_INT(r) => Some(UpStep::Request(r.seq)),
            MavMessage::MISSION_REQUEST(r) => Some(UpStep::Request(r.seq)),
            MavMessage::MISSION_ACK(a) => Some(UpStep::Ack(a.mavtype)),
            _ => None,
        })
        .await?;
        match step {
            None => {
                silent += 1;
                if silent >= o.attempts {
                    return Err(UploadError::NoAnswer {
                        what,
                        attempts: o.attempts,
                    });
                }
                tracing::debug!(%what, silent, "no answer, sending again");
                link.send(&last_sent).await?;
            }
            Some(UpStep::Request(seq)) => {
                silent = 0;
                let Some(it) = items.get(seq as usize) else {
                    return Err(UploadError::BadItem {
                        seq,
                        detail: format!("requested, but the mission has {} items", items.len()),
                    });
                };
                let msg = MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
                    target_system: ts,
                    target_component: tc,
                    ..it.clone()
                });
                link.send(&msg).await?;
                last_sent = msg;
                what = format!("MISSION_ITEM_INT {seq}");
            }
            // The vehicle answers a stale (repeated) item so; it re-requests the one it wants.
            Some(UpStep::Ack(MavMissionResult::MAV_MISSION_INVALID_SEQUENCE)) => {}
            Some(UpStep::Ack(MavMissionResult::MAV_MISSION_ACCEPTED)) => return Ok(()),
            Some(UpStep::Ack(r)) => return Err(UploadError::Refused(r)),
        }
    }
}

/// Downloads the vehicle's mission, retrying unanswered requests.
pub async fn download(
    link: &mut Link,
    o: &UploadOptions,
) -> Result<Vec<MISSION_ITEM_INT_DATA>, UploadError> {
    let (ts, tc) = target(link);
    let mut count = None;
    for _ in 0..o.attempts {
        link.send(&MavMessage::MISSION_REQUEST_LIST(
            MISSION_REQUEST_LIST_DATA {
                target_system: ts,
                target_component: tc,
                ..Default::default()
            },
        ))
        .await?;
        count = wait_for(link, o.wait_each, |m| match m {
            MavMessage::MISSION_COUNT(c) => Some(c.count),
            _ => None,
        })
        .await?;
        if count.is_some() {
            break;
        }
    }
    let Some(count) = count else {
        return Err(UploadError::NoAnswer {
            what: "MISSION_REQUEST_LIST".into(),
            attempts: o.attempts,
        });
    };
    let mut items = Vec::with_capacity(count as usize);
    for seq in 0..count {
        let mut got = None;
        for _ in 0..o.attempts {
            link.send(&MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq,
                target_system: ts,
                target_component: tc,
                ..Default::default()
            }))
            .await?;
            got = wait_for(link, o.wait_each, |m| match m {
                MavMessage::MISSION_ITEM_INT(it) if it.seq == seq => Some(Ok(it.clone())),
                MavMessage::MISSION_ACK(a)
                    if a.mavtype != MavMissionResult::MAV_MISSION_ACCEPTED =>
                {
                    Some(Err(a.mavtype))
                }
                _ => None,
            })
            .await?;
            if got.is_some() {
                break;
            }
        }
        match got {
            Some(Ok(it)) => items.push(it),
            Some(Err(r)) => return Err(UploadError::Refused(r)),
            None => {
                return Err(UploadError::NoAnswer {
                    what: format!("MISSION_REQUEST_INT {seq}"),
                    attempts: o.attempts,
                });
            }
        }
    }
    link.send(&MavMessage::MISSION_ACK(MISSION_ACK_DATA {
        target_system: ts,
        target_component: tc,
        mavtype: MavMissionResult::MAV_MISSION_ACCEPTED,
        ..Default::default()
    }))
    .await?;
    Ok(items)
}

/// Items 1… of `got` that differ from `sent` (item 0 is the vehicle's home): (seq, what).
pub fn differences(
    sent: &[MISSION_ITEM_INT_DATA],
    got: &[MISSION_ITEM_INT_DATA],
) -> Vec<(u16, String)> {
    let mut out = Vec::new();
    if sent.len() != got.len() {
        out.push((
            0,
            format!("{} items sent, {} downloaded", sent.len(), got.len()),
        ));
    }
    for (a, b) in sent.iter().zip(got).skip(1) {
        let key = |i: &MISSION_ITEM_INT_DATA| {
            (
                i.seq,
                i.command,
                i.frame,
                i.x,
                i.y,
                i.z.to_bits(),
                i.param1.to_bits(),
                i.param2.to_bits(),
                i.autocontinue,
            )
        };
        if key(a) != key(b) {
            out.push((a.seq, format!("sent {a:?}, got {b:?}")));
        }
    }
    out
}

/// `companion upload PLAN --connect …`: upload, download back, compare; exit code 0 when
/// the vehicle holds the plan's items.
pub async fn run_upload(
    plan: &std::path::Path,
    connect: &str,
    vehicle_timeout_s: f64,
) -> anyhow::Result<i32> {
    use anyhow::{Context, anyhow};
    let file = plan.display().to_string();
    let text = std::fs::read_to_string(plan).with_context(|| format!("cannot read {file}"))?;
    let wps = planner::workspace::qgc::plan_waypoints(&text, &file).map_err(|e| anyhow!("{e}"))?;
    let home = planner::workspace::qgc::planned_home(&text)
        .or(wps.first().map(|w| (w.lat_deg, w.lon_deg)))
        .ok_or_else(|| anyhow!("{file}: no items and no plannedHomePosition"))?;
    let items = items_from_plan(home, &wps)?;
    let endpoint: crate::link::Endpoint = connect
        .parse()
        .map_err(|e: mavedge::EndpointError| anyhow!(e))?;
    let mut link = Link::open(endpoint, crate::link::LinkConfig::default(), None).await?;
    link.wait_vehicle(Duration::from_secs_f64(vehicle_timeout_s))
        .await?;
    let o = UploadOptions::default();
    upload(&mut link, &items, &o).await?;
    tracing::info!(items = items.len(), "mission uploaded");
    let back = download(&mut link, &o).await?;
    let diff = differences(&items, &back);
    let mut out = std::io::stdout();
    use std::io::Write;
    if diff.is_empty() {
        let _ = writeln!(
            out,
            "{file}: {} items uploaded (home + {} waypoints) and read back unchanged",
            items.len(),
            wps.len()
        );
        Ok(0)
    } else {
        for (seq, d) in &diff {
            let _ = writeln!(out, "{file}: item {seq} differs: {d}");
        }
        Ok(1)
    }
}
