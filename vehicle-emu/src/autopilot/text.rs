//! A STATUSTEXT the autopilot has to say (a leaf, so that the modes' own modules can say things
//! without importing the autopilot that runs them).

use mavlink::dialects::ardupilotmega::MavSeverity;

/// A STATUSTEXT to send to every link.
#[derive(Debug, Clone, PartialEq)]
pub struct Text {
    pub severity: MavSeverity,
    pub text: String,
}

impl Text {
    pub fn new(severity: MavSeverity, text: impl Into<String>) -> Self {
        Text {
            severity,
            text: text.into(),
        }
    }
}
