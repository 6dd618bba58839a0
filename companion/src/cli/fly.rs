//! `companion run` and `companion mission`: the flags of a flight over the mission file's sections, the
//! embedded emulator, and the outputs written after it.

use crate::cli::{apply_guidance, current};
use crate::config::controller::{ControllerConfig, GuidanceMode};
use crate::config::dive::Dive;
use crate::config::failsafe::{AfterFailsafeDisarm, Failsafe};
use crate::config::mission::{
    Mission, MissionFile, ParamSource, ParameterFiles, absolute, check_depth,
};
use crate::config::timeouts::Timeouts;
use crate::config::vehicle::{Compensation, MAX_DEPTH_M, VehicleSection};
use crate::control::WatchdogParams;
use crate::link::{Endpoint, LinkConfig, SetpointKind};
use crate::mission::outcome::Ending;
use crate::mission::run::{self, RunOptions};
use crate::mission::supervisor::{ActuatorSetup, SupervisorParams};
use crate::output::report;
use anyhow::{Context, Result, anyhow};
use mavedge::cli::values;
use planner::Plan;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use tracing::{info, warn};

/// The flags of a flight (`run` and `mission`); each replaces its key of the mission file.
#[derive(clap::Args, Clone)]
pub struct FlyArgs {
    /// MAVLink endpoint of the vehicle: udpin:ADDR:PORT (BlueOS and ArduSub SITL send to
    /// 14550) or udpout:HOST:PORT (`[vehicle] connect`).
    #[arg(long)]
    pub connect: Option<String>,
    /// Controller parameter file ([ppc], [guidance], [latency]) instead of the mission's
    /// (`[controller]`; default: the compiled-in section 4.3 values).
    #[arg(long)]
    pub controller: Option<PathBuf>,
    /// Setpoint message (`[vehicle] setpoint`).
    #[arg(long, value_enum)]
    pub setpoint: Option<SetpointKind>,
    /// Guidance mode (`[guidance] mode` of the controller file).
    #[arg(long, value_enum)]
    pub guidance: Option<GuidanceMode>,
    /// Output folder; default runs/<timestamp>/.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Dive to this depth (m) first (`[vehicle] depth_m`).
    #[arg(long, value_parser = values::number_in(0.0, MAX_DEPTH_M, "m"))]
    pub depth: Option<f64>,
    /// Our GCS system id, ArduSub's SYSID_MYGCS (`[vehicle] gcs_sysid`).
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..))]
    pub gcs_sysid: Option<u8>,
    /// Control rate requested from the vehicle, Hz (`[vehicle] control_rate_hz`).
    #[arg(long, value_parser = values::positive_up_to(400.0, "Hz"))]
    pub rate: Option<f64>,
    /// Wait this long for the vehicle's position estimate, s (`[timeouts] position_s`).
    #[arg(long, value_parser = values::positive_up_to(86_400.0, "s"))]
    pub position_timeout: Option<f64>,
    /// Wait this long for the vehicle's first HEARTBEAT, s (`[timeouts] vehicle_s`).
    #[arg(long, value_parser = values::positive_up_to(86_400.0, "s"))]
    pub vehicle_timeout: Option<f64>,
    /// Abort the mission after this much wall time, s (`[timeouts] mission_s`).
    #[arg(long, value_parser = values::positive_up_to(1e7, "s"))]
    pub max_time: Option<f64>,
    /// Mission time limit in vehicle seconds (`[watchdog] time_limit_s`; default: 3 x path
    /// / cruise speed + 120 s).
    #[arg(long)]
    pub time_limit: Option<f64>,
    /// End the mission as stalled after this many vehicle seconds without progress
    /// (`[watchdog] stall_s`).
    #[arg(long)]
    pub stall_timeout: Option<f64>,
    /// Thruster dead-band and curve compensation (`[vehicle.actuator] compensation`).
    #[arg(long, value_enum)]
    pub compensation: Option<Compensation>,
    /// Allow a survey at the surface (no --depth, or shallower than 0.5 m).
    #[arg(long)]
    pub allow_surface: bool,
    /// Fly the funnels `companion tune` proposes when condition (10) fails for the given ones.
    #[arg(long)]
    pub auto_tune: bool,
    /// `companion mission`: side overlap of the sweeps, a fraction of the footprint
    /// (`[planner] overlap`; `companion tune --navigation` derives it).
    #[arg(long, value_name = "FRACTION", value_parser = values::number_in(0.0, planner::sweep::MAX_OVERLAP, ""))]
    pub overlap: Option<f64>,
    /// `companion mission`: plan this many metres past an open-water boundary (`[planner]
    /// boundary_margin_m`; `companion tune --navigation` derives it from the displacement
    /// bound; the workspace must say `boundary_open_water = true`).
    #[arg(long, value_name = "M", value_parser = values::number_in(0.0, 1000.0, "m"))]
    pub boundary_margin: Option<f64>,
    /// MAVLink 2 signing key: a file of 32 bytes, or of 64 hex digits. What we send is
    /// signed; unsigned, wrongly signed and replayed telemetry is ignored.
    #[arg(long, value_name = "FILE", conflicts_with = "signing_passphrase")]
    pub signing_key: Option<PathBuf>,
    /// MAVLink 2 signing passphrase, turned into the key as MAVProxy's `signing setup`
    /// does (SHA-256 of the passphrase).
    #[arg(long, value_name = "TEXT")]
    pub signing_passphrase: Option<String>,
    /// No progress line.
    #[arg(long)]
    pub quiet: bool,
    /// Serve the live mission page on ADDR:PORT (e.g. 0.0.0.0:8720 on the vehicle, a
    /// port BlueOS does not use); off by default. Reading is open; pause / resume / abort
    /// need the token printed at start. With `mission`, the embedded emulator is then
    /// flown over UDP (not in-process).
    #[arg(long, value_name = "ADDR:PORT")]
    pub web: Option<std::net::SocketAddr>,
    /// After the vehicle's failsafe disarmed it across a link gap: end the mission (exit
    /// 2), or re-arm in ALT_HOLD and continue (`[failsafe] after_failsafe_disarm`).
    #[arg(long, value_enum)]
    pub after_failsafe_disarm: Option<AfterFailsafeDisarm>,
}

/// The embedded emulator's flags (`companion mission` without a vehicle endpoint).
#[derive(clap::Args, Clone)]
pub struct EmulatorArgs {
    /// Embedded emulator paced at this many simulated seconds per wall second, to watch
    /// it live (MAVProxy, QGroundControl). Default: lockstep as fast as the machine
    /// allows. With --no-lockstep the mission file's `[emulator] speedup` is the default.
    #[arg(long, conflicts_with = "realtime", value_parser = values::paced_speedup)]
    pub speedup: Option<f64>,
    /// Embedded emulator paced at real time (--speedup 1).
    #[arg(long)]
    pub realtime: bool,
    /// Embedded emulator without lockstep: paced against the wall clock only, the
    /// companion's loop racing the vehicle's clock as with a real vehicle.
    #[arg(long)]
    pub no_lockstep: bool,
    /// Embedded emulator: water current N,E in m/s (`[emulator] current_ned_mps`).
    #[arg(long, value_parser = current, allow_hyphen_values = true)]
    pub current: Option<[f64; 2]>,
    /// Embedded emulator: also stream to this endpoint, e.g. udpout:127.0.0.1:14560
    /// for MAVProxy or pymavlink (`[emulator] extra_out`).
    #[arg(long)]
    pub emu_out: Option<String>,
    /// Embedded in-process emulator: fly this vehicle file (e.g.
    /// params/vehicle/bluerov2-14v.toml, thrusters off the companion's table, or one with
    /// odometry noise or a `[navigation]` preset) while the companion keeps its own table
    /// (`[vehicle.actuator]`). Its `[environment]` current is replaced by --current / `[emulator]`.
    #[arg(long, value_name = "FILE")]
    pub vehicle_params: Option<PathBuf>,
    /// Embedded emulator: a world file (TOML or GeoJSON, as `vehicle-emu --world`) of
    /// obstacles the plan does not know. The hull stops at them (a contact fails the
    /// mission), the emulator's sonar sees them, and the companion replans the rest of
    /// the survey around what the sonar finds (`[replan]`).
    #[arg(long, value_name = "FILE")]
    pub world: Option<PathBuf>,
    /// Replan around what the vehicle's sonar (OBSTACLE_DISTANCE) finds, without a world
    /// file too: a real vehicle over --connect (`[replan]`). On with --world.
    #[arg(long)]
    pub replan: bool,
}

impl FlyArgs {
    /// The signing key asked for, if any.
    fn signing_key(&self) -> Result<Option<mavedge::SigningKey>> {
        Ok(mavedge::SigningKey::from_options(
            self.signing_key.as_deref(),
            self.signing_passphrase.as_deref(),
        )?)
    }

    /// The flags over a mission's sections; the changed sections are checked again.
    fn apply(
        &self,
        vehicle: &mut VehicleSection,
        watchdog: &mut WatchdogParams,
        timeouts: &mut Timeouts,
        failsafe: &mut Failsafe,
    ) -> Result<()> {
        if let Some(d) = self.depth {
            vehicle.depth_m = Some(d);
        }
        vehicle.allow_surface |= self.allow_surface;
        if let Some(c) = self.compensation {
            vehicle.actuator.compensation = c;
        }
        if let Some(s) = self.setpoint {
            vehicle.setpoint = s;
        }
        if let Some(g) = self.gcs_sysid {
            vehicle.gcs_sysid = g;
        }
        if let Some(r) = self.rate {
            vehicle.control_rate_hz = r;
        }
        if let Some(c) = &self.connect {
            vehicle.connect = Some(c.clone());
        }
        if let Some(t) = self.time_limit {
            watchdog.time_limit_s = Some(t);
        }
        if let Some(t) = self.stall_timeout {
            watchdog.stall_s = t;
        }
        if let Some(t) = self.vehicle_timeout {
            timeouts.vehicle_s = t;
        }
        if let Some(t) = self.position_timeout {
            timeouts.position_s = t;
        }
        if self.max_time.is_some() {
            timeouts.mission_s = self.max_time;
        }
        if let Some(a) = self.after_failsafe_disarm {
            failsafe.after_failsafe_disarm = a;
        }
        watchdog.validate().map_err(|e| anyhow!("{e}"))?;
        timeouts.validate().map_err(|e| anyhow!("{e}"))?;
        check_depth(vehicle).map_err(|e| anyhow!("{e}"))?;
        Ok(())
    }

    /// `--controller FILE` (read where the user named it), else `default` with its source.
    fn controller(
        &self,
        default: (ControllerConfig, ParamSource),
    ) -> Result<(ControllerConfig, ParamSource)> {
        let (mut c, source) = match &self.controller {
            Some(p) => (
                crate::config::controller::load(p)?,
                ParamSource::File(absolute(p)),
            ),
            None => default,
        };
        apply_guidance(&mut c, self.guidance);
        Ok((c, source))
    }
}

/// Where the flight's vehicle is.
// One per process, built once and moved into the flight: the size difference costs nothing.
#[allow(clippy::large_enum_variant)]
pub(crate) enum Vehicle {
    /// Over a MAVLink link: a real vehicle, SITL, a separate emulator, or the embedded one
    /// on loopback (stopped after the flight).
    Link {
        endpoint: Endpoint,
        emu: Option<vehicle_emu::server::EmuHandle>,
    },
    /// The embedded emulator in-process, without sockets: in lockstep, as fast as the
    /// machine allows (`companion mission` without a vehicle endpoint, pacing or --emu-out).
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

/// Everything a flight needs, resolved.
pub(crate) struct Flight {
    plan: Plan,
    controller: ControllerConfig,
    /// Where the vehicle is.
    at: Vehicle,
    vehicle: VehicleSection,
    /// Embedded emulator only: its pace and current, for the report.
    speedup: Option<f64>,
    current: Option<[f64; 2]>,
    actuator: ActuatorSetup,
    watchdog: WatchdogParams,
    timeouts: Timeouts,
    dive: Dive,
    failsafe: Failsafe,
    takeover: crate::config::takeover::Takeover,
    /// Take lockstep if the vehicle offers it.
    lockstep: bool,
    files: ParameterFiles,
    /// Replanning around what the sonar finds (`--world`).
    replan: Option<crate::mission::replanning::ReplanSetup>,
}

/// `companion run --plan FILE`: the compiled-in mission sections, the flags over them.
pub async fn run_plan(plan: &Path, fly: &FlyArgs, lockstep: bool) -> Result<i32> {
    let text = std::fs::read_to_string(plan)
        .with_context(|| format!("cannot read plan {}", plan.display()))?;
    let plan_v: Plan = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a subsweep plan.json", plan.display()))?;
    if fly.overlap.is_some() || fly.boundary_margin.is_some() {
        return Err(anyhow!(
            "--overlap and --boundary-margin plan a mission's workspace (`companion mission`); \
             `run --plan` flies {} as it was planned",
            plan.display()
        ));
    }
    let mut s = MissionFile::default();
    fly.apply(
        &mut s.vehicle,
        &mut s.watchdog,
        &mut s.timeouts,
        &mut s.failsafe,
    )?;
    let (actuator_vehicle, vehicle_source) = (
        vehicle_emu::model::params::VehicleParams::default(),
        ParamSource::CompiledIn,
    );
    let (controller, controller_source) =
        fly.controller((ControllerConfig::default(), ParamSource::CompiledIn))?;
    let endpoint: Endpoint = s
        .vehicle
        .connect
        .as_deref()
        .unwrap_or("udpin:0.0.0.0:14550")
        .parse()
        .map_err(|e: mavedge::EndpointError| anyhow!(e))?;
    let flight = Flight {
        plan: plan_v,
        controller,
        at: Vehicle::Link {
            endpoint,
            emu: None,
        },
        speedup: None,
        current: None,
        actuator: ActuatorSetup {
            params: s.vehicle.actuator.clone(),
            vehicle: actuator_vehicle,
        },
        vehicle: s.vehicle,
        watchdog: s.watchdog,
        timeouts: s.timeouts,
        dive: s.dive,
        failsafe: s.failsafe,
        takeover: s.takeover,
        lockstep,
        files: ParameterFiles {
            plan: Some(absolute(plan)),
            controller: controller_source,
            vehicle: vehicle_source,
            ..ParameterFiles::default()
        },
        replan: None,
    };
    execute(flight, fly).await
}

/// `companion mission FILE`: plans the mission's workspace and flies it, against the embedded emulator when
/// no vehicle endpoint is given.
pub async fn mission(file: &Path, fly: &FlyArgs, emu: &EmulatorArgs) -> Result<i32> {
    let (m, origin) = load_mission(file, fly).await?;
    let plan = plan_mission(&m, origin)?;
    info!(
        sweeps = plan.num_sweeps,
        path_length_m = format!("{:.1}", plan.path_length_m),
        planned_coverage = format!("{:.3}", plan.planned_coverage),
        "plan ready"
    );
    let flight = prepare(&m, plan, fly, emu, &Placement::default()).await?;
    execute(flight, fly).await
}

/// The mission file with the flags over it (the controller of `--controller` in
/// `controller`), and the vehicle's origin where a lon/lat workspace needs it.
pub(crate) async fn load_mission(
    file: &Path,
    fly: &FlyArgs,
) -> Result<(Mission, Option<geodesy::GeoOrigin>)> {
    let mut m = Mission::load(file)?;
    fly.apply(
        &mut m.vehicle,
        &mut m.watchdog,
        &mut m.timeouts,
        &mut m.failsafe,
    )?;
    if let Some(o) = fly.overlap {
        m.planner.overlap = o;
    }
    if let Some(b) = fly.boundary_margin {
        m.planner.boundary_margin_m = b;
    }
    let (controller, controller_source) =
        fly.controller((m.controller.clone(), m.files.controller.clone()))?;
    m.controller = controller;
    m.files.controller = controller_source;
    info!(workspace = %m.workspace_path.display(), "planning");
    // A lon/lat workspace is placed about the vehicle's EKF origin; the embedded
    // emulator instead takes the workspace's own origin.
    let origin = match &m.vehicle.connect {
        Some(c) if crate::link::origin::is_lonlat(&m.workspace_path) => {
            let first = c.split(',').next().unwrap_or(c);
            Some(vehicle_origin(first, &m.vehicle, &m.timeouts).await?)
        }
        _ => None,
    };
    Ok((m, origin))
}

/// What a survey (one sortie, one vehicle of a fleet) sets over the mission for its flight.
#[derive(Debug, Clone, Default)]
pub(crate) struct Placement {
    /// The embedded emulator puts the vehicle in the water here (its dock), [north, east] m.
    pub home_ned_m: Option<[f64; 2]>,
    /// The embedded emulator's SYSID_THISMAV (a fleet's vehicle id).
    pub sysid: Option<u8>,
    /// This vehicle's endpoint instead of the mission's `connect` (one of a fleet's).
    pub connect: Option<String>,
}

/// The flight of `plan` as the mission and the flags set it up: where the vehicle is (a
/// link, or the embedded emulator in-process or on loopback), its sections.
pub(crate) async fn prepare(
    m: &Mission,
    plan: Plan,
    fly: &FlyArgs,
    emu: &EmulatorArgs,
    place: &Placement,
) -> Result<Flight> {
    let mut m = m.clone();
    if let Some(c) = &place.connect {
        m.vehicle.connect = Some(c.clone());
    }
    let controller = m.controller.clone();
    let speedup = if emu.realtime { Some(1.0) } else { emu.speedup };
    let lockstep = !emu.no_lockstep;
    // Lockstep: paced only when asked; without lockstep the mission file's pace.
    let speedup_v = match (speedup, lockstep) {
        (Some(s), _) => s,
        (None, true) => f64::INFINITY,
        (None, false) => m.emulator.speedup,
    };
    let current_v = emu.current.unwrap_or(m.emulator.current_ned_mps);
    let extra = emu.emu_out.clone().or(m.emulator.extra_out.clone());
    let signing = fly.signing_key()?;
    if m.vehicle.connect.is_some() && emu.vehicle_params.is_some() {
        return Err(anyhow!(
            "--vehicle-params sets the embedded emulator's vehicle: it has no meaning with \
             --connect (or [vehicle] connect)"
        ));
    }
    if m.vehicle.connect.is_some() && emu.world.is_some() {
        return Err(anyhow!(
            "--world sets the embedded emulator's world: it has no meaning with --connect \
             (or [vehicle] connect); run `vehicle-emu --world FILE` and --connect to it"
        ));
    }
    let world = match &emu.world {
        Some(p) => {
            let d = vehicle_emu::sim::SimConfig::default();
            let origin = plan.origin.unwrap_or(geodesy::GeoOrigin {
                lat_deg: d.origin_lat_deg,
                lon_deg: d.origin_lon_deg,
            });
            let w = vehicle_emu::model::world::load(p, origin)
                .map_err(|e| anyhow!("--world {}: {e}", p.display()))?;
            info!(world = %w.name, obstacles = w.obstacles.len(), "world loaded (unknown to the plan)");
            Some(w)
        }
        None => None,
    };
    let replan = if world.is_some() || emu.replan {
        Some(crate::mission::replanning::ReplanSetup {
            params: m.replan.clone(),
            survey: planner::replan::Survey::from_plan(&plan, &m.planner)
                .map_err(|e| anyhow!("replanning: {e}"))?,
        })
    } else {
        None
    };
    let (at, speedup_r, current_r) = match &m.vehicle.connect {
        Some(c) => (
            Vehicle::Link {
                endpoint: c.parse().map_err(|e: mavedge::EndpointError| anyhow!(e))?,
                emu: None,
            },
            None,
            None,
        ),
        // Lockstep as fast as possible, nobody watching the wire: in-process.
        None if lockstep
            && speedup.is_none()
            && extra.is_none()
            && signing.is_none()
            && fly.web.is_none() =>
        {
            let mut sim = vehicle_emu::sim::SimConfig {
                speedup: 0.0,
                ..Default::default()
            };
            if let Some(o) = plan.origin {
                sim.origin_lat_deg = o.lat_deg;
                sim.origin_lon_deg = o.lon_deg;
            }
            sim.world = world.clone();
            if let Some(h) = place.home_ned_m {
                sim.home_ned_m = h;
            }
            if let Some(id) = place.sysid {
                sim.sysid = id;
            }
            let mut vehicle = match &emu.vehicle_params {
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
        None if emu.vehicle_params.is_some() => {
            return Err(anyhow!(
                "--vehicle-params flies the in-process emulator only (lockstep, not paced, no \
                 --emu-out or signing); run `vehicle-emu --params FILE` and --connect to it otherwise"
            ));
        }
        None => {
            let embedded = EmbeddedEmulator {
                speedup: speedup_v,
                lockstep,
                current_ned_mps: current_v,
                extra_out: extra,
                origin: plan.origin,
                signing,
                world: world.clone(),
                home_ned_m: place.home_ned_m,
                sysid: place.sysid,
            };
            let (endpoint, handle) = start_emulator(&embedded)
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
        at,
        speedup: speedup_r,
        current: current_r,
        actuator: ActuatorSetup {
            params: m.vehicle.actuator.clone(),
            vehicle: m.actuator_vehicle.clone(),
        },
        vehicle: m.vehicle,
        watchdog: m.watchdog,
        timeouts: m.timeouts,
        dive: m.dive,
        failsafe: m.failsafe,
        takeover: m.takeover,
        lockstep,
        files: m.files,
        replan,
    };
    Ok(flight)
}

/// The EKF origin of the vehicle at `connect`, on a short link of its own.
async fn vehicle_origin(
    connect: &str,
    vehicle: &VehicleSection,
    timeouts: &Timeouts,
) -> Result<geodesy::GeoOrigin> {
    let endpoint: Endpoint = connect
        .parse()
        .map_err(|e: mavedge::EndpointError| anyhow!(e))?;
    let cfg = LinkConfig {
        gcs_sysid: vehicle.gcs_sysid,
        ..LinkConfig::default()
    };
    let mut link = crate::link::Link::open(endpoint, cfg, None).await?;
    link.wait_vehicle(std::time::Duration::from_secs_f64(timeouts.vehicle_s))
        .await?;
    let wait = std::time::Duration::from_secs_f64(timeouts.position_s);
    Ok(
        crate::link::origin::vehicle_origin(&mut link, wait, std::time::Duration::from_secs(2))
            .await?,
    )
}

pub(crate) fn default_out_dir() -> PathBuf {
    let stamp = chrono::Local::now().format("%Y%m%d-%H%M%S");
    let mut dir = PathBuf::from("runs").join(stamp.to_string());
    let mut i = 1;
    while dir.exists() {
        dir = PathBuf::from("runs").join(format!("{stamp}-{i}"));
        i += 1;
    }
    dir
}

/// Flies, then (the embedded emulator stopped at once: it would only hold or idle) writes
/// the report.
async fn execute(f: Flight, fly: &FlyArgs) -> Result<i32> {
    Ok(execute_flown(f, fly).await?.code)
}

/// What one flight left: its exit code, report and tracks (for a survey's or a fleet's
/// union).
pub(crate) struct Flown {
    pub code: i32,
    pub report: report::Report,
    /// The estimate's track, one point per control step.
    pub trajectory: Vec<[f64; 2]>,
    /// The flight's last line, after its workspace name.
    pub verdict: String,
    pub out_dir: PathBuf,
}

/// [`execute`], returning what was flown.
pub(crate) async fn execute_flown(f: Flight, fly: &FlyArgs) -> Result<Flown> {
    let out_dir = fly.out.clone().unwrap_or_else(default_out_dir);
    std::fs::create_dir_all(&out_dir)
        .with_context(|| format!("cannot create output folder {}", out_dir.display()))?;
    info!(out = %out_dir.display(), vehicle = %f.at.name(), "flying");
    info!(
        controller = %f.files.controller,
        vehicle = %f.files.vehicle,
        "parameters"
    );
    // The mission file's sections (the flags over them) are the supervisor's.
    let mut sp = SupervisorParams::new(f.controller.clone());
    sp.setpoint = f.vehicle.setpoint;
    sp.control_rate_hz = f.vehicle.control_rate_hz;
    sp.depth_m = f.vehicle.depth_m;
    sp.timeouts = f.timeouts.clone();
    sp.dive = f.dive.clone();
    sp.failsafe = f.failsafe.clone();
    sp.takeover = f.takeover.clone();
    sp.actuator = f.actuator.clone();
    sp.watchdog = f.watchdog.clone();
    sp.lockstep = f.lockstep;
    sp.auto_tune = fly.auto_tune;
    sp.current_mps = f.current.map(|c| c[0].hypot(c[1])).unwrap_or(0.0);
    sp.replan_sonar_hz = f.replan.as_ref().map(|r| r.params.sonar_rate_hz);
    sp.validate().map_err(|e| anyhow!("{e}"))?;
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
        f.vehicle.setpoint,
        &f.at.name(),
        f.speedup,
        f.current,
    );
    run_ctx.thruster_compensation =
        Some(report::compensation_name(f.actuator.params.compensation).into());
    run_ctx.watchdog = f.watchdog.clone();
    run_ctx.parameters = f.files.clone();
    report::write_context(&out_dir, &run_ctx)?;
    let mut page: Option<crate::web::WebHandle> = None;
    let outcome = match f.at {
        Vehicle::Link { endpoint, emu } => {
            let mut opts = RunOptions::new(endpoint, sp, out_dir.clone());
            opts.link.gcs_sysid = f.vehicle.gcs_sysid;
            opts.supervisor.own_ids = (opts.link.gcs_sysid, opts.link.gcs_compid);
            opts.progress = !fly.quiet;
            opts.signing_key = fly.signing_key()?;
            opts.coverage_water = Some(water.clone());
            opts.replan = f.replan.clone();
            if let Some(addr) = fly.web {
                let token = crate::web::new_token()
                    .with_context(|| "cannot read /dev/urandom for the page's token")?;
                let view = crate::web::MissionView::new(
                    &f.plan.workspace.name,
                    &water.0,
                    &f.plan.path,
                    f.plan.workspace.footprint_m,
                );
                let h = crate::web::start(addr, view, Some(water.clone()), token)
                    .await
                    .with_context(|| format!("--web {addr}: cannot serve the mission page"))?;
                // On stdout, before anything else: whoever started us needs it to act.
                let _ = writeln!(
                    std::io::stdout(),
                    "mission page: http://{}/  token: {}",
                    h.addr,
                    h.token
                );
                let _ = std::io::stdout().flush();
                info!(addr = %h.addr, "mission page served");
                page = Some(h);
            }
            let outcome = run::fly_with_page(
                &f.plan.path,
                &f.plan.legs,
                &opts,
                interrupted,
                page.as_mut(),
            )
            .await;
            if let Some(h) = emu {
                stop_emulator(h).await;
            }
            outcome?
        }
        Vehicle::InProcess { sim, vehicle } => {
            let mut sf = crate::mission::simloop::SimFlight::new(f.controller.clone(), vehicle);
            sf.supervisor = sp;
            sf.sim = sim;
            sf.replan = f.replan.clone();
            let rec = crate::mission::simloop::Recording {
                out_dir: out_dir.clone(),
                progress: crate::output::recorder::ProgressSetup {
                    wanted: !fly.quiet,
                    water: Some(water),
                },
                interrupted,
            };
            let path = f.plan.path.clone();
            let legs = f.plan.legs.clone();
            tokio::task::spawn_blocking(move || {
                crate::mission::simloop::fly_recorded(&path, &legs, &sf, rec)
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
    let (verdict, contact_failed) =
        crate::output::verdict::verdict(&crate::output::verdict::VerdictFacts {
            ending: &rep.ending,
            funnel_violations: rep.funnel_violations,
            control_steps: outcome.metrics.steps,
            max_error_ratio: rep.max_error_ratio,
            contacts: rep.contacts,
            replans: rep.replans.len(),
            coverage_reachable: rep.coverage_reachable,
            replanning: f.replan.is_some(),
        });
    if let Some(p) = page {
        p.verdict(&verdict);
        p.shutdown().await;
    }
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
    let code = if contact_failed {
        2
    } else {
        outcome.ending.exit_code(funnel_held)
    };
    Ok(Flown {
        code,
        report: rep,
        trajectory: outcome.metrics.trajectory,
        verdict,
        out_dir,
    })
}

fn write_plan(out_dir: &Path, plan: &Plan) -> Result<()> {
    let p = out_dir.join("plan.json");
    std::fs::write(&p, report::plan_json(plan)?)
        .with_context(|| format!("cannot write {}", p.display()))
}

/// Loads the mission's workspace (a lon/lat one about `origin` when given) and plans it
/// with its `[planner]` options.
pub fn plan_mission(m: &Mission, origin: Option<geodesy::GeoOrigin>) -> Result<Plan> {
    let opts = planner::workspace::LoadOptions {
        origin,
        ..Default::default()
    };
    let loaded = planner::workspace::load(&m.workspace_path, &opts).map_err(|e| anyhow!("{e}"))?;
    planner::pipeline::plan(&loaded.workspace, &m.planner).map_err(|e| {
        anyhow!(
            "{}: planning {}: {e}",
            m.source.display(),
            m.workspace_path.display()
        )
    })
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
    /// The world (`--world`).
    world: Option<vehicle_emu::model::world::World>,
    /// Where the vehicle is put in the water (a sortie's or a fleet vehicle's dock).
    home_ned_m: Option<[f64; 2]>,
    /// SYSID_THISMAV (a fleet's vehicle id).
    sysid: Option<u8>,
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
    cfg.sim.world = e.world.clone();
    if let Some(h) = e.home_ned_m {
        cfg.sim.home_ned_m = h;
    }
    if let Some(id) = e.sysid {
        cfg.sim.sysid = id;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_replace_their_keys_and_are_checked_again() {
        #[derive(clap::Parser)]
        struct T {
            #[command(flatten)]
            fly: FlyArgs,
        }
        let t: T = mavedge::cli::try_parse_from([
            "t",
            "--depth",
            "3",
            "--rate",
            "10",
            "--vehicle-timeout",
            "4",
            "--after-failsafe-disarm",
            "resume",
            "--stall-timeout",
            "60",
        ])
        .unwrap();
        let mut s = MissionFile::default();
        t.fly
            .apply(
                &mut s.vehicle,
                &mut s.watchdog,
                &mut s.timeouts,
                &mut s.failsafe,
            )
            .unwrap();
        assert_eq!(s.vehicle.depth_m, Some(3.0));
        assert_eq!(s.vehicle.control_rate_hz, 10.0);
        assert_eq!(s.timeouts.vehicle_s, 4.0);
        assert_eq!(s.watchdog.stall_s, 60.0);
        assert_eq!(
            s.failsafe.after_failsafe_disarm,
            AfterFailsafeDisarm::Resume
        );
        // What a flag leaves alone keeps the file's value.
        assert_eq!(s.timeouts.position_s, Timeouts::default().position_s);
        let t: T = mavedge::cli::try_parse_from(["t", "--stall-timeout", "-1"]).unwrap();
        let e = t
            .fly
            .apply(
                &mut s.vehicle,
                &mut s.watchdog,
                &mut s.timeouts,
                &mut s.failsafe,
            )
            .unwrap_err()
            .to_string();
        assert!(e.contains("stall_s"), "{e}");
    }
}
