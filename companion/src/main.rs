//! `companion`: fly a subsweep plan on an ArduSub vehicle (`run`), or plan a workspace and
//! fly it, against our embedded emulator when no vehicle is given (`mission`).
//!
//! Exit codes: 0 mission completed with the funnel held; 1 could not start (bad input, no
//! vehicle, no position, arming refused); 2 aborted in flight (failsafe, pilot took over,
//! stalled, time limit); 3 completed but the funnel was broken; 130 Ctrl-C.

use anyhow::{Context, Result, anyhow};
use clap::{Parser, Subcommand, ValueEnum};
use companion::config::controller::{ControllerConfig, GuidanceMode};
use companion::config::failsafe::AfterFailsafeDisarm;
use companion::config::mission::{self, Mission};
use companion::control::WatchdogParams;
use companion::control::actuator::Compensation;
use companion::link::{Endpoint, LinkConfig, SetpointKind};
use companion::mission::outcome::Ending;
use companion::mission::run::{self, RunOptions};
use companion::mission::supervisor::{ActuatorSetup, SupervisorParams};
use companion::output::report;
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

#[derive(Clone, Copy, ValueEnum)]
enum CompensationArg {
    /// Compensate unless the firmware reports doing it (MOT_DZ_PWM > 0).
    Auto,
    /// Always compensate with the vehicle file's T200 model.
    On,
    /// Send tau as the stick value.
    Off,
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
    /// Mission time limit in vehicle seconds (default: 3 x path / cruise speed + 120 s).
    #[arg(long)]
    time_limit: Option<f64>,
    /// End the mission as stalled after this many vehicle seconds without progress.
    #[arg(long)]
    stall_timeout: Option<f64>,
    /// Thruster dead-band and curve compensation.
    #[arg(long, value_enum)]
    compensation: Option<CompensationArg>,
    /// Allow a survey at the surface (no --depth, or shallower than 0.5 m).
    #[arg(long)]
    allow_surface: bool,
    /// Fly the funnels `companion tune` proposes when condition (10) fails for the given ones.
    #[arg(long)]
    auto_tune: bool,
    /// MAVLink 2 signing key: a file of 32 bytes, or of 64 hex digits. What we send is
    /// signed; unsigned, wrongly signed and replayed telemetry is ignored.
    #[arg(long, value_name = "FILE", conflicts_with = "signing_passphrase")]
    signing_key: Option<PathBuf>,
    /// MAVLink 2 signing passphrase, turned into the key as MAVProxy's `signing setup`
    /// does (SHA-256 of the passphrase).
    #[arg(long, value_name = "TEXT")]
    signing_passphrase: Option<String>,
    /// No progress line.
    #[arg(long)]
    quiet: bool,
    /// After the vehicle's failsafe disarmed it across a link gap: end the mission (exit
    /// 2), or re-arm in ALT_HOLD and continue.
    #[arg(long, value_enum, default_value_t = AfterFailsafeDisarm::Abort)]
    after_failsafe_disarm: AfterFailsafeDisarm,
}

impl FlyArgs {
    /// The signing key asked for, if any.
    fn signing_key(&self) -> Result<Option<mavedge::SigningKey>> {
        Ok(mavedge::SigningKey::from_options(
            self.signing_key.as_deref(),
            self.signing_passphrase.as_deref(),
        )?)
    }
}

#[derive(Subcommand)]
enum Cmd {
    /// Fly a plan (plan.json from `planner plan`).
    Run {
        #[arg(long)]
        plan: PathBuf,
        #[command(flatten)]
        fly: FlyArgs,
        /// Do not take lockstep when the vehicle offers it (our emulator's SIM_LOCKSTEP):
        /// fly against the wall clock as with a real vehicle (a lossy link in lockstep
        /// waits out the emulator's lockstep timeout at each lost setpoint).
        #[arg(long)]
        no_lockstep: bool,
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
        #[arg(long, conflicts_with = "realtime", value_parser = parse_speedup)]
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
        /// Embedded in-process emulator: fly this vehicle file (e.g.
        /// params/vehicle/bluerov2-14v.toml, thrusters off the companion's table, or one with
        /// odometry noise) while the companion keeps its own table (`[vehicle.actuator]`).
        /// Its `[environment]` current is replaced by --current / `[emulator]`.
        #[arg(long, value_name = "FILE")]
        vehicle_params: Option<PathBuf>,
    },
    /// Check the saturation condition (10) of the mission's funnels on its plan and vehicle;
    /// propose the tightest feasible funnels when it fails.
    Tune {
        /// Mission TOML or a workspace.
        file: PathBuf,
        /// Replace τ_max [surge, sway], e.g. 0.1,0.1.
        #[arg(long, value_parser = parse_pair, allow_hyphen_values = true)]
        tau_max: Option<[f64; 2]>,
        /// Water current N,E in m/s to allow for and to fly the verification in (default:
        /// the mission's emulator current).
        #[arg(long, value_parser = parse_current, allow_hyphen_values = true)]
        current: Option<[f64; 2]>,
        /// Guidance mode (overrides the controller file).
        #[arg(long, value_enum)]
        guidance: Option<GuidanceArg>,
        /// Pilot gain of the vehicle (MANUAL_CONTROL reaches at most this axis demand).
        #[arg(long, default_value_t = 0.5)]
        pilot_gain: f64,
        /// Fly the verdict's parameters against the emulator in-process (lockstep, as fast
        /// as the CPU allows) and report what the flight measured.
        #[arg(long)]
        verify: bool,
        /// With --verify: fly the given funnels even when the check proposes others.
        #[arg(long)]
        as_given: bool,
        /// Loop delay (sample to setpoint), s: checked, and flown with --verify.
        #[arg(long, default_value_t = 0.0)]
        loop_delay: f64,
        /// With --verify: a simulated link, this mean delay each way, ms (checked too).
        #[arg(long, default_value_t = 0.0)]
        link_delay: f64,
        /// With --verify: uniform jitter of the link's delay, ± ms each way (reorders).
        #[arg(long, default_value_t = 0.0)]
        link_jitter: f64,
        /// With --verify: probability that a message is lost, each way, in [0, 1).
        #[arg(long, default_value_t = 0.0)]
        link_loss: f64,
        /// With --verify: seed of the link's delays and losses.
        #[arg(long, default_value_t = 1)]
        link_seed: u64,
        /// With --verify: the controller ignores the measured delay (`[latency] compensate
        /// = false`).
        #[arg(long)]
        no_latency_compensation: bool,
        /// The vehicle as it is (a vehicle file, e.g. params/vehicle/bluerov2-14v.toml, or one
        /// with `odometry_*_noise_std`): its odometry noise enters the floor of ρ_p∞ and
        /// --verify flies it; the companion keeps its own table (`[vehicle.actuator]`).
        #[arg(long, value_name = "FILE")]
        vehicle_params: Option<PathBuf>,
        /// White noise of the vehicle's odometry, position m and velocity m/s (std), e.g.
        /// 0.02,0.01: what the floor of ρ_p∞ accounts for after the measurement filter
        /// (default: `[controller.filter]`'s declared figures, else the vehicle file's).
        #[arg(long, value_parser = parse_pair, value_name = "POS_M,VEL_MPS")]
        odometry_noise: Option<[f64; 2]>,
        /// 95 % cross-track error of the vehicle's position estimate, m (its navigation's
        /// drift between fixes): the side overlap `[planner] overlap` that keeps the true
        /// swaths together is derived from it (≥ 2·e95/footprint), and --verify flies it.
        #[arg(long, value_name = "M")]
        nav_error_m: Option<f64>,
        /// Print the verdict as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Rebuild report.json, report.svg and funnel.svg of a run folder from its
    /// control.csv, plan.json and context.json (after a crash).
    Report {
        run_dir: PathBuf,
        /// Controller parameters, for a run folder without context.json.
        #[arg(long)]
        controller: Option<PathBuf>,
    },
    /// Upload a QGroundControl .plan of waypoints (`planner plan --qgc`) with the MAVLink
    /// mission protocol, then download it back and compare.
    Upload {
        /// The .plan file.
        plan: PathBuf,
        /// MAVLink endpoint of the vehicle (udpin:ADDR:PORT or udpout:HOST:PORT).
        #[arg(long, default_value = "udpin:0.0.0.0:14550")]
        connect: String,
        /// Wait this long for the vehicle's first HEARTBEAT, s.
        #[arg(long, default_value_t = 15.0)]
        vehicle_timeout: f64,
    },
}

/// A paced speed-up, simulated seconds per wall second.
fn parse_speedup(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v <= 1e6 => Ok(v),
        _ => Err(format!(
            "'{s}' must be a number in (0, 1e6] (leave --speedup out for lockstep as fast as \
             the machine allows)"
        )),
    }
}

fn parse_pair(s: &str) -> Result<[f64; 2], String> {
    parse_two(s, ["surge", "sway"], "0.1,0.1")
}

fn parse_current(s: &str) -> Result<[f64; 2], String> {
    let c = parse_two(s, ["north", "east"], "0.1,0")?;
    let max = vehicle_emu::model::params::MAX_CURRENT_MPS;
    if c[0].hypot(c[1]) > max {
        return Err(format!(
            "'{s}': a current of {:.3} m/s is beyond the emulator's model (at most {max} m/s)",
            c[0].hypot(c[1])
        ));
    }
    Ok(c)
}

/// Two comma-separated numbers named `names` (for the error), e.g. `example`.
fn parse_two(s: &str, names: [&str; 2], example: &str) -> Result<[f64; 2], String> {
    let parts: Vec<_> = s.split(',').map(str::trim).collect();
    if parts.len() != 2 {
        return Err(format!(
            "'{s}': expected {},{}, e.g. {example}",
            names[0].to_uppercase(),
            names[1].to_uppercase()
        ));
    }
    let num = |i: usize| {
        parts[i]
            .parse::<f64>()
            .map_err(|e| format!("'{s}': {}: {e}", names[i]))
            .and_then(|v| {
                v.is_finite()
                    .then_some(v)
                    .ok_or_else(|| format!("'{s}': {} must be a finite number", names[i]))
            })
    };
    Ok([num(0)?, num(1)?])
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
    mavedge::cli::init_tracing();
    let cli: Cli = mavedge::cli::parse();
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

/// Where the flight's vehicle is.
// One per process, built once and moved into the flight: the size difference costs nothing.
#[allow(clippy::large_enum_variant)]
enum Vehicle {
    /// Over a MAVLink link: a real vehicle, SITL, a separate emulator, or the embedded one
    /// on loopback (stopped after the flight).
    Link {
        endpoint: Endpoint,
        emu: Option<vehicle_emu::server::EmuHandle>,
    },
    /// The embedded emulator in-process, without sockets: in lockstep, as fast as the
    /// machine allows (`companion mission` without --connect, pacing or --emu-out).
    InProcess {
        sim: vehicle_emu::sim::SimConfig,
        vehicle: vehicle_emu::model::params::VehicleParams,
    },
}

impl Vehicle {
    fn name(&self) -> String {
        match self {
            Vehicle::Link { endpoint, .. } => endpoint.to_string(),
            Vehicle::InProcess { .. } => "in-process emulator".into(),
        }
    }
}

struct Flight {
    plan: Plan,
    controller: ControllerConfig,
    vehicle: Vehicle,
    setpoint: SetpointKind,
    depth_m: Option<f64>,
    gcs_sysid: u8,
    rate_hz: f64,
    position_timeout_s: f64,
    speedup: Option<f64>,
    current: Option<[f64; 2]>,
    actuator: ActuatorSetup,
    watchdog: WatchdogParams,
    /// Take lockstep if the vehicle offers it.
    lockstep: bool,
}

/// The mission's vehicle, actuator and watchdog sections with the command line's overrides.
fn apply_fly_args(
    vehicle: &mut mission::VehicleSection,
    watchdog: &mut WatchdogParams,
    fly: &FlyArgs,
) -> Result<()> {
    if let Some(d) = fly.depth {
        vehicle.depth_m = Some(d);
    }
    vehicle.allow_surface |= fly.allow_surface;
    if let Some(c) = fly.compensation {
        vehicle.actuator.compensation = match c {
            CompensationArg::Auto => Compensation::Auto,
            CompensationArg::On => Compensation::On,
            CompensationArg::Off => Compensation::Off,
        };
    }
    if let Some(t) = fly.time_limit {
        watchdog.time_limit_s = Some(t);
    }
    if let Some(t) = fly.stall_timeout {
        watchdog.stall_s = t;
    }
    watchdog.validate().map_err(|e| anyhow!("{e}"))?;
    mission::check_depth(vehicle).map_err(|e| anyhow!("{e}"))?;
    // Every number from the command line, checked before anything starts.
    let check = |name: &str, v: Option<f64>, lo: f64, hi: f64| match v {
        Some(x) if !(x.is_finite() && x > lo && x <= hi) => {
            let shown = if x.abs() < 1e9 {
                format!("{x}")
            } else {
                format!("{x:e}")
            };
            Err(anyhow!(
                "--{name} {shown}: must be a number in ({lo}, {hi}]"
            ))
        }
        _ => Ok(()),
    };
    check("rate", fly.rate, 0.0, 400.0)?;
    check("position-timeout", fly.position_timeout, 0.0, 86_400.0)?;
    check("vehicle-timeout", Some(fly.vehicle_timeout), 0.0, 86_400.0)?;
    check("max-time", fly.max_time, 0.0, 1e7)?;
    check("depth", fly.depth, -1.0, 300.0)?;
    Ok(())
}

async fn real_main(cli: Cli) -> Result<i32> {
    match cli.cmd {
        Cmd::Tune {
            file,
            tau_max,
            current,
            pilot_gain,
            verify,
            as_given,
            loop_delay,
            link_delay,
            link_jitter,
            link_loss,
            link_seed,
            no_latency_compensation,
            vehicle_params,
            odometry_noise,
            nav_error_m,
            json,
            guidance,
        } => tune_cmd(
            &file,
            TuneArgs {
                tau_max,
                current,
                guidance,
                pilot_gain,
                verify: verify.then_some(as_given),
                loop_delay_s: loop_delay,
                link: companion::mission::simloop::LinkModel::symmetric(
                    link_delay / 1e3,
                    link_jitter / 1e3,
                    link_loss,
                    link_seed,
                ),
                latency_compensation: !no_latency_compensation,
                vehicle_params,
                odometry_noise,
                nav_error_m,
                json,
            },
        ),
        Cmd::Report {
            run_dir,
            controller,
        } => {
            let fallback = controller
                .unwrap_or_else(|| mission::repo_root().join("params/controller/ppc.toml"));
            let rep = report::rebuild(&run_dir, &fallback)?;
            let _ = writeln!(
                std::io::stdout(),
                "{}: rebuilt from {} control steps; coverage {:.3}, redundant {:.3}, max |e|/rho {:.2}, funnel violations {}",
                run_dir.display(),
                rep.control_steps,
                rep.coverage,
                rep.redundant_coverage,
                rep.max_error_ratio,
                rep.funnel_violations
            );
            Ok(0)
        }
        Cmd::Run {
            plan,
            fly,
            no_lockstep,
        } => {
            let text = std::fs::read_to_string(&plan)
                .with_context(|| format!("cannot read plan {}", plan.display()))?;
            let plan_v: Plan = serde_json::from_str(&text)
                .with_context(|| format!("{}: not a subsweep plan.json", plan.display()))?;
            let mut defaults = mission::defaults_for(&plan)?;
            apply_fly_args(&mut defaults.vehicle, &mut defaults.watchdog, &fly)?;
            let actuator_vehicle =
                mission::load_actuator_vehicle(&defaults.vehicle.actuator, &mission::repo_root())
                    .map_err(|e| anyhow!("[vehicle.actuator]: {e}"))?;
            let controller_path = fly
                .controller
                .clone()
                .unwrap_or_else(|| mission::repo_root().join("params/controller/ppc.toml"));
            let mut controller = companion::config::controller::load(&controller_path)?;
            apply_guidance(&mut controller, fly.guidance);
            let endpoint: Endpoint = fly
                .connect
                .as_deref()
                .unwrap_or("udpin:0.0.0.0:14550")
                .parse()
                .map_err(|e: mavedge::EndpointError| anyhow!(e))?;
            let flight = Flight {
                plan: plan_v,
                controller,
                vehicle: Vehicle::Link {
                    endpoint,
                    emu: None,
                },
                setpoint: fly.setpoint.unwrap_or_default(),
                depth_m: defaults.vehicle.depth_m,
                gcs_sysid: fly.gcs_sysid.unwrap_or(255),
                rate_hz: fly.rate.unwrap_or(20.0),
                position_timeout_s: fly.position_timeout.unwrap_or(120.0),
                speedup: None,
                current: None,
                actuator: ActuatorSetup {
                    params: defaults.vehicle.actuator.clone(),
                    vehicle: actuator_vehicle,
                },
                watchdog: defaults.watchdog.clone(),
                lockstep: !no_lockstep,
            };
            execute(flight, &fly).await
        }
        Cmd::Mission {
            file,
            fly,
            speedup,
            realtime,
            no_lockstep,
            current,
            emu_out,
            vehicle_params,
        } => {
            let mut m = Mission::load(&file)?;
            apply_fly_args(&mut m.vehicle, &mut m.watchdog, &fly)?;
            let connect = fly.connect.clone().or(m.vehicle.connect.clone());
            let mut controller = m.controller.clone();
            if let Some(p) = &fly.controller {
                controller = companion::config::controller::load(p)?;
            }
            apply_guidance(&mut controller, fly.guidance);
            info!(workspace = %m.workspace_path.display(), "planning");
            // A lon/lat workspace is placed about the vehicle's EKF origin; the embedded
            // emulator instead takes the workspace's own origin.
            let origin = match &connect {
                Some(c) if companion::link::origin::is_lonlat(&m.workspace_path) => {
                    Some(vehicle_origin(c, &fly).await?)
                }
                _ => None,
            };
            let plan = plan_mission(&m, origin)?;
            info!(
                sweeps = plan.num_sweeps,
                path_length_m = format!("{:.1}", plan.path_length_m),
                planned_coverage = format!("{:.3}", plan.planned_coverage),
                "plan ready"
            );
            let speedup = if realtime { Some(1.0) } else { speedup };
            let lockstep = !no_lockstep;
            // Lockstep: paced only when asked; without lockstep the mission file's pace.
            let speedup_v = match (speedup, lockstep) {
                (Some(s), _) => s,
                (None, true) => f64::INFINITY,
                (None, false) => m.emulator.speedup,
            };
            let current_v = current.unwrap_or(m.emulator.current_ned_mps);
            let extra = emu_out.or(m.emulator.extra_out.clone());
            let signing = fly.signing_key()?;
            if connect.is_some() && vehicle_params.is_some() {
                return Err(anyhow!(
                    "--vehicle-params sets the embedded emulator's vehicle: it has no meaning with \
                     --connect (or [vehicle] connect)"
                ));
            }
            let (vehicle, speedup_r, current_r) = match connect {
                Some(c) => (
                    Vehicle::Link {
                        endpoint: c.parse().map_err(|e: mavedge::EndpointError| anyhow!(e))?,
                        emu: None,
                    },
                    None,
                    None,
                ),
                // Lockstep as fast as possible, nobody watching the wire: in-process.
                None if lockstep && speedup.is_none() && extra.is_none() && signing.is_none() => {
                    let mut sim = vehicle_emu::sim::SimConfig {
                        speedup: 0.0,
                        ..Default::default()
                    };
                    if let Some(o) = plan.origin {
                        sim.origin_lat_deg = o.lat_deg;
                        sim.origin_lon_deg = o.lon_deg;
                    }
                    let mut vehicle = match &vehicle_params {
                        Some(p) => vehicle_emu::model::params::load(p)?,
                        None => vehicle_emu::model::params::VehicleParams::default(),
                    };
                    vehicle.environment.current_ned_mps = [current_v[0], current_v[1], 0.0];
                    info!(current = ?current_v, "embedded emulator in-process, in lockstep");
                    (
                        Vehicle::InProcess { sim, vehicle },
                        Some(speedup_v),
                        Some(current_v),
                    )
                }
                None if vehicle_params.is_some() => {
                    return Err(anyhow!(
                        "--vehicle-params flies the in-process emulator only (lockstep, not \
                         paced, no --emu-out or signing); run `vehicle-emu --params FILE` and \
                         --connect to it otherwise"
                    ));
                }
                None => {
                    let emu = EmbeddedEmulator {
                        speedup: speedup_v,
                        lockstep,
                        current_ned_mps: current_v,
                        extra_out: extra,
                        origin: plan.origin,
                        signing,
                    };
                    let (endpoint, handle) = start_emulator(&emu)
                        .await
                        .context("cannot start the embedded emulator")?;
                    (
                        Vehicle::Link {
                            endpoint,
                            emu: Some(handle),
                        },
                        Some(speedup_v),
                        Some(current_v),
                    )
                }
            };
            let flight = Flight {
                plan,
                controller,
                vehicle,
                setpoint: fly.setpoint.unwrap_or(m.vehicle.setpoint),
                depth_m: m.vehicle.depth_m,
                gcs_sysid: fly.gcs_sysid.unwrap_or(m.vehicle.gcs_sysid),
                rate_hz: fly.rate.unwrap_or(m.vehicle.control_rate_hz),
                position_timeout_s: fly.position_timeout.unwrap_or(m.vehicle.position_timeout_s),
                speedup: speedup_r,
                current: current_r,
                actuator: ActuatorSetup {
                    params: m.vehicle.actuator.clone(),
                    vehicle: m.actuator_vehicle.clone(),
                },
                watchdog: m.watchdog.clone(),
                lockstep,
            };
            execute(flight, &fly).await
        }
        Cmd::Upload {
            plan,
            connect,
            vehicle_timeout,
        } => {
            anyhow::ensure!(
                vehicle_timeout.is_finite() && vehicle_timeout > 0.0 && vehicle_timeout <= 86_400.0,
                "--vehicle-timeout {vehicle_timeout}: must be a number in (0, 86400]"
            );
            companion::link::upload::run_upload(&plan, &connect, vehicle_timeout).await
        }
    }
}

/// The EKF origin of the vehicle at `connect`, on a short link of its own.
async fn vehicle_origin(connect: &str, fly: &FlyArgs) -> Result<geodesy::GeoOrigin> {
    let endpoint: Endpoint = connect
        .parse()
        .map_err(|e: mavedge::EndpointError| anyhow!(e))?;
    let cfg = LinkConfig {
        gcs_sysid: fly.gcs_sysid.unwrap_or(255),
        ..LinkConfig::default()
    };
    let mut link = companion::link::Link::open(endpoint, cfg, None).await?;
    link.wait_vehicle(std::time::Duration::from_secs_f64(fly.vehicle_timeout))
        .await?;
    let wait = std::time::Duration::from_secs_f64(fly.position_timeout.unwrap_or(120.0));
    Ok(
        companion::link::origin::vehicle_origin(&mut link, wait, std::time::Duration::from_secs(2))
            .await?,
    )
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
async fn execute(f: Flight, fly: &FlyArgs) -> Result<i32> {
    let out_dir = fly.out.clone().unwrap_or_else(default_out_dir);
    std::fs::create_dir_all(&out_dir)
        .with_context(|| format!("cannot create output folder {}", out_dir.display()))?;
    info!(out = %out_dir.display(), vehicle = %f.vehicle.name(), "flying");
    let mut sp = SupervisorParams::new(f.controller.clone());
    sp.setpoint = f.setpoint;
    sp.control_rate_hz = f.rate_hz;
    sp.depth_m = f.depth_m;
    sp.timeouts.vehicle_s = fly.vehicle_timeout;
    sp.timeouts.position_s = f.position_timeout_s;
    sp.timeouts.mission_s = fly.max_time;
    sp.failsafe.after_failsafe_disarm = fly.after_failsafe_disarm;
    sp.actuator = f.actuator.clone();
    sp.watchdog = f.watchdog.clone();
    sp.lockstep = f.lockstep;
    sp.auto_tune = fly.auto_tune;
    sp.current_mps = f.current.map(|c| c[0].hypot(c[1])).unwrap_or(0.0);
    let water = (
        report::water_polygon(&f.plan),
        f.plan.workspace.footprint_m / 2.0,
    );

    let interrupted = Arc::new(AtomicBool::new(false));
    // SIGTERM (a supervisor stopping us) and SIGHUP (the terminal or SSH session gone)
    // wind down as Ctrl-C does: neutral setpoints, disarm, every output written.
    for kind in [
        tokio::signal::unix::SignalKind::terminate(),
        tokio::signal::unix::SignalKind::hangup(),
    ] {
        if let Ok(mut sig) = tokio::signal::unix::signal(kind) {
            let flag = interrupted.clone();
            tokio::spawn(async move {
                if sig.recv().await.is_some() {
                    warn!("{kind:?}: stopping (neutral setpoints, disarm, writing outputs)");
                    flag.store(true, Ordering::SeqCst);
                }
            });
        }
    }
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
    let mut run_ctx = report::RunContext::new(
        &f.controller,
        f.setpoint,
        &f.vehicle.name(),
        f.speedup,
        f.current,
    );
    run_ctx.thruster_compensation = Some(
        match f.actuator.params.compensation {
            Compensation::Off => "off",
            _ => "model",
        }
        .into(),
    );
    report::write_context(&out_dir, &run_ctx)?;
    let outcome = match f.vehicle {
        Vehicle::Link { endpoint, emu } => {
            let mut opts = RunOptions::new(endpoint, sp, out_dir.clone());
            opts.link.gcs_sysid = f.gcs_sysid;
            opts.progress = !fly.quiet;
            opts.signing_key = fly.signing_key()?;
            opts.coverage_water = Some(water);
            let outcome = run::fly(&f.plan.path, &f.plan.legs, &opts, interrupted).await;
            if let Some(h) = emu {
                stop_emulator(h).await;
            }
            outcome?
        }
        Vehicle::InProcess { sim, vehicle } => {
            let mut sf = companion::mission::simloop::SimFlight::new(f.controller.clone(), vehicle);
            sf.supervisor = sp;
            sf.sim = sim;
            let rec = companion::mission::simloop::Recording {
                out_dir: out_dir.clone(),
                progress: companion::output::recorder::ProgressSetup {
                    wanted: !fly.quiet,
                    water: Some(water),
                },
                interrupted,
            };
            let path = f.plan.path.clone();
            let legs = f.plan.legs.clone();
            tokio::task::spawn_blocking(move || {
                companion::mission::simloop::fly_recorded(&path, &legs, &sf, rec)
            })
            .await
            .map_err(|e| anyhow!("the in-process flight failed: {e}"))??
        }
    };
    // A mission that never started says why, as any other start-up failure (exit 1).
    if let Ending::NotStarted(why) = &outcome.ending {
        return Err(anyhow!("{why}"));
    }
    // What was flown (the proposal, with --auto-tune) is what the report describes.
    run_ctx.controller = outcome.controller.clone();
    report::write_context(&out_dir, &run_ctx)?;
    let mut ctx = run_ctx.report_context();
    ctx.funnel = outcome.funnel.clone();
    let rep = report::build(&f.plan, &outcome, &ctx, &out_dir);
    report::write_all(&out_dir, &f.plan, &rep, &outcome.metrics.trajectory)
        .with_context(|| format!("cannot write the report into {}", out_dir.display()))?;
    // A lon/lat plan: workspace, plan and flown track as GeoJSON for GIS.
    if let Some(origin) = f.plan.origin {
        let gj = planner::workspace::to_geojson(
            &f.plan.workspace,
            &f.plan.path,
            Some(&outcome.metrics.trajectory),
            origin,
        );
        let p = out_dir.join("track.geojson");
        std::fs::write(&p, serde_json::to_string(&gj)?)
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    let funnel_held = rep.funnel_violations == 0;
    let verdict = match &rep.ending {
        Ending::Completed if funnel_held => "completed, funnel held".to_string(),
        Ending::Completed => format!(
            "completed, FUNNEL BROKEN ({} of {} steps outside rho_p, max |e|/rho {:.2})",
            rep.funnel_violations, outcome.metrics.steps, rep.max_error_ratio
        ),
        Ending::Interrupted => "interrupted".to_string(),
        Ending::Aborted(r) => format!("ABORTED: {r}"),
        Ending::NotStarted(f) => format!("NOT STARTED: {f}"),
    };
    // The last line says how it ended; a closed stdout must not turn the exit status into
    // a panic's.
    let _ = writeln!(
        std::io::stdout(),
        "{}: {verdict}; {:.1} s vehicle time, coverage {:.3} (planned {:.3}), redundant {:.3}, max |e|/rho {:.2}; report {}",
        rep.workspace,
        rep.mission_time_s,
        rep.coverage,
        rep.planned_coverage,
        rep.redundant_coverage,
        rep.max_error_ratio,
        out_dir.join("report.svg").display()
    );
    Ok(outcome.ending.exit_code(funnel_held))
}

/// `companion tune`: the verdict of condition (10), a proposal if it fails, and with
/// `--verify` an in-process flight of what it recommends.
struct TuneArgs {
    tau_max: Option<[f64; 2]>,
    current: Option<[f64; 2]>,
    guidance: Option<GuidanceArg>,
    pilot_gain: f64,
    /// Fly a verification: `Some(true)` the given funnels, `Some(false)` the proposal.
    verify: Option<bool>,
    loop_delay_s: f64,
    /// The simulated link the verification flies over.
    link: companion::mission::simloop::LinkModel,
    latency_compensation: bool,
    /// The vehicle as it is (default: the companion's table).
    vehicle_params: Option<PathBuf>,
    /// Declared white odometry noise [position m, velocity m/s].
    odometry_noise: Option<[f64; 2]>,
    /// 95 % cross-track estimate error, m: derive the side overlap.
    nav_error_m: Option<f64>,
    json: bool,
}

fn tune_cmd(file: &Path, a: TuneArgs) -> Result<i32> {
    use companion::mission::tune;
    let TuneArgs {
        tau_max,
        current,
        guidance,
        pilot_gain,
        verify,
        loop_delay_s,
        link,
        latency_compensation,
        vehicle_params,
        odometry_noise,
        nav_error_m,
        json,
    } = a;
    link.validate().map_err(|e| anyhow!("--link-*: {e}"))?;
    if !(loop_delay_s.is_finite() && (0.0..=2.0).contains(&loop_delay_s)) {
        return Err(anyhow!(
            "--loop-delay must be in [0, 2] s, got {loop_delay_s}"
        ));
    }
    let m = Mission::load(file)?;
    let mut controller = m.controller.clone();
    controller.latency.compensate &= latency_compensation;
    apply_guidance(&mut controller, guidance);
    if let Some(t) = tau_max {
        controller.ppc.tau_max = t;
        controller
            .validate()
            .map_err(|e| anyhow!("--tau-max: {e}"))?;
    }
    if !(pilot_gain > 0.0 && pilot_gain <= 1.0) {
        return Err(anyhow!("--pilot-gain must be in (0, 1], got {pilot_gain}"));
    }
    // The vehicle as it is: its noise keys (or the declared noise) and, for --verify, its
    // thrusters; the companion's table stays `[vehicle.actuator]`'s.
    let mut real_vehicle = match &vehicle_params {
        Some(p) => vehicle_emu::model::params::load(p)?,
        None => m.actuator_vehicle.clone(),
    };
    if let Some([p, v]) = odometry_noise {
        if !(p.is_finite()
            && v.is_finite()
            && (0.0..=10.0).contains(&p)
            && (0.0..=10.0).contains(&v))
        {
            return Err(anyhow!(
                "--odometry-noise {p},{v}: position m and velocity m/s must be in [0, 10]"
            ));
        }
        real_vehicle.environment.odometry_pos_noise_std_m = p;
        real_vehicle.environment.odometry_vel_noise_std_mps = v;
    }
    let mut m = m;
    let overlap = match nav_error_m {
        Some(e) => {
            let fp = plan_footprint_m(&m)?;
            let o =
                tune::overlap_for_navigation(e, fp).map_err(|r| anyhow!("--nav-error-m: {r}"))?;
            m.planner.insert("overlap".into(), toml::Value::Float(o));
            Some(serde_json::json!({"nav_error_95_m": e, "footprint_m": fp, "overlap": o}))
        }
        None => None,
    };
    let plan = plan_mission(&m, None)?;
    let compensate = m.vehicle.actuator.compensation != Compensation::Off;
    let actuator =
        companion::control::actuator::ActuatorModel::new(&m.actuator_vehicle, compensate, 0.0);
    let u_limit = match m.vehicle.setpoint {
        SetpointKind::ManualControl => pilot_gain,
        SetpointKind::RcOverride => 1.0,
    };
    let current_ned = current.unwrap_or(m.emulator.current_ned_mps);
    let cur = current_ned[0].hypot(current_ned[1]);
    if !cur.is_finite() {
        return Err(anyhow!("--current must be finite, got {current_ned:?}"));
    }
    let mut noisy_table = m.actuator_vehicle.clone();
    noisy_table.environment.odometry_pos_noise_std_m =
        real_vehicle.environment.odometry_pos_noise_std_m;
    noisy_table.environment.odometry_vel_noise_std_mps =
        real_vehicle.environment.odometry_vel_noise_std_mps;
    let inputs = tune::TuneInputs {
        vehicle: noisy_table,
        tau_reachable: actuator.reachable_tau(u_limit),
        actuator,
        control_rate_hz: m.vehicle.control_rate_hz,
        link_delay_s: loop_delay_s / 2.0 + link.down.delay_s.max(link.up.delay_s),
        current_mps: cur,
        path: plan.path.clone(),
    };
    let given = tune::evaluate(&controller, &inputs);
    let (proposal, proposed) = tune::propose(&controller, &inputs);
    let mut out = std::io::stdout();
    let flown = if verify == Some(true) {
        controller.clone()
    } else {
        proposal.apply(&controller)
    };
    let verification = if verify.is_some() {
        let mut sf =
            companion::mission::simloop::SimFlight::new(flown.clone(), m.actuator_vehicle.clone());
        sf.vehicle = real_vehicle.clone();
        sf.supervisor.actuator.params = m.vehicle.actuator.clone();
        sf.supervisor.setpoint = m.vehicle.setpoint;
        sf.supervisor.watchdog = m.watchdog.clone();
        sf.supervisor.depth_m = Some(
            m.vehicle
                .depth_m
                .unwrap_or(companion::config::mission::DEFAULT_SURVEY_DEPTH_M),
        );
        sf.supervisor.control_rate_hz = m.vehicle.control_rate_hz;
        sf.vehicle.environment.current_ned_mps = [current_ned[0], current_ned[1], 0.0];
        sf.sim.speedup = 0.0;
        sf.loop_delay_s = loop_delay_s;
        sf.link = link;
        let v = companion::mission::simloop::fly(&plan.path, &plan.legs, &sf)
            .map_err(|e| anyhow!(e))?;
        let cov = companion::output::report::flown_coverage(&plan, &v.metrics.trajectory);
        Some(serde_json::json!({
            "ending": v.ending,
            "lockstep": v.lockstep,
            "link": {
                "delay_ms": link.down.delay_s * 1e3,
                "jitter_ms": link.down.jitter_s * 1e3,
                "loss": link.down.loss,
                "seed": link.seed,
                "lost_down_up": v.link_lost,
            },
            "latency": companion::mission::outcome::LatencyReport {
                law: v.metrics.latency.clone(),
                timesync: Some(v.timesync.clone()),
            },
            "funnel_violations": v.metrics.funnel_violations,
            "max_error_ratio": v.metrics.max_error_ratio,
            "max_abs_tau": v.metrics.max_abs_tau,
            "saturated_fraction": [
                v.metrics.saturated_steps[0] as f64 / v.metrics.steps.max(1) as f64,
                v.metrics.saturated_steps[1] as f64 / v.metrics.steps.max(1) as f64,
            ],
            "tau_max_effective": v.metrics.tau_max_effective,
            "mission_time_s": v.metrics.mission_time_s,
            "coverage": cov.coverage,
            "raw_funnel_violations": v.metrics.raw_funnel_violations,
            "measurement_noise": v.metrics.measurement_noise,
            "delivered_thrust": v.delivered.check(v.metrics.tau_max_effective).map_err(|e| e.to_string()),
            "path_length_m": plan.path_length_m,
            "path_length_over_cruise_speed_s": plan.path_length_m / flown.guidance.cruise_speed_mps,
        }))
    } else {
        None
    };
    if json {
        let v = serde_json::json!({
            "given": given,
            "proposal": proposal,
            "proposal_check": proposed,
            "overlap": overlap,
            "verification": verification,
        });
        let _ = writeln!(out, "{}", serde_json::to_string_pretty(&v)?);
    } else {
        let p = &given.parameters;
        let _ = writeln!(
            out,
            "{}: condition (10) with rho_p_inf {:?} m, lambda_p {:?}, rho_v0/inf {:?}/{:?} m/s, lambda_v {:?}, tau_max {:?} (flown {:.3?}), cruise {} m/s:",
            m.source.display(),
            p.rho_p_inf,
            p.lambda_p,
            p.rho_v0,
            p.rho_v_inf,
            p.lambda_v,
            p.tau_max,
            [given.axes[0].tau_max, given.axes[1].tau_max],
            p.cruise_speed_mps
        );
        for a in &given.axes {
            let _ = writeln!(
                out,
                "  {:5}: needs tau {:.3} of {:.3} (damping {:.3} + reference {:.3} + rho_v {:.3}), tau(0) {:.3}; rho_p floor {:.3} m, corners {:.3} m; closing speed {:.3} of {:.3} m/s spare",
                a.axis,
                a.tau_needed,
                a.tau_max,
                a.tau_damping,
                a.tau_reference_accel,
                a.tau_rho_v_rate,
                a.tau_at_start,
                a.rho_p_floor_m,
                a.rho_p_corner_m,
                a.closing_speed_needed_mps,
                a.speed_margin_mps
            );
        }
        if given.feasible {
            let _ = writeln!(
                out,
                "FEASIBLE: margin {:.2} (binding: {})",
                given.margin, given.binding
            );
        } else {
            for f in &given.failures {
                let _ = writeln!(out, "  fails: {f}");
            }
            let _ = writeln!(
                out,
                "INFEASIBLE; proposal ({}): rho_p_inf {:?} m, lambda_p {:?}, rho_v_inf {:?} m/s, lambda_v {:?}, cruise_speed {} m/s",
                if proposed.feasible {
                    "feasible"
                } else {
                    "still infeasible"
                },
                proposal.rho_p_inf,
                proposal.lambda_p,
                proposal.rho_v_inf,
                proposal.lambda_v,
                proposal.cruise_speed_mps
            );
        }
        let _ = writeln!(
            out,
            "  odometry noise {:.3} m / {:.3} m/s, {:.4} m after the measurement filter (3 sigma of it in the floor)",
            given.odometry_noise.pos_std_m,
            given.odometry_noise.vel_std_mps,
            given.filtered_pos_std_m
        );
        if let Some(o) = &overlap {
            let _ = writeln!(
                out,
                "  side overlap for the navigation: {} (95 % cross-track error {} m, footprint {} m); path {:.1} m",
                o["overlap"], o["nav_error_95_m"], o["footprint_m"], plan.path_length_m
            );
        }
        if let Some(v) = &verification {
            let _ = writeln!(out, "verification flight (in-process emulator): {v}");
        }
    }
    Ok(if given.feasible || proposed.feasible {
        0
    } else {
        3
    })
}

fn write_plan(out_dir: &Path, plan: &Plan) -> Result<()> {
    let p = out_dir.join("plan.json");
    std::fs::write(&p, report::plan_json(plan)?)
        .with_context(|| format!("cannot write {}", p.display()))
}

/// Loads the mission's workspace (a lon/lat one about `origin` when given) and plans it
/// with its `[planner]` options.
fn plan_mission(m: &Mission, origin: Option<geodesy::GeoOrigin>) -> Result<Plan> {
    let opts = planner::workspace::LoadOptions {
        origin,
        ..Default::default()
    };
    let loaded = planner::workspace::load(&m.workspace_path, &opts).map_err(|e| anyhow!("{e}"))?;
    let opts: planner::pipeline::PlanOptions = toml::Value::Table(m.planner.clone())
        .try_into()
        .map_err(|e| anyhow!("{}: [planner]: {e}", m.source.display()))?;
    planner::pipeline::plan(&loaded.workspace, &opts)
        .map_err(|e| anyhow!("planning {}: {e}", m.workspace_path.display()))
}

/// The footprint a mission is planned with (`[planner] footprint_m`, else the workspace's).
fn plan_footprint_m(m: &Mission) -> Result<f64> {
    if let Some(f) = m.planner.get("footprint_m").and_then(|v| v.as_float()) {
        return Ok(f);
    }
    let loaded = planner::workspace::load(&m.workspace_path, &Default::default())
        .map_err(|e| anyhow!("{e}"))?;
    Ok(loaded.workspace.footprint_m)
}

/// How to run the embedded emulator of `companion mission`.
struct EmbeddedEmulator {
    /// Simulated seconds per wall second; infinite = as fast as the machine allows.
    speedup: f64,
    /// SIM_LOCKSTEP at boot: its time waits for our setpoints (we announce ourselves).
    lockstep: bool,
    current_ned_mps: [f64; 2],
    extra_out: Option<String>,
    /// The plan's geographic origin (a lon/lat workspace): the emulator's EKF origin.
    origin: Option<geodesy::GeoOrigin>,
    /// MAVLink 2 signing: the emulator requires it with the companion's key.
    signing: Option<mavedge::SigningKey>,
}

/// Starts our emulator in-process, listening on a free loopback port; we connect to it.
async fn start_emulator(
    e: &EmbeddedEmulator,
) -> Result<(Endpoint, vehicle_emu::server::EmuHandle)> {
    let mut cfg = vehicle_emu::server::EmuConfig {
        endpoints: vec!["udpin:127.0.0.1:0".parse().map_err(|e| anyhow!("{e}"))?],
        speedup: e.speedup,
        lockstep: e.lockstep,
        signing: e.signing.clone(),
        ..Default::default()
    };
    // A lon/lat plan: the emulator's EKF origin is the plan's.
    if let Some(o) = e.origin {
        cfg.sim.origin_lat_deg = o.lat_deg;
        cfg.sim.origin_lon_deg = o.lon_deg;
    }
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
    Ok((Endpoint::udpout(addr), handle))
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
