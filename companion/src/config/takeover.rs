//! `[takeover]`: the pilot always wins. When another GCS sends pilot input (MANUAL_CONTROL,
//! RC_CHANNELS_OVERRIDE) or the vehicle leaves ALT_HOLD without our asking, the companion
//! stops sending and holds the mission paused (`crate::mission::supervisor`); these are
//! the times that decide when it holds the vehicle again and when it may resume.

use serde::{Deserialize, Serialize};

/// `[takeover]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Takeover {
    /// A resume (COMMAND_LONG, the page) is accepted only after the other source has been
    /// quiet this long, s of the supervisor's clock, [0.5, 600]. 5 s: Cockpit and
    /// QGroundControl send their joystick's MANUAL_CONTROL continuously (even centred), so
    /// a few seconds of silence means the pilot let go of control, not a lull between
    /// stick moves; and it is longer than ArduSub's 3 s FS_PILOT_TIMEOUT, so a GCS that
    /// went quiet must have been replaced by our neutral hold below.
    pub quiet_s: f64,
    /// While paused by a takeover, neutral input resumes (the vehicle holds its depth in
    /// ALT_HOLD, the mission still paused) once the other source has been quiet this long,
    /// s, [0.1, 2.5]. 1 s: well inside ArduSub's 3 s FS_PILOT_TIMEOUT (its pilot-input
    /// failsafe disarms by default), and ten periods of a 10 Hz joystick stream.
    pub hold_after_s: f64,
}

impl Default for Takeover {
    fn default() -> Self {
        Takeover {
            quiet_s: 5.0,
            hold_after_s: 1.0,
        }
    }
}

impl Takeover {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.quiet_s.is_finite() && (0.5..=600.0).contains(&self.quiet_s)) {
            return Err(format!(
                "takeover.quiet_s = {}: must be in [0.5, 600] s",
                self.quiet_s
            ));
        }
        if !(self.hold_after_s.is_finite() && (0.1..=2.5).contains(&self.hold_after_s)) {
            return Err(format!(
                "takeover.hold_after_s = {}: must be in [0.1, 2.5] s (below ArduSub's 3 s \
                 FS_PILOT_TIMEOUT)",
                self.hold_after_s
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bad_values_name_their_key() {
        Takeover::default().validate().unwrap();
        let e = Takeover {
            quiet_s: 0.0,
            ..Default::default()
        }
        .validate()
        .unwrap_err();
        assert!(e.contains("takeover.quiet_s"), "{e}");
        let e = Takeover {
            hold_after_s: 3.0,
            ..Default::default()
        }
        .validate()
        .unwrap_err();
        assert!(e.contains("takeover.hold_after_s"), "{e}");
    }
}
