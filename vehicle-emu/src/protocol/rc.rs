//! Pilot input from the GCS, as ArduSub takes it: MANUAL_CONTROL (the joystick), RC_CHANNELS_OVERRIDE (per
//! channel, each valid for RC_OVERRIDE_TIME) and the GCS's HEARTBEAT, all only from a GCS system id
//! (`GCS::sysid_is_gcs`: SYSID_MYGCS, or the range SYSID_MYGCS..=MAV_GCS_SYSID_HI of ArduPilot 4.7), and
//! addressed to this vehicle. Two GCSs are both accepted, whatever their component: the last writer wins
//! (a MANUAL_CONTROL sets every channel, an RC_CHANNELS_OVERRIDE the channels it names), as in ArduSub.
//!
//! [`RcOverrides::handle`] keeps the override channels and hands what the autopilot acts on back as
//! [`FromGcs`]: the joystick's transform, the failsafe timers and the buttons are the autopilot's.

use crate::autopilot::param_table::ParamTable;
use crate::autopilot::{N_CHANNELS, NEUTRAL_CHANNELS, Sticks};
use crate::protocol::outbox::{Addressee, Sender};
use mavedge::TrafficCounters;
use mavlink::dialects::ardupilotmega::MavMessage;

/// MANUAL_CONTROL's x, y and r range, and z's (ArduSub's joystick: z 0..1000, 500 neutral).
const STICK_RANGE: std::ops::RangeInclusive<i16> = -1000..=1000;
const THROTTLE_STICK_RANGE: std::ops::RangeInclusive<i16> = 0..=1000;
/// Pulse widths an RC override may carry without being counted as out of range, µs (what an RC input
/// reads; ArduPilot's `RC_Channel` clamps to its MIN/MAX and the mixer to 1100..1900).
const OVERRIDE_PWM_RANGE_US: std::ops::RangeInclusive<u16> = 800..=2200;
/// RC_CHANNELS_OVERRIDE: "leave this channel as it is" and "release the override" (MAVLink).
const OVERRIDE_IGNORE: u16 = u16::MAX;
const OVERRIDE_RELEASE: u16 = 0;

/// What the GCS's input asks of the autopilot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FromGcs {
    /// SYSID_MYGCS's HEARTBEAT: the GCS failsafe's clock.
    Heartbeat,
    /// A MANUAL_CONTROL for the joystick to turn into channels (and buttons).
    Sticks(Sticks),
    /// An RC_CHANNELS_OVERRIDE, already applied to the overrides: pilot input seen.
    Override,
}

/// RC overrides per channel, with the time each was last set.
#[derive(Debug, Clone, Default)]
pub struct RcOverrides {
    chans: [Option<(u16, u64)>; N_CHANNELS],
}

impl RcOverrides {
    /// Every channel overridden at `now_ms` (the joystick's channels, or neutral by a failsafe).
    pub fn set_all(&mut self, c: [u16; N_CHANNELS], now_ms: u64) {
        for (slot, v) in self.chans.iter_mut().zip(c) {
            *slot = Some((v, now_ms));
        }
    }

    /// Effective channels: an override while valid (RC_OVERRIDE_TIME), else neutral — a
    /// BlueROV2 has no RC receiver behind the overrides.
    pub fn channels(&self, now_ms: u64, override_time_s: f32) -> [u16; N_CHANNELS] {
        let mut out = NEUTRAL_CHANNELS;
        if override_time_s == 0.0 {
            return out;
        }
        for (o, slot) in out.iter_mut().zip(&self.chans) {
            if let Some((v, t)) = *slot {
                let valid = override_time_s < 0.0
                    || (now_ms.saturating_sub(t) as f64) < override_time_s as f64 * 1000.0;
                if valid {
                    *o = v;
                }
            }
        }
        out
    }

    /// HEARTBEAT, MANUAL_CONTROL and RC_CHANNELS_OVERRIDE; any other message is left alone. Input from a
    /// system other than SYSID_MYGCS is counted as `wrong_sender` and ignored, a MANUAL_CONTROL for another
    /// vehicle (its `target` must be SYSID_THISMAV, as in ArduSub) as `wrong_target`.
    pub fn handle(
        &mut self,
        from: Sender,
        msg: &MavMessage,
        now_ms: u64,
        us: Addressee,
        params: &ParamTable,
        counters: &mut TrafficCounters,
    ) -> Option<FromGcs> {
        let from_mygcs = params.sysid_is_gcs(from.system_id);
        match msg {
            MavMessage::HEARTBEAT(_) => from_mygcs.then_some(FromGcs::Heartbeat),
            MavMessage::MANUAL_CONTROL(m) => {
                if !from_mygcs {
                    counters.wrong_sender += 1;
                    return None;
                }
                if m.target as u32 != us.system_id {
                    counters.wrong_target += 1;
                    return None;
                }
                if !STICK_RANGE.contains(&m.x)
                    || !STICK_RANGE.contains(&m.y)
                    || !STICK_RANGE.contains(&m.r)
                    || !THROTTLE_STICK_RANGE.contains(&m.z)
                {
                    counters.out_of_range += 1;
                }
                Some(FromGcs::Sticks(Sticks::new(
                    m.x,
                    m.y,
                    m.z,
                    m.r,
                    m.buttons as u32,
                )))
            }
            MavMessage::RC_CHANNELS_OVERRIDE(m) => {
                if !from_mygcs {
                    counters.wrong_sender += 1;
                    return None;
                }
                if !us.check(m.target_system, m.target_component, counters) {
                    return None;
                }
                let raw = [
                    m.chan1_raw,
                    m.chan2_raw,
                    m.chan3_raw,
                    m.chan4_raw,
                    m.chan5_raw,
                    m.chan6_raw,
                ];
                for (slot, v) in self.chans.iter_mut().zip(raw) {
                    match v {
                        OVERRIDE_IGNORE => {}
                        OVERRIDE_RELEASE => *slot = None,
                        v => {
                            if !OVERRIDE_PWM_RANGE_US.contains(&v) {
                                counters.out_of_range += 1;
                            }
                            *slot = Some((v, now_ms));
                        }
                    }
                }
                Some(FromGcs::Override)
            }
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{MANUAL_CONTROL_DATA, RC_CHANNELS_OVERRIDE_DATA};

    const US: Addressee = Addressee {
        system_id: 1,
        component_id: 1,
    };

    fn from(system_id: u32) -> Sender {
        Sender {
            link: 0,
            system_id,
            component_id: 190,
        }
    }

    fn overrides(c: [u16; 6]) -> MavMessage {
        MavMessage::RC_CHANNELS_OVERRIDE(RC_CHANNELS_OVERRIDE_DATA {
            chan1_raw: c[0],
            chan2_raw: c[1],
            chan3_raw: c[2],
            chan4_raw: c[3],
            chan5_raw: c[4],
            chan6_raw: c[5],
            target_system: 1,
            target_component: 1,
            ..Default::default()
        })
    }

    #[test]
    fn only_mygcs_is_heard_and_only_for_this_vehicle() {
        let params = ParamTable::new(1);
        let mut rc = RcOverrides::default();
        let mut c = TrafficCounters::default();
        let hb = MavMessage::HEARTBEAT(Default::default());
        assert_eq!(
            rc.handle(from(255), &hb, 0, US, &params, &mut c),
            Some(FromGcs::Heartbeat)
        );
        assert_eq!(rc.handle(from(42), &hb, 0, US, &params, &mut c), None);
        let sticks = |target| {
            MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
                x: 300,
                z: 500,
                target,
                ..Default::default()
            })
        };
        assert_eq!(
            rc.handle(from(255), &sticks(1), 0, US, &params, &mut c),
            Some(FromGcs::Sticks(Sticks::new(300, 0, 500, 0, 0)))
        );
        assert_eq!(
            rc.handle(from(42), &sticks(1), 0, US, &params, &mut c),
            None
        );
        assert_eq!(
            rc.handle(from(255), &sticks(0), 0, US, &params, &mut c),
            None,
            "no broadcast"
        );
        let ov = overrides([1600; 6]);
        assert_eq!(rc.handle(from(42), &ov, 0, US, &params, &mut c), None);
        assert_eq!((c.wrong_sender, c.wrong_target), (2, 1));
        assert_eq!(
            rc.channels(10, 3.0),
            NEUTRAL_CHANNELS,
            "nothing from strangers"
        );
    }

    #[test]
    fn a_gcs_range_accepts_two_gcss_and_the_last_writer_wins() {
        let mut params = ParamTable::new(1);
        let mut rc = RcOverrides::default();
        let mut c = TrafficCounters::default();
        // Default (MAV_GCS_SYSID_HI 0): 250 is no GCS.
        let ov = |v| overrides([v; 6]);
        assert_eq!(
            rc.handle(from(250), &ov(1600), 0, US, &params, &mut c),
            None
        );
        params.set_by_name("MAV_GCS_SYSID", 0.0).unwrap_err();
        params.set_by_name("SYSID_MYGCS", 245.0).unwrap();
        params.set_by_name("MAV_GCS_SYSID_HI", 255.0).unwrap();
        // Both are heard; each writes the channels, the later wins.
        assert_eq!(
            rc.handle(from(250), &ov(1600), 0, US, &params, &mut c),
            Some(FromGcs::Override)
        );
        assert_eq!(
            rc.handle(from(255), &ov(1400), 10, US, &params, &mut c),
            Some(FromGcs::Override)
        );
        assert_eq!(rc.channels(20, 3.0), [1400; 6]);
        rc.handle(from(250), &ov(1700), 30, US, &params, &mut c);
        assert_eq!(rc.channels(40, 3.0), [1700; 6]);
        assert_eq!(
            rc.handle(from(244), &ov(1600), 50, US, &params, &mut c),
            None
        );
        assert_eq!(c.wrong_sender, 2);
    }

    #[test]
    fn overrides_hold_release_and_expire_per_channel() {
        let params = ParamTable::new(1);
        let mut rc = RcOverrides::default();
        let mut c = TrafficCounters::default();
        let m = overrides([OVERRIDE_IGNORE, 1400, 1600, 1500, 2500, 1500]);
        assert_eq!(
            rc.handle(from(255), &m, 1000, US, &params, &mut c),
            Some(FromGcs::Override)
        );
        assert_eq!(c.out_of_range, 1, "2500 µs counted, still applied");
        assert_eq!(rc.channels(1000, 3.0), [1500, 1400, 1600, 1500, 2500, 1500]);
        let m = overrides([
            OVERRIDE_IGNORE,
            OVERRIDE_RELEASE,
            1700,
            OVERRIDE_IGNORE,
            1500,
            1500,
        ]);
        rc.handle(from(255), &m, 2000, US, &params, &mut c);
        assert_eq!(rc.channels(2000, 3.0), [1500, 1500, 1700, 1500, 1500, 1500]);
        // Channel 3 was set at 2.0 s, the others at 1.0 s: each expires 3 s after its own.
        let mut rc2 = rc.clone();
        rc2.set_all([1550; 6], 0);
        assert_eq!(rc.channels(3999, 3.0)[3], 1500);
        assert_eq!(rc.channels(4999, 3.0)[2], 1700);
        assert_eq!(rc.channels(5000, 3.0)[2], 1500);
        assert_eq!(rc.channels(60_000, -1.0)[2], 1700, "-1: never expires");
        assert_eq!(rc.channels(2000, 0.0), NEUTRAL_CHANNELS, "0: overrides off");
        assert_eq!(rc2.channels(2999, 3.0), [1550; 6]);
    }
}
