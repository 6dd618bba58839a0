//! `[dive]`: how the supervisor takes the vehicle down to the survey depth before flying,
//! and back there after a failsafe resume. ALT_HOLD holds whatever depth the throttle
//! leaves it at; the dive is a steady down demand until the depth is reached.

use serde::{Deserialize, Serialize};

/// `[dive]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Dive {
    /// Heave demand while diving, a fraction of full down authority, [-1, 0). −0.2: in
    /// ALT_HOLD ArduSub turns it into a descent rate well inside PILOT_SPEED_DN, gentle on
    /// the tether and the ALT_HOLD capture.
    pub heave: f64,
    /// At depth when within this of the survey depth, m, (0, 1]: 0.05 m, twice the
    /// depth sensor's noise.
    pub depth_tolerance_m: f64,
    /// Neutral this long after reaching the depth before flying, s, [0, 10]: ALT_HOLD
    /// sets its target depth when the throttle returns to neutral, and the vertical
    /// speed takes about 0.5 s to settle.
    pub settle_s: f64,
}

impl Default for Dive {
    fn default() -> Self {
        Dive {
            heave: -0.2,
            depth_tolerance_m: 0.05,
            settle_s: 0.5,
        }
    }
}

impl Dive {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.heave.is_finite() && (-1.0..0.0).contains(&self.heave)) {
            return Err(format!(
                "dive.heave = {}: must be in [-1, 0) (down)",
                self.heave
            ));
        }
        if !(self.depth_tolerance_m > 0.0 && self.depth_tolerance_m <= 1.0) {
            return Err(format!(
                "dive.depth_tolerance_m = {}: must be in (0, 1] m",
                self.depth_tolerance_m
            ));
        }
        if !(self.settle_s.is_finite() && (0.0..=10.0).contains(&self.settle_s)) {
            return Err(format!(
                "dive.settle_s = {}: must be in [0, 10] s",
                self.settle_s
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_an_upward_dive_is_refused() {
        Dive::default().validate().unwrap();
        let up = Dive {
            heave: 0.2,
            ..Default::default()
        };
        assert!(up.validate().unwrap_err().contains("dive.heave"));
    }
}
