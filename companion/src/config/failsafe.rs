//! `[failsafe]`: what the supervisor does when the vehicle's own failsafe disarmed it
//! because it could not hear us.

use serde::{Deserialize, Serialize};

/// What the companion does after the vehicle's failsafe (ArduSub's pilot-input or GCS
/// failsafe, `ArduSub/failsafe.cpp`) disarmed it because it could not hear us.
///
/// A disarm counts as the failsafe's when the vehicle's failsafe STATUSTEXT ("Lost manual
/// control", "MYGCS: …, heartbeat lost") arrived, or when we had lost its odometry between
/// the last HEARTBEAT that showed it armed and the first that showed it disarmed (the
/// STATUSTEXT is then usually lost in the same gap). A disarm on a healthy link is the
/// pilot's and always ends the mission.
///
/// The default is `Abort`: ArduSub itself never re-arms after a failsafe, the vehicle has
/// drifted with its thrusters off meanwhile, and nobody has confirmed that starting them
/// again is safe (a diver, a snagged tether, a pilot on another console), so re-arming on
/// our own is a choice the operator makes in advance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum AfterFailsafeDisarm {
    /// End the mission (exit 2).
    #[default]
    Abort,
    /// Re-arm in ALT_HOLD, dive back to the survey depth and continue from where it was,
    /// at most `max_resumes` times.
    Resume,
}

/// `[failsafe]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Failsafe {
    pub after_failsafe_disarm: AfterFailsafeDisarm,
    /// Resumes per flight at most, [0, 100]: a link that keeps dropping for longer than
    /// the vehicle's timeouts is not one to keep flying on; 3.
    pub max_resumes: u32,
}

impl Default for Failsafe {
    fn default() -> Self {
        Failsafe {
            after_failsafe_disarm: AfterFailsafeDisarm::Abort,
            max_resumes: 3,
        }
    }
}

impl Failsafe {
    pub fn validate(&self) -> Result<(), String> {
        if self.max_resumes > 100 {
            return Err(format!(
                "failsafe.max_resumes = {}: must be in [0, 100]",
                self.max_resumes
            ));
        }
        Ok(())
    }
}

/// ArduSub's failsafe texts (`ArduSub/failsafe.cpp`: `failsafe_pilot_input_check`,
/// `failsafe_gcs_check`).
pub fn is_failsafe_text(text: &str) -> bool {
    text == "Lost manual control"
        || (text.starts_with("MYGCS: ") && text.ends_with("heartbeat lost"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failsafe_disarm_aborts_by_default_and_reads_ardusubs_texts() {
        assert_eq!(
            Failsafe::default().after_failsafe_disarm,
            AfterFailsafeDisarm::Abort
        );
        let f: Failsafe = toml::from_str(r#"after_failsafe_disarm = "resume""#).unwrap();
        assert_eq!(f.after_failsafe_disarm, AfterFailsafeDisarm::Resume);
        assert!(toml::from_str::<Failsafe>(r#"after_failsafe_disarm = "retry""#).is_err());
        assert!(is_failsafe_text("Lost manual control"));
        assert!(is_failsafe_text("MYGCS: 255, heartbeat lost"));
        assert!(!is_failsafe_text("GCS Failsafe Cleared"));
        assert!(!is_failsafe_text("Disarming motors"));
        assert!(
            Failsafe {
                max_resumes: 1000,
                ..Default::default()
            }
            .validate()
            .is_err()
        );
    }
}
