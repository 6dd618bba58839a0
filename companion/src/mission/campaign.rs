//! The robustness campaign (`companion campaign`): N perturbed vehicles, each drawn from the
//! documented ranges of `[campaign]` (`crate::config::campaign`) and of its navigation preset
//! (`NavigationRanges`), each flying the same plan with the one mission supervisor through the
//! in-process loop ([`crate::mission::simloop::fly`], lockstep), in parallel on a few threads.
//!
//! Deterministic: vehicle i is a function of (campaign seed, i) alone, and each flight a
//! function of its vehicle, so the table is the same whatever the number of threads and
//! whichever thread finishes first (rows are kept in vehicle order).
//!
//! A vehicle *succeeds* when it completes with the funnel held (no step with |e| ≥ ρ_p) and its
//! true coverage (on the seafloor, from SIMSTATE) reaches the goal; the campaign meets its goal
//! when at least `goal_fraction` of them succeed.

use crate::config::campaign::{CampaignParams, Range, within};
use crate::mission::outcome::Ending;
use crate::mission::simloop::{SimFlight, SimOutcome};
use crate::mission::supervisor::SupervisorParams;
use crate::output::report;
use planner::Plan;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};
use vehicle_emu::model::battery::BatteryParams;
use vehicle_emu::model::navigation::{EstimatedModel, NavigationRanges, Preset};
use vehicle_emu::model::params::VehicleParams;
use vehicle_emu::sim::SimConfig;

/// One thruster as drawn.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ThrusterDraw {
    /// Factor on its thrust (times the vehicle file's gain).
    pub gain: f64,
    pub dead_band_us: f64,
    pub linear_fraction: f64,
    pub time_constant_s: f64,
}

/// The navigation errors as drawn from the preset's ranges.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct NavigationDraw {
    pub dvl_velocity_noise_std_mps: f64,
    pub dvl_scale_factor_error: f64,
    pub dvl_misalignment_deg: f64,
    pub heading_bias_deg: f64,
    pub heading_drift_deg_per_min: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fix_noise_std_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fix_rate_hz: Option<f64>,
}

/// How one vehicle of the campaign differs from the vehicle file.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Perturbation {
    /// The seed of its draw and of its environment (current variation, sensor noise).
    pub seed: u64,
    /// In SERVO order.
    pub thrusters: [ThrusterDraw; 6],
    pub battery_open_circuit_voltage_v: f64,
    pub battery_internal_resistance_ohm: f64,
    /// Mean current, north and east, m/s.
    pub current_ne_mps: [f64; 2],
    pub current_variation_mps: f64,
    /// With an estimated navigation preset.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub navigation: Option<NavigationDraw>,
}

/// splitmix64 of the campaign seed and the vehicle's index: each vehicle its own stream.
fn vehicle_seed(campaign_seed: u64, index: usize) -> u64 {
    let mut z = campaign_seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(
            (index as u64)
                .wrapping_add(1)
                .wrapping_mul(0xD1B5_4A32_D192_ED03),
        );
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn uniform(rng: &mut ChaCha8Rng, r: &Range) -> f64 {
    if r[1] > r[0] {
        rng.gen_range(r[0]..=r[1])
    } else {
        r[0]
    }
}

/// The navigation of a preset as the campaign perturbs it: its base model and its ranges
/// (`None` for `perfect`).
#[derive(Debug, Clone, Copy)]
pub struct NavigationSpread {
    pub preset: Preset,
    pub ranges: Option<(EstimatedModel, NavigationRanges)>,
}

impl NavigationSpread {
    pub fn of(preset: Preset) -> Self {
        NavigationSpread {
            preset,
            ranges: EstimatedModel::preset(preset).zip(NavigationRanges::of(preset)),
        }
    }
}

impl Perturbation {
    /// Vehicle `index` of the campaign `campaign_seed`: every value drawn from its range.
    pub fn draw(
        c: &CampaignParams,
        nav: &NavigationSpread,
        campaign_seed: u64,
        index: usize,
    ) -> Self {
        let seed = vehicle_seed(campaign_seed, index);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let thrusters = std::array::from_fn(|_| ThrusterDraw {
            gain: uniform(&mut rng, &c.thruster_gain),
            dead_band_us: uniform(&mut rng, &c.thruster_dead_band_us),
            linear_fraction: uniform(&mut rng, &c.thruster_linear_fraction),
            time_constant_s: uniform(&mut rng, &c.thruster_time_constant_s),
        });
        let battery_open_circuit_voltage_v = uniform(&mut rng, &c.battery_open_circuit_voltage_v);
        let battery_internal_resistance_ohm = uniform(&mut rng, &c.battery_internal_resistance_ohm);
        let speed = uniform(&mut rng, &c.current_mps);
        let heading = rng.gen_range(0.0..std::f64::consts::TAU);
        let current_variation_mps = uniform(&mut rng, &c.current_variation_mps);
        let navigation = nav.ranges.map(|(base, ranges)| {
            let m = ranges.sample(&base, &mut rng);
            NavigationDraw {
                dvl_velocity_noise_std_mps: m.dvl.velocity_noise_std_mps,
                dvl_scale_factor_error: m.dvl.scale_factor_error,
                dvl_misalignment_deg: m.dvl.misalignment_deg,
                heading_bias_deg: m.heading.bias_deg,
                heading_drift_deg_per_min: m.heading.drift_deg_per_min,
                fix_noise_std_m: ranges.fix_noise_std_m.map(|_| m.fixes.noise_std_m),
                fix_rate_hz: ranges.fix_rate_hz.map(|_| m.fixes.rate_hz),
            }
        });
        Perturbation {
            seed,
            thrusters,
            battery_open_circuit_voltage_v,
            battery_internal_resistance_ohm,
            current_ne_mps: [speed * heading.cos(), speed * heading.sin()],
            current_variation_mps,
            navigation,
        }
    }

    /// Whether every value lies in its range; the first that does not, named.
    pub fn check(&self, c: &CampaignParams, nav: &NavigationSpread) -> Result<(), String> {
        // (value's name, its range's key, range, value)
        let mut checks: Vec<(String, &'static str, &Range, f64)> = Vec::new();
        for (i, t) in self.thrusters.iter().enumerate() {
            for (name, key, r, v) in [
                ("gain", "thruster_gain", &c.thruster_gain, t.gain),
                (
                    "dead_band_us",
                    "thruster_dead_band_us",
                    &c.thruster_dead_band_us,
                    t.dead_band_us,
                ),
                (
                    "linear_fraction",
                    "thruster_linear_fraction",
                    &c.thruster_linear_fraction,
                    t.linear_fraction,
                ),
                (
                    "time_constant_s",
                    "thruster_time_constant_s",
                    &c.thruster_time_constant_s,
                    t.time_constant_s,
                ),
            ] {
                checks.push((format!("thrusters[{i}].{name}"), key, r, v));
            }
        }
        // The speed went through cos/sin: a rounding's tolerance.
        let current = [c.current_mps[0] - 1e-12, c.current_mps[1] + 1e-12];
        for (key, r, v) in [
            (
                "battery_open_circuit_voltage_v",
                &c.battery_open_circuit_voltage_v,
                self.battery_open_circuit_voltage_v,
            ),
            (
                "battery_internal_resistance_ohm",
                &c.battery_internal_resistance_ohm,
                self.battery_internal_resistance_ohm,
            ),
            (
                "current_mps",
                &current,
                self.current_ne_mps[0].hypot(self.current_ne_mps[1]),
            ),
            (
                "current_variation_mps",
                &c.current_variation_mps,
                self.current_variation_mps,
            ),
        ] {
            checks.push((key.to_string(), key, r, v));
        }
        for (name, key, r, v) in checks {
            if !within(r, v) {
                return Err(format!("{name} = {v} lies outside campaign.{key} {r:?}"));
            }
        }
        match (&self.navigation, &nav.ranges) {
            (None, None) => Ok(()),
            (Some(d), Some((base, ranges))) => {
                let mut m = *base;
                m.dvl.velocity_noise_std_mps = d.dvl_velocity_noise_std_mps;
                m.dvl.scale_factor_error = d.dvl_scale_factor_error;
                m.dvl.misalignment_deg = d.dvl_misalignment_deg;
                m.heading.bias_deg = d.heading_bias_deg;
                m.heading.drift_deg_per_min = d.heading_drift_deg_per_min;
                if let Some(v) = d.fix_noise_std_m {
                    m.fixes.noise_std_m = v;
                }
                if let Some(v) = d.fix_rate_hz {
                    m.fixes.rate_hz = v;
                }
                if ranges.contains(&m) {
                    Ok(())
                } else {
                    Err(format!(
                        "navigation {d:?} lies outside the documented ranges of preset {}",
                        nav.preset.name()
                    ))
                }
            }
            _ => Err(format!(
                "navigation drawn for another preset than {}",
                nav.preset.name()
            )),
        }
    }

    /// The vehicle file `base` with this perturbation: each thruster's overrides (its gain
    /// times the file's), a battery, the current, the navigation preset and its errors, the
    /// floor when the campaign sets one, and its own seed.
    pub fn apply(
        &self,
        base: &VehicleParams,
        nav: &NavigationSpread,
        floor_depth_m: Option<f64>,
    ) -> VehicleParams {
        let mut v = base.clone();
        for (t, d) in v.thrusters.iter_mut().zip(&self.thrusters) {
            t.gain = Some(t.gain() * d.gain);
            t.dead_band_us = Some(d.dead_band_us);
            t.linear_fraction = Some(d.linear_fraction);
            t.time_constant_s = Some(d.time_constant_s);
        }
        v.battery = Some(BatteryParams {
            open_circuit_voltage_v: self.battery_open_circuit_voltage_v,
            internal_resistance_ohm: self.battery_internal_resistance_ohm,
            ..base.battery.unwrap_or_default()
        });
        let e = &mut v.environment;
        e.current_ned_mps = [self.current_ne_mps[0], self.current_ne_mps[1], 0.0];
        e.current_variation_mps = self.current_variation_mps;
        e.seed = self.seed;
        if let Some(f) = floor_depth_m {
            e.floor_depth_m = f;
        }
        v.navigation.preset = nav.preset;
        if let Some(d) = &self.navigation {
            let n = &mut v.navigation;
            n.dvl.velocity_noise_std_mps = Some(d.dvl_velocity_noise_std_mps);
            n.dvl.scale_factor_error = Some(d.dvl_scale_factor_error);
            n.dvl.misalignment_deg = Some(d.dvl_misalignment_deg);
            n.heading.bias_deg = Some(d.heading_bias_deg);
            n.heading.drift_deg_per_min = Some(d.heading_drift_deg_per_min);
            if let Some(x) = d.fix_noise_std_m {
                n.fixes.noise_std_m = Some(x);
            }
            if let Some(x) = d.fix_rate_hz {
                n.fixes.rate_hz = Some(x);
            }
        }
        v
    }
}

/// What every vehicle of a campaign shares.
#[derive(Debug, Clone)]
pub struct CampaignSetup {
    pub plan: Plan,
    /// The mission's supervisor (its actuator model is the companion's table, not the
    /// perturbed vehicle).
    pub supervisor: SupervisorParams,
    /// The vehicle file the perturbations apply to.
    pub vehicle: VehicleParams,
    pub sim: SimConfig,
    pub params: CampaignParams,
    pub navigation: NavigationSpread,
    pub seed: u64,
    pub vehicles: usize,
}

/// One vehicle's line of the table.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CampaignRow {
    pub index: usize,
    pub perturbation: Perturbation,
    /// As `companion mission`'s last line says it.
    pub verdict: String,
    /// `companion mission`'s exit status for this flight (0 completed with the funnel held,
    /// 2 aborted, 3 funnel broken, 1 did not start or the harness failed).
    pub exit_status: i32,
    pub funnel_held: bool,
    pub funnel_violations: u64,
    pub max_error_ratio: f64,
    /// On the estimate the vehicle reported.
    pub coverage: f64,
    /// On the seafloor (SIMSTATE); null without ground truth.
    pub coverage_true: Option<f64>,
    pub max_estimate_error_m: Option<f64>,
    pub mission_time_s: f64,
    /// Share of control steps saturated, [surge, sway].
    pub saturation: [f64; 2],
    /// Completed, funnel held and `coverage_true` ≥ the goal.
    pub success: bool,
}

/// The campaign's summary.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CampaignSummary {
    pub vehicles: usize,
    pub seed: u64,
    pub navigation: &'static str,
    /// Completed with the funnel held.
    pub funnel_held: usize,
    /// Of those, with `coverage_true` ≥ `goal_coverage_true`.
    pub succeeded: usize,
    /// succeeded / vehicles.
    pub fraction: f64,
    pub goal_fraction: f64,
    pub goal_coverage_true: f64,
    pub goal_met: bool,
    /// Vehicles by exit status: [0, 1, 2, 3].
    pub exit_statuses: [usize; 4],
    pub min_coverage_true: Option<f64>,
    pub max_mission_time_s: f64,
    pub max_error_ratio: f64,
}

/// The table (deterministic) and the wall time it took (not).
#[derive(Debug, Clone, Serialize)]
pub struct Campaign {
    pub summary: CampaignSummary,
    pub rows: Vec<CampaignRow>,
    pub ranges: CampaignParams,
    pub wall_time_s: f64,
    pub jobs: usize,
}

/// `companion mission`'s verdict sentence for an ending.
pub fn verdict(ending: &Ending, violations: u64, steps: u64, max_ratio: f64) -> String {
    match ending {
        Ending::Completed if violations == 0 => "completed, funnel held".to_string(),
        Ending::Completed => format!(
            "completed, FUNNEL BROKEN ({violations} of {steps} steps outside rho_p, max |e|/rho {max_ratio:.2})"
        ),
        Ending::Interrupted => "interrupted".to_string(),
        Ending::Aborted(r) => format!("ABORTED: {r}"),
        Ending::NotStarted(f) => format!("NOT STARTED: {f}"),
    }
}

fn row(
    setup: &CampaignSetup,
    index: usize,
    p: Perturbation,
    flown: Result<SimOutcome, String>,
) -> CampaignRow {
    let o = match flown {
        Ok(o) => o,
        Err(e) => {
            return CampaignRow {
                index,
                perturbation: p,
                verdict: format!("HARNESS ERROR: {e}"),
                exit_status: 1,
                funnel_held: false,
                funnel_violations: 0,
                max_error_ratio: f64::NAN,
                coverage: 0.0,
                coverage_true: None,
                max_estimate_error_m: None,
                mission_time_s: 0.0,
                saturation: [0.0; 2],
                success: false,
            };
        }
    };
    let m = &o.metrics;
    let completed = o.ending == Ending::Completed;
    let funnel_held = completed && m.funnel_violations == 0;
    let coverage = report::flown_coverage(&setup.plan, &m.trajectory).coverage;
    let truth = report::truth_summary(&setup.plan, m);
    let steps = m.steps.max(1) as f64;
    let success = funnel_held
        && truth
            .coverage_true
            .is_some_and(|c| c >= setup.params.goal_coverage_true);
    CampaignRow {
        index,
        perturbation: p,
        verdict: verdict(&o.ending, m.funnel_violations, m.steps, m.max_error_ratio),
        exit_status: o.ending.exit_code(m.funnel_violations == 0),
        funnel_held,
        funnel_violations: m.funnel_violations,
        max_error_ratio: m.max_error_ratio,
        coverage,
        coverage_true: truth.coverage_true,
        max_estimate_error_m: truth.max_estimate_error_m,
        mission_time_s: m.mission_time_s,
        saturation: m.saturated_steps.map(|s| s as f64 / steps),
        success,
    }
}

/// Draws vehicle `index` and flies it (lockstep, in-process).
pub fn fly_one(setup: &CampaignSetup, index: usize) -> CampaignRow {
    let p = Perturbation::draw(&setup.params, &setup.navigation, setup.seed, index);
    let vehicle = p.apply(
        &setup.vehicle,
        &setup.navigation,
        setup.params.floor_depth_m,
    );
    let flown = vehicle
        .validate()
        .map_err(|(k, r)| format!("perturbed vehicle: `{k}` {r}"))
        .and_then(|()| {
            let mut f = SimFlight::new(setup.supervisor.controller.clone(), vehicle);
            f.supervisor = setup.supervisor.clone();
            f.sim = setup.sim.clone();
            crate::mission::simloop::fly(&setup.plan.path, &setup.plan.legs, &f)
        });
    row(setup, index, p, flown)
}

/// The summary of rows.
pub fn summarise(setup: &CampaignSetup, rows: &[CampaignRow]) -> CampaignSummary {
    let n = rows.len();
    let succeeded = rows.iter().filter(|r| r.success).count();
    let fraction = if n == 0 {
        0.0
    } else {
        succeeded as f64 / n as f64
    };
    let mut exit_statuses = [0usize; 4];
    for r in rows {
        if let Some(c) = exit_statuses.get_mut(r.exit_status as usize) {
            *c += 1;
        }
    }
    CampaignSummary {
        vehicles: n,
        seed: setup.seed,
        navigation: setup.navigation.preset.name(),
        funnel_held: rows.iter().filter(|r| r.funnel_held).count(),
        succeeded,
        fraction,
        goal_fraction: setup.params.goal_fraction,
        goal_coverage_true: setup.params.goal_coverage_true,
        goal_met: n > 0 && fraction >= setup.params.goal_fraction,
        exit_statuses,
        min_coverage_true: rows
            .iter()
            .filter_map(|r| r.coverage_true)
            .min_by(f64::total_cmp),
        max_mission_time_s: rows.iter().map(|r| r.mission_time_s).fold(0.0, f64::max),
        max_error_ratio: rows
            .iter()
            .map(|r| r.max_error_ratio)
            .filter(|x| x.is_finite())
            .fold(0.0, f64::max),
    }
}

/// Flies the campaign on `jobs` threads; `done` is told of each row as it finishes (in any
/// order); the rows come back in vehicle order. Each flight logs only its errors (the table says
/// what each one did); a flight that panics is a row with a harness error, not a crash.
pub fn run(setup: &CampaignSetup, jobs: usize, done: &(dyn Fn(&CampaignRow) + Sync)) -> Campaign {
    let wall = std::time::Instant::now();
    let jobs = jobs.clamp(1, setup.vehicles.max(1));
    let next = AtomicUsize::new(0);
    let rows: Mutex<Vec<Option<CampaignRow>>> = Mutex::new(vec![None; setup.vehicles]);
    std::thread::scope(|s| {
        for _ in 0..jobs {
            s.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= setup.vehicles {
                        break;
                    }
                    // The flight logs its errors only (to stderr, under its vehicle's span):
                    // every vehicle's start-up warnings would bury the table, which says
                    // how each flight ended.
                    let quiet = tracing_subscriber::fmt()
                        .with_max_level(tracing::Level::ERROR)
                        .with_writer(std::io::stderr)
                        .finish();
                    let r = tracing::subscriber::with_default(quiet, || {
                        tracing::error_span!("vehicle", i).in_scope(|| {
                            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                                fly_one(setup, i)
                            }))
                            .unwrap_or_else(|e| {
                                let what = e
                                    .downcast_ref::<&str>()
                                    .map(|s| s.to_string())
                                    .or_else(|| e.downcast_ref::<String>().cloned())
                                    .unwrap_or_default();
                                let p = Perturbation::draw(
                                    &setup.params,
                                    &setup.navigation,
                                    setup.seed,
                                    i,
                                );
                                row(setup, i, p, Err(format!("the flight panicked: {what}")))
                            })
                        })
                    });
                    done(&r);
                    if let Ok(mut rows) = rows.lock() {
                        rows[i] = Some(r);
                    }
                }
            });
        }
    });
    let rows: Vec<CampaignRow> = rows
        .into_inner()
        .unwrap_or_else(|e| e.into_inner())
        .into_iter()
        .flatten()
        .collect();
    Campaign {
        summary: summarise(setup, &rows),
        rows,
        ranges: setup.params.clone(),
        wall_time_s: wall.elapsed().as_secs_f64(),
        jobs,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_vehicle_drawn_outside_its_ranges_is_impossible() {
        let c = CampaignParams::default();
        for preset in Preset::ALL {
            let nav = NavigationSpread::of(preset);
            for i in 0..300 {
                let p = Perturbation::draw(&c, &nav, 7, i);
                p.check(&c, &nav)
                    .unwrap_or_else(|e| panic!("{preset:?} vehicle {i}: {e}"));
                let v = p.apply(&VehicleParams::default(), &nav, Some(4.0));
                assert!(
                    v.validate().is_ok(),
                    "{preset:?} vehicle {i}: {:?}",
                    v.validate()
                );
                assert_eq!(v.navigation.preset, preset);
            }
        }
        // The check can fail: a value outside is named.
        let nav = NavigationSpread::of(Preset::DvlA50);
        let mut p = Perturbation::draw(&c, &nav, 7, 0);
        p.thrusters[3].gain = 0.1;
        let e = p.check(&c, &nav).unwrap_err();
        assert!(
            e.contains("thrusters[3].gain") && e.contains("thruster_gain"),
            "{e}"
        );
        let mut p = Perturbation::draw(&c, &nav, 7, 0);
        p.navigation.as_mut().unwrap().dvl_scale_factor_error = 0.05;
        assert!(p.check(&c, &nav).unwrap_err().contains("dvl-a50"));
        let mut p = Perturbation::draw(&c, &nav, 7, 0);
        p.current_ne_mps = [0.3, 0.0];
        assert!(p.check(&c, &nav).unwrap_err().contains("current_mps"));
    }

    #[test]
    fn draws_depend_on_seed_and_index_only_and_apply_keeps_the_file() {
        let c = CampaignParams::default();
        let nav = NavigationSpread::of(Preset::DvlA50);
        let a = Perturbation::draw(&c, &nav, 1, 5);
        assert_eq!(a, Perturbation::draw(&c, &nav, 1, 5));
        assert_ne!(a, Perturbation::draw(&c, &nav, 1, 6));
        assert_ne!(a, Perturbation::draw(&c, &nav, 2, 5));
        // A file's own gain is multiplied, not replaced: a broken thruster stays broken.
        let mut base = VehicleParams::default();
        base.thrusters[1].gain = Some(0.1);
        let v = a.apply(&base, &nav, None);
        assert!((v.thrusters[1].gain() - 0.1 * a.thrusters[1].gain).abs() < 1e-12);
        assert_eq!(v.environment.floor_depth_m, base.environment.floor_depth_m);
        assert_eq!(v.rigid_body, base.rigid_body);
        let r = v.navigation.resolve().unwrap();
        let vehicle_emu::model::navigation::NavigationModel::Estimated(m) = r else {
            panic!("estimated")
        };
        assert_eq!(
            m.dvl.scale_factor_error,
            a.navigation.unwrap().dvl_scale_factor_error
        );
    }
}
