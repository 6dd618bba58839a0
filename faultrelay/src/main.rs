//! `subsweep-relay`: a seeded fault-injecting UDP relay, and a flooder.
//!
//! ```text
//! subsweep-relay --listen 127.0.0.1:14560 --forward 127.0.0.1:14561 [--seed 1]
//!     [--loss P] [--delay-ms D --jitter-ms J] [--reorder P] [--duplicate P] [--corrupt P]
//!     [--up-… | --down-… the same per direction] [--blackout START+DURATION]…
//!     [--signal-blackout S] [--stats FILE.json]
//! subsweep-relay flood --target HOST:PORT --rate N --seconds S [--kind garbage|heartbeat|param-request-list|mixed]
//! ```
//!
//! The listen side faces the client (the companion's `udpout`), the forward side the
//! vehicle (the emulator's `udpin`); replies go to the client that spoke last. `up` is
//! client → vehicle, `down` vehicle → client; a per-direction flag overrides the one for
//! both. Blackout windows count seconds from the relay's start (its sockets bound), and
//! SIGUSR1 starts one of `--signal-blackout` seconds at once. SIGINT or SIGTERM end it:
//! the statistics are logged and written to `--stats`.

use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use faultrelay::faults::DEFAULT_REORDER_MAX_HOLD_MS;
use faultrelay::flood::{FloodConfig, FloodKind};
use faultrelay::relay::{self, Relay, RelayConfig};
use faultrelay::{Blackout, Faults};
use mavedge::cli::values;
use std::io::Write;
use std::net::{SocketAddr, ToSocketAddrs};
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(
    name = "subsweep-relay",
    version,
    about = "Seeded fault-injecting UDP relay (loss, delay, jitter, reordering, duplication, corruption, blackouts), and a flooder"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Option<Cmd>,
    #[command(flatten)]
    relay: RelayArgs,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Send datagrams at a fixed rate at a target and report the rate achieved (JSON).
    Flood {
        /// HOST:PORT to flood.
        #[arg(long)]
        target: String,
        /// Datagrams per second.
        #[arg(long, value_parser = values::positive_up_to(faultrelay::flood::MAX_RATE, "datagrams/s"))]
        rate: f64,
        /// How long, s.
        #[arg(long, value_parser = values::positive_up_to(86_400.0, "s"))]
        seconds: f64,
        #[arg(long, value_enum, default_value_t = FloodKind::Mixed)]
        kind: FloodKind,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Source system id of the MAVLink frames (255: the GCS id ArduSub obeys).
        #[arg(long, default_value_t = 255)]
        sysid: u8,
        #[arg(long, default_value_t = 190)]
        compid: u8,
        /// target_system of PARAM_REQUEST_LIST.
        #[arg(long, default_value_t = 1)]
        target_system: u8,
        #[arg(long, default_value_t = 1)]
        target_component: u8,
    },
}

#[derive(Args, Debug)]
struct RelayArgs {
    /// Address the client sends to (ADDR:PORT).
    #[arg(long)]
    listen: Option<SocketAddr>,
    /// Where the vehicle listens (HOST:PORT).
    #[arg(long)]
    forward: Option<String>,
    /// Seed of both directions' RNGs (each direction its own stream).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Nothing passes either way in this window, START+DURATION in seconds from the
    /// relay's start (repeatable), e.g. 30+3.
    #[arg(long = "blackout", value_name = "START+DURATION")]
    blackouts: Vec<Blackout>,
    /// Seconds of blackout SIGUSR1 starts.
    #[arg(long, default_value_t = 3.0, value_parser = values::positive_up_to(1e9, "s"))]
    signal_blackout: f64,
    /// Write the statistics as JSON here at exit.
    #[arg(long)]
    stats: Option<PathBuf>,

    /// Loss probability, both directions.
    #[arg(long, value_parser = values::probability)]
    loss: Option<f64>,
    /// Fixed delay, ms, both directions.
    #[arg(long, value_parser = ms)]
    delay_ms: Option<f64>,
    /// Uniform jitter about the delay (± ms), both directions.
    #[arg(long, value_parser = ms)]
    jitter_ms: Option<f64>,
    /// Probability of holding a datagram back behind the next one, both directions.
    #[arg(long, value_parser = values::probability)]
    reorder: Option<f64>,
    /// Longest a held-back datagram waits for the next, ms.
    #[arg(long, value_parser = ms)]
    reorder_max_hold_ms: Option<f64>,
    /// Duplication probability, both directions.
    #[arg(long, value_parser = values::probability)]
    duplicate: Option<f64>,
    /// Corruption probability (flip bytes or truncate), both directions.
    #[arg(long, value_parser = values::probability)]
    corrupt: Option<f64>,

    #[arg(long, value_parser = values::probability, help = "Loss probability, client → vehicle")]
    up_loss: Option<f64>,
    #[arg(long, value_parser = ms, help = "Delay, ms, client → vehicle")]
    up_delay_ms: Option<f64>,
    #[arg(long, value_parser = ms, help = "Jitter, ± ms, client → vehicle")]
    up_jitter_ms: Option<f64>,
    #[arg(long, value_parser = values::probability, help = "Reorder probability, client → vehicle")]
    up_reorder: Option<f64>,
    #[arg(long, value_parser = values::probability, help = "Duplication probability, client → vehicle")]
    up_duplicate: Option<f64>,
    #[arg(long, value_parser = values::probability, help = "Corruption probability, client → vehicle")]
    up_corrupt: Option<f64>,
    #[arg(long, value_parser = values::probability, help = "Loss probability, vehicle → client")]
    down_loss: Option<f64>,
    #[arg(long, value_parser = ms, help = "Delay, ms, vehicle → client")]
    down_delay_ms: Option<f64>,
    #[arg(long, value_parser = ms, help = "Jitter, ± ms, vehicle → client")]
    down_jitter_ms: Option<f64>,
    #[arg(long, value_parser = values::probability, help = "Reorder probability, vehicle → client")]
    down_reorder: Option<f64>,
    #[arg(long, value_parser = values::probability, help = "Duplication probability, vehicle → client")]
    down_duplicate: Option<f64>,
    #[arg(long, value_parser = values::probability, help = "Corruption probability, vehicle → client")]
    down_corrupt: Option<f64>,
}

/// Delays and jitters, ms.
fn ms(s: &str) -> Result<f64, String> {
    values::number_in(0.0, faultrelay::faults::MAX_DELAY_MS, "ms")(s)
}

impl RelayArgs {
    /// The faults of one direction: its own flags over the flags for both.
    fn faults(&self, up: bool) -> Faults {
        let pick = |own_up: Option<f64>, own_down: Option<f64>, both: Option<f64>| {
            if up { own_up } else { own_down }.or(both).unwrap_or(0.0)
        };
        Faults {
            loss: pick(self.up_loss, self.down_loss, self.loss),
            delay_ms: pick(self.up_delay_ms, self.down_delay_ms, self.delay_ms),
            jitter_ms: pick(self.up_jitter_ms, self.down_jitter_ms, self.jitter_ms),
            reorder: pick(self.up_reorder, self.down_reorder, self.reorder),
            reorder_max_hold_ms: self
                .reorder_max_hold_ms
                .unwrap_or(DEFAULT_REORDER_MAX_HOLD_MS),
            duplicate: pick(self.up_duplicate, self.down_duplicate, self.duplicate),
            corrupt: pick(self.up_corrupt, self.down_corrupt, self.corrupt),
        }
    }
}

fn resolve(s: &str, what: &str) -> anyhow::Result<SocketAddr> {
    s.to_socket_addrs()
        .with_context(|| format!("{what} {s:?}: expected HOST:PORT"))?
        .next()
        .ok_or_else(|| anyhow::anyhow!("{what} {s:?}: no address"))
}

async fn run_relay(a: RelayArgs) -> anyhow::Result<()> {
    let listen = a
        .listen
        .ok_or_else(|| anyhow::anyhow!("--listen ADDR:PORT is required"))?;
    let forward = resolve(
        a.forward
            .as_deref()
            .ok_or_else(|| anyhow::anyhow!("--forward HOST:PORT is required"))?,
        "--forward",
    )?;
    let cfg = RelayConfig {
        listen,
        forward,
        seed: a.seed,
        up: a.faults(true),
        down: a.faults(false),
        blackouts: a.blackouts.clone(),
    };
    let relay = Relay::bind(cfg).await?;
    let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
    let signal_blackout = a.signal_blackout;
    let mut usr1 = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::user_defined1())?;
    tokio::spawn(async move {
        while usr1.recv().await.is_some() {
            if tx.send(signal_blackout).is_err() {
                break;
            }
        }
    });
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    let report = relay
        .run(
            async move {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = term.recv() => {}
                }
                tracing::info!("stopping");
            },
            rx,
        )
        .await?;
    relay::log_report(&report);
    if let Some(p) = &a.stats {
        std::fs::write(p, serde_json::to_string_pretty(&report)? + "\n")
            .with_context(|| format!("cannot write --stats {}", p.display()))?;
    }
    Ok(())
}

fn main() -> std::process::ExitCode {
    mavedge::cli::init_tracing();
    let cli: Cli = mavedge::cli::parse();
    let result = match cli.cmd {
        Some(Cmd::Flood {
            target,
            rate,
            seconds,
            kind,
            seed,
            sysid,
            compid,
            target_system,
            target_component,
        }) => resolve(&target, "--target").and_then(|target| {
            let r = faultrelay::flood::flood(&FloodConfig {
                target,
                rate,
                seconds,
                kind,
                seed,
                sysid,
                compid,
                target_system,
                target_component,
            })?;
            let _ = writeln!(std::io::stdout(), "{}", serde_json::to_string(&r)?);
            Ok(())
        }),
        None => tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .context("tokio runtime")
            .and_then(|rt| rt.block_on(run_relay(cli.relay))),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            let _ = writeln!(std::io::stderr(), "subsweep-relay: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
