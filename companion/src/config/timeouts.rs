//! `[timeouts]`: how long the mission supervisor waits for the vehicle at each step of the
//! start-up, and the link failsafes. One struct, one TOML section, the defaults compiled in.
//!
//! Two clocks (see `crate::mission::supervisor`): link-health limits (`vehicle_s`,
//! `odometry_loss_s`, `link_loss_s`, `mission_s`) run on the wall clock, because a dead
//! link stops the vehicle's clock too; waits for the vehicle to do something
//! (`position_s`, `mode_s`, `arm_s`, `dive_s`, …) run on the supervisor's clock, which is
//! the vehicle's own in lockstep (its time waits for us) and the wall clock otherwise.

use serde::{Deserialize, Serialize};

/// `[timeouts]`, seconds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Timeouts {
    /// First vehicle HEARTBEAT (wall clock), (0, 86400]. 15 s: a BlueOS router or SITL
    /// that is up sends one a second.
    pub vehicle_s: f64,
    /// First LOCAL_POSITION_NED and ATTITUDE, (0, 86400]. ArduSub SITL sends the position
    /// about 41 s after boot, a real BlueROV2 only with a DVL or acoustic positioning: 120 s.
    pub position_s: f64,
    /// Vehicle time over which the odometry rate is measured before flying, (0, 60]: 2 s
    /// is 40 samples of ArduSub's 20 Hz stream.
    pub rate_window_s: f64,
    /// The vehicle's pilot gain (NAMED_VALUE_FLOAT "PilotGain", 2 Hz on ArduSub), (0, 60];
    /// without it JS_GAIN_DEFAULT is assumed. 2 s: four of its messages.
    pub pilot_gain_s: f64,
    /// The vehicle in ALT_HOLD (COMMAND_ACK and a HEARTBEAT showing it), (0, 600]: 15 s.
    pub mode_s: f64,
    /// Arming accepted and shown armed, (0, 600]: ArduSub refuses in its first seconds and
    /// while its pre-arm checks fail; 60 s.
    pub arm_s: f64,
    /// After a refused arming, try again this much later, (0, 60]: 1 s, as a pilot would.
    pub arm_retry_s: f64,
    /// The dive to the survey depth, (0, 3600]: 120 s is 2 m at a tenth of the BlueROV2's
    /// descent rate at the dive's demand.
    pub dive_s: f64,
    /// No LOCAL_POSITION_NED for this long (wall clock): neutral setpoints until it
    /// returns, (0, 60]. 0.8 s so that, with one receive tick (0.1 s) on top, a dead link
    /// gets neutral within 1 s: 16 samples of ArduSub's 20 Hz stream, never a jittery one.
    /// Off in lockstep, where a slow step of ours only slows the vehicle's clock.
    pub odometry_loss_s: f64,
    /// The vehicle's clock ran this far past the last LOCAL_POSITION_NED (its other
    /// messages still tick it): neutral setpoints, (0, 60]. 0.5 s: at a speed-up the wall
    /// clock's 0.8 s is many vehicle seconds, more than ArduSub's 3 s pilot-input timeout.
    pub odometry_gap_s: f64,
    /// Nothing at all from the vehicle (HEARTBEAT or telemetry) for this long (wall
    /// clock): the link is lost, (0, 600]. 5 s, ArduSub's own GCS failsafe timeout.
    pub link_loss_s: f64,
    /// The flight, from the survey depth to the end, on the wall clock; `None` = no limit
    /// (the mission's own time limit, on vehicle time, is `[watchdog]`'s).
    pub mission_s: Option<f64>,
}

impl Default for Timeouts {
    fn default() -> Self {
        Timeouts {
            vehicle_s: 15.0,
            position_s: 120.0,
            rate_window_s: 2.0,
            pilot_gain_s: 2.0,
            mode_s: 15.0,
            arm_s: 60.0,
            arm_retry_s: 1.0,
            dive_s: 120.0,
            odometry_loss_s: 0.8,
            odometry_gap_s: 0.5,
            link_loss_s: 5.0,
            mission_s: None,
        }
    }
}

impl Timeouts {
    /// Every duration finite, positive and within its range; the error names the key.
    pub fn validate(&self) -> Result<(), String> {
        let checks = [
            ("vehicle_s", self.vehicle_s, 86_400.0),
            ("position_s", self.position_s, 86_400.0),
            ("rate_window_s", self.rate_window_s, 60.0),
            ("pilot_gain_s", self.pilot_gain_s, 60.0),
            ("mode_s", self.mode_s, 600.0),
            ("arm_s", self.arm_s, 600.0),
            ("arm_retry_s", self.arm_retry_s, 60.0),
            ("dive_s", self.dive_s, 3600.0),
            ("odometry_loss_s", self.odometry_loss_s, 60.0),
            ("odometry_gap_s", self.odometry_gap_s, 60.0),
            ("link_loss_s", self.link_loss_s, 600.0),
        ];
        for (name, v, max) in checks {
            if !(v.is_finite() && v > 0.0 && v <= max) {
                return Err(format!("timeouts.{name} = {v}: must be in (0, {max}] s"));
            }
        }
        if let Some(m) = self.mission_s
            && !(m.is_finite() && m > 0.0)
        {
            return Err(format!("timeouts.mission_s = {m}: must be > 0 s"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bad_values_are_named() {
        Timeouts::default().validate().unwrap();
        let t: Timeouts = toml::from_str("arm_s = 30.0\nmission_s = 600.0").unwrap();
        assert_eq!((t.arm_s, t.mission_s, t.dive_s), (30.0, Some(600.0), 120.0));
        let e = Timeouts {
            odometry_loss_s: f64::NAN,
            ..Default::default()
        }
        .validate()
        .unwrap_err();
        assert!(e.contains("timeouts.odometry_loss_s"), "{e}");
        assert!(toml::from_str::<Timeouts>("arm = 3.0").is_err());
    }
}
