//! `companion`: fly a subsweep plan on an ArduSub vehicle (`run`), or plan a workspace and
//! fly it, against our embedded emulator when no vehicle is given (`mission`).
//!
//! Exit codes: 0 mission completed; 1 could not start (bad input, no vehicle, no position,
//! arming refused); 2 aborted in flight (failsafe, pilot took over); 130 Ctrl-C.

use anyhow::{Context, Result, anyhow};
use clap::{Parser, Subcommand, ValueEnum};
use companion::link::{Endpoint, LinkConfig, SetpointKind};
use companion::mission::{self, Mission};
use companion::params::{ControllerConfig, GuidanceMode};
use companion::report::{self, ReportContext};
use companion::run::{self, Ending, RunOptions, Timeouts};
use planner::Plan;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use tracing::{error, info, warn};

#[derive(Parser)]
#[command(
    name = "companion",
    version,
    about = "Prescribed-performance coverage control of an ArduSub vehicle over MAVLink"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Clone, Copy, ValueEnum)]
enum GuidanceArg {
    /// The paper's: waypoints, the funnel re-initialised at each one (slow).
    Waypoint,
    /// A target moving along the path at the cruise speed (default of ppc.toml).
    Cruise,
}

#[derive(clap::Args, Clone)]
struct FlyArgs {
    /// MAVLink endpoint of the vehicle: udpin:ADDR:PORT (BlueOS and ArduSub SITL send to
    /// 14550) or udpout:HOST:PORT.
    #[arg(long)]
    connect: Option<String>,
    /// Controller parameters ([ppc], [guidance]).
    #[arg(long)]
    controller: Option<PathBuf>,
    /// Setpoint message.
    #[arg(long, value_enum)]
    setpoint: Option<SetpointKind>,
    /// Guidance mode (overrides the controller file).
    #[arg(long, value_enum)]
    guidance: Option<GuidanceArg>,
    /// Output folder; default runs/<timestamp>/.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Dive to this depth (m) first.
    #[arg(long)]
    depth: Option<f64>,
    /// Our GCS system id (ArduSub's SYSID_MYGCS).
    #[arg(long)]
    gcs_sysid: Option<u8>,
    /// Control rate requested from the vehicle, Hz.
    #[arg(long)]
    rate: Option<f64>,
    /// Wait this long for the vehicle's position estimate, s.
    #[arg(long)]
    position_timeout: Option<f64>,
    /// Wait this long for the vehicle's first HEARTBEAT, s.
    #[arg(long, default_value_t = 15.0)]
    vehicle_timeout: f64,
    /// Abort the mission after this much wall time, s.
    #[arg(long)]
    max_time: Option<f64>,
    /// No progress line.
    #[arg(long)]
    quiet: bool,
}

#[derive(Subcommand)]
enum Cmd {
    /// Fly a plan (plan.json from `planner plan`).
    Run {
        #[arg(long)]
        plan: PathBuf,
        #[command(flatten)]
        fly: FlyArgs,
    },
    /// Plan a workspace (or a mission file) and fly it; with no --connect, against the
    /// emulator started in-process on loopback.
    Mission {
        /// Mission TOML (params/missions/*.toml) or a workspace (TOML / GeoJSON).
        file: PathBuf,
        #[command(flatten)]
        fly: FlyArgs,
        /// Embedded emulator paced at this many simulated seconds per wall second, to watch
        /// it live (MAVProxy, QGroundControl). Default: lockstep as fast as the machine
        /// allows. With --no-lockstep the mission file's `[emulator] speedup` is the default.
        #[arg(long, conflicts_with = "realtime")]
        speedup: Option<f64>,
        /// Embedded emulator paced at real time (--speedup 1).
        #[arg(long)]
        realtime: bool,
        /// Embedded emulator without lockstep: paced against the wall clock only, the
        /// companion's loop racing the vehicle's clock as with a real vehicle.
        #[arg(long)]
        no_lockstep: bool,
        /// Embedded emulator: water current N,E in m/s.
        #[arg(long, value_parser = parse_current, allow_hyphen_values = true)]
        current: Option<[f64; 2]>,
        /// Embedded emulator: also stream to this endpoint (e.g. udpout:127.0.0.1:14560
        /// for MAVProxy or pymavlink).
        #[arg(long)]
        emu_out: Option<String>,
    },
}

fn parse_current(s: &str) -> Result<[f64; 2], String> {
    let parts: Vec<_> = s.split(',').map(str::trim).collect();
    if parts.len() != 2 {
        return Err(format!("'{s}': expected N,E in m/s, e.g. 0.1,0"));
    }
    let n = parts[0]
        .parse::<f64>()
        .map_err(|e| format!("'{s}': north: {e}"))?;
    let e = parts[1]
        .parse::<f64>()
        .map_err(|e| format!("'{s}': east: {e}"))?;
    Ok([n, e])
}

fn default_out_dir() -> PathBuf {
    let stamp = chrono::Local::now().format("%Y%m%d-%H%M%S");
    let mut dir = PathBuf::from("runs").join(stamp.to_string());
    let mut i = 1;
    while dir.exists() {
        dir = PathBuf::from("runs").join(format!("{stamp}-{i}"));
        i += 1;
    }
    dir
}

fn main() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        // A closed stderr must not stop a flight: tracing's default reports its write
        // errors with eprintln!, which panics there.
        .log_internal_errors(false)
        .init();
    let cli = Cli::parse();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("tokio runtime");
    let code = match rt.block_on(real_main(cli)) {
        Ok(code) => code,
        Err(e) => {
            error!("{e:#}");
            let _ = writeln!(std::io::stderr(), "companion: {e:#}");
            1
        }
    };
    drop(rt);
    std::process::exit(code);
}

struct Flight {
    plan: Plan,
    controller: ControllerConfig,
    endpoint: Endpoint,
    setpoint: SetpointKind,
    depth_m: Option<f64>,
    gcs_sysid: u8,
    rate_hz: f64,
    position_timeout_s: f64,
    speedup: Option<f64>,
    current: Option<[f64; 2]>,
}

async fn real_main(cli: Cli) -> Result<i32> {
    match cli.cmd {
        Cmd::Run { plan, fly } => {
            let text = std::fs::read_to_string(&plan)
                .with_context(|| format!("cannot read plan {}", plan.display()))?;
            let plan_v: Plan = serde_json::from_str(&text)
                .with_context(|| format!("{}: not a subsweep plan.json", plan.display()))?;
            let controller_path = fly
                .controller
                .clone()
                .unwrap_or_else(|| mission::repo_root().join("params/controller/ppc.toml"));
            let mut controller = companion::params::load(&controller_path)?;
            apply_guidance(&mut controller, fly.guidance);
            let endpoint: Endpoint = fly
                .connect
                .as_deref()
                .unwrap_or("udpin:0.0.0.0:14550")
                .parse()
                .map_err(|e: String| anyhow!(e))?;
            let flight = Flight {
                plan: plan_v,
                controller,
                endpoint,
                setpoint: fly.setpoint.unwrap_or_default(),
                depth_m: fly.depth,
                gcs_sysid: fly.gcs_sysid.unwrap_or(255),
                rate_hz: fly.rate.unwrap_or(20.0),
                position_timeout_s: fly.position_timeout.unwrap_or(120.0),
                speedup: None,
                current: None,
            };
            execute(flight, &fly, None).await
        }
        Cmd::Mission {
            file,
            fly,
            speedup,
            realtime,
            no_lockstep,
            current,
            emu_out,
        } => {
            let m = Mission::load(&file)?;
            let mut controller = m.controller.clone();
            if let Some(p) = &fly.controller {
                controller = companion::params::load(p)?;
            }
            apply_guidance(&mut controller, fly.guidance);
            info!(workspace = %m.workspace_path.display(), "planning");
            let plan = plan_mission(&m)?;
            info!(
                sweeps = plan.num_sweeps,
                path_length_m = format!("{:.1}", plan.path_length_m),
                planned_coverage = format!("{:.3}", plan.planned_coverage),
                "plan ready"
            );
            let connect = fly.connect.clone().or(m.vehicle.connect.clone());
            let speedup = if realtime { Some(1.0) } else { speedup };
            if let Some(s) = speedup {
                anyhow::ensure!(
                    s.is_finite() && s > 0.0,
                    "--speedup {s} must be a positive number"
                );
            }
            let lockstep = !no_lockstep;
            // Lockstep: paced only when asked; without lockstep the mission file's pace.
            let speedup_v = match (speedup, lockstep) {
                (Some(s), _) => s,
                (None, true) => f64::INFINITY,
                (None, false) => m.emulator.speedup,
            };
            let current_v = current.unwrap_or(m.emulator.current_ned_mps);
            let (endpoint, emu, speedup_r, current_r) = match connect {
                Some(c) => (c.parse().map_err(|e: String| anyhow!(e))?, None, None, None),
                None => {
                    let extra = emu_out.or(m.emulator.extra_out.clone());
                    let emu = EmbeddedEmulator {
                        speedup: speedup_v,
                        lockstep,
                        current_ned_mps: current_v,
                        extra_out: extra,
                    };
                    let (ep, handle) = start_emulator(&emu)
                        .await
                        .context("cannot start the embedded emulator")?;
                    (ep, Some(handle), Some(speedup_v), Some(current_v))
                }
            };
            let flight = Flight {
                plan,
                controller,
                endpoint,
                setpoint: fly.setpoint.unwrap_or(m.vehicle.setpoint),
                depth_m: fly.depth.or(m.vehicle.depth_m),
                gcs_sysid: fly.gcs_sysid.unwrap_or(m.vehicle.gcs_sysid),
                rate_hz: fly.rate.unwrap_or(m.vehicle.control_rate_hz),
                position_timeout_s: fly.position_timeout.unwrap_or(m.vehicle.position_timeout_s),
                speedup: speedup_r,
                current: current_r,
            };
            execute(flight, &fly, emu).await
        }
    }
}

fn apply_guidance(c: &mut ControllerConfig, g: Option<GuidanceArg>) {
    match g {
        Some(GuidanceArg::Waypoint) => c.guidance.mode = GuidanceMode::Waypoint,
        Some(GuidanceArg::Cruise) => c.guidance.mode = GuidanceMode::Cruise,
        None => {}
    }
}

/// Flies, then (the embedded emulator stopped at once: it would only hold or idle) writes
/// the report.
async fn execute(
    f: Flight,
    fly: &FlyArgs,
    emu: Option<vehicle_emu::server::EmuHandle>,
) -> Result<i32> {
    let out_dir = fly.out.clone().unwrap_or_else(default_out_dir);
    std::fs::create_dir_all(&out_dir)
        .with_context(|| format!("cannot create output folder {}", out_dir.display()))?;
    info!(out = %out_dir.display(), endpoint = %f.endpoint, "flying");
    let mut opts = RunOptions::new(f.endpoint, f.controller.clone(), out_dir.clone());
    opts.link = LinkConfig {
        gcs_sysid: f.gcs_sysid,
        ..LinkConfig::default()
    };
    opts.setpoint = f.setpoint;
    opts.control_rate_hz = f.rate_hz;
    opts.depth_m = f.depth_m;
    opts.timeouts = Timeouts {
        vehicle_s: fly.vehicle_timeout,
        position_s: f.position_timeout_s,
        mission_s: fly.max_time,
        ..Timeouts::default()
    };
    opts.progress = !fly.quiet;
    opts.coverage_water = Some((
        report::water_polygon(&f.plan),
        f.plan.workspace.footprint_m / 2.0,
    ));

    let interrupted = Arc::new(AtomicBool::new(false));
    {
        let flag = interrupted.clone();
        tokio::spawn(async move {
            if tokio::signal::ctrl_c().await.is_ok() {
                warn!("Ctrl-C: stopping (neutral setpoints, disarm, writing outputs)");
                flag.store(true, Ordering::SeqCst);
            }
        });
    }
    // Plan copy first, so that even a failed start leaves a record.
    write_plan(&out_dir, &f.plan)?;
    let outcome = run::fly(&f.plan.path, &f.plan.legs, &opts, interrupted).await;
    if let Some(h) = emu {
        stop_emulator(h).await;
    }
    let outcome = outcome?;
    let ctx = ReportContext {
        guidance: format!("{:?}", f.controller.guidance.mode).to_lowercase(),
        setpoint: match f.setpoint {
            SetpointKind::ManualControl => "manual-control".into(),
            SetpointKind::RcOverride => "rc-override".into(),
        },
        cruise_speed_mps: f.controller.guidance.cruise_speed_mps,
        tau_max: f.controller.ppc.tau_max,
        endpoint: f.endpoint.to_string(),
        speedup: f.speedup,
        current_ned_mps: f.current,
    };
    let rep = report::build(&f.plan, &outcome, &ctx, &out_dir);
    report::write_all(&out_dir, &f.plan, &rep, &outcome.metrics.trajectory)
        .with_context(|| format!("cannot write the report into {}", out_dir.display()))?;
    // writeln!, not println!: a closed stdout must not panic after the flight.
    let _ = writeln!(
        std::io::stdout(),
        "{}: {} in {:.1} s vehicle time; coverage {:.3} (planned {:.3}), redundant {:.3}, max |e|/rho {:.2}, funnel violations {}; outputs in {}\nreport: {}",
        rep.workspace,
        match &rep.ending {
            Ending::Completed => "completed".to_string(),
            Ending::Interrupted => "interrupted".to_string(),
            Ending::Aborted(r) => format!("ABORTED ({r})"),
        },
        rep.mission_time_s,
        rep.coverage,
        rep.planned_coverage,
        rep.redundant_coverage,
        rep.max_error_ratio,
        rep.funnel_violations,
        out_dir.display(),
        out_dir.join("report.svg").display()
    );
    Ok(match outcome.ending {
        Ending::Completed => 0,
        Ending::Interrupted => 130,
        Ending::Aborted(reason) => {
            let _ = writeln!(std::io::stderr(), "companion: mission aborted: {reason}");
            2
        }
    })
}

fn write_plan(out_dir: &Path, plan: &Plan) -> Result<()> {
    let p = out_dir.join("plan.json");
    std::fs::write(&p, serde_json::to_string_pretty(plan)?)
        .with_context(|| format!("cannot write {}", p.display()))
}

/// Loads the mission's workspace and plans it with its `[planner]` options.
fn plan_mission(m: &Mission) -> Result<Plan> {
    let loaded = planner::workspace::load(&m.workspace_path, &Default::default())
        .map_err(|e| anyhow!("{e}"))?;
    let opts: planner::pipeline::PlanOptions = toml::Value::Table(m.planner.clone())
        .try_into()
        .map_err(|e| anyhow!("{}: [planner]: {e}", m.source.display()))?;
    planner::pipeline::plan(&loaded.workspace, &opts)
        .map_err(|e| anyhow!("planning {}: {e}", m.workspace_path.display()))
}

/// How to run the embedded emulator of `companion mission`.
struct EmbeddedEmulator {
    /// Simulated seconds per wall second; infinite = as fast as the machine allows.
    speedup: f64,
    /// SIM_LOCKSTEP at boot: its time waits for our setpoints (we announce ourselves).
    lockstep: bool,
    current_ned_mps: [f64; 2],
    extra_out: Option<String>,
}

/// Starts our emulator in-process, listening on a free loopback port; we connect to it.
async fn start_emulator(
    e: &EmbeddedEmulator,
) -> Result<(Endpoint, vehicle_emu::server::EmuHandle)> {
    let mut cfg = vehicle_emu::server::EmuConfig {
        endpoints: vec!["udpin:127.0.0.1:0".parse().map_err(|e| anyhow!("{e}"))?],
        speedup: e.speedup,
        lockstep: e.lockstep,
        ..Default::default()
    };
    if let Some(x) = &e.extra_out {
        cfg.endpoints
            .push(x.parse().map_err(|e| anyhow!("--emu-out {x}: {e}"))?);
    }
    cfg.vehicle.environment.current_ned_mps = [e.current_ned_mps[0], e.current_ned_mps[1], 0.0];
    let handle = tokio::task::spawn_blocking(move || vehicle_emu::server::spawn(cfg))
        .await
        .map_err(|e| anyhow!("{e}"))??;
    let addr = handle.local_addrs[0];
    info!(
        %addr,
        speedup = if e.speedup.is_finite() { format!("{}", e.speedup) } else { "max".into() },
        lockstep = e.lockstep,
        current = ?e.current_ned_mps,
        "embedded emulator started"
    );
    Ok((Endpoint::UdpOut(addr), handle))
}

async fn stop_emulator(h: vehicle_emu::server::EmuHandle) {
    match tokio::task::spawn_blocking(move || h.stop()).await {
        Ok(Ok(s)) => info!(
            sim_time_s = format!("{:.1}", s.sim_time_s),
            wall_time_s = format!("{:.1}", s.wall_time_s),
            "embedded emulator stopped"
        ),
        Ok(Err(e)) => warn!("embedded emulator: {e:#}"),
        Err(e) => warn!("embedded emulator: {e}"),
    }
}
