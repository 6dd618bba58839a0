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
//! back the vehicle's home there; items 1… must come back holding what was sent, in what the
//! vehicle keeps ([`compare`]): ArduSub's `AP_Mission` keeps NAV_WAYPOINT's delay but not its
//! acceptance radius, answers the non-INT frames, and keeps the altitude in centimetres. What
//! differed only where it does not keep anything is said in one line. A vehicle that answers
//! MAV_MISSION_NO_SPACE (ArduSub does in its first seconds) is asked again, a bounded number of
//! times ([`upload_when_ready`]).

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
    /// Uploads sent again while the vehicle answers MAV_MISSION_NO_SPACE (ArduSub does in
    /// its first seconds, while its mission storage is not initialised), and the wait between
    /// them (wall clock).
    pub no_space_retries: u32,
    pub no_space_wait: Duration,
}

impl Default for UploadOptions {
    fn default() -> Self {
        // QGroundControl: 5 retries, 1.5 s each (PlanManager's _ackTimeoutMilliseconds).
        // NO_SPACE: ArduSub SITL refused about 1 s after start and accepted a few seconds
        // later (issue 22); 10 tries 1 s apart cover its boot, and end a mission that is
        // really too big for the vehicle in 10 s.
        Self {
            attempts: 5,
            wait_each: Duration::from_millis(1500),
            no_space_retries: 10,
            no_space_wait: Duration::from_secs(1),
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
    #[error(
        "the vehicle has no space for {items} items (MAV_MISSION_NO_SPACE {tries} times): \
         its mission storage holds fewer (see its STATUSTEXT \"Only N items are supported\")"
    )]
    NoSpace { items: usize, tries: u32 },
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

/// The frame with the INT variants folded onto the others: ArduPilot keeps the frame as a
/// relative-altitude and a terrain flag and answers MAV_FRAME_GLOBAL, …_RELATIVE_ALT or
/// …_TERRAIN_ALT whichever was sent (`AP_Mission::mission_cmd_to_mavlink_int`).
fn frame_meaning(f: MavFrame) -> MavFrame {
    match f {
        MavFrame::MAV_FRAME_GLOBAL_INT | MavFrame::MAV_FRAME_MISSION => MavFrame::MAV_FRAME_GLOBAL,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT => MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
        MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT => MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT,
        f => f,
    }
}

/// Altitude precision of a stored item: ArduPilot keeps whole centimetres (`alt = z * 100`,
/// truncated), so a download differs from the upload by less than 1 cm.
pub const ALTITUDE_STORED_M: f32 = 0.01;

/// The parameters a vehicle keeps of `command`, as `AP_Mission` does outside Plane: for
/// NAV_WAYPOINT only param1 (the delay), in whole seconds. The rest is not compared.
fn kept_params(command: MavCmd) -> &'static [(usize, &'static str)] {
    match command {
        MavCmd::MAV_CMD_NAV_WAYPOINT => &[(0, "param1 (hold, s)")],
        _ => &[],
    }
}

/// What the comparison of an upload with its download found.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Comparison {
    /// Items that do not hold what was sent, in what the vehicle keeps: (seq, what).
    pub differences: Vec<(u16, String)>,
    /// What differed where the vehicle does not keep it (ArduSub's AP_Mission): (what, items),
    /// for a one-line summary.
    pub ignored: Vec<(String, usize)>,
}

impl Comparison {
    /// One line saying what was ignored, or None.
    pub fn ignored_line(&self) -> Option<String> {
        if self.ignored.is_empty() {
            return None;
        }
        let what: Vec<String> = self
            .ignored
            .iter()
            .map(|(w, n)| format!("{w} on {n} item{}", if *n == 1 { "" } else { "s" }))
            .collect();
        Some(format!(
            "ignored what the vehicle does not keep (ArduPilot AP_Mission): {}",
            what.join(", ")
        ))
    }
}

/// Compares items 1… of `got` (a download) with `sent` in what a vehicle keeps: the
/// command, lat/lon at 1e-7 degree, the altitude to [`ALTITUDE_STORED_M`], the frame's meaning
/// and the parameters the command keeps. Item 0 is the vehicle's home. Fields the vehicle does
/// not keep (NAV_WAYPOINT's acceptance radius, pass-by and yaw; the INT frame variant;
/// autocontinue) are counted in [`Comparison::ignored`] when they differ.
pub fn compare(sent: &[MISSION_ITEM_INT_DATA], got: &[MISSION_ITEM_INT_DATA]) -> Comparison {
    let mut c = Comparison::default();
    if sent.len() != got.len() {
        c.differences.push((
            0,
            format!("{} items sent, {} downloaded", sent.len(), got.len()),
        ));
    }
    let mut ignored: Vec<(String, usize)> = Vec::new();
    let mut ignore = |what: String| match ignored.iter_mut().find(|(w, _)| *w == what) {
        Some((_, n)) => *n += 1,
        None => ignored.push((what, 1)),
    };
    const PARAM_NAMES: [&str; 4] = ["param1", "param2", "param3", "param4"];
    for (a, b) in sent.iter().zip(got).skip(1) {
        let mut wrong = Vec::new();
        if a.seq != b.seq {
            wrong.push(format!("seq {} came back as {}", a.seq, b.seq));
        }
        if a.command != b.command {
            wrong.push(format!(
                "command {:?} came back as {:?}",
                a.command, b.command
            ));
        }
        if (a.x, a.y) != (b.x, b.y) {
            wrong.push(format!(
                "position ({}, {}) e-7° came back as ({}, {})",
                a.x, a.y, b.x, b.y
            ));
        }
        let dz = (a.z - b.z).abs();
        if dz.is_nan() || dz >= ALTITUDE_STORED_M * 1.01 {
            wrong.push(format!("altitude {} m came back as {} m", a.z, b.z));
        }
        if frame_meaning(a.frame) != frame_meaning(b.frame) {
            wrong.push(format!("frame {:?} came back as {:?}", a.frame, b.frame));
        } else if a.frame != b.frame {
            ignore(format!("frame {:?} answered as {:?}", a.frame, b.frame));
        }
        let pa = [a.param1, a.param2, a.param3, a.param4];
        let pb = [b.param1, b.param2, b.param3, b.param4];
        let kept = kept_params(a.command);
        for k in 0..4 {
            let same = pa[k].to_bits() == pb[k].to_bits() || (pa[k].is_nan() && pb[k].is_nan());
            if let Some((_, name)) = kept.iter().find(|(i, _)| *i == k) {
                // Kept in an integer: whole units.
                if pa[k].trunc() != pb[k] {
                    wrong.push(format!("{name} {} came back as {}", pa[k], pb[k]));
                }
            } else if !same {
                let label = match (a.command, k) {
                    (MavCmd::MAV_CMD_NAV_WAYPOINT, 1) => "param2 (acceptance radius)".to_string(),
                    (MavCmd::MAV_CMD_NAV_WAYPOINT, 2) => "param3 (pass-by)".to_string(),
                    (MavCmd::MAV_CMD_NAV_WAYPOINT, 3) => "param4 (yaw)".to_string(),
                    _ => format!("{} of {:?}", PARAM_NAMES[k], a.command),
                };
                ignore(label);
            }
        }
        if a.autocontinue != b.autocontinue {
            ignore("autocontinue".to_string());
        }
        if !wrong.is_empty() {
            c.differences.push((a.seq, wrong.join("; ")));
        }
    }
    c.ignored = ignored;
    c
}

/// Items 1… of `got` that do not hold what `sent` asked for, in what a vehicle keeps
/// ([`compare`]): (seq, what).
pub fn differences(
    sent: &[MISSION_ITEM_INT_DATA],
    got: &[MISSION_ITEM_INT_DATA],
) -> Vec<(u16, String)> {
    compare(sent, got).differences
}

/// [`upload`], sent again while the vehicle answers MAV_MISSION_NO_SPACE, up to
/// [`UploadOptions::no_space_retries`] times [`UploadOptions::no_space_wait`] apart;
/// `on_retry(k)` is told before the k-th retry (1-based).
pub async fn upload_when_ready(
    link: &mut Link,
    items: &[MISSION_ITEM_INT_DATA],
    o: &UploadOptions,
    mut on_retry: impl FnMut(u32),
) -> Result<(), UploadError> {
    let mut k = 0;
    loop {
        match upload(link, items, o).await {
            Err(UploadError::Refused(MavMissionResult::MAV_MISSION_NO_SPACE))
                if k < o.no_space_retries =>
            {
                k += 1;
                on_retry(k);
                tokio::time::sleep(o.no_space_wait).await;
            }
            Err(UploadError::Refused(MavMissionResult::MAV_MISSION_NO_SPACE)) => {
                return Err(UploadError::NoSpace {
                    items: items.len(),
                    tries: k + 1,
                });
            }
            r => return r,
        }
    }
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
    let mut out = std::io::stdout();
    use std::io::Write;
    let retries = o.no_space_retries;
    let wait_s = o.no_space_wait.as_secs_f64();
    upload_when_ready(&mut link, &items, &o, |k| {
        let _ = writeln!(
            std::io::stdout(),
            "{file}: the vehicle answered MAV_MISSION_NO_SPACE (ArduSub does while it boots); \
             trying again in {wait_s} s ({k}/{retries})"
        );
    })
    .await?;
    tracing::info!(items = items.len(), "mission uploaded");
    let back = download(&mut link, &o).await?;
    let c = compare(&items, &back);
    if let Some(line) = c.ignored_line() {
        let _ = writeln!(out, "{file}: {line}");
    }
    if c.differences.is_empty() {
        let _ = writeln!(
            out,
            "{file}: {} items uploaded (home + {} waypoints) and read back as sent, in what the vehicle keeps",
            items.len(),
            wps.len()
        );
        Ok(0)
    } else {
        for (seq, d) in &c.differences {
            let _ = writeln!(out, "{file}: item {seq} differs: {d}");
        }
        Ok(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wp(seq: u16) -> MISSION_ITEM_INT_DATA {
        MISSION_ITEM_INT_DATA {
            seq,
            x: 338_100_000 + seq as i32,
            y: -1_183_900_000,
            z: -2.345,
            param1: 2.0,
            param2: 0.3,
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            autocontinue: 1,
            ..Default::default()
        }
    }

    /// What ArduSub 4.7 answers for `wp(seq)`: radius 0, non-INT frame, altitude in cm.
    fn as_ardusub(seq: u16) -> MISSION_ITEM_INT_DATA {
        MISSION_ITEM_INT_DATA {
            param2: 0.0,
            z: -2.34,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            ..wp(seq)
        }
    }

    #[test]
    fn ardusubs_download_passes_and_what_it_drops_is_one_summary() {
        let sent: Vec<_> = (0..116).map(wp).collect();
        let got: Vec<_> = (0..116).map(as_ardusub).collect();
        let c = compare(&sent, &got);
        assert!(c.differences.is_empty(), "{:?}", c.differences);
        let line = c.ignored_line().unwrap();
        assert!(
            line.contains("param2 (acceptance radius) on 115 items"),
            "{line}"
        );
        assert!(line.contains("frame MAV_FRAME_GLOBAL_RELATIVE_ALT_INT answered as MAV_FRAME_GLOBAL_RELATIVE_ALT on 115 items"), "{line}");
        assert_eq!(line.lines().count(), 1);
    }

    #[test]
    fn what_a_vehicle_keeps_is_still_checked() {
        let sent: Vec<_> = (0..4).map(wp).collect();
        let check = |f: &dyn Fn(&mut MISSION_ITEM_INT_DATA)| {
            let mut got: Vec<_> = (0..4).map(as_ardusub).collect();
            f(&mut got[2]);
            differences(&sent, &got)
        };
        assert!(check(&|_| {}).is_empty());
        assert_eq!(check(&|i| i.x += 1)[0].0, 2, "1e-7 degree off");
        assert_eq!(check(&|i| i.z = -2.36).len(), 1, "2 cm off");
        assert_eq!(check(&|i| i.param1 = 0.0).len(), 1, "hold lost");
        assert_eq!(
            check(&|i| i.frame = MavFrame::MAV_FRAME_GLOBAL).len(),
            1,
            "absolute altitude"
        );
        assert_eq!(
            check(&|i| i.command = MavCmd::MAV_CMD_NAV_LOITER_UNLIM).len(),
            1
        );
        assert_eq!(differences(&sent, &sent[..3]).len(), 1, "an item missing");
    }
}
