//! Guidance: turns a plan's path into controller targets, and says when to
//! re-initialise the controller's funnels.
//!
//! Both modes first prepend an approach from wherever the vehicle is at the first
//! sample to the path's start, so a mission may start anywhere.
//!
//! - [`GuidanceMode::Waypoint`], the paper's scheme (4.3): the path is cut into
//!   waypoints at most `min(waypoint_spacing_m, funnel_margin · ρ_p0 − acceptance)` apart
//!   (path vertices always included), so that each waypoint starts inside its funnel on
//!   each body axis (|e_i(0)| ≤ |e(0)| ≤ spacing + acceptance < margin · ρ_p0); the
//!   controller is re-initialised for each, and the next is taken once max_i |e_i| is
//!   within the acceptance radius (default ρ_p∞). Slow: every waypoint waits for the
//!   vehicle to stop on it.
//! - [`GuidanceMode::Cruise`] (default): a target moving along the path at the cruise
//!   speed, with its velocity as feed-forward, so the funnel bounds the error to a
//!   *moving* reference on both body axes, and hence the cross-track error coverage
//!   depends on. The target's speed follows an acceleration-limited profile that stops
//!   at every corner (vertex turning more than `corner_angle_deg`, e.g. sweep ends);
//!   there it waits for the vehicle (acceptance radius) and re-initialises the funnels
//!   (`reset_at_corners`), as the waypoint scheme does for every waypoint. Along a
//!   straight stretch the target also slows, and finally waits, when the error ratio
//!   max_i |e_i|/ρ_p,i grows past `slow_error_ratio` towards `stop_error_ratio`, so the
//!   target never drags the vehicle out of its funnel: along-track lag is allowed, within
//!   the funnel.
//!
//! Why cruise is the default: it keeps the same guarantee (error inside ρ_p at every
//! sample) while the vehicle moves continuously along each sweep instead of stopping
//! every metre; [`estimate_mission_time`] gives its expected time from the speed profile.
//!
//! Use: on each odometry sample, `let g = guidance.update(&meas)`; if `g.reset_funnel`,
//! `state = state.reinit(meas.t_s)` (or `PpcState::new` the first time); then
//! `ppc::step(&state, &params, &meas, &g.target)`.

use crate::config::controller::{GuidanceMode, GuidanceParams, PpcParams};
use crate::control::ppc::{Measurement, Target, ned_to_body, performance};
use planner::types::Leg;

/// Why a path cannot be flown.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GuidanceError {
    #[error("the plan's path is empty")]
    EmptyPath,
    #[error("path vertex {index} is not finite: {point:?}")]
    NonFinite { index: usize, point: [f64; 2] },
    #[error("invalid guidance parameters: {0}")]
    Params(String),
}

/// What guidance asks for on one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GuidanceOutput {
    /// Where the controller should be now (with feed-forward velocity in cruise mode).
    pub target: Target,
    /// Re-initialise the controller's funnels at this sample (first sample, new
    /// waypoint, corner).
    pub reset_funnel: bool,
    /// Waypoints (waypoint mode) or path vertices (cruise mode, approach included)
    /// reached so far.
    pub waypoint_index: usize,
    /// Waypoints (waypoint mode) or path vertices (cruise mode), approach included.
    pub waypoints_total: usize,
    /// Fraction of the path length (approach included) the target has covered, [0, 1].
    pub progress: f64,
    /// Index into the plan's `legs` of where the target is (`None` on the approach).
    pub leg: Option<usize>,
    /// The error ratio max_i |e_i|/ρ_p,i guidance computed for this sample.
    pub error_ratio: f64,
    /// Cruise mode: speed factor from the error ratio (1 = full profile speed, 0 = waiting).
    pub speed_factor: f64,
    /// The last target is reached: the mission is complete.
    pub done: bool,
}

/// Path → targets; see the module doc.
#[derive(Debug, Clone)]
pub struct Guidance {
    params: GuidanceParams,
    rho_p0: [f64; 2],
    rho_p_inf: [f64; 2],
    lambda_p: [f64; 2],
    acceptance_m: f64,
    final_m: f64,
    plan_path: Vec<[f64; 2]>,
    /// Per plan vertex k, the leg whose `start <= k < end` (for reporting).
    vertex_leg: Vec<Option<usize>>,
    /// Built on the first sample (the approach needs the vehicle's position).
    track: Option<Track>,
    /// Funnel start of the last reset, vehicle time.
    t0_s: f64,
    t_prev_s: f64,
    done: bool,
}

/// An approach longer than this gets a warning, metres.
const APPROACH_WARN_M: f64 = 5.0;

/// The flown polyline (approach + plan path) and the mode's progress on it.
#[derive(Debug, Clone)]
struct Track {
    pts: Vec<[f64; 2]>,
    /// Cumulative arc length at each vertex.
    s_at: Vec<f64>,
    /// Offset of the plan's vertex 0 in `pts` (1 with an approach, else 0).
    plan_offset: usize,
    /// Waypoint mode: the waypoints and the current index.
    waypoints: Vec<[f64; 2]>,
    wp: usize,
    /// Cruise mode: indices into `pts` where the target stops (corners, the end).
    stops: Vec<usize>,
    next_stop: usize,
    /// Arc length of the target, its speed, and whether it is waiting at a stop.
    s: f64,
    speed_mps: f64,
    holding: bool,
    /// Rejoins inserted after a takeover: (first inserted vertex, count), in order.
    inserted: Vec<(usize, usize)>,
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Removes consecutive duplicates (zero-length segments) from a polyline.
fn dedup(pts: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut out: Vec<[f64; 2]> = Vec::with_capacity(pts.len());
    for p in pts {
        if out.last().is_none_or(|q| dist(*q, *p) > 1e-9) {
            out.push(*p);
        }
    }
    out
}

/// Indices of `pts` where a cruise target must stop: vertices turning by more than
/// `corner_deg`, and the last vertex.
fn corner_stops(pts: &[[f64; 2]], corner_deg: f64) -> Vec<usize> {
    let mut stops = Vec::new();
    let cos_lim = corner_deg.to_radians().cos();
    for k in 1..pts.len().saturating_sub(1) {
        let a = [pts[k][0] - pts[k - 1][0], pts[k][1] - pts[k - 1][1]];
        let b = [pts[k + 1][0] - pts[k][0], pts[k + 1][1] - pts[k][1]];
        let c = (a[0] * b[0] + a[1] * b[1]) / (a[0].hypot(a[1]) * b[0].hypot(b[1]));
        if c < cos_lim {
            stops.push(k);
        }
    }
    stops.push(pts.len() - 1);
    stops
}

/// Waypoints along `pts`, at most `spacing` apart, every vertex included.
fn cut_waypoints(pts: &[[f64; 2]], spacing: f64) -> Vec<[f64; 2]> {
    let mut wps = vec![pts[0]];
    for w in pts.windows(2) {
        let len = dist(w[0], w[1]);
        let n = (len / spacing).ceil().max(1.0) as usize;
        for k in 1..=n {
            let f = k as f64 / n as f64;
            wps.push([
                w[0][0] + f * (w[1][0] - w[0][0]),
                w[0][1] + f * (w[1][1] - w[0][1]),
            ]);
        }
    }
    wps
}

/// Cruise target speed allowed at distance `d` before the next stop: the deceleration
/// profile √(2 a d), a creep speed so the stop is reached in finite time, the cruise cap.
fn profile_speed(d: f64, p: &GuidanceParams) -> f64 {
    let creep = 0.02f64.min(p.cruise_speed_mps);
    (2.0 * p.cruise_accel_mps2 * d.max(0.0))
        .sqrt()
        .clamp(creep, p.cruise_speed_mps)
}

impl Guidance {
    /// Guidance along a plan's `path` (its `legs` are used for reporting only).
    pub fn new(
        path: &[[f64; 2]],
        legs: &[Leg],
        ppc: &PpcParams,
        params: &GuidanceParams,
    ) -> Result<Self, GuidanceError> {
        params.validate().map_err(GuidanceError::Params)?;
        ppc.validate().map_err(GuidanceError::Params)?;
        if path.is_empty() {
            return Err(GuidanceError::EmptyPath);
        }
        if let Some((index, p)) = path
            .iter()
            .enumerate()
            .find(|(_, p)| !(p[0].is_finite() && p[1].is_finite()))
        {
            return Err(GuidanceError::NonFinite { index, point: *p });
        }
        let mut vertex_leg = vec![None; path.len()];
        for (li, leg) in legs.iter().enumerate() {
            for v in vertex_leg
                .iter_mut()
                .take(leg.end.min(path.len()))
                .skip(leg.start)
            {
                *v = Some(li);
            }
        }
        let acceptance_m = params.acceptance_radius(ppc);
        Ok(Self {
            params: params.clone(),
            rho_p0: ppc.rho_p0,
            rho_p_inf: ppc.rho_p_inf,
            lambda_p: ppc.lambda_p,
            acceptance_m,
            final_m: params.final_radius_m.unwrap_or(acceptance_m),
            plan_path: path.to_vec(),
            vertex_leg,
            track: None,
            t0_s: 0.0,
            t_prev_s: 0.0,
            done: false,
        })
    }

    /// The effective waypoint spacing: each waypoint starts inside its funnel with margin.
    pub fn waypoint_spacing_m(&self) -> f64 {
        let rho0 = self.rho_p0[0].min(self.rho_p0[1]);
        let budget = self.params.funnel_margin * rho0 - self.acceptance_m;
        self.params.waypoint_spacing_m.min(budget.max(0.05 * rho0))
    }

    /// The acceptance radius in use, metres.
    pub fn acceptance_radius_m(&self) -> f64 {
        self.acceptance_m
    }

    /// Tells guidance that the caller re-initialised the controller's funnels itself at
    /// `t_s` (e.g. after an odometry gap), so that its error ratio uses the same ρ_p.
    pub fn notify_funnel_reset(&mut self, t_s: f64) {
        self.t0_s = t_s;
    }

    /// True once the last target was reached.
    pub fn is_done(&self) -> bool {
        self.done
    }

    /// Length of the flown polyline (approach + path), metres; 0 before the first sample.
    pub fn track_length_m(&self) -> f64 {
        self.track
            .as_ref()
            .map_or(0.0, |t| *t.s_at.last().unwrap_or(&0.0))
    }

    /// What is left of the path ahead of the target, from the target's position to the
    /// end (the plan's path before the first sample), metres in NED. What a replanner
    /// compares a new obstacle with.
    pub fn remaining_path(&self) -> Vec<[f64; 2]> {
        let Some(t) = &self.track else {
            return self.plan_path.clone();
        };
        match self.params.mode {
            GuidanceMode::Waypoint => t.waypoints[t.wp.min(t.waypoints.len() - 1)..].to_vec(),
            GuidanceMode::Cruise => {
                let (here, _, seg) = Self::point_at(t, t.s);
                let mut out = vec![here];
                out.extend(t.pts.iter().skip(seg + 1).copied());
                out
            }
        }
    }

    fn build_track(&self, start: [f64; 2]) -> Track {
        let plan = dedup(&self.plan_path);
        let approach = dist(start, plan[0]) > self.acceptance_m;
        if dist(start, plan[0]) > APPROACH_WARN_M {
            tracing::warn!(
                approach_m = dist(start, plan[0]),
                "the vehicle is far from the plan's start: the approach is flown straight, \
                 unchecked against the workspace (set [planner] start to the launch point)"
            );
        }
        let pts = if approach {
            std::iter::once(start).chain(plan.iter().copied()).collect()
        } else {
            plan
        };
        let pts = dedup(&pts);
        let mut s_at = vec![0.0];
        for w in pts.windows(2) {
            s_at.push(s_at.last().unwrap() + dist(w[0], w[1]));
        }
        let waypoints = match self.params.mode {
            GuidanceMode::Waypoint => {
                // The first vertex is where the vehicle is (or within acceptance of it).
                let mut w = cut_waypoints(&pts, self.waypoint_spacing_m());
                if w.len() > 1 {
                    w.remove(0);
                }
                w
            }
            GuidanceMode::Cruise => Vec::new(),
        };
        let stops = corner_stops(&pts, self.params.corner_angle_deg);
        Track {
            pts,
            s_at,
            plan_offset: approach as usize,
            waypoints,
            wp: 0,
            stops,
            next_stop: 0,
            s: 0.0,
            speed_mps: 0.0,
            holding: false,
            inserted: Vec::new(),
        }
    }

    /// Flies on from `pos` after someone else moved the vehicle (a takeover; cruise mode):
    /// the target restarts where the vehicle is and goes straight back to where it left off
    /// on the path, stops there (a corner: fresh funnels when `reset_at_corners`), and
    /// continues along the rest of the path. So the first funnel after the resume starts
    /// around the vehicle, as at a waypoint, wherever the pilot left it; nothing of the path
    /// is skipped. Within the acceptance radius of the target, or in waypoint mode (each
    /// waypoint already starts a funnel where the vehicle is), nothing changes.
    pub fn rejoin(&mut self, pos: [f64; 2]) {
        if self.params.mode != GuidanceMode::Cruise || !pos.iter().all(|x| x.is_finite()) {
            return;
        }
        let Some(track) = self.track.as_mut() else {
            return;
        };
        let (here, _, k) = Self::point_at(track, track.s);
        if dist(pos, here) <= self.acceptance_m || track.pts.len() < 2 {
            return;
        }
        let mut pts = track.pts[..=k].to_vec();
        let at = pts.len();
        if dist(here, track.pts[k]) > 1e-9 {
            pts.push(here);
        }
        let from = pts.len();
        pts.push(pos);
        pts.push(here);
        let rejoin_at = pts.len() - 1;
        let n_inserted = pts.len() - at;
        // Where the target left off coincides with the next vertex: that vertex is the
        // rejoin point itself.
        let at_vertex = dist(here, track.pts[k + 1]) <= 1e-9;
        let rest = &track.pts[k + 1 + at_vertex as usize..];
        let dropped = at_vertex as usize;
        pts.extend_from_slice(rest);
        let mut s_at = vec![0.0];
        for w in pts.windows(2) {
            s_at.push(s_at.last().unwrap() + dist(w[0], w[1]));
        }
        let mut stops = corner_stops(&pts, self.params.corner_angle_deg);
        stops.push(rejoin_at);
        stops.sort_unstable();
        stops.dedup();
        track.next_stop = stops
            .iter()
            .position(|&i| i > from)
            .unwrap_or(stops.len() - 1);
        track.s = s_at[from];
        track.pts = pts;
        track.s_at = s_at;
        track.stops = stops;
        track.speed_mps = 0.0;
        track.holding = false;
        track.inserted.push((at, n_inserted - dropped));
    }

    fn rho_p(&self, t_s: f64) -> [f64; 2] {
        let t = (t_s - self.t0_s).max(0.0);
        [0, 1].map(|i| performance(self.rho_p0[i], self.rho_p_inf[i], self.lambda_p[i], t))
    }

    /// Error of `meas` to `target` on the body axes, and its ratio to the funnel.
    fn error(&self, meas: &Measurement, target: &[f64; 2]) -> ([f64; 2], f64) {
        let e = ned_to_body(
            [meas.pos_ned_m[0] - target[0], meas.pos_ned_m[1] - target[1]],
            meas.yaw_rad,
        );
        let rho = self.rho_p(meas.t_s);
        (e, (e[0] / rho[0]).abs().max((e[1] / rho[1]).abs()))
    }

    /// One guidance step on an odometry sample (vehicle time).
    pub fn update(&mut self, meas: &Measurement) -> GuidanceOutput {
        let mut reset = false;
        if self.track.is_none() {
            self.track = Some(self.build_track(meas.pos_ned_m));
            self.t0_s = meas.t_s;
            self.t_prev_s = meas.t_s;
            reset = true;
        }
        // Odometry gaps: the target does not jump ahead by more than a second.
        let dt = (meas.t_s - self.t_prev_s).clamp(0.0, 1.0);
        self.t_prev_s = self.t_prev_s.max(meas.t_s);
        match self.params.mode {
            GuidanceMode::Waypoint => self.update_waypoint(meas, reset),
            GuidanceMode::Cruise => self.update_cruise(meas, dt, reset),
        }
    }

    fn update_waypoint(&mut self, meas: &Measurement, mut reset: bool) -> GuidanceOutput {
        let acceptance = self.acceptance_m;
        let mut track = self.track.take().expect("track built");
        let (mut e, mut ratio) = self.error(meas, &track.waypoints[track.wp]);
        if !self.done && e[0].abs().max(e[1].abs()) <= acceptance {
            if track.wp + 1 < track.waypoints.len() {
                track.wp += 1;
                self.t0_s = meas.t_s;
                reset = true;
                (e, ratio) = self.error(meas, &track.waypoints[track.wp]);
            } else {
                self.done = true;
            }
        }
        let _ = e;
        let wp = track.waypoints[track.wp];
        let total = track.waypoints.len();
        let reached = track.wp + self.done as usize;
        // Progress along the polyline: the share of waypoints reached (they are evenly
        // spaced within each segment).
        let progress = if total > 1 {
            reached.min(total - 1) as f64 / (total - 1) as f64
        } else {
            1.0
        };
        let leg = self.leg_at(&track, self.nearest_vertex(&track, wp));
        self.track = Some(track);
        GuidanceOutput {
            target: Target::waypoint(wp),
            reset_funnel: reset,
            waypoint_index: reached,
            waypoints_total: total,
            progress,
            leg,
            error_ratio: ratio,
            speed_factor: 0.0,
            done: self.done,
        }
    }

    fn nearest_vertex(&self, track: &Track, p: [f64; 2]) -> usize {
        // Last vertex at or before p along the track (cheap: vertices are few; this is
        // only for reporting the leg).
        let mut best = 0;
        let mut bd = f64::INFINITY;
        for (k, q) in track.pts.iter().enumerate() {
            let d = dist(*q, p);
            if d < bd {
                bd = d;
                best = k;
            }
        }
        best
    }

    fn leg_at(&self, track: &Track, vertex: usize) -> Option<usize> {
        let mut vertex = vertex;
        // Undo the rejoins, latest first: their own vertices are transit.
        for &(at, n) in track.inserted.iter().rev() {
            if vertex >= at + n {
                vertex -= n;
            } else if vertex >= at {
                return None;
            }
        }
        vertex
            .checked_sub(track.plan_offset)
            .and_then(|k| self.vertex_leg.get(k).copied().flatten())
    }

    /// Position and unit tangent at arc length `s`, and the segment index.
    fn point_at(track: &Track, s: f64) -> ([f64; 2], [f64; 2], usize) {
        let n = track.pts.len();
        if n == 1 {
            return (track.pts[0], [0.0; 2], 0);
        }
        let k = match track.s_at.binary_search_by(|v| v.total_cmp(&s)) {
            Ok(k) => k.min(n - 2),
            Err(k) => k.saturating_sub(1).min(n - 2),
        };
        let (a, b) = (track.pts[k], track.pts[k + 1]);
        let len = track.s_at[k + 1] - track.s_at[k];
        let f = ((s - track.s_at[k]) / len).clamp(0.0, 1.0);
        let u = [(b[0] - a[0]) / len, (b[1] - a[1]) / len];
        ([a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])], u, k)
    }

    fn update_cruise(&mut self, meas: &Measurement, dt: f64, mut reset: bool) -> GuidanceOutput {
        let p = self.params.clone();
        let mut track = self.track.take().expect("track built");
        let stop_idx = track.stops[track.next_stop];
        let s_stop = track.s_at[stop_idx];
        let (here, _, _) = Self::point_at(&track, track.s);
        let (e, ratio) = self.error(meas, &here);
        let within = |e: [f64; 2], r: f64| e[0].abs().max(e[1].abs()) <= r;

        let factor;
        if track.holding {
            // Waiting at a stop for the vehicle.
            let last = track.next_stop + 1 == track.stops.len();
            if last {
                if within(e, self.final_m) {
                    self.done = true;
                }
            } else if within(e, self.acceptance_m) {
                track.holding = false;
                track.next_stop += 1;
                if p.reset_at_corners {
                    self.t0_s = meas.t_s;
                    reset = true;
                }
            }
            track.speed_mps = 0.0;
            factor = 0.0;
        } else {
            // Slow down as the error ratio approaches the funnel, wait beyond the stop ratio.
            factor = ((p.stop_error_ratio - ratio) / (p.stop_error_ratio - p.slow_error_ratio))
                .clamp(0.0, 1.0);
            let allowed = profile_speed(s_stop - track.s, &p);
            track.speed_mps = (track.speed_mps + p.cruise_accel_mps2 * dt)
                .min(allowed)
                .min(factor * p.cruise_speed_mps);
            track.s = (track.s + track.speed_mps * dt).min(s_stop);
            if track.s >= s_stop - 1e-9 {
                track.s = s_stop;
                track.holding = true;
                track.speed_mps = 0.0;
            }
        }
        let (pos, tangent, seg) = Self::point_at(&track, track.s);
        let vel = [tangent[0] * track.speed_mps, tangent[1] * track.speed_mps];
        let total_len = *track.s_at.last().unwrap();
        let progress = if total_len > 0.0 {
            (track.s / total_len).clamp(0.0, 1.0)
        } else {
            1.0
        };
        // Vertices passed by the target.
        let passed = if track.s >= total_len {
            track.pts.len()
        } else {
            seg + 1
        };
        let leg = self.leg_at(&track, seg);
        let (_, ratio_now) = self.error(meas, &pos);
        let out = GuidanceOutput {
            target: Target {
                pos_ned_m: pos,
                vel_ned_mps: vel,
            },
            reset_funnel: reset,
            waypoint_index: passed.min(track.pts.len()),
            waypoints_total: track.pts.len(),
            progress,
            leg,
            error_ratio: if reset { 0.0 } else { ratio_now },
            speed_factor: factor,
            done: self.done,
        };
        self.track = Some(track);
        out
    }
}

/// Expected durations of flying `path` (vehicle starting on its first vertex).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MissionTimeEstimate {
    /// Length of the path, metres.
    pub path_length_m: f64,
    /// Path length over cruise speed, seconds: the ideal.
    pub nominal_s: f64,
    /// Cruise mode: time of the target's speed profile (acceleration limits and stops at
    /// corners), not counting waits for the vehicle, seconds.
    pub cruise_profile_s: f64,
    /// Corners where the cruise target stops.
    pub corners: usize,
    /// Waypoint mode: number of waypoints.
    pub waypoints: usize,
}

/// A pure estimate of mission time for a path under the guidance parameters.
pub fn estimate_mission_time(
    path: &[[f64; 2]],
    ppc: &PpcParams,
    params: &GuidanceParams,
) -> MissionTimeEstimate {
    let pts = dedup(path);
    let length: f64 = pts.windows(2).map(|w| dist(w[0], w[1])).sum();
    if pts.len() < 2 {
        return MissionTimeEstimate {
            path_length_m: 0.0,
            nominal_s: 0.0,
            cruise_profile_s: 0.0,
            corners: 0,
            waypoints: pts.len(),
        };
    }
    let stops = corner_stops(&pts, params.corner_angle_deg);
    let (v, a) = (params.cruise_speed_mps, params.cruise_accel_mps2);
    let mut t = 0.0;
    let mut from = 0usize;
    let mut s_at = vec![0.0];
    for w in pts.windows(2) {
        s_at.push(s_at.last().unwrap() + dist(w[0], w[1]));
    }
    for &k in &stops {
        // Rest-to-rest stretch of length d: trapezoid or triangle speed profile.
        let d = s_at[k] - s_at[from];
        let d_ramp = v * v / a;
        t += if d >= d_ramp {
            d / v + v / a
        } else {
            2.0 * (d / a).sqrt()
        };
        from = k;
    }
    let acceptance = params.acceptance_radius(ppc);
    let rho0 = ppc.rho_p0[0].min(ppc.rho_p0[1]);
    let spacing = params
        .waypoint_spacing_m
        .min((params.funnel_margin * rho0 - acceptance).max(0.05 * rho0));
    MissionTimeEstimate {
        path_length_m: length,
        nominal_s: length / v,
        cruise_profile_s: t,
        corners: stops.len() - 1,
        waypoints: cut_waypoints(&pts, spacing).len(),
    }
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::*;
    use crate::control::invariants::{assert_inside_funnel, assert_within_saturation};
    use crate::control::ppc::tests::Plant;
    use crate::control::ppc::{PpcOutput, PpcState, step};

    struct Flight {
        outs: Vec<PpcOutput>,
        guid: Vec<GuidanceOutput>,
        traj: Vec<[f64; 2]>,
        t_end_s: f64,
    }

    fn fly(plant: &mut Plant, ppc: &PpcParams, g: &mut Guidance, max_s: f64, dt: f64) -> Flight {
        let mut state = PpcState::new(plant.t_s);
        let mut f = Flight {
            outs: Vec::new(),
            guid: Vec::new(),
            traj: Vec::new(),
            t_end_s: f64::NAN,
        };
        let n = (max_s / dt) as usize;
        for _ in 0..n {
            let m = plant.meas();
            let go = g.update(&m);
            if go.reset_funnel {
                state = state.reinit(m.t_s);
            }
            let (s, o) = step(&state, ppc, &m, &go.target);
            state = s;
            f.outs.push(o);
            f.guid.push(go);
            f.traj.push(plant.pos_ned_m);
            if go.done {
                f.t_end_s = plant.t_s;
                break;
            }
            plant.advance(o.tau_sat, dt);
        }
        f
    }

    fn check_funnels(f: &Flight, ppc: &PpcParams) {
        for i in 0..2 {
            let e: Vec<f64> = f.outs.iter().map(|o| o.e_body_m[i]).collect();
            let r: Vec<f64> = f.outs.iter().map(|o| o.rho_p[i]).collect();
            assert_inside_funnel(&format!("axis {i}"), &e, &r);
            let t: Vec<f64> = f.outs.iter().map(|o| o.tau_sat[i]).collect();
            assert_within_saturation(&t, ppc.tau_max[i]);
        }
    }

    /// A lawnmower over a 12 m × 4 m box: five sweeps 1 m apart with 1 m transitions.
    fn lawnmower() -> Vec<[f64; 2]> {
        let mut p = Vec::new();
        for k in 0..5 {
            let y = k as f64;
            if k % 2 == 0 {
                p.push([0.0, y]);
                p.push([12.0, y]);
            } else {
                p.push([12.0, y]);
                p.push([0.0, y]);
            }
        }
        p
    }

    /// Distance from `q` to the polyline.
    fn dist_to_path(q: [f64; 2], path: &[[f64; 2]]) -> f64 {
        path.windows(2)
            .map(|w| {
                let (a, b) = (w[0], w[1]);
                let d = [b[0] - a[0], b[1] - a[1]];
                let l2 = d[0] * d[0] + d[1] * d[1];
                let t = (((q[0] - a[0]) * d[0] + (q[1] - a[1]) * d[1]) / l2).clamp(0.0, 1.0);
                dist(q, [a[0] + t * d[0], a[1] + t * d[1]])
            })
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn waypoints_start_inside_their_funnel() {
        let ppc = PpcParams::default();
        let params = GuidanceParams {
            mode: GuidanceMode::Waypoint,
            waypoint_spacing_m: 5.0, // asks for too much: capped by the funnel
            ..GuidanceParams::default()
        };
        let g = Guidance::new(&lawnmower(), &[], &ppc, &params).unwrap();
        let sp = g.waypoint_spacing_m();
        assert!(sp + g.acceptance_radius_m() < ppc.rho_p0[0] * params.funnel_margin + 1e-12);
        let track = g.build_track([0.0, 0.0]);
        for w in track.waypoints.windows(2) {
            assert!(dist(w[0], w[1]) <= sp + 1e-9);
        }
        // Every path vertex is a waypoint.
        for v in &lawnmower()[1..] {
            assert!(track.waypoints.iter().any(|w| dist(*w, *v) < 1e-12));
        }
        assert!(dist(track.waypoints[0], [0.0, 0.0]) <= sp + 1e-9);
    }

    #[test]
    fn waypoint_mode_reaches_every_waypoint_inside_the_funnel() {
        let ppc = PpcParams::default();
        let params = GuidanceParams {
            mode: GuidanceMode::Waypoint,
            ..GuidanceParams::default()
        };
        let path = [[0.0, 0.0], [4.0, 0.0], [4.0, 1.0], [0.0, 1.0]];
        let mut g = Guidance::new(&path, &[], &ppc, &params).unwrap();
        let mut plant = Plant::realistic(0.3);
        plant.pos_ned_m = [-1.0, 0.5]; // starts off the path: an approach is prepended
        let f = fly(&mut plant, &ppc, &mut g, 900.0, 0.05);
        assert!(f.t_end_s.is_finite(), "did not finish");
        let last = f.guid.last().unwrap();
        assert!(last.done && last.waypoint_index == last.waypoints_total);
        // Resets happen exactly when a new waypoint is taken, indices step by one.
        let resets = f.guid.iter().filter(|g| g.reset_funnel).count();
        assert_eq!(resets, last.waypoints_total);
        for w in f.guid.windows(2) {
            assert!(w[1].waypoint_index - w[0].waypoint_index <= 1);
        }
        check_funnels(&f, &ppc);
        assert!(dist(*f.traj.last().unwrap(), path[3]) <= 2f64.sqrt() * g.acceptance_radius_m());
    }

    #[test]
    fn cruise_mode_tracks_a_lawnmower_inside_the_funnel() {
        let ppc = PpcParams::default();
        let params = GuidanceParams::default();
        let path = lawnmower();
        let mut g = Guidance::new(&path, &[], &ppc, &params).unwrap();
        let mut plant = Plant::realistic(0.5);
        let f = fly(&mut plant, &ppc, &mut g, 2000.0, 0.05);
        assert!(f.t_end_s.is_finite(), "did not finish");
        check_funnels(&f, &ppc);
        // Cross-track: the flown trajectory stays near the path once on it.
        let worst = f
            .traj
            .iter()
            .map(|q| dist_to_path(*q, &path))
            .fold(0.0, f64::max);
        assert!(worst < 0.5 * 1.0, "cross-track error {worst} m");
        // Faster than the waypoint scheme's lower bound: the expected profile time plus
        // settling at the corners.
        let est = estimate_mission_time(&path, &ppc, &params);
        assert!(
            f.t_end_s < 3.0 * est.cruise_profile_s,
            "{} vs {est:?}",
            f.t_end_s
        );
        assert!(f.guid.last().unwrap().progress == 1.0);
        // The paper's waypoint scheme on the same path and plant is over 1.5× slower.
        let wp = GuidanceParams {
            mode: GuidanceMode::Waypoint,
            ..params
        };
        let mut g = Guidance::new(&path, &[], &ppc, &wp).unwrap();
        let mut plant = Plant::realistic(0.5);
        let w = fly(&mut plant, &ppc, &mut g, 4000.0, 0.05);
        check_funnels(&w, &ppc);
        assert!(
            w.t_end_s > 1.5 * f.t_end_s,
            "waypoint {} s vs cruise {} s",
            w.t_end_s,
            f.t_end_s
        );
    }

    #[test]
    fn a_rejoin_after_a_takeover_starts_at_the_vehicle_and_skips_nothing() {
        let ppc = PpcParams::default();
        let params = GuidanceParams::default();
        let path = lawnmower();
        let mut g = Guidance::new(&path, &[], &ppc, &params).unwrap();
        let mut plant = Plant::realistic(0.3);
        let before = fly(&mut plant, &ppc, &mut g, 40.0, 0.05);
        assert!(before.t_end_s.is_nan(), "finished before the takeover");
        let left_off = before.guid.last().unwrap().target.pos_ned_m;
        let progress = before.guid.last().unwrap().progress;
        // The pilot moves the vehicle 1.8 m off the path and lets go.
        plant.pos_ned_m[1] += 1.8;
        plant.pos_ned_m[0] -= 0.5;
        let at = plant.pos_ned_m;
        g.rejoin(at);
        // Fresh funnels at the resume (fly starts a new state).
        let after = fly(&mut plant, &ppc, &mut g, 2000.0, 0.05);
        assert!(after.t_end_s.is_finite(), "did not finish after the rejoin");
        check_funnels(&after, &ppc);
        let first = after.guid[0].target.pos_ned_m;
        assert!(
            dist(first, at) < 0.05,
            "the target restarts at the vehicle: {first:?}"
        );
        // It goes back to where it left off before going on.
        let back = after
            .guid
            .iter()
            .map(|o| dist(o.target.pos_ned_m, left_off))
            .fold(f64::INFINITY, f64::min);
        assert!(back < 1e-6, "never back where it left off ({back} m)");
        assert!(after.guid[0].progress <= progress + 0.2);
        assert!(after.guid.last().unwrap().done);
    }

    #[test]
    fn cruise_waits_when_the_vehicle_lags() {
        // A current pushing against the path: the target slows so the funnel holds.
        let ppc = PpcParams::default();
        let params = GuidanceParams::default();
        let path = [[0.0, 0.0], [15.0, 0.0]];
        let mut g = Guidance::new(&path, &[], &ppc, &params).unwrap();
        let mut plant = Plant::realistic(0.0);
        plant.dist_ned_n = [-10.0, 0.0];
        let f = fly(&mut plant, &ppc, &mut g, 1000.0, 0.05);
        assert!(f.t_end_s.is_finite());
        check_funnels(&f, &ppc);
        assert!(f.guid.iter().any(|g| g.speed_factor < 1.0));
    }

    #[test]
    fn estimate_counts_corners_and_profile() {
        let ppc = PpcParams::default();
        let params = GuidanceParams::default();
        let est = estimate_mission_time(&lawnmower(), &ppc, &params);
        assert_eq!(est.corners, 8);
        assert!((est.path_length_m - 64.0).abs() < 1e-9);
        assert!((est.nominal_s - 64.0 / 0.3).abs() < 1e-9);
        assert!(est.cruise_profile_s > est.nominal_s);
        assert!(est.waypoints >= 64);
    }

    #[test]
    fn error_ratio_follows_an_external_reset() {
        let ppc = PpcParams::default();
        let mut g = Guidance::new(
            &[[0.0, 0.0], [10.0, 0.0]],
            &[],
            &ppc,
            &GuidanceParams::default(),
        )
        .unwrap();
        let m = |t_s: f64| Measurement {
            t_s,
            pos_ned_m: [0.0, if t_s > 0.0 { 0.5 } else { 0.0 }],
            vel_ned_mps: [0.0; 2],
            yaw_rad: 0.0,
        };
        g.update(&m(0.0)); // on the path's start: no approach
        let late = g.update(&m(100.0)).error_ratio; // ρ_p ≈ ρ_p∞: ratio ≈ 5
        g.notify_funnel_reset(100.0);
        let fresh = g.update(&m(100.05)).error_ratio; // ρ_p ≈ ρ_p0: ratio ≈ 0.25
        assert!(late > 4.0 && fresh < 0.3, "{late} {fresh}");
    }

    #[test]
    fn bad_paths_are_rejected() {
        let ppc = PpcParams::default();
        let p = GuidanceParams::default();
        assert_eq!(
            Guidance::new(&[], &[], &ppc, &p).unwrap_err(),
            GuidanceError::EmptyPath
        );
        assert!(matches!(
            Guidance::new(&[[0.0, 0.0], [f64::NAN, 1.0]], &[], &ppc, &p).unwrap_err(),
            GuidanceError::NonFinite { index: 1, .. }
        ));
    }
}
