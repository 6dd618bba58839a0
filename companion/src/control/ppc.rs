//! The paper's prescribed-performance controller with reference modification
//! (section 3.3, eqs. 3 and 5–9; parameters of section 4.3), on the two horizontal axes
//! of the body frame (surge, sway).
//!
//! [`step`] is a pure function of the controller state, the parameters, one odometry
//! sample and the target: no I/O, no clock, no allocation. It is stepped on each
//! odometry sample with the vehicle's own clock (`time_boot_ms` → `t_s`), so it runs
//! the same at any emulator speed-up and on a real vehicle.
//!
//! Per axis i, with t measured from the last (re-)initialisation:
//! - ρ_p(t) = (ρ_p0 − ρ_p∞) e^{−λ_p t} + ρ_p∞, ρ_v likewise;
//! - ξ_p = e/ρ_p (eq. 6), e the position error rotated into the body frame;
//! - v_d = −k_p T(ξ_p) (eq. 7), T(ξ) = ln((1 + ξ)/(1 − ξ));
//! - ξ_v = (v − v_d − v_mod)/ρ_v (eq. 8), v the velocity relative to the target
//!   (the target's feed-forward velocity is 0 for waypoints, as in the paper);
//! - τ = −k_v (1/ρ_v) T'(ξ_v) T(ξ_v) (eq. 9), T'(ξ) = 2/(1 − ξ²);
//! - sat(τ) at ±τ_max (eq. 3) is what is sent;
//! - v̇_mod = −β v_mod + (sat(τ) − τ) (eq. 5).
//!
//! # Sampled-data implementation (implicit discretisation)
//! The law is high-gain near the funnel floor: around ξ_v = 0, τ ≈ −4 k_v (v − …)/ρ_v²,
//! i.e. 100 per m/s at ρ_v∞ = 0.2. Sampled at 20 Hz on a vehicle accelerating at a few
//! m/s² per unit τ, the explicit law chatters between ±τ_max, and the chattering winds
//! up v_mod until it cancels v_d and the position funnel breaks. As in the implicit
//! discretisation of sliding-mode control (Acary & Brogliato 2010), both the law and
//! the modification are therefore evaluated at the end of the coming interval h (the
//! last sample interval), with v, v_d and ρ_v frozen at the sample:
//! - eq. 5, decay exact and coupling implicit:
//!   v_mod⁺ = e^{−β dt} v_mod + (1 − e^{−β dt})/β · Δτ⁺;
//! - eq. 8 on the predicted velocity: ξ_v⁺ = (v + b̂ h sat(τ⁺) − v_d − v_mod⁺)/ρ_v, with
//!   b̂ = `accel_per_tau_mps2`, an upper estimate of the acceleration per unit τ;
//! - eq. 9: τ⁺ = −k_v (1/ρ_v) T'(ξ_v⁺) T(ξ_v⁺);
//! - and, for the thrusters' lag L = `lead_s`, eq. 7 on the error predicted L ahead,
//!   v_d = −k_p T((e + v L)/ρ_p), and b̂ (h + L) as the lead of the velocity.
//!
//! These form one scalar equation in ξ_v⁺ per axis whose residual is strictly monotone,
//! so the root is unique and found by safeguarded Newton. The result is stable for any
//! sample interval and any gain (the per-step velocity correction is at most the
//! b/b̂ share of the error), reduces to the paper's law as h → 0 or with b̂ = 0, and keeps
//! the property that v_mod only changes by decay while τ is not saturated.
//!
//! # Dead time of the loop
//! Over a link, the sample is already old when it arrives (down-link delay) and the
//! setpoint acts later still (up-link delay, the vehicle's input sampling): a dead time D
//! between the measured state and the thrust it answers with. [`step_with_dead_time`] takes
//! D exactly as the thrusters' lag is taken, so the lead becomes L + D in both places:
//! v_d = −k_p T((e + v (L + D))/ρ_p) and b̂ (h + L + D). D is an input of the step, set by
//! the caller from the measured delay (`crate::link::timesync`, `LatencyParams::dead_time_s`: the
//! round trip times a prediction gain); the step reads no clock. D = 0
//! is [`step`]. A non-finite or negative D counts as 0, and D above [`MAX_DEAD_TIME_S`] is
//! held there: see that constant for why.
//!
//! # Broken funnels
//! Where ξ would leave (−1, 1) (the saturation condition (10) fails, or a target starts
//! outside its funnel), ξ is held at ±(1 − [`XI_LIMIT_EPS`]), the step is flagged in
//! [`PpcOutput`] and counted in [`PpcState`]; nothing becomes NaN or infinite.

use crate::config::controller::PpcParams;

/// Distance from ±1 at which ξ is held when a funnel is broken.
pub const XI_LIMIT_EPS: f64 = 1e-6;

/// Longest sample interval used as the prediction horizon of the implicit law, seconds.
pub const MAX_HORIZON_S: f64 = 0.2;

/// Sample interval assumed before two samples were seen, seconds (20 Hz).
pub const DEFAULT_SAMPLE_INTERVAL_S: f64 = 0.05;

/// Longest extra prediction horizon D the law takes, seconds: ten times the thrusters'
/// lag. A second of extrapolation at the paper's cruise speed (0.3 m/s) is 0.3 m, three
/// funnel floors ρ_p∞: beyond that the extrapolation, not the measurement, would decide
/// where the law thinks the vehicle is, and the velocity lead b̂ (h + L + D) would soften the
/// velocity loop until it no longer holds ρ_v. Held here, a bogus input (a stalled link
/// measured as a 5 s round trip) costs at most a softer loop, never an unbounded prediction.
pub const MAX_DEAD_TIME_S: f64 = 1.0;

/// One odometry sample, local NED frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Vehicle time, seconds (from `time_boot_ms`).
    pub t_s: f64,
    /// Horizontal position [north, east], metres.
    pub pos_ned_m: [f64; 2],
    /// Horizontal velocity [north, east], m/s.
    pub vel_ned_mps: [f64; 2],
    /// Heading, radians (0 = north, positive towards east).
    pub yaw_rad: f64,
}

/// What to track: a position and its velocity (feed-forward; zero for a waypoint).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Target {
    pub pos_ned_m: [f64; 2],
    pub vel_ned_mps: [f64; 2],
}

impl Target {
    /// A fixed waypoint (zero feed-forward velocity).
    pub fn waypoint(pos_ned_m: [f64; 2]) -> Self {
        Self {
            pos_ned_m,
            vel_ned_mps: [0.0; 2],
        }
    }
}

/// Controller state carried from one odometry sample to the next.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PpcState {
    /// Time of the last (re-)initialisation, seconds: the funnels start here.
    pub t0_s: f64,
    /// Time of the last sample stepped, seconds.
    pub t_last_s: f64,
    /// Reference modification v_mod per axis [surge, sway], m/s.
    pub v_mod_mps: [f64; 2],
    /// Samples stepped since the state was created (kept across [`PpcState::reinit`]).
    pub steps: u64,
    /// Samples whose position error was outside ρ_p, per axis (kept across re-inits).
    pub position_funnel_breaks: [u64; 2],
    /// Samples whose velocity error was outside ρ_v before the modification, per axis.
    pub velocity_funnel_breaks: [u64; 2],
    /// Samples with a saturated τ, per axis.
    pub saturated_steps: [u64; 2],
    /// Samples rejected because the measurement or target was not finite.
    pub invalid_inputs: u64,
    /// Last sample interval (bounded by [`MAX_HORIZON_S`]): the prediction horizon h.
    pub sample_interval_s: f64,
}

impl PpcState {
    /// A fresh controller whose funnels start at `t0_s` (vehicle time, seconds), with
    /// v_mod(0) = 0 (eq. 5).
    pub fn new(t0_s: f64) -> Self {
        Self {
            t0_s,
            t_last_s: t0_s,
            v_mod_mps: [0.0; 2],
            steps: 0,
            position_funnel_breaks: [0; 2],
            velocity_funnel_breaks: [0; 2],
            saturated_steps: [0; 2],
            invalid_inputs: 0,
            sample_interval_s: DEFAULT_SAMPLE_INTERVAL_S,
        }
    }

    /// Re-initialises the funnels and v_mod at `t0_s` for a new target, as the paper
    /// does for each waypoint; keeps the counters.
    pub fn reinit(&self, t0_s: f64) -> Self {
        Self {
            t0_s,
            t_last_s: t0_s,
            v_mod_mps: [0.0; 2],
            ..*self
        }
    }

    /// Seconds since the funnels started.
    pub fn elapsed_s(&self, t_s: f64) -> f64 {
        (t_s - self.t0_s).max(0.0)
    }
}

/// Everything about one step that the log needs, per axis `[surge, sway]`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PpcOutput {
    /// Seconds since the funnels started.
    pub t_rel_s: f64,
    /// Position error q − q_d in the body frame, metres.
    pub e_body_m: [f64; 2],
    /// Velocity relative to the target in the body frame, m/s.
    pub vel_rel_body_mps: [f64; 2],
    /// Position funnel ρ_p, metres.
    pub rho_p: [f64; 2],
    /// Velocity funnel ρ_v, m/s.
    pub rho_v: [f64; 2],
    /// Normalised position error e/ρ_p (eq. 6) as measured, held inside (−1, 1).
    pub xi_p: [f64; 2],
    /// (e + v (L + D))/ρ_p, the normalised error predicted `lead_s` plus the dead time
    /// ahead that eq. 7 uses.
    pub xi_p_lead: [f64; 2],
    /// The loop dead time D the step predicted over (after the clamp), seconds.
    pub dead_time_s: f64,
    /// Normalised modified velocity error (eq. 8), held inside (−1, 1).
    pub xi_v: [f64; 2],
    /// Virtual velocity v_d (eq. 7), m/s.
    pub v_d: [f64; 2],
    /// Reference modification v_mod after this step (eq. 5), m/s.
    pub v_mod: [f64; 2],
    /// Control law τ before saturation (eq. 9), normalised thrust.
    pub tau: [f64; 2],
    /// sat(τ) (eq. 3): what is sent, normalised thrust in [−τ_max, τ_max].
    pub tau_sat: [f64; 2],
    /// |τ| reached τ_max.
    pub saturated: [bool; 2],
    /// |e| ≥ ρ_p: the position funnel is broken (ξ_p held at ±(1 − ε)).
    pub funnel_broken_p: [bool; 2],
    /// |v − v_d − v_mod| ≥ ρ_v with v_mod before this step's modification: the velocity
    /// funnel was left between samples (the modification then pulls ξ_v back inside).
    pub funnel_broken_v: [bool; 2],
    /// The measurement or target was not finite: τ = 0 was output and the state kept.
    pub invalid_input: bool,
}

/// Performance function ρ(t) = (ρ0 − ρ∞) e^{−λ t} + ρ∞.
#[inline]
pub fn performance(rho0: f64, rho_inf: f64, lambda: f64, t_s: f64) -> f64 {
    (rho0 - rho_inf) * (-lambda * t_s).exp() + rho_inf
}

/// T(ξ) = ln((1 + ξ)/(1 − ξ)) on (−1, 1).
#[inline]
pub fn transform(xi: f64) -> f64 {
    // ln(1+ξ) − ln(1−ξ), accurate near 0.
    xi.ln_1p() - (-xi).ln_1p()
}

/// T'(ξ) = 2/(1 − ξ²).
#[inline]
pub fn transform_deriv(xi: f64) -> f64 {
    2.0 / (1.0 - xi * xi)
}

/// Holds ξ inside ±(1 − ε); returns it and whether it had to be held (or was NaN).
#[inline]
fn hold_inside(xi: f64) -> (f64, bool) {
    let lim = 1.0 - XI_LIMIT_EPS;
    if xi.is_nan() {
        (0.0, true)
    } else if xi.abs() > lim {
        (lim.copysign(xi), true)
    } else {
        (xi, false)
    }
}

/// |τ| of eq. 9 at |ξ| = x ≥ 0: f(x) = k_v/ρ_v · T'(x) T(x), and its derivative.
#[inline]
fn demand(x: f64, kv_over_rho: f64) -> (f64, f64) {
    let tp = transform_deriv(x);
    let t = transform(x);
    let tpp = 4.0 * x / ((1.0 - x * x) * (1.0 - x * x));
    (kv_over_rho * tp * t, kv_over_rho * (tpp * t + tp * tp))
}

/// Solves the implicit step on one axis for ξ_v (see the module doc). `xi_a` is ξ_v
/// with v_mod only decayed, `gain` = (1 − e^{−β dt})/β, `lead` = b̂ h (m/s per unit τ).
///
/// Residual R(ξ) = ρ_v (ξ − ξ_a) − lead · sat(τ(ξ)) + gain · Δτ(ξ), τ(ξ) of eq. 9: the
/// velocity error ρ_v ξ must equal what is measured, plus what the applied thrust adds
/// over the next interval, minus the modification's move. R is strictly increasing, so
/// the root is unique; safeguarded Newton (bisection when Newton leaves the bracket).
/// Returns ξ_v held inside ±(1 − ε).
fn solve_implicit(xi_a: f64, rho_v: f64, kv: f64, tau_max: f64, gain: f64, lead: f64) -> f64 {
    let kr = kv / rho_v;
    let lim = 1.0 - XI_LIMIT_EPS;
    // R and R' at ξ (odd symmetric demand f(|ξ|)).
    let eval = |xi: f64| -> (f64, f64) {
        let (f, df) = demand(xi.abs(), kr);
        let tau = -f.copysign(xi);
        let (sat, dtau) = if f > tau_max {
            (tau_max.copysign(tau), tau_max.copysign(tau) - tau)
        } else {
            (tau, 0.0)
        };
        let r = rho_v * (xi - xi_a) - lead * sat + gain * dtau;
        let dr = rho_v + if f > tau_max { gain * df } else { lead * df };
        (r, dr)
    };
    // R(0) = −ρ_v ξ_a and R(ξ_a) has the sign of ξ_a: the root lies between 0 and ξ_a.
    let (mut lo, mut hi) = if xi_a >= 0.0 {
        (0.0, xi_a.min(lim))
    } else {
        (xi_a.max(-lim), 0.0)
    };
    if xi_a.abs() > lim {
        // Beyond the clamp: the root may be past it (broken funnel, zero-length step).
        let edge = lim.copysign(xi_a);
        let r = eval(edge).0;
        if (xi_a > 0.0 && r <= 0.0) || (xi_a < 0.0 && r >= 0.0) {
            return edge;
        }
    }
    if hi - lo <= 0.0 {
        return lo;
    }
    // First guess: the linearised law around ξ = 0 (exact while unsaturated and small).
    let (_, df0) = demand(0.0, kr);
    let mut x = (rho_v * xi_a / (rho_v + lead * df0)).clamp(lo, hi);
    for _ in 0..200 {
        let (r, dr) = eval(x);
        if r == 0.0 {
            return x;
        }
        if r < 0.0 {
            lo = x;
        } else {
            hi = x;
        }
        let step = r / dr;
        if step.abs() <= 1e-13 || hi - lo <= 1e-12 {
            return (x - step).clamp(lo, hi);
        }
        let mut next = x - step;
        if !(next > lo && next < hi) {
            next = 0.5 * (lo + hi);
        }
        x = next;
    }
    x
}

/// Keeps the reference modification where it still serves the position funnel: the
/// modified reference v_d + v_mod lies between 0 and v_d, i.e.
/// v_mod ∈ [min(0, −v_d), max(0, −v_d)].
///
/// Why this keeps Theorem 1's argument:
/// - where condition (10) holds, sat(τ) = τ, Δτ ≡ 0 and v_mod ≡ 0 from v_mod(0) = 0 (eq. 5):
///   0 always lies in the interval, so the bound is never active and the law is the paper's;
/// - the theorem's position step needs the velocity reference to point into the funnel
///   (v_d = −k_p T(ξ_p) → ∓∞ at its edge): with the bound, v_d + v_mod never points
///   outwards, so the modification may slow the approach (what it is for: a reference the
///   saturated thrust can follow) but never reverses it, and a velocity inside the velocity
///   funnel moves outwards at most at ρ_v;
/// - and |v_mod| ≤ |v_d|, finite wherever ξ_p is inside (−1, 1), as the proof needs.
///
/// Without it, a modification wound up while v_d had one sign survives a sign change of
/// v_d and reverses the reference: at a stop where the error crosses zero this is the
/// bang-bang chatter with v_mod swinging ±14 m/s. Clamping only ever shrinks |v_mod|
/// (the interval contains 0), so it never adds effort.
#[inline]
pub fn bound_modification(v_mod: f64, v_d: f64) -> f64 {
    let lo = (-v_d).min(0.0);
    let hi = (-v_d).max(0.0);
    v_mod.clamp(lo, hi)
}

/// Rotates a local-NED horizontal vector into the body frame (surge, sway) by `yaw_rad`.
#[inline]
pub fn ned_to_body(v: [f64; 2], yaw_rad: f64) -> [f64; 2] {
    let (s, c) = yaw_rad.sin_cos();
    [c * v[0] + s * v[1], -s * v[0] + c * v[1]]
}

/// Rotates a body-frame horizontal vector (surge, sway) into local NED by `yaw_rad`.
#[inline]
pub fn body_to_ned(v: [f64; 2], yaw_rad: f64) -> [f64; 2] {
    let (s, c) = yaw_rad.sin_cos();
    [c * v[0] - s * v[1], s * v[0] + c * v[1]]
}

/// One control step on an odometry sample. Returns the next state and what was
/// computed; `out.tau_sat` ([surge, sway], normalised) is what to send.
///
/// # Examples
/// ```
/// use companion::config::controller::PpcParams;
/// use companion::control::ppc::{step, Measurement, PpcState, Target};
/// let p = PpcParams::default();
/// let s0 = PpcState::new(0.0);
/// let m = Measurement { t_s: 0.05, pos_ned_m: [0.0, 0.0], vel_ned_mps: [0.0, 0.0], yaw_rad: 0.0 };
/// let (s1, out) = step(&s0, &p, &m, &Target::waypoint([1.0, 0.0]));
/// assert!(out.tau_sat[0] > 0.0 && out.tau_sat[0] <= p.tau_max[0]); // push forward, within limits
/// assert_eq!(s1.steps, 1);
/// ```
pub fn step(
    state: &PpcState,
    params: &PpcParams,
    meas: &Measurement,
    target: &Target,
) -> (PpcState, PpcOutput) {
    step_with_dead_time(state, params, meas, target, 0.0)
}

/// [`step`] with the loop's dead time `dead_time_s` (down-link age of the sample plus the
/// time until the setpoint acts) added to the thrusters' lead; see the module doc.
pub fn step_with_dead_time(
    state: &PpcState,
    params: &PpcParams,
    meas: &Measurement,
    target: &Target,
    dead_time_s: f64,
) -> (PpcState, PpcOutput) {
    let dead_time_s = if dead_time_s.is_finite() {
        dead_time_s.clamp(0.0, MAX_DEAD_TIME_S)
    } else {
        0.0
    };
    let lead_s = params.lead_s + dead_time_s;
    let finite = meas.t_s.is_finite()
        && meas.yaw_rad.is_finite()
        && meas.pos_ned_m.iter().all(|v| v.is_finite())
        && meas.vel_ned_mps.iter().all(|v| v.is_finite())
        && target.pos_ned_m.iter().all(|v| v.is_finite())
        && target.vel_ned_mps.iter().all(|v| v.is_finite());
    let mut next = *state;
    next.steps += 1;
    if !finite {
        next.invalid_inputs += 1;
        let out = PpcOutput {
            v_mod: state.v_mod_mps,
            invalid_input: true,
            ..PpcOutput::default()
        };
        return (next, out);
    }

    let t_rel = state.elapsed_s(meas.t_s);
    // A repeated or out-of-order sample integrates nothing.
    let dt = (meas.t_s - state.t_last_s).max(0.0);
    next.t_last_s = state.t_last_s.max(meas.t_s);
    // The interval this τ will act over is not known yet: take the last one (bounded).
    if dt > 0.0 {
        next.sample_interval_s = dt.min(MAX_HORIZON_S);
    }
    let horizon_s = next.sample_interval_s;

    let e_ned = [
        meas.pos_ned_m[0] - target.pos_ned_m[0],
        meas.pos_ned_m[1] - target.pos_ned_m[1],
    ];
    let v_ned = [
        meas.vel_ned_mps[0] - target.vel_ned_mps[0],
        meas.vel_ned_mps[1] - target.vel_ned_mps[1],
    ];
    let e_body = ned_to_body(e_ned, meas.yaw_rad);
    let v_body = ned_to_body(v_ned, meas.yaw_rad);

    let mut out = PpcOutput {
        t_rel_s: t_rel,
        e_body_m: e_body,
        vel_rel_body_mps: v_body,
        dead_time_s,
        ..PpcOutput::default()
    };
    for i in 0..2 {
        let rho_p = performance(
            params.rho_p0[i],
            params.rho_p_inf[i],
            params.lambda_p[i],
            t_rel,
        );
        let rho_v = performance(
            params.rho_v0[i],
            params.rho_v_inf[i],
            params.lambda_v[i],
            t_rel,
        );
        let (xi_p, broken_p) = hold_inside(e_body[i] / rho_p);
        // The law acts on the error predicted L ahead (actuation lag); see the module doc.
        let (xi_p_lead, _) = hold_inside((e_body[i] + v_body[i] * lead_s) / rho_p);
        let v_d = -params.k_p[i] * transform(xi_p_lead);

        // Eq. 5 over dt: exact decay, implicit coupling (see the module doc).
        let beta = params.beta[i];
        let decay = (-beta * dt).exp();
        let gain = if beta > 0.0 {
            -(-beta * dt).exp_m1() / beta
        } else {
            dt
        };
        let v_mod_a = bound_modification(state.v_mod_mps[i] * decay, v_d);
        let xi_a = (v_body[i] - v_d - v_mod_a) / rho_v;
        let broken_v = xi_a.is_nan() || xi_a.abs() >= 1.0;
        let lead = params.accel_per_tau_mps2[i] * (horizon_s + lead_s);
        let xi_v = if xi_a.is_nan() {
            0.0
        } else {
            solve_implicit(xi_a, rho_v, params.k_v[i], params.tau_max[i], gain, lead)
        };

        let tau = -params.k_v[i] / rho_v * transform_deriv(xi_v) * transform(xi_v);
        let tau_max = params.tau_max[i];
        let tau_sat = tau.clamp(-tau_max, tau_max);
        let saturated = tau.abs() >= tau_max;
        let v_mod = bound_modification(v_mod_a + gain * (tau_sat - tau), v_d);

        next.v_mod_mps[i] = v_mod;
        next.position_funnel_breaks[i] += broken_p as u64;
        next.velocity_funnel_breaks[i] += broken_v as u64;
        next.saturated_steps[i] += saturated as u64;
        out.rho_p[i] = rho_p;
        out.rho_v[i] = rho_v;
        out.xi_p[i] = xi_p;
        out.xi_p_lead[i] = xi_p_lead;
        out.xi_v[i] = xi_v;
        out.v_d[i] = v_d;
        out.v_mod[i] = v_mod;
        out.tau[i] = tau;
        out.tau_sat[i] = tau_sat;
        out.saturated[i] = saturated;
        out.funnel_broken_p[i] = broken_p;
        out.funnel_broken_v[i] = broken_v;
    }
    (next, out)
}

/// Something that makes the paper's guarantees unlikely for a target, found before
/// flying it (a rough check of the initial conditions and of condition (10)).
#[derive(Debug, Clone, PartialEq)]
pub enum Feasibility {
    /// |e_i(0)| ≥ ρ_p0: the target starts outside its position funnel.
    PositionOutsideFunnel {
        axis: usize,
        error_m: f64,
        rho_p0: f64,
    },
    /// |v_i(0)| ≥ ρ_v0: the vehicle moves faster than the velocity funnel admits.
    VelocityOutsideFunnel {
        axis: usize,
        vel_mps: f64,
        rho_v0: f64,
    },
    /// τ_max is below what the control law asks for at the start (τ_i,max(0) in (10));
    /// the reference modification will absorb it, at the cost of slower convergence.
    SaturatedAtStart { axis: usize, tau: f64, tau_max: f64 },
}

impl std::fmt::Display for Feasibility {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let ax = |a: &usize| if *a == 0 { "surge" } else { "sway" };
        match self {
            Feasibility::PositionOutsideFunnel {
                axis,
                error_m,
                rho_p0,
            } => write!(
                f,
                "{} error {error_m:.3} m starts outside the position funnel rho_p0 = {rho_p0} m",
                ax(axis)
            ),
            Feasibility::VelocityOutsideFunnel {
                axis,
                vel_mps,
                rho_v0,
            } => write!(
                f,
                "{} speed {vel_mps:.3} m/s starts outside the velocity funnel rho_v0 = {rho_v0} m/s",
                ax(axis)
            ),
            Feasibility::SaturatedAtStart { axis, tau, tau_max } => write!(
                f,
                "{} demand |tau(0)| = {tau:.3} exceeds tau_max = {tau_max} (saturation condition (10) fails at t = 0)",
                ax(axis)
            ),
        }
    }
}

/// Rough feasibility check of a target from a measurement, before re-initialising for
/// it: the initial errors against ρ_p0 and ρ_v0, and τ(0) against τ_max.
pub fn check_feasibility(
    params: &PpcParams,
    meas: &Measurement,
    target: &Target,
) -> Vec<Feasibility> {
    let mut issues = Vec::new();
    let e = ned_to_body(
        [
            meas.pos_ned_m[0] - target.pos_ned_m[0],
            meas.pos_ned_m[1] - target.pos_ned_m[1],
        ],
        meas.yaw_rad,
    );
    let v = ned_to_body(
        [
            meas.vel_ned_mps[0] - target.vel_ned_mps[0],
            meas.vel_ned_mps[1] - target.vel_ned_mps[1],
        ],
        meas.yaw_rad,
    );
    for axis in 0..2 {
        if e[axis].abs() >= params.rho_p0[axis] {
            issues.push(Feasibility::PositionOutsideFunnel {
                axis,
                error_m: e[axis],
                rho_p0: params.rho_p0[axis],
            });
        }
        if v[axis].abs() >= params.rho_v0[axis] {
            issues.push(Feasibility::VelocityOutsideFunnel {
                axis,
                vel_mps: v[axis],
                rho_v0: params.rho_v0[axis],
            });
        }
    }
    // τ(0) with v_mod = 0, computed by a zero-length step from a fresh state.
    let (_, out) = step(&PpcState::new(meas.t_s), params, meas, target);
    for axis in 0..2 {
        if out.tau[axis].abs() > params.tau_max[axis] {
            issues.push(Feasibility::SaturatedAtStart {
                axis,
                tau: out.tau[axis].abs(),
                tau_max: params.tau_max[axis],
            });
        }
    }
    issues
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)] // per-axis indexing reads like the paper's i = 1, 2
pub(crate) mod tests {
    use super::*;
    use crate::control::invariants::{assert_inside_funnel, assert_within_saturation};

    /// One horizontal axis pair of a vehicle: m v̇ = sat(τ) F_max − d v − d2 |v| v + F_dist,
    /// in the body frame of a vehicle with constant heading. Roughly our emulated BlueROV2.
    #[derive(Clone, Copy)]
    pub(crate) struct Plant {
        pub mass_kg: [f64; 2],
        pub f_max_n: [f64; 2],
        pub drag_lin: [f64; 2],
        pub drag_quad: [f64; 2],
        /// Constant disturbance force, NED, newtons.
        pub dist_ned_n: [f64; 2],
        /// Thruster first-order lag, seconds (0 = none), and dead band in |τ| (thrust
        /// rescaled beyond it), as our emulator's T200 model (0.1 s, 25 µs = 0.0625).
        pub lag_s: f64,
        pub dead_band: f64,
        pub thrust: [f64; 2],
        pub yaw_rad: f64,
        pub pos_ned_m: [f64; 2],
        pub vel_ned_mps: [f64; 2],
        pub t_s: f64,
    }

    impl Plant {
        pub(crate) fn bluerov(yaw_rad: f64) -> Self {
            Self {
                // params/vehicle/bluerov2.toml: mass + added mass, damping; F_max such
                // that τ = 0.3 gives 0.5 m/s in surge and τ = 0.5 gives 0.65 m/s in sway.
                mass_kg: [17.9, 18.6],
                f_max_n: [52.0, 76.0],
                drag_lin: [5.07, 6.2],
                drag_quad: [52.2, 80.3],
                dist_ned_n: [0.0; 2],
                lag_s: 0.0,
                dead_band: 0.0,
                thrust: [0.0; 2],
                yaw_rad,
                pos_ned_m: [0.0; 2],
                vel_ned_mps: [0.0; 2],
                t_s: 0.0,
            }
        }

        /// With the emulator's thruster lag and dead band.
        pub(crate) fn realistic(yaw_rad: f64) -> Self {
            Self {
                lag_s: 0.1,
                dead_band: 0.0625,
                ..Self::bluerov(yaw_rad)
            }
        }

        pub(crate) fn meas(&self) -> Measurement {
            Measurement {
                t_s: self.t_s,
                pos_ned_m: self.pos_ned_m,
                vel_ned_mps: self.vel_ned_mps,
                yaw_rad: self.yaw_rad,
            }
        }

        /// Advances by `dt` with the body-frame demand held (zero-order hold), in small
        /// sub-steps; the demand is saturated at full authority again for safety.
        pub(crate) fn advance(&mut self, tau_body: [f64; 2], dt: f64) {
            let n = 20;
            let h = dt / n as f64;
            let dist_body = ned_to_body(self.dist_ned_n, self.yaw_rad);
            for _ in 0..n {
                let vb = ned_to_body(self.vel_ned_mps, self.yaw_rad);
                let mut acc_b = [0.0; 2];
                for i in 0..2 {
                    let t = tau_body[i].clamp(-1.0, 1.0);
                    let c =
                        ((t.abs() - self.dead_band).max(0.0) / (1.0 - self.dead_band)).copysign(t);
                    if self.lag_s > 0.0 {
                        self.thrust[i] += (c - self.thrust[i]) * (h / self.lag_s).min(1.0);
                    } else {
                        self.thrust[i] = c;
                    }
                    let f = self.thrust[i] * self.f_max_n[i]
                        - self.drag_lin[i] * vb[i]
                        - self.drag_quad[i] * vb[i].abs() * vb[i]
                        + dist_body[i];
                    acc_b[i] = f / self.mass_kg[i];
                }
                let acc = body_to_ned(acc_b, self.yaw_rad);
                for i in 0..2 {
                    self.vel_ned_mps[i] += acc[i] * h;
                    self.pos_ned_m[i] += self.vel_ned_mps[i] * h;
                }
            }
            self.t_s += dt;
        }
    }

    struct Run {
        outs: Vec<PpcOutput>,
        state: PpcState,
    }

    fn fly(plant: &mut Plant, p: &PpcParams, target: Target, dur_s: f64, dt: f64) -> Run {
        let mut s = PpcState::new(plant.t_s);
        let mut outs = Vec::new();
        let n = (dur_s / dt).round() as usize;
        for _ in 0..n {
            let (s1, o) = step(&s, p, &plant.meas(), &target);
            s = s1;
            outs.push(o);
            plant.advance(o.tau_sat, dt);
        }
        Run { outs, state: s }
    }

    fn axis(outs: &[PpcOutput], f: impl Fn(&PpcOutput) -> f64) -> Vec<f64> {
        outs.iter().map(f).collect()
    }

    /// Flies `plant` with the loop's dead time `dead_s` (each demand acts `dead_s` after the
    /// sample it answers, held until the next one arrives), the law told `told_s` of it.
    fn fly_delayed(
        plant: &mut Plant,
        p: &PpcParams,
        target: Target,
        dur_s: f64,
        dt: f64,
        dead_s: f64,
        told_s: f64,
    ) -> Run {
        let mut s = PpcState::new(plant.t_s);
        let mut outs = Vec::new();
        let lag = (dead_s / dt).round() as usize;
        let mut queue = std::collections::VecDeque::from(vec![[0.0; 2]; lag]);
        for _ in 0..(dur_s / dt).round() as usize {
            let (s1, o) = step_with_dead_time(&s, p, &plant.meas(), &target, told_s);
            s = s1;
            outs.push(o);
            queue.push_back(o.tau_sat);
            plant.advance(queue.pop_front().unwrap(), dt);
        }
        Run { outs, state: s }
    }

    #[test]
    fn dead_time_zero_is_the_plain_step_and_bogus_values_are_held() {
        let p = PpcParams::default();
        let m = Measurement {
            t_s: 0.05,
            pos_ned_m: [0.0, 0.0],
            vel_ned_mps: [0.2, -0.1],
            yaw_rad: 0.3,
        };
        let s = PpcState::new(0.0);
        let tgt = Target::waypoint([1.0, 0.5]);
        assert_eq!(
            step(&s, &p, &m, &tgt),
            step_with_dead_time(&s, &p, &m, &tgt, 0.0)
        );
        for bogus in [f64::NAN, -1.0, f64::NEG_INFINITY] {
            assert_eq!(
                step_with_dead_time(&s, &p, &m, &tgt, bogus),
                step(&s, &p, &m, &tgt)
            );
        }
        let (_, capped) = step_with_dead_time(&s, &p, &m, &tgt, 5.0);
        let (_, at_max) = step_with_dead_time(&s, &p, &m, &tgt, MAX_DEAD_TIME_S);
        assert_eq!(capped, at_max);
        assert_eq!(capped.dead_time_s, MAX_DEAD_TIME_S);
        // The prediction moves with D: e + v (L + D).
        let (_, o) = step_with_dead_time(&s, &p, &m, &tgt, 0.1);
        let e = o.e_body_m[0] + o.vel_rel_body_mps[0] * (p.lead_s + 0.1);
        assert!((o.xi_p_lead[0] - e / o.rho_p[0]).abs() < 1e-12, "{o:?}");
    }

    /// A 150 ms loop dead time (a tether's 75 ms each way) on the realistic plant at the
    /// funnel floor: ignored, the 20 Hz loop rings out of ρ_p∞; predicted over, it holds.
    #[test]
    fn predicting_over_the_dead_time_holds_the_funnel_the_delay_breaks() {
        let p = PpcParams::default();
        let fly = |told: f64| {
            let mut plant = Plant::realistic(0.4);
            plant.dist_ned_n = [-2.0, 1.5];
            fly_delayed(
                &mut plant,
                &p,
                Target::waypoint([1.2, 0.9]),
                120.0,
                0.05,
                0.15,
                told,
            )
        };
        let ignored = fly(0.0);
        let told = fly(0.15);
        let breaks =
            |r: &Run| r.state.position_funnel_breaks[0] + r.state.position_funnel_breaks[1];
        assert!(breaks(&ignored) > 0, "the delay must matter for this test");
        assert_eq!(breaks(&told), 0, "{:?}", told.state.position_funnel_breaks);
        assert!(told.outs.iter().all(|o| o.dead_time_s == 0.15));
    }

    #[test]
    fn transform_and_performance_basics() {
        assert!((transform(0.5) - 3.0f64.ln()).abs() < 1e-12);
        assert_eq!(transform(0.0), 0.0);
        assert!((transform(-0.3) + transform(0.3)).abs() < 1e-15);
        // Derivative numerically.
        let h = 1e-6;
        let num = (transform(0.4 + h) - transform(0.4 - h)) / (2.0 * h);
        assert!((num - transform_deriv(0.4)).abs() < 1e-6);
        assert_eq!(performance(2.0, 0.1, 0.15, 0.0), 2.0);
        assert!((performance(2.0, 0.1, 0.15, 1e3) - 0.1).abs() < 1e-12);
    }

    #[test]
    fn body_frame_rotation_matches_heading() {
        // Heading east: a target to the east is straight ahead (negative surge error).
        let p = PpcParams::default();
        let m = Measurement {
            t_s: 0.0,
            pos_ned_m: [0.0, 0.0],
            vel_ned_mps: [0.0, 0.0],
            yaw_rad: std::f64::consts::FRAC_PI_2,
        };
        let (_, o) = step(&PpcState::new(0.0), &p, &m, &Target::waypoint([0.0, 1.0]));
        assert!((o.e_body_m[0] + 1.0).abs() < 1e-12 && o.e_body_m[1].abs() < 1e-12);
        assert!(o.tau_sat[0] > 0.0 && o.tau_sat[1].abs() < 1e-9, "{o:?}");
        let v = [0.3, -1.2];
        let b = body_to_ned(ned_to_body(v, 0.7), 0.7);
        assert!((b[0] - v[0]).abs() < 1e-12 && (b[1] - v[1]).abs() < 1e-12);
    }

    /// With τ_max large enough for this plant (condition (10)), the error stays inside
    /// ρ_p on both axes from any admissible start, at any heading and at 10–50 Hz.
    #[test]
    fn error_stays_inside_funnel_when_saturation_condition_holds() {
        let p = PpcParams {
            tau_max: [0.8, 0.8],
            ..PpcParams::default()
        };
        for (yaw, target, dt) in [
            (0.0, [1.3, -0.8], 0.05),
            (2.1, [-1.2, 1.1], 0.05),
            (-0.7, [0.9, 1.3], 0.1),
            (3.0, [-1.35, -0.2], 0.02),
        ] {
            let mut plant = Plant::bluerov(yaw);
            let run = fly(&mut plant, &p, Target::waypoint(target), 60.0, dt);
            for i in 0..2 {
                assert_inside_funnel(
                    &format!("axis {i} yaw {yaw}"),
                    &axis(&run.outs, |o| o.e_body_m[i]),
                    &axis(&run.outs, |o| o.rho_p[i]),
                );
                assert_within_saturation(&axis(&run.outs, |o| o.tau_sat[i]), p.tau_max[i]);
            }
            assert_eq!(run.state.position_funnel_breaks, [0, 0]);
            let last = run.outs.last().unwrap();
            // Converged to within the steady-state funnel.
            assert!(
                last.e_body_m.iter().all(|e| e.abs() < p.rho_p_inf[0]),
                "{last:?}"
            );
        }
    }

    /// The paper's parameters, on a plant with the emulator's thruster lag and dead band,
    /// sampled at 20 Hz, against a current (drag at about 0.15 m/s): inside for 200 s.
    #[test]
    fn paper_parameters_hold_the_funnel_against_a_current() {
        let p = PpcParams::default();
        let mut plant = Plant::realistic(0.4);
        plant.dist_ned_n = [-2.0, 1.5];
        let run = fly(&mut plant, &p, Target::waypoint([1.2, 0.9]), 200.0, 0.05);
        for i in 0..2 {
            assert_inside_funnel(
                &format!("axis {i}"),
                &axis(&run.outs, |o| o.e_body_m[i]),
                &axis(&run.outs, |o| o.rho_p[i]),
            );
            assert_within_saturation(&axis(&run.outs, |o| o.tau_sat[i]), p.tau_max[i]);
        }
    }

    /// v_mod changes only by decay when τ is unsaturated: |v_mod| never grows then,
    /// and it is nonzero somewhere (the test exercises saturation).
    #[test]
    fn v_mod_grows_only_while_saturated() {
        let p = PpcParams::default();
        let mut plant = Plant::bluerov(0.0);
        // A far target in surge saturates τ for a while.
        let run = fly(&mut plant, &p, Target::waypoint([1.8, -1.5]), 60.0, 0.05);
        let mut prev = [0.0f64; 2];
        let mut saw_sat = false;
        for o in &run.outs {
            for i in 0..2 {
                if !o.saturated[i] {
                    assert!(
                        o.v_mod[i].abs() <= prev[i].abs() + 1e-12,
                        "axis {i}: |v_mod| grew from {} to {} while unsaturated",
                        prev[i],
                        o.v_mod[i]
                    );
                } else {
                    saw_sat = true;
                }
                prev[i] = o.v_mod[i];
            }
        }
        assert!(saw_sat, "the scenario must saturate");
        assert!(run.outs.iter().any(|o| o.v_mod[0].abs() > 1e-3));
    }

    /// The sent demand never exceeds τ_max, even with huge errors and odd steps.
    #[test]
    fn modification_bound_keeps_the_reference_pointing_into_the_funnel() {
        for &(v_mod, v_d) in &[
            (14.0, 7.0),
            (-14.0, 7.0),
            (3.0, -2.0),
            (0.1, 0.0),
            (-1.0, 2.0),
        ] {
            let b = bound_modification(v_mod, v_d);
            let v_r = v_d + b;
            assert!(b.abs() <= v_mod.abs(), "only ever shrinks: {v_mod} -> {b}");
            assert!(b.abs() <= v_d.abs() + 1e-12);
            assert!(v_r * v_d >= 0.0, "reference reversed: v_d {v_d}, v_r {v_r}");
            assert!(v_r.abs() <= v_d.abs() + 1e-12, "reference amplified");
        }
        // Inside the interval nothing changes.
        assert_eq!(bound_modification(-1.0, 2.0), -1.0);
        assert_eq!(bound_modification(0.0, 5.0), 0.0);
    }

    #[test]
    fn v_mod_stays_bounded_and_never_reverses_the_reference_at_a_stop() {
        // A vehicle that cannot push hard enough (τ_max 0.05 against a 5 N current) held at
        // a waypoint with the funnel at its floor: the law saturates on and off and v_d
        // changes sign as the error swings. Each step the modified reference keeps the
        // sign of v_d and |v_mod| ≤ |v_d|: no modification outlives a sign change of v_d.
        let mut plant = Plant::realistic(0.0);
        plant.dist_ned_n = [5.0, -3.0];
        let p = PpcParams {
            tau_max: [0.05, 0.05],
            ..PpcParams::default()
        };
        let mut state = PpcState::new(0.0);
        let dt = 0.05;
        let mut max_vmod: f64 = 0.0;
        let mut saturated = 0;
        for k in 1..=20_000 {
            plant.t_s = k as f64 * dt;
            let (next, out) = step(&state, &p, &plant.meas(), &Target::waypoint([0.0, 0.0]));
            state = next;
            for i in 0..2 {
                max_vmod = max_vmod.max(out.v_mod[i].abs());
                assert!(
                    out.v_mod[i].abs() <= out.v_d[i].abs() + 1e-9,
                    "step {k} axis {i}: v_mod {} v_d {}",
                    out.v_mod[i],
                    out.v_d[i]
                );
                assert!((out.v_d[i] + out.v_mod[i]) * out.v_d[i] >= 0.0, "step {k}");
                saturated += out.saturated[i] as u32;
            }
            plant.advance(out.tau_sat, dt);
        }
        assert!(saturated > 100, "the case must saturate to test anything");
        assert!(max_vmod > 0.0);
    }

    #[test]
    fn tau_sat_never_exceeds_its_limit() {
        let p = PpcParams::default();
        let mut s = PpcState::new(0.0);
        let mut rng_x: u64 = 12345;
        let mut rnd = || {
            rng_x ^= rng_x << 13;
            rng_x ^= rng_x >> 7;
            rng_x ^= rng_x << 17;
            (rng_x % 20001) as f64 / 10000.0 - 1.0
        };
        let mut t = 0.0;
        for _ in 0..5000 {
            t += 0.5 * (rnd() + 1.0) * 0.2;
            let m = Measurement {
                t_s: t,
                pos_ned_m: [rnd() * 50.0, rnd() * 50.0],
                vel_ned_mps: [rnd() * 10.0, rnd() * 10.0],
                yaw_rad: rnd() * 4.0,
            };
            let (s1, o) = step(&s, &p, &m, &Target::waypoint([rnd(), rnd()]));
            s = s1;
            for i in 0..2 {
                assert!(o.tau_sat[i].abs() <= p.tau_max[i], "{o:?}");
                assert!(o.tau[i].is_finite() && o.v_mod[i].is_finite() && o.xi_v[i].is_finite());
                assert!(o.xi_p[i].abs() < 1.0 && o.xi_v[i].abs() < 1.0);
            }
        }
    }

    /// Starting outside the funnel with a tiny τ_max: flagged and counted, never NaN.
    #[test]
    fn broken_funnel_stays_finite_and_is_reported() {
        let p = PpcParams {
            tau_max: [0.01, 0.01],
            ..PpcParams::default()
        };
        let mut plant = Plant::bluerov(0.3);
        let run = fly(&mut plant, &p, Target::waypoint([6.0, -4.0]), 30.0, 0.05);
        assert!(run.outs.iter().all(|o| {
            o.tau
                .iter()
                .chain(&o.tau_sat)
                .chain(&o.v_mod)
                .chain(&o.v_d)
                .chain(&o.xi_p)
                .chain(&o.xi_v)
                .all(|v| v.is_finite())
        }));
        assert!(run.outs[0].funnel_broken_p.iter().all(|b| *b));
        assert!(run.state.position_funnel_breaks.iter().all(|n| *n > 0));
        assert!(
            run.outs
                .iter()
                .all(|o| o.tau_sat[0].abs() <= 0.01 && o.tau_sat[1].abs() <= 0.01)
        );
        // Nonsense input: neutral output, counted, state otherwise kept.
        let bad = Measurement {
            t_s: f64::NAN,
            ..plant.meas()
        };
        let (s2, o) = step(&run.state, &p, &bad, &Target::default());
        assert!(o.invalid_input && o.tau_sat == [0.0, 0.0]);
        assert_eq!(s2.invalid_inputs, 1);
        assert_eq!(s2.v_mod_mps, run.state.v_mod_mps);
    }

    /// The implicit modification is stable for any sample gap: a 5 s gap after a
    /// saturated stretch gives a bounded, finite v_mod, and repeated samples integrate nothing.
    #[test]
    fn modification_is_robust_to_the_step_length() {
        let p = PpcParams::default();
        let m0 = Measurement {
            t_s: 0.0,
            pos_ned_m: [0.0, 0.0],
            vel_ned_mps: [0.0, 0.0],
            yaw_rad: 0.0,
        };
        // 0.95 m short of the target after 5 s: inside ρ_p(5) ≈ 1 m, demand far above τ_max.
        let tgt = Target::waypoint([0.95, 0.0]);
        let s = PpcState::new(0.0);
        let (s1, o1) = step(&s, &p, &Measurement { t_s: 5.0, ..m0 }, &tgt);
        assert!(o1.saturated[0] && !o1.funnel_broken_p[0], "{o1:?}");
        // v_mod pulls the reference towards what the vehicle does (v = 0) but never past it.
        assert!(o1.v_mod[0] < 0.0 && o1.v_d[0] + o1.v_mod[0] > 0.0, "{o1:?}");
        assert!(o1.xi_v[0].abs() < 1.0);
        // A repeated sample integrates nothing.
        let (s2, o2) = step(&s1, &p, &Measurement { t_s: 5.0, ..m0 }, &tgt);
        assert_eq!(o2.v_mod, o1.v_mod);
        assert_eq!(s2.t_last_s, 5.0);
        // Huge gaps stay bounded: v_mod tends to the equilibrium Δτ/β, finite.
        let (_, o3) = step(&s2, &p, &Measurement { t_s: 1e4, ..m0 }, &tgt);
        assert!(
            o3.v_mod.iter().all(|v| v.is_finite() && v.abs() < 100.0),
            "{o3:?}"
        );
    }

    #[test]
    fn reinit_restarts_the_funnel_and_keeps_counters() {
        let p = PpcParams::default();
        let mut plant = Plant::bluerov(0.0);
        let run = fly(&mut plant, &p, Target::waypoint([1.0, 0.5]), 30.0, 0.05);
        let s = run.state.reinit(plant.t_s);
        assert_eq!(s.v_mod_mps, [0.0; 2]);
        assert_eq!(s.steps, run.state.steps);
        let (_, o) = step(&s, &p, &plant.meas(), &Target::waypoint([2.0, 0.5]));
        assert_eq!(o.rho_p, p.rho_p0);
        assert_eq!(o.t_rel_s, 0.0);
    }

    #[test]
    fn feasibility_flags_bad_starts() {
        let p = PpcParams::default();
        let m = Measurement {
            t_s: 3.0,
            pos_ned_m: [0.0, 0.0],
            vel_ned_mps: [0.0, 6.0],
            yaw_rad: 0.0,
        };
        let issues = check_feasibility(&p, &m, &Target::waypoint([2.5, 0.0]));
        assert!(
            issues
                .iter()
                .any(|i| matches!(i, Feasibility::PositionOutsideFunnel { axis: 0, .. }))
        );
        assert!(
            issues
                .iter()
                .any(|i| matches!(i, Feasibility::VelocityOutsideFunnel { axis: 1, .. }))
        );
        assert!(
            issues
                .iter()
                .any(|i| matches!(i, Feasibility::SaturatedAtStart { .. }))
        );
        let still = Measurement {
            vel_ned_mps: [0.0; 2],
            ..m
        };
        assert!(check_feasibility(&p, &still, &Target::waypoint([0.05, 0.0])).is_empty());
        assert!(!issues[0].to_string().is_empty());
    }
}
