//! Condition (10) as a tool (the paper's future work): does τ_max suffice for the funnels
//! on this vehicle and this plan, and if not, what are the tightest funnels it does hold?
//!
//! Theorem 1 asks τ_i,max ≥ max{τ_i,max(0), sup F_v,i} with
//! F_v,i = |(C v̄)_i| + |d_i| + m_i |v̄̇_d,i| + m_i |ρ̇_v,i|. Taken literally over the whole set
//! S̄_v the supremum is far from what a flight needs (m|v̇_d| alone is tens of newtons at
//! ρ_p∞ = 0.1 m), so [`evaluate`] reads each term on the plan the vehicle will fly, per body
//! axis, in normalised force (the actuator model's full authority = 1):
//! - |d_i|: hydrodynamic damping at the cruise speed plus the current (the heading is held,
//!   so either body axis may meet the whole speed);
//! - m_i |v̄̇_d,i|: the reference's acceleration, the cruise profile's `cruise_accel_mps2`;
//! - m_i |ρ̇_v,i|: the velocity funnel's fastest shrink, λ_v (ρ_v0 − ρ_v∞), at its start;
//! - (C v̄)_i: zero, ALT_HOLD holds the heading (r ≈ 0);
//! - τ_i,max(0): the law's demand when a funnel starts with the largest error guidance
//!   allows (`funnel_margin` ρ_p0, at rest); above τ_max the modification absorbs it.
//!
//! and adds what the continuous-time theorem leaves out but a sampled, lagging vehicle
//! cannot: the floor of ρ_p∞ (odometry noise, and the distance covered at full acceleration
//! over one control period plus the thrusters' lag and the link's delay; plus a dead-band
//! limit cycle when the dead band is not compensated), the funnel's shrink rate against
//! the speed left over at τ_max, and the corners the cruise target takes without stopping
//! (the velocity step there must be absorbed inside half the funnel floor).
//!
//! [`propose`] then gives the tightest feasible ρ_p∞, the fastest feasible λ_p and λ_v, and
//! if even the cruise speed cannot be held, a cruise speed that can.

use crate::config::controller::{ControllerConfig, GuidanceMode};
use crate::control::actuator::ActuatorModel;
use crate::control::filter::{NoiseFigures, steady_state_pos_std_m};
use crate::control::ppc::{transform, transform_deriv};
use serde::Serialize;
use vehicle_emu::model::params::VehicleParams;

/// What the check needs besides the controller parameters.
#[derive(Debug, Clone)]
pub struct TuneInputs {
    pub vehicle: VehicleParams,
    pub actuator: ActuatorModel,
    /// τ_max the setpoint can carry ([`ActuatorModel::reachable_tau`] at the pilot gain).
    pub tau_reachable: [f64; 2],
    pub control_rate_hz: f64,
    /// One-way link delay, s (0 for the embedded emulator).
    pub link_delay_s: f64,
    /// Water current speed, m/s.
    pub current_mps: f64,
    /// The plan's path (local NED, m).
    pub path: Vec<[f64; 2]>,
}

/// One axis of the verdict.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct AxisCheck {
    pub axis: &'static str,
    /// τ_max flown (the configured one, limited by what the setpoint can carry).
    pub tau_max: f64,
    /// F_v's terms, normalised force: damping, reference acceleration, ρ̇_v.
    pub tau_damping: f64,
    pub tau_reference_accel: f64,
    pub tau_rho_v_rate: f64,
    /// sup F_v over the plan, normalised: the sum of the three.
    pub tau_needed: f64,
    /// τ(0) at a funnel start with the largest allowed error.
    pub tau_at_start: f64,
    /// Speed the axis reaches at τ_max against damping, m/s.
    pub speed_at_tau_max_mps: f64,
    /// Closing speed the position funnel demands of a target that starts with the largest
    /// error guidance allows (`funnel_margin` ρ_p0): max over t of
    /// (margin ρ_p0 − ρ_p(t))/t, m/s.
    pub closing_speed_needed_mps: f64,
    /// Speed left for closing the funnel: speed at τ_max − cruise speed, m/s.
    pub speed_margin_mps: f64,
    /// Smallest ρ_p∞ the sampled loop can hold, m.
    pub rho_p_floor_m: f64,
    /// ρ_p∞ the uncut corners need (velocity step absorbed in half the floor), m.
    pub rho_p_corner_m: f64,
}

/// The verdict of condition (10) on a plan.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct FunnelCheck {
    pub feasible: bool,
    /// min over the axes and conditions of (available − needed)/available: > 0 feasible.
    pub margin: f64,
    /// Which condition sets the margin.
    pub binding: String,
    pub axes: [AxisCheck; 2],
    /// Largest direction change the cruise target takes without stopping, degrees.
    pub max_uncut_corner_deg: f64,
    /// What was checked: ρ_p∞, λ_p, ρ_v0, ρ_v∞, λ_v, τ_max, cruise speed.
    pub parameters: FunnelParameters,
    /// Conditions that fail, in words.
    pub failures: Vec<String>,
    /// The odometry's white noise the floor accounts for: `[filter]`'s declared figures,
    /// else the vehicle file's `odometry_*_noise_std` keys (or what `tune` was told).
    pub odometry_noise: NoiseFigures,
    /// What the measurement filter leaves of that noise on the position, std m: 3σ of it
    /// is the noise's share of the ρ_p∞ floor.
    pub filtered_pos_std_m: f64,
}

/// The funnel parameters a check or a proposal is about.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct FunnelParameters {
    pub rho_p0: [f64; 2],
    pub rho_p_inf: [f64; 2],
    pub lambda_p: [f64; 2],
    pub rho_v0: [f64; 2],
    pub rho_v_inf: [f64; 2],
    pub lambda_v: [f64; 2],
    pub tau_max: [f64; 2],
    pub cruise_speed_mps: f64,
}

impl FunnelParameters {
    pub fn of(c: &ControllerConfig) -> Self {
        FunnelParameters {
            rho_p0: c.ppc.rho_p0,
            rho_p_inf: c.ppc.rho_p_inf,
            lambda_p: c.ppc.lambda_p,
            rho_v0: c.ppc.rho_v0,
            rho_v_inf: c.ppc.rho_v_inf,
            lambda_v: c.ppc.lambda_v,
            tau_max: c.ppc.tau_max,
            cruise_speed_mps: c.guidance.cruise_speed_mps,
        }
    }

    /// `c` with these funnels.
    pub fn apply(&self, c: &ControllerConfig) -> ControllerConfig {
        let mut out = c.clone();
        out.ppc.rho_p_inf = self.rho_p_inf;
        out.ppc.lambda_p = self.lambda_p;
        out.ppc.rho_v_inf = self.rho_v_inf;
        out.ppc.lambda_v = self.lambda_v;
        out.guidance.cruise_speed_mps = self.cruise_speed_mps;
        out
    }
}

/// Damping force on body axis `i` at speed `v` ≥ 0, N.
fn damping_n(vp: &VehicleParams, i: usize, v: f64) -> f64 {
    let h = &vp.hydrodynamics;
    h.linear_damping[i] * v + h.quadratic_damping[i] * v * v
}

/// Mass plus added mass on body axis `i`, kg.
fn mass_kg(vp: &VehicleParams, i: usize) -> f64 {
    vp.rigid_body.mass_kg + vp.hydrodynamics.added_mass[i]
}

/// Speed at which damping equals `force_n`, m/s.
fn speed_for_force(vp: &VehicleParams, i: usize, force_n: f64) -> f64 {
    let (a, b) = (
        vp.hydrodynamics.quadratic_damping[i],
        vp.hydrodynamics.linear_damping[i],
    );
    if force_n <= 0.0 {
        0.0
    } else if a <= 0.0 {
        force_n / b.max(1e-9)
    } else {
        (-b + (b * b + 4.0 * a * force_n).sqrt()) / (2.0 * a)
    }
}

/// The constant closing speed that keeps an error starting at `e0` inside
/// ρ_p(t) = (ρ0 − ρ∞) e^{−λt} + ρ∞ until it reaches ρ∞: max over t of (e0 − ρ_p(t))/t.
fn closing_speed_needed(e0: f64, rho0: f64, rho_inf: f64, lambda: f64) -> f64 {
    let horizon = 10.0 / lambda.max(1e-6);
    (1..=2000)
        .map(|k| {
            let t = horizon * k as f64 / 2000.0;
            (e0 - crate::control::ppc::performance(rho0, rho_inf, lambda, t)) / t
        })
        .fold(0.0, f64::max)
}

/// Largest turn at a path vertex that the cruise target takes without stopping, degrees.
fn max_uncut_corner_deg(path: &[[f64; 2]], corner_deg: f64) -> f64 {
    let mut worst: f64 = 0.0;
    for k in 1..path.len().saturating_sub(1) {
        let a = [path[k][0] - path[k - 1][0], path[k][1] - path[k - 1][1]];
        let b = [path[k + 1][0] - path[k][0], path[k + 1][1] - path[k][1]];
        let (na, nb) = (a[0].hypot(a[1]), b[0].hypot(b[1]));
        if na < 1e-9 || nb < 1e-9 {
            continue;
        }
        let c = ((a[0] * b[0] + a[1] * b[1]) / (na * nb)).clamp(-1.0, 1.0);
        let deg = c.acos().to_degrees();
        if deg <= corner_deg {
            worst = worst.max(deg);
        }
    }
    worst
}

/// Evaluates condition (10) and the sampled-loop conditions for `c` on `inp`.
pub fn evaluate(c: &ControllerConfig, inp: &TuneInputs) -> FunnelCheck {
    let vp = &inp.vehicle;
    let g = &c.guidance;
    let p = &c.ppc;
    let cruise = match g.mode {
        GuidanceMode::Cruise => g.cruise_speed_mps,
        // The paper's waypoints: the error closes at up to what the funnel shrink asks.
        GuidanceMode::Waypoint => 0.0,
    };
    let corner_deg = match g.mode {
        GuidanceMode::Cruise => max_uncut_corner_deg(&inp.path, g.corner_angle_deg),
        GuidanceMode::Waypoint => 0.0,
    };
    let h = 1.0 / inp.control_rate_hz.max(1e-3);
    let dead_time = h + vp.t200.time_constant_s + 2.0 * inp.link_delay_s;
    let odometry_noise = NoiseFigures {
        pos_std_m: c
            .filter
            .pos_noise_std_m
            .unwrap_or(vp.environment.odometry_pos_noise_std_m),
        vel_std_mps: c
            .filter
            .vel_noise_std_mps
            .unwrap_or(vp.environment.odometry_vel_noise_std_mps),
        samples: 0,
    };
    let noise = steady_state_pos_std_m(&c.filter, &odometry_noise, h);
    let mut failures = Vec::new();
    let mut margin = f64::INFINITY;
    let mut binding = String::new();
    let mut note = |m: f64, what: String, failures: &mut Vec<String>| {
        if m < margin {
            margin = m;
            binding = what.clone();
        }
        if m < 0.0 {
            failures.push(what);
        }
    };
    let names = ["surge", "sway"];
    let axes = [0, 1].map(|i| {
        let full = inp.actuator.full_force_n[i];
        let tau_max = p.tau_max[i].min(inp.tau_reachable[i]);
        let speed = cruise + inp.current_mps;
        let tau_damping = damping_n(vp, i, speed) / full;
        let tau_reference_accel = mass_kg(vp, i) * g.cruise_accel_mps2 / full;
        let tau_rho_v_rate = mass_kg(vp, i) * p.lambda_v[i] * (p.rho_v0[i] - p.rho_v_inf[i]) / full;
        let tau_needed = tau_damping + tau_reference_accel + tau_rho_v_rate;
        // τ(0): error funnel_margin·ρ_p0 at rest, v_d from eq. 7, eq. 9 at ρ_v0.
        let v_d0 = p.k_p[i] * transform(g.funnel_margin);
        let xi_v0 = (v_d0 / p.rho_v0[i]).min(1.0 - 1e-6);
        let tau_at_start = p.k_v[i] / p.rho_v0[i] * transform_deriv(xi_v0) * transform(xi_v0);
        let speed_at_tau_max = speed_for_force(vp, i, tau_max * full - damping_n(vp, i, 0.0));
        let shrink = closing_speed_needed(
            g.funnel_margin * p.rho_p0[i],
            p.rho_p0[i],
            p.rho_p_inf[i],
            p.lambda_p[i],
        );
        let speed_margin = speed_at_tau_max - cruise - inp.current_mps;
        // Floor: 3σ of the odometry noise the law sees (after the measurement filter) + the
        // distance a full-τ_max acceleration covers over the dead time before the law can
        // react.
        let accel = tau_max * full / mass_kg(vp, i);
        let mut floor = 3.0 * noise + 0.5 * accel * dead_time * dead_time;
        if !inp.actuator.compensating {
            // The uncompensated dead band: the law's demand crosses it only after the
            // current has pushed the vehicle for a dead time (relay with dead zone).
            let db = vp.t200.dead_band_us / 400.0;
            floor += (inp.current_mps + db * accel * dead_time) * dead_time;
        }
        // An uncut corner: velocity step Δv = 2 V sin(θ/2), absorbed at the acceleration
        // left at cruise speed; the distance must fit in half the funnel floor.
        let dv = 2.0 * cruise * (corner_deg.to_radians() / 2.0).sin();
        let a_left = ((tau_max - tau_damping) * full / mass_kg(vp, i)).max(1e-9);
        let corner = 2.0 * dv * dv / (2.0 * a_left);
        AxisCheck {
            axis: names[i],
            tau_max,
            tau_damping,
            tau_reference_accel,
            tau_rho_v_rate,
            tau_needed,
            tau_at_start,
            speed_at_tau_max_mps: speed_at_tau_max,
            closing_speed_needed_mps: shrink,
            speed_margin_mps: speed_margin,
            rho_p_floor_m: floor,
            rho_p_corner_m: corner,
        }
    });
    for (i, a) in axes.iter().enumerate() {
        note(
            (a.tau_max - a.tau_needed) / a.tau_max,
            format!(
                "{}: thrust {:.3} needed of tau_max {:.3} (damping at cruise speed + current {:.3}, reference acceleration {:.3}, rho_v shrink {:.3})",
                a.axis,
                a.tau_needed,
                a.tau_max,
                a.tau_damping,
                a.tau_reference_accel,
                a.tau_rho_v_rate
            ),
            &mut failures,
        );
        let rho = p.rho_p_inf[i];
        note(
            (rho - a.rho_p_floor_m) / rho,
            format!(
                "{}: rho_p_inf {:.3} m against the sampled loop's floor {:.3} m",
                a.axis, rho, a.rho_p_floor_m
            ),
            &mut failures,
        );
        note(
            (rho - a.rho_p_corner_m) / rho,
            format!(
                "{}: a {:.0} deg corner at cruise speed needs rho_p_inf >= {:.3} m (given {:.3} m)",
                a.axis, corner_deg, a.rho_p_corner_m, rho
            ),
            &mut failures,
        );
        if a.speed_margin_mps > 0.0 || a.closing_speed_needed_mps > 0.0 {
            note(
                (a.speed_margin_mps - a.closing_speed_needed_mps)
                    / a.speed_margin_mps.abs().max(1e-9),
                format!(
                    "{}: the funnel asks a closing speed of {:.3} m/s, the speed left at tau_max is {:.3} m/s",
                    a.axis, a.closing_speed_needed_mps, a.speed_margin_mps
                ),
                &mut failures,
            );
        }
    }
    FunnelCheck {
        feasible: failures.is_empty(),
        margin,
        binding,
        axes,
        max_uncut_corner_deg: corner_deg,
        parameters: FunnelParameters::of(c),
        failures,
        odometry_noise,
        filtered_pos_std_m: noise,
    }
}

/// The tightest funnels `inp` holds with `c`'s τ_max: ρ_p∞ at its floor (or the corners'
/// need) with a 25 % margin, the fastest λ_p the speed left allows, the fastest λ_v the
/// thrust left allows; the cruise speed lowered only if the thrust cannot hold it.
/// Never tighter than asked: a feasible `c` is returned as it is.
pub fn propose(c: &ControllerConfig, inp: &TuneInputs) -> (FunnelParameters, FunnelCheck) {
    let check = evaluate(c, inp);
    if check.feasible {
        return (FunnelParameters::of(c), check);
    }
    let vp = &inp.vehicle;
    let mut fp = FunnelParameters::of(c);
    const MARGIN: f64 = 0.8;
    for i in 0..2 {
        let full = inp.actuator.full_force_n[i];
        let tau_max = check.axes[i].tau_max;
        // Cruise speed: damping at (V + current) within 60 % of τ_max, leaving the rest
        // for the reference's and the funnel's accelerations.
        let v_hold = speed_for_force(vp, i, 0.6 * tau_max * full) - inp.current_mps;
        if fp.cruise_speed_mps > v_hold {
            fp.cruise_speed_mps = (v_hold * 100.0).floor().max(1.0) / 100.0;
        }
    }
    for _ in 0..4 {
        let probe = evaluate(&fp.apply(c), inp);
        for i in 0..2 {
            let a = &probe.axes[i];
            let full = inp.actuator.full_force_n[i];
            let m = mass_kg(vp, i);
            let need = a.rho_p_floor_m.max(a.rho_p_corner_m) / MARGIN;
            fp.rho_p_inf[i] = ((need.max(c.ppc.rho_p_inf[i]) * 1000.0).ceil()) / 1000.0;
            // The fastest λ_p whose closing speed fits in the speed left (bisection: the
            // closing speed grows with λ_p).
            let spare = MARGIN * a.speed_margin_mps.max(0.0);
            let e0 = c.guidance.funnel_margin * fp.rho_p0[i];
            let closing = |l: f64| closing_speed_needed(e0, fp.rho_p0[i], fp.rho_p_inf[i], l);
            if closing(c.ppc.lambda_p[i]) > spare {
                let (mut lo, mut hi) = (1e-3, c.ppc.lambda_p[i]);
                for _ in 0..40 {
                    let mid = 0.5 * (lo + hi);
                    if closing(mid) > spare {
                        hi = mid;
                    } else {
                        lo = mid;
                    }
                }
                fp.lambda_p[i] = lo;
            } else {
                fp.lambda_p[i] = c.ppc.lambda_p[i];
            }
            let left = MARGIN * a.tau_max - a.tau_damping - a.tau_reference_accel;
            let vspan = (fp.rho_v0[i] - fp.rho_v_inf[i]).max(1e-9);
            fp.lambda_v[i] = c.ppc.lambda_v[i]
                .min((left * full / (m * vspan)).max(0.0))
                .max(1e-3);
            fp.lambda_p[i] = (fp.lambda_p[i] * 1000.0).floor().max(1.0) / 1000.0;
            fp.lambda_v[i] = (fp.lambda_v[i] * 1000.0).floor().max(1.0) / 1000.0;
        }
    }
    let final_check = evaluate(&fp.apply(c), inp);
    (fp, final_check)
}

/// The side overlap (`[planner] overlap`) that leaves no gap between neighbouring true
/// swaths when the navigation's cross-track estimate error stays within `e95_m` (95 %):
/// each of two neighbours may be off by e towards the other, so the swaths must share 2e,
/// overlap ≥ 2·e95/footprint (rounded up to a hundredth; capped at the planner's largest).
pub fn overlap_for_navigation(e95_m: f64, footprint_m: f64) -> Result<f64, String> {
    if !(e95_m.is_finite() && e95_m >= 0.0) {
        return Err(format!(
            "the estimate error must be a distance >= 0 m, got {e95_m}"
        ));
    }
    if !(footprint_m.is_finite() && footprint_m > 0.0) {
        return Err(format!("the footprint must be > 0 m, got {footprint_m}"));
    }
    let o = (2.0 * e95_m / footprint_m * 100.0 - 1e-9).ceil() / 100.0;
    if o > planner::sweep::MAX_OVERLAP {
        return Err(format!(
            "a 95 % estimate error of {e95_m} m needs an overlap of {o:.2} of the {footprint_m} m \
             footprint, more than the planner's {}: the navigation cannot keep this footprint's \
             swaths together",
            planner::sweep::MAX_OVERLAP
        ));
    }
    Ok(o.max(0.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inputs(c: &ControllerConfig) -> TuneInputs {
        let vehicle: VehicleParams = VehicleParams::default();
        let actuator = ActuatorModel::new(&vehicle, true, 0.0);
        let _ = c;
        TuneInputs {
            tau_reachable: actuator.reachable_tau(1.0),
            vehicle,
            actuator,
            control_rate_hz: 20.0,
            link_delay_s: 0.0,
            current_mps: 0.0,
            // A lawnmower: 20 m rows 1 m apart (U-turns are 90° corners: stops).
            path: vec![
                [0.0, 0.0],
                [20.0, 0.0],
                [20.0, 1.0],
                [0.0, 1.0],
                [0.0, 2.0],
                [20.0, 2.0],
            ],
        }
    }

    #[test]
    fn the_papers_funnels_are_feasible_on_the_compensated_bluerov2() {
        let c = ControllerConfig::default();
        let chk = evaluate(&c, &inputs(&c));
        assert!(chk.feasible, "{:#?}", chk.failures);
        assert!(chk.margin > 0.0 && chk.margin < 1.0);
        let (fp, _) = propose(&c, &inputs(&c));
        assert_eq!(
            fp,
            FunnelParameters::of(&c),
            "a feasible set is kept as it is"
        );
    }

    #[test]
    fn a_weak_vehicle_gets_wider_slower_funnels_that_pass_the_check() {
        let mut c = ControllerConfig::default();
        c.ppc.tau_max = [0.1, 0.1];
        let inp = inputs(&c);
        let chk = evaluate(&c, &inp);
        assert!(!chk.feasible);
        let (fp, after) = propose(&c, &inp);
        assert!(after.feasible, "{:#?}", after.failures);
        for i in 0..2 {
            assert!(fp.rho_p_inf[i] >= c.ppc.rho_p_inf[i]);
            assert!(fp.lambda_p[i] <= c.ppc.lambda_p[i]);
            assert!(fp.lambda_v[i] <= c.ppc.lambda_v[i]);
        }
        assert!(fp.cruise_speed_mps < c.guidance.cruise_speed_mps);
    }

    /// The floor accounts for the odometry's noise as the measurement filter leaves it:
    /// 5 cm / 2 cm/s of white noise unfiltered puts the floor above the paper's 0.1 m
    /// (named, and a wider funnel proposed); filtered, section 4.3's funnel holds.
    #[test]
    fn the_floor_takes_the_odometry_noise_after_the_filter() {
        let mut c = ControllerConfig::default();
        let mut inp = inputs(&c);
        inp.vehicle.environment.odometry_pos_noise_std_m = 0.05;
        inp.vehicle.environment.odometry_vel_noise_std_mps = 0.02;
        let filtered = evaluate(&c, &inp);
        assert!(filtered.feasible, "{:#?}", filtered.failures);
        assert_eq!(filtered.odometry_noise.pos_std_m, 0.05);
        assert!(
            filtered.filtered_pos_std_m < 0.02,
            "{}",
            filtered.filtered_pos_std_m
        );
        c.filter.enabled = false;
        let raw = evaluate(&c, &inp);
        assert!(!raw.feasible);
        assert_eq!(raw.filtered_pos_std_m, 0.05);
        assert!(
            raw.failures
                .iter()
                .any(|f| f.contains("rho_p_inf") && f.contains("floor")),
            "{:#?}",
            raw.failures
        );
        let (fp, after) = propose(&c, &inp);
        assert!(after.feasible, "{:#?}", after.failures);
        assert!(fp.rho_p_inf[0] >= 0.15 && fp.rho_p_inf[1] >= 0.15, "{fp:?}");
        // Declared noise in [filter] takes precedence over the vehicle file's keys.
        c.filter.pos_noise_std_m = Some(0.01);
        assert_eq!(evaluate(&c, &inp).odometry_noise.pos_std_m, 0.01);
    }

    #[test]
    fn the_overlap_covers_twice_the_estimate_error() {
        assert_eq!(overlap_for_navigation(0.0, 1.0), Ok(0.0));
        assert_eq!(overlap_for_navigation(0.1, 1.0), Ok(0.2));
        assert_eq!(overlap_for_navigation(0.123, 1.0), Ok(0.25));
        assert_eq!(overlap_for_navigation(0.25, 2.0), Ok(0.25));
        assert!(
            overlap_for_navigation(0.6, 1.0)
                .unwrap_err()
                .contains("cannot keep")
        );
        assert!(overlap_for_navigation(-1.0, 1.0).is_err());
    }

    #[test]
    fn a_current_beyond_the_thrust_is_infeasible_and_named() {
        let c = ControllerConfig::default();
        let mut inp = inputs(&c);
        inp.current_mps = 2.0;
        let chk = evaluate(&c, &inp);
        assert!(!chk.feasible);
        assert!(
            chk.failures.iter().any(|f| f.contains("thrust")),
            "{:?}",
            chk.failures
        );
    }

    #[test]
    fn without_compensation_the_floor_rises() {
        let c = ControllerConfig::default();
        let mut inp = inputs(&c);
        let with = evaluate(&c, &inp).axes[0].rho_p_floor_m;
        inp.actuator = ActuatorModel::new(&inp.vehicle, false, 0.0);
        let without = evaluate(&c, &inp).axes[0].rho_p_floor_m;
        assert!(without > with, "{without} vs {with}");
    }
}
