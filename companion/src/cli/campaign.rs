//! `companion campaign MISSION --vehicles N --seed S`: the robustness campaign
//! (`crate::mission::campaign`) on the mission's plan, written as campaign.json and campaign.svg.

use crate::cli::fly::plan_mission;
use crate::config::mission::Mission;
use crate::mission::campaign::{CampaignRow, CampaignSetup, NavigationSpread};
use crate::mission::supervisor::SupervisorParams;
use crate::output::campaign_svg;
use anyhow::{Context, Result, anyhow};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use vehicle_emu::model::navigation::Preset;

/// The exit status when the campaign's goal is not met.
pub const GOAL_NOT_MET: i32 = 4;

fn preset(s: &str) -> Result<Preset, String> {
    Preset::ALL
        .into_iter()
        .find(|p| p.name() == s)
        .ok_or_else(|| {
            let names: Vec<_> = Preset::ALL.iter().map(|p| p.name()).collect();
            format!(
                "'{s}': unknown navigation preset (one of {})",
                names.join(", ")
            )
        })
}

/// `companion campaign`'s arguments.
#[derive(clap::Args, Clone)]
#[command(
    after_help = "Exit status: 0 when at least goal_fraction (0.95) of the vehicles complete \
with the funnel held and reach coverage_true >= goal_coverage_true (0.95) (both in the campaign \
file); 4 when fewer do; 1 when it cannot start (bad input). Each vehicle's own verdict and exit \
status (as `companion mission` gives them) are in campaign.json. Flights log only their errors; \
the table says how each ended."
)]
pub struct CampaignArgs {
    /// Mission TOML (params/missions/*.toml) or a workspace.
    pub file: PathBuf,
    /// How many perturbed vehicles to fly.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=100_000))]
    pub vehicles: u32,
    /// Seed of the draws: the same seed gives the same table, whatever --jobs.
    #[arg(long)]
    pub seed: u64,
    /// Navigation preset of every vehicle ("perfect", "dvl-a50", "dvl-a50+ugps"), its errors
    /// drawn from the preset's documented ranges (default: the vehicle file's preset).
    #[arg(long, value_parser = preset)]
    pub navigation: Option<Preset>,
    /// Threads to fly on (default: the machine's cores).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=1024))]
    pub jobs: Option<u32>,
    /// Output folder for campaign.json and campaign.svg (default: runs/campaign-TIMESTAMP).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The campaign's ranges and goal (default: the compiled-in ones, as
    /// params/campaign/default.toml shows them).
    #[arg(long, value_name = "FILE")]
    pub campaign: Option<PathBuf>,
    /// The vehicle the perturbations apply to (default: the compiled-in BlueROV2); the
    /// companion keeps its own table (`[vehicle.actuator]`).
    #[arg(long, value_name = "FILE")]
    pub vehicle_params: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Runs the campaign; the exit status as `--help` says.
pub fn run(a: &CampaignArgs) -> Result<i32> {
    let m = Mission::load(&a.file)?;
    let params = match &a.campaign {
        Some(p) => crate::config::campaign::load(p).map_err(|e| anyhow!(e))?,
        None => Default::default(),
    };
    let vehicle = match &a.vehicle_params {
        Some(p) => vehicle_emu::model::params::load(p)?,
        None => vehicle_emu::model::params::VehicleParams::default(),
    };
    let navigation = NavigationSpread::of(a.navigation.unwrap_or(vehicle.navigation.preset));
    let plan = plan_mission(&m, None)?;
    // The supervisor as `companion mission` sets it up for its in-process emulator.
    let mut sp = SupervisorParams::new(m.controller.clone());
    sp.setpoint = m.vehicle.setpoint;
    sp.control_rate_hz = m.vehicle.control_rate_hz;
    sp.depth_m = m.vehicle.depth_m;
    sp.timeouts = m.timeouts.clone();
    sp.dive = m.dive.clone();
    sp.failsafe = m.failsafe.clone();
    sp.takeover = m.takeover.clone();
    sp.actuator = crate::mission::supervisor::ActuatorSetup {
        params: m.vehicle.actuator.clone(),
        vehicle: m.actuator_vehicle.clone(),
    };
    sp.watchdog = m.watchdog.clone();
    sp.lockstep = true;
    // What the operator tells condition (10): the mission's current; the drawn one is the
    // water's, unknown to the companion.
    sp.current_mps = m.emulator.current_ned_mps[0].hypot(m.emulator.current_ned_mps[1]);
    sp.validate().map_err(|e| anyhow!("{e}"))?;
    let mut sim = vehicle_emu::sim::SimConfig {
        speedup: 0.0,
        ..Default::default()
    };
    if let Some(o) = plan.origin {
        sim.origin_lat_deg = o.lat_deg;
        sim.origin_lon_deg = o.lon_deg;
    }
    let setup = CampaignSetup {
        plan,
        supervisor: sp,
        vehicle,
        sim,
        params,
        navigation,
        seed: a.seed,
        vehicles: a.vehicles as usize,
    };
    let jobs = a.jobs.map(|j| j as usize).unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    let out_dir = a.out.clone().unwrap_or_else(|| {
        PathBuf::from("runs").join(format!(
            "campaign-{}",
            chrono::Local::now().format("%Y%m%d-%H%M%S")
        ))
    });
    std::fs::create_dir_all(&out_dir)
        .with_context(|| format!("cannot create output folder {}", out_dir.display()))?;
    tracing::info!(
        vehicles = setup.vehicles,
        seed = setup.seed,
        navigation = setup.navigation.preset.name(),
        jobs,
        path_length_m = format!("{:.1}", setup.plan.path_length_m),
        "campaign"
    );
    let bar = (!a.quiet && std::io::stderr().is_terminal()).then(|| {
        let b = ProgressBar::with_draw_target(
            Some(setup.vehicles as u64),
            ProgressDrawTarget::stderr(),
        );
        if let Ok(style) =
            ProgressStyle::with_template("{elapsed_precise} [{bar:30}] {pos}/{len} vehicles {msg}")
        {
            b.set_style(style.progress_chars("=> "));
        }
        b
    });
    let failed = std::sync::atomic::AtomicUsize::new(0);
    let done = |r: &CampaignRow| {
        if !r.success {
            failed.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        }
        let line = format!(
            "vehicle {}: {}; coverage_true {}, {:.0} s, max |e|/rho {:.2}",
            r.index,
            r.verdict,
            r.coverage_true.map_or("none".into(), |c| format!("{c:.3}")),
            r.mission_time_s,
            r.max_error_ratio
        );
        match &bar {
            Some(b) => {
                b.println(line);
                b.inc(1);
                b.set_message(format!(
                    "({} failed)",
                    failed.load(std::sync::atomic::Ordering::Relaxed)
                ));
            }
            None => tracing::info!("{line}"),
        }
    };
    let c = crate::mission::campaign::run(&setup, jobs, &done);
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let json = out_dir.join("campaign.json");
    crate::output::atomic::write(&json, serde_json::to_string_pretty(&c)?)
        .with_context(|| format!("cannot write {}", json.display()))?;
    let svg = out_dir.join("campaign.svg");
    crate::output::atomic::write(&svg, campaign_svg::svg(&c))
        .with_context(|| format!("cannot write {}", svg.display()))?;
    let s = &c.summary;
    let _ = writeln!(
        std::io::stdout(),
        "campaign of {} vehicles (seed {}, navigation {}): {} completed with the funnel held, {} of them with coverage_true >= {:.2}: {:.1} % (goal {:.0} %): {}; exit statuses 0/1/2/3: {:?}; {:.1} s wall time on {} threads; {}",
        s.vehicles,
        s.seed,
        s.navigation,
        s.funnel_held,
        s.succeeded,
        s.goal_coverage_true,
        100.0 * s.fraction,
        100.0 * s.goal_fraction,
        if s.goal_met {
            "goal met"
        } else {
            "GOAL NOT MET"
        },
        s.exit_statuses,
        c.wall_time_s,
        c.jobs,
        json.display()
    );
    Ok(if s.goal_met { 0 } else { GOAL_NOT_MET })
}
