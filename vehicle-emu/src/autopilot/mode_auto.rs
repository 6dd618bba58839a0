//! AUTO: the stored mission flown as ArduSub's `mode_auto.cpp`, `commands_logic.cpp` and
//! `AP_Mission` fly it, on [`crate::autopilot::wpnav`] and the position controller.
//!
//! - `ModeAuto::init` refuses without a position estimate or with fewer than two stored commands
//!   (home and one more: `mission.num_commands() < 2`);
//! - the mission starts at the stored current command (`start_or_resume`, MIS_RESTART 0) or the
//!   first after home; each navigation command is announced "Mission: N WP" and becomes
//!   MISSION_CURRENT's seq;
//! - `start_command` refuses a location above the surface ("BAD NAV ALT") and any altitude frame
//!   but relative-to-home ("BAD NAV AltFrame"); a refused or unsupported command is skipped;
//! - NAV_WAYPOINT: lat = lon = 0 means here, altitude 0 means this depth; with no delay (param1)
//!   the waypoint is "fast"; `verify_nav_wp` completes once the navigator has arrived and the
//!   delay has run (whole seconds), with "Reached command #N" and MISSION_ITEM_REACHED N;
//! - NAV_LOITER_TIME: to the location, then param1 seconds there; NAV_LOITER_UNLIM: there for good;
//! - DO_CHANGE_SPEED (param2 m/s > 0) sets the horizontal speed; the DO commands after a navigation
//!   command run when it starts (`advance_current_do_cmd`);
//! - after the last command: "Mission complete"-less `exit_mission`, holding at the stopping point
//!   (`auto_loiter_start`) with MISSION_CURRENT's state COMPLETE;
//! - heading: WP_YAW_BEHAVIOR's ArduSub default, CORRECT_XTRACK: the leg's bearing (the target's
//!   velocity never leaves the straight leg, so its cross-track correction is zero), slewed at
//!   AUTO_YAW_SLEW_RATE (60°/s); held after the mission.
//!
//! Not emulated: splines, circles, NAV_LAND (surface), ROI, terrain frames; they are skipped as an
//! unknown command is ("Skipping invalid cmd #id").

use crate::autopilot::text::Text;
use crate::autopilot::wpnav::{Target, WpNav, WpNavParams};
use mavlink::dialects::ardupilotmega::{MISSION_ITEM_INT_DATA, MavCmd, MavFrame, MavSeverity};
use nalgebra::Vector3;

/// AUTO_YAW_SLEW_RATE, rad/s.
pub const AUTO_YAW_SLEW_RATE_RADPS: f64 = 60.0 * std::f64::consts::PI / 180.0;
/// `MAV_CMD_NAV_LAST`: ids up to it are navigation commands.
const NAV_LAST: u32 = 95;

/// What the navigator knows: the navigation estimate (NED from the EKF origin).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct NavInput {
    pub pos_ned_m: Vector3<f64>,
    pub vel_ned_mps: Vector3<f64>,
    /// `position_ok()`: LOCAL_POSITION_NED is available.
    pub position_ok: bool,
}

/// A stored command as AUTO reads it.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// NAV_WAYPOINT / NAV_LOITER_TIME / NAV_LOITER_UNLIM to `pos` (None components: keep the
    /// current one), then wait `delay_s` (None: forever).
    Nav {
        north_east_m: Option<[f64; 2]>,
        down_m: Option<f64>,
        delay_s: Option<u32>,
        name: &'static str,
    },
    /// DO_CHANGE_SPEED to this horizontal speed, m/s.
    ChangeSpeed(f64),
    /// A command `start_command` refuses, with the warning it sends.
    Refused { nav: bool, text: Option<String> },
}

/// One mission item for AUTO: its seq and command.
#[derive(Debug, Clone, PartialEq)]
pub struct Item {
    pub seq: u16,
    pub command: Command,
}

/// The stored mission (item 0 home first, as the mission store keeps it) as AUTO reads it, with
/// positions relative to `origin` (lat, lon degrees; ArduPilot's flat-earth offset).
pub fn items_from_mission(
    items: &[MISSION_ITEM_INT_DATA],
    origin: geodesy::GeoOrigin,
) -> Vec<Item> {
    items
        .iter()
        .enumerate()
        .skip(1)
        .map(|(i, it)| Item {
            seq: i as u16,
            command: command_of(it, origin),
        })
        .collect()
}

fn command_of(it: &MISSION_ITEM_INT_DATA, origin: geodesy::GeoOrigin) -> Command {
    let id = it.command as u32;
    let nav = id <= NAV_LAST;
    let name = match it.command {
        MavCmd::MAV_CMD_NAV_WAYPOINT => "WP",
        MavCmd::MAV_CMD_NAV_LOITER_TIME => "LoitTime",
        MavCmd::MAV_CMD_NAV_LOITER_UNLIM => "LoitUnlim",
        MavCmd::MAV_CMD_DO_CHANGE_SPEED => {
            return if it.param2 > 0.0 {
                Command::ChangeSpeed(it.param2 as f64)
            } else {
                Command::Refused {
                    nav: false,
                    text: None,
                }
            };
        }
        _ => {
            return Command::Refused {
                nav,
                text: Some(format!("Skipping invalid cmd #{id}")),
            };
        }
    };
    // start_command: below the surface, relative to home, or refused.
    let alt_cm = (it.z * 100.0) as i32;
    if alt_cm > 0 {
        return Command::Refused {
            nav,
            text: Some(format!("BAD NAV ALT {:.2}", alt_cm as f64)),
        };
    }
    if it.frame != MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT {
        let frame = match it.frame {
            MavFrame::MAV_FRAME_GLOBAL => 0,
            MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT => 3,
            _ => 2,
        };
        return Command::Refused {
            nav,
            text: Some(format!("BAD NAV AltFrame {frame}")),
        };
    }
    let north_east_m = if it.x == 0 && it.y == 0 {
        None
    } else {
        let (lat, lon) = (it.x as f64 * 1e-7, it.y as f64 * 1e-7);
        Some(geodesy::ardupilot_offset_m(origin, lon, lat))
    };
    let down_m = if alt_cm == 0 {
        None
    } else {
        Some(-(alt_cm as f64) / 100.0)
    };
    let delay_s = match it.command {
        MavCmd::MAV_CMD_NAV_LOITER_UNLIM => None,
        _ => Some(it.param1.max(0.0) as u32),
    };
    Command::Nav {
        north_east_m,
        down_m,
        delay_s,
        name,
    }
}

/// What AUTO tells the rest of the vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    /// A navigation command started: MISSION_CURRENT's seq.
    Current(u16),
    /// `send_mission_item_reached_message`.
    Reached(u16),
    /// The last command is done.
    Complete,
}

/// Where the mission is.
#[derive(Debug, Clone, Copy, PartialEq)]
enum State {
    /// Flying item `index` (into `items`); `arrived_ms`: when the navigator arrived.
    Nav {
        index: usize,
        arrived_ms: Option<u64>,
    },
    /// Done, holding at the stopping point.
    Complete,
}

/// AUTO's mission runner and navigator.
#[derive(Debug, Clone)]
pub struct ModeAuto {
    items: Vec<Item>,
    state: State,
    pub wpnav: WpNav,
    heading_target_rad: f64,
}

/// Why AUTO refused to start.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AutoRefusal {
    NoPosition,
    NoMission,
}

impl ModeAuto {
    /// `ModeAuto::init` then `start_or_resume`: from item `resume_seq` when it is a stored command
    /// past home, else the first. `items` without home (see [`items_from_mission`]).
    pub fn start(
        items: Vec<Item>,
        resume_seq: Option<u16>,
        nav: &NavInput,
        yaw_rad: f64,
        params: WpNavParams,
        texts: &mut Vec<Text>,
        events: &mut Vec<Event>,
    ) -> Result<ModeAuto, AutoRefusal> {
        if !nav.position_ok {
            return Err(AutoRefusal::NoPosition);
        }
        if items.is_empty() {
            return Err(AutoRefusal::NoMission);
        }
        let stop = WpNav::stopping_point(&params, nav.pos_ned_m, nav.vel_ned_mps);
        let mut auto = ModeAuto {
            state: State::Complete,
            wpnav: WpNav::new(params, stop),
            heading_target_rad: yaw_rad,
            items,
        };
        let first = resume_seq
            .and_then(|s| auto.items.iter().position(|it| it.seq == s))
            .unwrap_or(0);
        auto.advance_from(first, nav, texts, events);
        Ok(auto)
    }

    /// Runs the DO commands from `i` and starts the first navigation command AUTO can fly.
    fn advance_from(
        &mut self,
        mut i: usize,
        nav: &NavInput,
        texts: &mut Vec<Text>,
        events: &mut Vec<Event>,
    ) {
        while i < self.items.len() {
            let it = self.items[i].clone();
            match it.command {
                Command::Nav {
                    north_east_m,
                    down_m,
                    delay_s,
                    name,
                } => {
                    texts.push(Text::new(
                        MavSeverity::MAV_SEVERITY_INFO,
                        format!("Mission: {} {name}", it.seq),
                    ));
                    let [n, e] = north_east_m.unwrap_or([nav.pos_ned_m.x, nav.pos_ned_m.y]);
                    let d = down_m.unwrap_or(nav.pos_ned_m.z);
                    self.wpnav
                        .set_destination(Vector3::new(n, e, d), delay_s == Some(0));
                    self.state = State::Nav {
                        index: i,
                        arrived_ms: None,
                    };
                    events.push(Event::Current(it.seq));
                    // The DO commands up to the next navigation command run now.
                    let mut j = i + 1;
                    while j < self.items.len() {
                        match self.items[j].command.clone() {
                            Command::ChangeSpeed(v) => self.change_speed(v),
                            Command::Refused { nav: false, text } => {
                                if let Some(t) = text {
                                    texts.push(Text::new(MavSeverity::MAV_SEVERITY_WARNING, t));
                                }
                            }
                            _ => break,
                        }
                        j += 1;
                    }
                    return;
                }
                Command::ChangeSpeed(v) => self.change_speed(v),
                Command::Refused { text, .. } => {
                    if let Some(t) = text {
                        texts.push(Text::new(MavSeverity::MAV_SEVERITY_WARNING, t));
                    }
                }
            }
            i += 1;
        }
        self.complete(nav, events);
    }

    fn change_speed(&mut self, v_mps: f64) {
        // `set_speed_xy`: honoured from WPNAV_WP_SPEED_MIN up; takes effect from the next leg.
        if v_mps >= crate::autopilot::wpnav::SPEED_MIN_MPS {
            self.wpnav.params.speed_mps = v_mps;
        }
    }

    /// `exit_mission` → `auto_loiter_start`: hold at the stopping point.
    fn complete(&mut self, nav: &NavInput, events: &mut Vec<Event>) {
        let params = self.wpnav.params;
        let stop = WpNav::stopping_point(&params, nav.pos_ned_m, nav.vel_ned_mps);
        let mut hold = WpNav::new(params, self.wpnav.target().pos_ned_m);
        hold.set_destination(
            Vector3::new(stop.x, stop.y, self.wpnav.destination().z),
            false,
        );
        self.wpnav = hold;
        self.state = State::Complete;
        events.push(Event::Complete);
    }

    /// On arming: the leg being flown starts again from the vehicle's stopping point (the
    /// navigator was held at rest while disarmed).
    pub fn restart_leg(&mut self, nav: &NavInput, yaw_rad: f64) {
        let params = self.wpnav.params;
        let stop = WpNav::stopping_point(&params, nav.pos_ned_m, nav.vel_ned_mps);
        let dest = self.wpnav.destination();
        let fast = self.wpnav.is_fast();
        self.wpnav = WpNav::new(params, stop);
        self.wpnav.set_destination(dest, fast);
        self.heading_target_rad = yaw_rad;
    }

    /// Whether the mission is done.
    pub fn is_complete(&self) -> bool {
        self.state == State::Complete
    }

    /// The seq of the navigation command being flown (the last one once complete).
    pub fn current_seq(&self) -> Option<u16> {
        match self.state {
            State::Nav { index, .. } => Some(self.items[index].seq),
            State::Complete => None,
        }
    }

    /// One period: the mission's verify step, then the navigator. Returns the target and the
    /// heading to hold.
    pub fn update(
        &mut self,
        now_ms: u64,
        nav: &NavInput,
        dt_s: f64,
        texts: &mut Vec<Text>,
        events: &mut Vec<Event>,
    ) -> (Target, f64) {
        if let State::Nav { index, arrived_ms } = self.state
            && self.wpnav.reached()
        {
            let arrived = arrived_ms.unwrap_or(now_ms);
            self.state = State::Nav {
                index,
                arrived_ms: Some(arrived),
            };
            let it = self.items[index].clone();
            let delay = match it.command {
                Command::Nav { delay_s, .. } => delay_s,
                _ => Some(0),
            };
            if let Some(d) = delay
                && (now_ms - arrived) / 1000 >= d as u64
            {
                texts.push(Text::new(
                    MavSeverity::MAV_SEVERITY_INFO,
                    format!("Reached command #{}", it.seq),
                ));
                events.push(Event::Reached(it.seq));
                self.advance_from(index + 1, nav, texts, events);
            }
        }
        let target = self.wpnav.update(nav.pos_ned_m, nav.vel_ned_mps, dt_s);
        // CORRECT_XTRACK: the leg's bearing while on a leg with a horizontal length.
        let d = self.wpnav.destination() - self.wpnav.origin();
        let desired = if !self.is_complete() && (d.x * d.x + d.y * d.y).sqrt() > 0.01 {
            d.y.atan2(d.x)
        } else {
            self.heading_target_rad
        };
        let err = wrap_pi(desired - self.heading_target_rad);
        let step = AUTO_YAW_SLEW_RATE_RADPS * dt_s;
        self.heading_target_rad = wrap_pi(self.heading_target_rad + err.clamp(-step, step));
        (target, self.heading_target_rad)
    }
}

fn wrap_pi(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autopilot::param_table::ParamTable;

    fn origin() -> geodesy::GeoOrigin {
        geodesy::GeoOrigin {
            lat_deg: -35.0,
            lon_deg: 149.0,
        }
    }

    fn wp(n: f64, e: f64, alt: f32, delay: f32) -> MISSION_ITEM_INT_DATA {
        let o = origin();
        // Inverse of ardupilot_offset_m near the origin.
        let scale = 6378100.0f64.to_radians();
        let lat = o.lat_deg + n / scale;
        let lon = o.lon_deg + e / (scale * ((lat + o.lat_deg) / 2.0).to_radians().cos());
        MISSION_ITEM_INT_DATA {
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            x: (lat * 1e7).round() as i32,
            y: (lon * 1e7).round() as i32,
            z: alt,
            param1: delay,
            ..Default::default()
        }
    }

    #[test]
    fn reads_positions_refuses_what_start_command_refuses() {
        let mut above = wp(1.0, 1.0, 2.0, 0.0);
        above.seq = 2;
        let mut msl = wp(1.0, 1.0, -2.0, 0.0);
        msl.frame = MavFrame::MAV_FRAME_GLOBAL;
        let items = items_from_mission(
            &[wp(0.0, 0.0, 0.0, 0.0), wp(10.0, 5.0, -3.0, 2.0), above, msl],
            origin(),
        );
        assert_eq!(items.len(), 3);
        match items[0].command {
            Command::Nav {
                north_east_m: Some([n, e]),
                down_m: Some(d),
                delay_s: Some(2),
                ..
            } => {
                assert!((n - 10.0).abs() < 0.02 && (e - 5.0).abs() < 0.02, "{n} {e}");
                assert_eq!(d, 3.0);
            }
            ref c => panic!("{c:?}"),
        }
        assert!(
            matches!(items[1].command, Command::Refused { nav: true, text: Some(ref t) } if t.starts_with("BAD NAV ALT"))
        );
        assert!(
            matches!(items[2].command, Command::Refused { nav: true, text: Some(ref t) } if t == "BAD NAV AltFrame 0")
        );
        let _ = ParamTable::new(1);
    }

    #[test]
    fn refuses_without_position_or_mission() {
        let p = WpNavParams::from_table(&ParamTable::new(1));
        let (mut t, mut e) = (Vec::new(), Vec::new());
        let nav = NavInput::default();
        let items =
            items_from_mission(&[wp(0.0, 0.0, 0.0, 0.0), wp(1.0, 0.0, -1.0, 0.0)], origin());
        assert_eq!(
            ModeAuto::start(items.clone(), None, &nav, 0.0, p, &mut t, &mut e).err(),
            Some(AutoRefusal::NoPosition)
        );
        let ok = NavInput {
            position_ok: true,
            ..nav
        };
        assert_eq!(
            ModeAuto::start(vec![], None, &ok, 0.0, p, &mut t, &mut e).err(),
            Some(AutoRefusal::NoMission)
        );
        let a = ModeAuto::start(items, None, &ok, 0.0, p, &mut t, &mut e).unwrap();
        assert_eq!(a.current_seq(), Some(1));
        assert_eq!(e, vec![Event::Current(1)]);
        assert_eq!(t[0].text, "Mission: 1 WP");
    }

    #[test]
    fn a_perfect_follower_reaches_every_item_in_order_and_waits_the_delay() {
        let p = WpNavParams::from_table(&ParamTable::new(1));
        let mission = [
            wp(0.0, 0.0, 0.0, 0.0),
            wp(5.0, 0.0, -2.0, 0.0),
            wp(5.0, 5.0, -2.0, 3.0),
            wp(0.0, 5.0, -2.0, 0.0),
        ];
        let items = items_from_mission(&mission, origin());
        let mut nav = NavInput {
            position_ok: true,
            pos_ned_m: Vector3::new(0.0, 0.0, 2.0),
            ..Default::default()
        };
        let (mut t, mut e) = (Vec::new(), Vec::new());
        let mut a = ModeAuto::start(items, None, &nav, 0.0, p, &mut t, &mut e).unwrap();
        let mut reached_at = Vec::new();
        for k in 0..200_000u64 {
            let now = k * 10;
            let n0 = e.len();
            let (target, _) = a.update(now, &nav, 0.01, &mut t, &mut e);
            nav.pos_ned_m = target.pos_ned_m;
            nav.vel_ned_mps = target.vel_ned_mps;
            for ev in &e[n0..] {
                if let Event::Reached(s) = ev {
                    reached_at.push((*s, now));
                }
            }
            if a.is_complete() {
                break;
            }
        }
        assert!(a.is_complete());
        let seqs: Vec<u16> = reached_at.iter().map(|r| r.0).collect();
        assert_eq!(seqs, vec![1, 2, 3]);
        assert_eq!(*e.last().unwrap(), Event::Complete);
        assert!(t.iter().any(|x| x.text == "Reached command #2"));
        // 5 m at 10 m/s is jerk-limited (~4.3 s a leg); item 2 waits its 3 s on top.
        let leg2 = reached_at[1].1 - reached_at[0].1;
        let leg3 = reached_at[2].1 - reached_at[1].1;
        assert!(leg2 >= leg3 + 2900, "{leg2} vs {leg3}");
    }
}
