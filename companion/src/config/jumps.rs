//! `[jumps]` of a controller file: how an estimate jump is absorbed (`control::jumps` runs
//! it). Not in the paper's parameters; section 4.3's `[ppc]` is untouched by it.

use serde::{Deserialize, Serialize};

/// `[jumps]` of a controller file; see `control::jumps` for the method.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct JumpParams {
    /// Absorb estimate jumps as a reference shift. Default true; false gives the law the
    /// estimate as it comes (a 1 Hz acoustic fix then breaks the 0.1 m funnel).
    pub enabled: bool,
    /// Samples over which the position's change is compared with the integral of the
    /// reported velocity, ≥ 2. Default 20 (1 s at 20 Hz): EKF3's output predictor spreads a
    /// fix's correction over about 0.5 s (EK3_TAU_OUTPUT 0.25 s), so one window holds most of
    /// it.
    pub window: usize,
    /// A window's inconsistency is a jump beyond this many standard deviations of what the
    /// measured noise explains, > 0. Default 4 (a false alarm every ~16,000 windows of white
    /// noise, and a false alarm only shifts the reference by a few σ, which then returns).
    pub k_sigma: f64,
    /// Smallest jump absorbed, m, > 0. Default 0.02: a fifth of section 4.3's funnel floor
    /// ρ_p∞ = 0.1 m, which the law absorbs as an ordinary error.
    pub min_jump_m: f64,
    /// Speed at which the shift returns to zero, as a fraction of the velocity funnel's floor
    /// ρ_v∞, in (0, 1]. Default 0.25 (0.05 m/s with section 4.3's ρ_v∞ = 0.2 m/s): a
    /// reference moving that fast costs the law k_p·T(ξ) = 0.05 m/s, ξ ≈ 0.025 of the funnel.
    pub return_fraction: f64,
    /// Odometry gap beyond which the window starts afresh, s, > 0. Default 0.5.
    pub max_gap_s: f64,
}

impl Default for JumpParams {
    fn default() -> Self {
        JumpParams {
            enabled: true,
            window: 20,
            k_sigma: 4.0,
            min_jump_m: 0.02,
            return_fraction: 0.25,
            max_gap_s: 0.5,
        }
    }
}

impl JumpParams {
    /// Range checks, naming the key.
    pub fn validate(&self) -> Result<(), String> {
        let bad = |k: &str, want: &str, v: f64| Err(format!("jumps.{k} = {v}: must be {want}"));
        if !(2..=1000).contains(&self.window) {
            return bad("window", "in 2..=1000", self.window as f64);
        }
        if !(self.k_sigma.is_finite() && self.k_sigma > 0.0) {
            return bad("k_sigma", "> 0", self.k_sigma);
        }
        if !(self.min_jump_m.is_finite() && self.min_jump_m > 0.0) {
            return bad("min_jump_m", "> 0", self.min_jump_m);
        }
        if !(self.return_fraction > 0.0 && self.return_fraction <= 1.0) {
            return bad("return_fraction", "in (0, 1]", self.return_fraction);
        }
        if !(self.max_gap_s.is_finite() && self.max_gap_s > 0.0) {
            return bad("max_gap_s", "> 0", self.max_gap_s);
        }
        Ok(())
    }
}
