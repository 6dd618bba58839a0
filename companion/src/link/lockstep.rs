//! Lockstep with an emulator that was started for it, in standard MAVLink.
//!
//! Our emulator exposes its simulator settings as `SIM_*` parameters, as ArduPilot SITL
//! does (`SIM_SPEEDUP`, …). `SIM_LOCKSTEP` reads 1 when it was started for lockstep
//! (`vehicle-emu --lockstep`, or the embedded emulator of `companion mission`): its time
//! then stops at each LOCAL_POSITION_NED sent to its lockstep client until that client's
//! setpoint for the sample arrives. A client announces itself by PARAM_SET of the value it
//! already has (1); the emulator makes the sender of that PARAM_SET its client.
//!
//! The companion joins only where lockstep was offered: it reads the parameter and sets it
//! only if it already reads 1. A free-running emulator (started to be watched with MAVProxy
//! or flown through a lossy relay) is never switched into lockstep by us: in ArduPilot SITL
//! lockstep is the simulator's configuration, never a client's request, and a vehicle whose
//! clock waits for a client over a lossy link stalls at every lost setpoint. A real BlueROV2
//! or ArduSub SITL has no such parameter and does not answer (ArduPilot 4.5 stays silent on
//! an unknown name; newer versions send PARAM_ERROR): the companion then flies as it
//! always has.
//!
//! The protocol runs in the mission supervisor (`crate::mission::supervisor`); once the
//! vehicle accepted us, [`crate::link::Link::set_lockstep`] makes the link answer every
//! sample with exactly one setpoint.

/// The emulator's lockstep parameter (vehicle_emu::autopilot::param_table).
pub const PARAM: &str = "SIM_LOCKSTEP";

/// Reads (and then the announcement) sent before concluding that the vehicle has no such
/// parameter, and the wall time each waits: lockstep only exists on loopback, where the
/// emulator answers in microseconds, so a real vehicle costs half a second at start.
pub const ATTEMPTS: u32 = 2;
pub const WAIT_EACH_S: f64 = 0.25;

/// What the vehicle's answer to a read of [`PARAM`] says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Offer {
    /// No answer: a real vehicle or ArduSub SITL.
    Absent,
    /// SIM_LOCKSTEP = 0: an emulator running free against the wall clock.
    FreeRunning,
    /// SIM_LOCKSTEP = 1: an emulator started for a lockstep client.
    Offered,
}

impl Offer {
    pub fn of(read: Option<f32>) -> Offer {
        match read {
            None => Offer::Absent,
            Some(v) if v >= 0.5 => Offer::Offered,
            Some(_) => Offer::FreeRunning,
        }
    }

    /// Why we do not join, for the log and report.json (`None`: we may join).
    pub fn refusal(self) -> Option<&'static str> {
        match self {
            Offer::Absent => Some(
                "the vehicle has no SIM_LOCKSTEP parameter (a real vehicle or ArduSub SITL): \
                 its clock is its own",
            ),
            Offer::FreeRunning => Some(
                "SIM_LOCKSTEP = 0: the emulator runs free against the wall clock (started \
                 without --lockstep); its clock is not ours to hold",
            ),
            Offer::Offered => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_an_emulator_that_reads_one_is_joined() {
        assert_eq!(Offer::of(Some(1.0)), Offer::Offered);
        assert!(Offer::Offered.refusal().is_none());
        assert_eq!(Offer::of(Some(0.0)), Offer::FreeRunning);
        assert!(Offer::FreeRunning.refusal().unwrap().contains("--lockstep"));
        assert_eq!(Offer::of(None), Offer::Absent);
        assert!(Offer::Absent.refusal().unwrap().contains("real vehicle"));
    }
}
