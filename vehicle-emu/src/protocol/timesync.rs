//! TIMESYNC, as ArduPilot's `GCS_MAVLINK::handle_timesync`: only a request (tc1 = 0) is answered, on the
//! link it came in on, with ts1 mirrored and tc1 the vehicle's boot clock at reception in ns (simulated
//! time here; never 0, which would read as a request). Stateless.

use mavlink::dialects::ardupilotmega::{MavMessage, TIMESYNC_DATA};

/// The answer to `msg` at `now_us` of simulated time, if it is a TIMESYNC request.
// `..Default::default()` stands for the MAVLink 2 extension fields where this mavlink build has them.
#[allow(clippy::needless_update)]
pub fn answer(msg: &MavMessage, now_us: u64) -> Option<MavMessage> {
    match msg {
        MavMessage::TIMESYNC(t) if t.tc1 == 0 => {
            let tc1 = (now_us.max(1) as i64).saturating_mul(1000);
            // ArduPilot leaves the target_system/target_component extensions at 0, and rust-mavlink
            // 0.21 without `mav2-message-extensions` has no such fields.
            Some(MavMessage::TIMESYNC(TIMESYNC_DATA {
                tc1,
                ts1: t.ts1,
                ..Default::default()
            }))
        }
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_are_answered_with_the_boot_clock_and_answers_are_not() {
        let req = MavMessage::TIMESYNC(TIMESYNC_DATA {
            tc1: 0,
            ts1: 12_345,
            ..Default::default()
        });
        let Some(MavMessage::TIMESYNC(r)) = answer(&req, 2_500_000) else {
            panic!("no answer")
        };
        assert_eq!((r.tc1, r.ts1), (2_500_000_000, 12_345));
        let Some(MavMessage::TIMESYNC(r0)) = answer(&req, 0) else {
            panic!("no answer at boot")
        };
        assert_eq!(r0.tc1, 1000, "never 0, which reads as a request");
        assert_eq!(answer(&MavMessage::TIMESYNC(r), 3_000_000), None);
        assert_eq!(answer(&MavMessage::HEARTBEAT(Default::default()), 0), None);
    }
}
