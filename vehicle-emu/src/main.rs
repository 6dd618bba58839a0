//! `vehicle-emu`: an ArduSub-equivalent BlueROV2 on MAVLink UDP.
//!
//! ```text
//! vehicle-emu [--out udpout:127.0.0.1:14550] [--out udpin:0.0.0.0:14551] [--speedup 10]
//!             [--lockstep [--lockstep-timeout 2]]
//!             [--params params/vehicle/bluerov2.toml] [--current 0.2,-0.1] [--seed 1]
//!             [--origin -35.36,149.16] [--home-depth 2] [--home 10,20] [--pos-delay 41] [--set NAME=VALUE]
//!             [--world params/worlds/quay-ahead.toml]
//!             [--signing-key FILE | --signing-passphrase TEXT]
//! vehicle-emu bench [--sim-seconds 120]
//! vehicle-emu json [--port 9002] [--bind 127.0.0.1] [--params FILE] [--backend-params FILE]
//!                  [--current N,E[,D]] [--seed S] [--world params/worlds/quay-ahead.toml]
//! ```

use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use mavedge::cli::values;
use mavedge::{Endpoint, SigningKey};
use std::io::Write;
use std::path::PathBuf;
use vehicle_emu::server::{self, EmuConfig};

#[derive(Parser, Debug)]
#[command(
    name = "vehicle-emu",
    version,
    about = "ArduSub-equivalent BlueROV2 emulator (MAVLink 2 over UDP)"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Option<Cmd>,
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Measure the speed-up reached as fast as possible while streaming full telemetry
    /// (ArduSub's default rates) to one client on loopback that decodes every datagram.
    Bench {
        /// Simulated seconds to run.
        #[arg(long, default_value_t = 120.0, value_parser = values::positive_up_to(1e7, "s"))]
        sim_seconds: f64,
    },
    /// ArduPilot SITL's JSON physics backend: ArduSub SITL started with
    /// `--model JSON:127.0.0.1` flies this vehicle model (one physics step per servo
    /// packet, in lockstep). Stops on Ctrl-C / SIGTERM and prints a JSON summary.
    Json(JsonArgs),
}

#[derive(Args, Debug)]
struct JsonArgs {
    /// UDP port SITL sends its servo packets to (SIM_JSON's default 9002).
    #[arg(long, default_value_t = server::sitl_json::DEFAULT_PORT)]
    port: u16,
    /// Address to listen on: 127.0.0.1 for SITL on this machine, 0.0.0.0 for a SITL on
    /// another one (started with --model JSON:<this machine's address>).
    #[arg(long, default_value = "127.0.0.1")]
    bind: std::net::IpAddr,
    /// Vehicle parameter file (TOML); default: built-in BlueROV2 values (same as
    /// params/vehicle/bluerov2.toml).
    #[arg(long)]
    params: Option<PathBuf>,
    /// Backend parameter file (TOML, section [json]: servo map, start depth and heading,
    /// rangefinder); default: built-in values (same as params/sitl/json.toml).
    #[arg(long)]
    backend_params: Option<PathBuf>,
    /// Water current north,east[,down] in m/s (overrides the vehicle file).
    #[arg(long, value_parser = values::current_ned, allow_hyphen_values = true)]
    current: Option<[f64; 3]>,
    /// Seed of the current variation.
    #[arg(long)]
    seed: Option<u64>,
    /// World file (TOML or GeoJSON, as `vehicle-emu --world`): obstacles the hull stops at
    /// (a warning and a count in the summary per contact) and the floor (for the physics and
    /// rng_1). GeoJSON is projected about the emulator's default origin.
    #[arg(long)]
    world: Option<PathBuf>,
}

fn json_config(a: &JsonArgs) -> anyhow::Result<server::sitl_json::JsonServerConfig> {
    let mut cfg = server::sitl_json::JsonServerConfig {
        bind: std::net::SocketAddr::new(a.bind, a.port),
        ..Default::default()
    };
    if let Some(p) = &a.params {
        cfg.vehicle = vehicle_emu::model::params::load(p)
            .with_context(|| format!("loading vehicle parameters {}", p.display()))?;
    }
    if let Some(c) = a.current {
        cfg.vehicle.environment.current_ned_mps = c;
        cfg.vehicle
            .validate()
            .map_err(|(key, reason)| anyhow::anyhow!("--current: `{key}` {reason}"))?;
    }
    if let Some(s) = a.seed {
        cfg.vehicle.environment.seed = s;
    }
    if let Some(p) = &a.backend_params {
        cfg.params = vehicle_emu::sitl_json::params::load(p)?;
    }
    if let Some(path) = &a.world {
        let sim = vehicle_emu::sim::SimConfig::default();
        let origin = geodesy::GeoOrigin {
            lat_deg: sim.origin_lat_deg,
            lon_deg: sim.origin_lon_deg,
        };
        let world = vehicle_emu::model::world::load(path, origin)?;
        tracing::info!(
            world = %world.name,
            obstacles = world.obstacles.len(),
            floor = ?world.floor,
            "world loaded"
        );
        cfg.world = Some(world);
    }
    Ok(cfg)
}

/// Runs the JSON backend until Ctrl-C or SIGTERM; prints its summary.
async fn json(a: &JsonArgs) -> anyhow::Result<()> {
    let cfg = json_config(a)?;
    let handle = server::sitl_json::spawn(cfg)?;
    tracing::info!(
        listening = %handle.local_addr,
        "JSON physics backend ready: start SITL with --model JSON:{}",
        if a.bind.is_unspecified() { "<this machine's address>".to_string() } else { a.bind.to_string() }
    );
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .context("installing the SIGTERM handler")?;
    tokio::select! {
        _ = tokio::signal::ctrl_c() => tracing::info!("Ctrl-C: stopping"),
        _ = term.recv() => tracing::info!("SIGTERM: stopping"),
    }
    let summary = handle.stop()?;
    let _ = writeln!(std::io::stdout(), "{}", serde_json::to_string(&summary)?);
    Ok(())
}

#[derive(Args, Debug)]
struct RunArgs {
    /// Endpoint, repeatable: udpout:HOST:PORT (send to a GCS) or udpin:ADDR:PORT (listen,
    /// answer the first sender, as ArduPilot; udp: = udpin). Default udpout:127.0.0.1:14550.
    #[arg(long = "out", value_name = "ENDPOINT")]
    out: Vec<Endpoint>,
    /// MAVLink system id (SYSID_THISMAV).
    #[arg(long, default_value_t = 1)]
    sysid: u8,
    /// MAVLink component id.
    #[arg(long, default_value_t = 1)]
    compid: u8,
    /// Simulated seconds per wall second; 0 or "max" = as fast as possible. Default 1, or
    /// "max" with --lockstep.
    #[arg(long, value_parser = values::speedup)]
    speedup: Option<f64>,
    /// Offer lockstep (SIM_LOCKSTEP = 1): simulated time stops at boot until a client sets
    /// SIM_LOCKSTEP to 1 (the companion does when it finds it at 1), then at each
    /// LOCAL_POSITION_NED sent to it until its MANUAL_CONTROL / RC_CHANNELS_OVERRIDE arrives.
    /// Without an answer for --lockstep-timeout it runs free (paced) and says so. Without this
    /// flag SIM_LOCKSTEP reads 0 and is read only: no client can make the clock wait.
    #[arg(long)]
    lockstep: bool,
    /// Wall seconds the lockstep waits for its client before running free.
    #[arg(long, default_value_t = vehicle_emu::server::DEFAULT_LOCKSTEP_TIMEOUT_S,
          value_parser = values::positive_up_to(86_400.0, "s"))]
    lockstep_timeout: f64,
    /// Vehicle parameter file (TOML); default: built-in BlueROV2 values (same as
    /// params/vehicle/bluerov2.toml).
    #[arg(long)]
    params: Option<PathBuf>,
    /// Water current north,east[,down] in m/s (overrides the parameter file).
    #[arg(long, value_parser = values::current_ned, allow_hyphen_values = true)]
    current: Option<[f64; 3]>,
    /// Seed of the current variation and odometry noise.
    #[arg(long)]
    seed: Option<u64>,
    /// Origin of LOCAL_POSITION_NED as lat,lon in degrees.
    #[arg(long, value_parser = values::lat_lon, allow_hyphen_values = true)]
    origin: Option<(f64, f64)>,
    /// Depth of the vehicle at boot, m.
    #[arg(long, default_value_t = 0.0, value_parser = values::number_in(0.0, 10_000.0, "m"))]
    home_depth: f64,
    /// Where the vehicle is put in the water, north,east in m of the local frame (a
    /// fleet's or a sortie's dock). Default 0,0.
    #[arg(long, value_parser = values::north_east, allow_hyphen_values = true)]
    home: Option<[f64; 2]>,
    /// Seconds after boot before LOCAL_POSITION_NED is sent (SIM_POS_DELAY; ArduSub SITL ~41).
    #[arg(long, value_parser = values::number_in(0.0, 86_400.0, "s"))]
    pos_delay: Option<f64>,
    /// World file (TOML or GeoJSON, the forms of a workspace file): its obstacles stand in
    /// the water (each up to its `height_m`, default through the surface), its `[floor]`
    /// sets the sea floor, its boundary is ignored. The hull stops at them (a "SIM: contact"
    /// STATUSTEXT and a count in the summary) and the sonars see them. GeoJSON is placed
    /// about --origin.
    #[arg(long, value_name = "FILE")]
    world: Option<PathBuf>,
    /// Stop after this many simulated seconds and print a JSON summary.
    #[arg(long, value_parser = values::positive_up_to(1e9, "s"))]
    duration: Option<f64>,
    /// Set a parameter at boot, NAME=VALUE (repeatable), e.g. --set FS_PILOT_TIMEOUT=1.5.
    #[arg(long = "set", value_name = "NAME=VALUE", value_parser = values::name_value)]
    set: Vec<(String, f32)>,
    /// MAVLink 2 signing key file (32 raw bytes, or 64 hex digits): every link signs what
    /// it sends and ignores unsigned, wrongly signed and replayed messages. Without it,
    /// SETUP_SIGNING can still install a key (kept until the process ends).
    #[arg(long, value_name = "FILE", conflicts_with = "signing_passphrase")]
    signing_key: Option<PathBuf>,
    /// Signing key as a passphrase, hashed (SHA-256) as MAVProxy's `signing setup` does.
    #[arg(long, value_name = "TEXT")]
    signing_passphrase: Option<String>,
}

fn config(a: &RunArgs) -> anyhow::Result<EmuConfig> {
    let mut cfg = EmuConfig::default();
    if !a.out.is_empty() {
        cfg.endpoints = a.out.clone();
    }
    if let Some(p) = &a.params {
        cfg.vehicle = vehicle_emu::model::params::load(p)
            .with_context(|| format!("loading vehicle parameters {}", p.display()))?;
    }
    if let Some(c) = a.current {
        cfg.vehicle.environment.current_ned_mps = c;
    }
    if let Some(s) = a.seed {
        cfg.vehicle.environment.seed = s;
    }
    cfg.lockstep = a.lockstep;
    cfg.lockstep_timeout_s = a.lockstep_timeout;
    cfg.speedup = a
        .speedup
        .unwrap_or(if a.lockstep { f64::INFINITY } else { 1.0 });
    cfg.sim.sysid = a.sysid;
    cfg.sim.compid = a.compid;
    if let Some((lat, lon)) = a.origin {
        cfg.sim.origin_lat_deg = lat;
        cfg.sim.origin_lon_deg = lon;
    }
    if let Some(path) = &a.world {
        let origin = geodesy::GeoOrigin {
            lat_deg: cfg.sim.origin_lat_deg,
            lon_deg: cfg.sim.origin_lon_deg,
        };
        let world = vehicle_emu::model::world::load(path, origin)?;
        tracing::info!(
            world = %world.name,
            obstacles = world.obstacles.len(),
            floor = ?world.floor,
            "world loaded"
        );
        cfg.sim.world = Some(world);
    }
    cfg.sim.home_depth_m = a.home_depth;
    if let Some(h) = a.home {
        cfg.sim.home_ned_m = h;
    }
    if let Some(d) = a.pos_delay {
        cfg.sim.pos_delay_s = d;
    }
    cfg.max_sim_time_s = a.duration;
    cfg.param_overrides = a.set.clone();
    cfg.signing =
        SigningKey::from_options(a.signing_key.as_deref(), a.signing_passphrase.as_deref())?;
    Ok(cfg)
}

async fn bench(mut cfg: EmuConfig, sim_seconds: f64) -> anyhow::Result<()> {
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
    let client = std::net::UdpSocket::bind("127.0.0.1:0")?;
    client.set_read_timeout(Some(std::time::Duration::from_millis(50)))?;
    cfg.endpoints = vec![Endpoint::udpout(client.local_addr()?)];
    cfg.speedup = f64::INFINITY;
    cfg.max_sim_time_s = Some(sim_seconds);
    let done = Arc::new(AtomicBool::new(false));
    let decoded = Arc::new(AtomicU64::new(0));
    let reader = {
        let (done, decoded) = (done.clone(), decoded.clone());
        std::thread::spawn(move || {
            let mut buf = [0u8; 2048];
            let mut c = mavedge::TrafficCounters::default();
            while !done.load(Ordering::Relaxed) {
                if let Ok((n, _)) = client.recv_from(&mut buf) {
                    let k = mavedge::decode_datagram(&buf[..n], &mut c, None).len();
                    decoded.fetch_add(k as u64, Ordering::Relaxed);
                }
            }
        })
    };
    let s = server::run(cfg, std::future::pending()).await?;
    done.store(true, Ordering::Relaxed);
    let _ = reader.join();
    let got = decoded.load(Ordering::Relaxed);
    println!(
        "{}",
        serde_json::json!({
            "sim_time_s": s.sim_time_s,
            "wall_time_s": s.wall_time_s,
            "speedup": s.speedup,
            "physics_steps_per_s": s.physics_steps as f64 / s.wall_time_s,
            "messages_sent": s.traffic.messages_out,
            "messages_per_sim_s": s.traffic.messages_out as f64 / s.sim_time_s,
            "messages_decoded_by_client": got,
        })
    );
    Ok(())
}

fn main() -> std::process::ExitCode {
    mavedge::cli::init_tracing();
    let cli: Cli = mavedge::cli::parse();
    let rt = match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            let _ = writeln!(std::io::stderr(), "vehicle-emu: tokio runtime: {e}");
            return std::process::ExitCode::FAILURE;
        }
    };
    let result = rt.block_on(async {
        match cli.cmd {
            Some(Cmd::Json(a)) => json(&a).await,
            Some(Cmd::Bench { sim_seconds }) => bench(config(&cli.run)?, sim_seconds).await,
            None => {
                let cfg = config(&cli.run)?;
                let duration = cfg.max_sim_time_s;
                let summary = server::run(cfg, async {
                    let _ = tokio::signal::ctrl_c().await;
                    tracing::info!("Ctrl-C: stopping");
                })
                .await?;
                if duration.is_some() {
                    let _ = writeln!(std::io::stdout(), "{}", serde_json::to_string(&summary)?);
                }
                Ok(())
            }
        }
    });
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            let _ = writeln!(std::io::stderr(), "vehicle-emu: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
