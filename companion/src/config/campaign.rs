//! The robustness campaign's ranges (`params/campaign/default.toml`, section `[campaign]`):
//! what `companion campaign` draws each perturbed vehicle from, and the goal it is judged by.
//!
//! Each range is `[lo, hi]`, drawn uniformly; a per-thruster range is drawn for each of the six
//! thrusters independently. The navigation errors are not repeated here: they come from the
//! preset's documented ranges (`vehicle_emu::model::navigation::NavigationRanges`).
//!
//! # Sources of the default ranges
//! - Thruster gain 0.85–1.05: unit-to-unit spread, wear and fouling of a T200 (**assumed**:
//!   Blue Robotics publishes one curve; a fouled or nicked propeller loses thrust, a new one does
//!   not gain much over the table).
//! - Dead band 25–36 µs: ArduSub SITL's 25 µs up to the 28–36 µs of Blue Robotics' T200 data set
//!   (below 300 rpm set to 0; `../shared/reference/ardusub-mavlink.md` D4).
//! - Linear fraction 0.15–0.4: about the table's 0.3 (fitted by eye to the chart's mid-range) and
//!   the off-table vehicle's 0.15 (`params/vehicle/bluerov2-14v.toml`): **assumed**.
//! - Lag 0.05–0.2 s: the order of magnitude of thruster-dynamics models, no primary source
//!   (the table's 0.1 s, the off-table vehicle's 0.15 s): **assumed**.
//! - Battery open-circuit voltage 14.0–16.8 V: a 4S Li-ion pack (Blue Robotics' BlueROV2
//!   battery: 14.8 V nominal, 16.8 V full) from full down to about 3.5 V a cell, where a pilot
//!   would recover the vehicle.
//! - Internal resistance 0.02–0.06 Ω: **assumed** (a fresh to an aged 4S pack with its wiring).
//! - Current 0–0.1 m/s, any direction, varying by 0–0.03 m/s (std, 60 s correlation): a
//!   sheltered harbour, lake or test tank, where a BlueROV2 survey at 0.3 m/s is planned;
//!   **assumed** (not a measured site).

use serde::{Deserialize, Serialize};
use std::path::Path;

/// A closed range `[lo, hi]`, drawn uniformly.
pub type Range = [f64; 2];

/// `[campaign]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CampaignParams {
    /// Factor on each thruster's thrust (over the vehicle file's own gain), in [0, 2].
    pub thruster_gain: Range,
    /// Each thruster's dead band half-width, µs, ≥ 0.
    pub thruster_dead_band_us: Range,
    /// Each thruster's linear share of the curve, in [0, 1].
    pub thruster_linear_fraction: Range,
    /// Each thruster's lag, s, > 0.
    pub thruster_time_constant_s: Range,
    /// The battery's open-circuit voltage, V, in (0, 60].
    pub battery_open_circuit_voltage_v: Range,
    /// The battery's internal resistance, Ω, in [0, 1].
    pub battery_internal_resistance_ohm: Range,
    /// Speed of the mean current, m/s, in [0, 5]; its direction is drawn uniformly.
    pub current_mps: Range,
    /// Std of the current's slow variation, m/s, ≥ 0.
    pub current_variation_mps: Range,
    /// The floor's depth, m (the DVL's altitude is the floor minus the survey depth); absent:
    /// the vehicle file's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub floor_depth_m: Option<f64>,
    /// The goal: at least this fraction of the vehicles hold the funnel and reach
    /// `goal_coverage_true`, in (0, 1]. 0.95: issue 16's acceptance.
    pub goal_fraction: f64,
    /// The true coverage each of them must reach, in (0, 1]. 0.95: issue 16's acceptance.
    pub goal_coverage_true: f64,
}

impl Default for CampaignParams {
    fn default() -> Self {
        CampaignParams {
            thruster_gain: [0.85, 1.05],
            thruster_dead_band_us: [25.0, 36.0],
            thruster_linear_fraction: [0.15, 0.4],
            thruster_time_constant_s: [0.05, 0.2],
            battery_open_circuit_voltage_v: [14.0, 16.8],
            battery_internal_resistance_ohm: [0.02, 0.06],
            current_mps: [0.0, 0.1],
            current_variation_mps: [0.0, 0.03],
            floor_depth_m: None,
            goal_fraction: 0.95,
            goal_coverage_true: 0.95,
        }
    }
}

/// The campaign file: one `[campaign]` section.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CampaignFile {
    pub campaign: CampaignParams,
}

/// Whether `v` lies in `r`.
pub fn within(r: &Range, v: f64) -> bool {
    v >= r[0] && v <= r[1]
}

impl CampaignParams {
    /// The ranges with their keys and the interval each must lie in.
    fn ranges(&self) -> [(&'static str, &Range, f64, f64); 8] {
        [
            ("thruster_gain", &self.thruster_gain, 0.0, 2.0),
            (
                "thruster_dead_band_us",
                &self.thruster_dead_band_us,
                0.0,
                200.0,
            ),
            (
                "thruster_linear_fraction",
                &self.thruster_linear_fraction,
                0.0,
                1.0,
            ),
            (
                "thruster_time_constant_s",
                &self.thruster_time_constant_s,
                1e-3,
                10.0,
            ),
            (
                "battery_open_circuit_voltage_v",
                &self.battery_open_circuit_voltage_v,
                1.0,
                60.0,
            ),
            (
                "battery_internal_resistance_ohm",
                &self.battery_internal_resistance_ohm,
                0.0,
                1.0,
            ),
            (
                "current_mps",
                &self.current_mps,
                0.0,
                vehicle_emu::model::params::MAX_CURRENT_MPS,
            ),
            (
                "current_variation_mps",
                &self.current_variation_mps,
                0.0,
                2.0,
            ),
        ]
    }

    /// Every range finite, `lo ≤ hi`, inside what the model accepts; the goal in (0, 1].
    /// Errors name the key (`campaign.…`).
    pub fn validate(&self) -> Result<(), String> {
        for (key, r, min, max) in self.ranges() {
            if !(r[0].is_finite() && r[1].is_finite() && r[0] <= r[1]) {
                return Err(format!(
                    "campaign.{key} must be [lo, hi] with lo <= hi, got {r:?}"
                ));
            }
            if r[0] < min || r[1] > max {
                return Err(format!(
                    "campaign.{key} must lie in [{min}, {max}], got {r:?}"
                ));
            }
        }
        if let Some(f) = self.floor_depth_m
            && !(f.is_finite() && f > 0.0)
        {
            return Err(format!("campaign.floor_depth_m must be > 0 m, got {f}"));
        }
        for (key, v) in [
            ("goal_fraction", self.goal_fraction),
            ("goal_coverage_true", self.goal_coverage_true),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 1.0) {
                return Err(format!("campaign.{key} must be in (0, 1], got {v}"));
            }
        }
        Ok(())
    }
}

/// Reads a campaign file; errors name the file and the key.
pub fn load(path: &Path) -> Result<CampaignParams, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read campaign file {}: {e}", path.display()))?;
    from_toml_str(&text, path)
}

/// Parses and validates a campaign file's text; `origin` names it in errors.
pub fn from_toml_str(text: &str, origin: &Path) -> Result<CampaignParams, String> {
    let f: CampaignFile = toml::from_str(text)
        .map_err(|e| format!("invalid campaign file {}: {e}", origin.display()))?;
    f.campaign
        .validate()
        .map_err(|e| format!("invalid campaign file {}: {e}", origin.display()))?;
    Ok(f.campaign)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_file_equals_the_compiled_in_defaults() {
        let p = crate::config::mission::repo_root().join("params/campaign/default.toml");
        assert_eq!(load(&p).unwrap(), CampaignParams::default());
        assert!(CampaignParams::default().validate().is_ok());
    }

    #[test]
    fn bad_ranges_are_named_with_the_file() {
        let o = Path::new("c.toml");
        let e = from_toml_str("[campaign]\nthruster_gain = [1.1, 0.9]\n", o).unwrap_err();
        assert!(
            e.contains("c.toml") && e.contains("campaign.thruster_gain"),
            "{e}"
        );
        let e = from_toml_str("[campaign]\ncurrent_mps = [0.0, 9.0]\n", o).unwrap_err();
        assert!(e.contains("campaign.current_mps"), "{e}");
        let e = from_toml_str("[campaign]\nthruster_gian = [1, 1]\n", o).unwrap_err();
        assert!(e.contains("thruster_gian"), "{e}");
        let e = from_toml_str("[campaign]\ngoal_fraction = 0\n", o).unwrap_err();
        assert!(e.contains("campaign.goal_fraction"), "{e}");
    }
}
