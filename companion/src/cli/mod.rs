//! The `companion` binary: its arguments and subcommands. `main.rs` only calls [`main`].
//!
//! - `run --plan plan.json`: fly a plan from `planner plan` ([`fly`]);
//! - `mission FILE`: plan a mission file (or a bare workspace) and fly it, against the embedded emulator when
//!   no vehicle is given ([`fly`]); `--sortie K|next` one sortie of a survey, `--vehicles N` a fleet
//!   ([`survey`]);
//! - `tune FILE`: condition (10) on the mission's plan, a proposal, an in-process verification ([`tune`]);
//! - `report RUN_DIR`: rebuild report.json/svg and funnel.svg from a run folder; with `--serve [ADDR:PORT]`, show
//!   the finished run in the mission page instead, read-only ([`report_page`]);
//! - `upload FILE.plan`: the MAVLink mission protocol, up and back;
//! - `campaign FILE --vehicles N --seed S`: N perturbed vehicles fly the mission in-process ([`campaign`]; exit
//!   4 when its goal is not met).
//!
//! Every value typed is checked by clap before anything starts (`mavedge::cli::values`, the parsers the edge's
//! three binaries share), and every key of a file by its section's `validate`.
//!
//! Exit codes: 0 mission completed with the funnel held; 1 could not start (bad input, no vehicle, no
//! position, arming refused); 2 aborted in flight (failsafe, pilot took over, stalled, time limit); 3
//! completed but the funnel was broken; 130 Ctrl-C (or SIGTERM / SIGHUP).

pub mod campaign;
pub mod fly;
pub mod report_page;
pub mod survey;
pub mod tune;

use crate::config::controller::{ControllerConfig, GuidanceMode};
use crate::config::mission::{ParamSource, absolute};
use crate::output::report;
use anyhow::Result;
use clap::{Parser, Subcommand};
use mavedge::cli::values;
use std::io::Write;
use std::path::PathBuf;
use tracing::error;

#[derive(Parser)]
#[command(
    name = "companion",
    version,
    about = "Prescribed-performance coverage control of an ArduSub vehicle over MAVLink"
)]
pub struct Cli {
    #[command(subcommand)]
    pub cmd: Cmd,
}

#[derive(Subcommand)]
pub enum Cmd {
    /// Fly a plan (plan.json from `planner plan`) with the compiled-in mission sections
    /// (params/missions/defaults.toml shows them) and the flags below.
    Run {
        #[arg(long)]
        plan: PathBuf,
        #[command(flatten)]
        fly: fly::FlyArgs,
        /// Do not take lockstep when the vehicle offers it (our emulator's SIM_LOCKSTEP):
        /// fly against the wall clock as with a real vehicle (a lossy link in lockstep
        /// waits out the emulator's lockstep timeout at each lost setpoint).
        #[arg(long)]
        no_lockstep: bool,
    },
    /// Plan a workspace (or a mission file) and fly it; with no --connect, against the
    /// emulator started in-process on loopback.
    Mission {
        /// Mission TOML (params/missions/*.toml) or a workspace (TOML / GeoJSON / .plan).
        file: PathBuf,
        #[command(flatten)]
        fly: fly::FlyArgs,
        #[command(flatten)]
        emulator: fly::EmulatorArgs,
        #[command(flatten)]
        survey: survey::SurveyArgs,
    },
    /// Check the saturation condition (10) of the mission's funnels on its plan and vehicle;
    /// propose the tightest feasible funnels when it fails.
    Tune(tune::TuneArgs),
    /// Rebuild report.json, report.svg and funnel.svg of a run folder from its
    /// control.csv, plan.json and context.json (after a crash, or to redraw them).
    Report {
        run_dir: PathBuf,
        /// Controller parameters, for a run folder without context.json (default: the
        /// compiled-in section 4.3 values).
        #[arg(long)]
        controller: Option<PathBuf>,
        /// Do not rebuild: open the finished run (report.json, plan.json, control.csv) in
        /// the mission page on ADDR:PORT (default 127.0.0.1:8720), read-only, until Ctrl-C.
        #[arg(long, value_name = "ADDR:PORT", num_args = 0..=1,
              default_missing_value = report_page::DEFAULT_SERVE, conflicts_with = "controller")]
        serve: Option<std::net::SocketAddr>,
    },
    /// Fly the mission on N perturbed vehicles (thrusters, battery, current, navigation drawn
    /// from documented ranges), in-process and in lockstep, in parallel: campaign.json and
    /// campaign.svg.
    Campaign(campaign::CampaignArgs),
    /// Upload a QGroundControl .plan of waypoints (`planner plan --qgc`) with the MAVLink
    /// mission protocol, then download it back and compare.
    Upload {
        /// The .plan file.
        plan: PathBuf,
        /// MAVLink endpoint of the vehicle (udpin:ADDR:PORT or udpout:HOST:PORT).
        #[arg(long, default_value = "udpin:0.0.0.0:14550")]
        connect: String,
        /// Wait this long for the vehicle's first HEARTBEAT, s.
        #[arg(long, default_value_t = 15.0, value_parser = values::positive_up_to(86_400.0, "s"))]
        vehicle_timeout: f64,
    },
}

/// `--current N,E`: a water current the emulator can model, m/s.
pub fn current(s: &str) -> Result<[f64; 2], String> {
    let c = values::north_east(s)?;
    let max = vehicle_emu::model::params::MAX_CURRENT_MPS;
    if c[0].hypot(c[1]) > max {
        return Err(format!(
            "'{s}': a current of {:.3} m/s is beyond the emulator's model (at most {max} m/s)",
            c[0].hypot(c[1])
        ));
    }
    Ok(c)
}

/// `--guidance`, over the controller file's `[guidance] mode`.
pub fn apply_guidance(c: &mut ControllerConfig, g: Option<GuidanceMode>) {
    if let Some(g) = g {
        c.guidance.mode = g;
    }
}

/// The binary: parses the command line, runs the subcommand on a two-worker tokio runtime and returns the
/// exit code. Errors before a flight are exit 1, printed on stderr (and logged).
pub fn main() -> i32 {
    mavedge::cli::init_tracing();
    let cli: Cli = mavedge::cli::parse();
    let rt = match tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            let _ = writeln!(std::io::stderr(), "companion: tokio runtime: {e}");
            return 1;
        }
    };
    let code = match rt.block_on(dispatch(cli)) {
        Ok(code) => code,
        Err(e) => {
            error!("{e:#}");
            let _ = writeln!(std::io::stderr(), "companion: {e:#}");
            1
        }
    };
    drop(rt);
    code
}

async fn dispatch(cli: Cli) -> Result<i32> {
    match cli.cmd {
        Cmd::Tune(a) => tune::run(&a),
        Cmd::Campaign(a) => tokio::task::spawn_blocking(move || campaign::run(&a))
            .await
            .map_err(|e| anyhow::anyhow!("the campaign failed: {e}"))?,
        Cmd::Report {
            run_dir,
            serve: Some(addr),
            ..
        } => report_page::serve(&run_dir, addr).await,
        Cmd::Report {
            run_dir,
            controller,
            serve: None,
        } => {
            let fallback = match controller {
                Some(p) => {
                    let c = crate::config::controller::load(&p)?;
                    (c, ParamSource::File(absolute(&p)))
                }
                None => (ControllerConfig::default(), ParamSource::CompiledIn),
            };
            let rep = report::rebuild(&run_dir, fallback)?;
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
        } => fly::run_plan(&plan, &fly, !no_lockstep).await,
        Cmd::Mission {
            file,
            fly,
            emulator,
            survey,
        } if survey.wanted() => survey::run(&file, &fly, &emulator, &survey).await,
        Cmd::Mission {
            file,
            fly,
            emulator,
            ..
        } => fly::mission(&file, &fly, &emulator).await,
        Cmd::Upload {
            plan,
            connect,
            vehicle_timeout,
        } => crate::link::upload::run_upload(&plan, &connect, vehicle_timeout).await,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(args: &[&str]) -> Result<Cli, clap::Error> {
        mavedge::cli::try_parse_from(std::iter::once("companion").chain(args.iter().copied()))
    }

    #[test]
    fn every_subcommand_parses_and_bad_numbers_are_refused_by_flag() {
        mavedge::cli::command::<Cli>().debug_assert();
        assert!(
            parse(&[
                "mission",
                "m.toml",
                "--speedup",
                "20",
                "--current",
                "0.1,-0.1"
            ])
            .is_ok()
        );
        assert!(parse(&["tune", "m.toml", "--tau-max", "0.1,0.1", "--verify"]).is_ok());
        assert!(parse(&["run", "--plan", "p.json", "--rate", "10"]).is_ok());
        for (args, needle) in [
            (&["mission", "m.toml", "--speedup", "0"][..], "--speedup"),
            (&["mission", "m.toml", "--current", "9,0"], "9.000 m/s"),
            (&["mission", "m.toml", "--current", "nan,0"], "north"),
            (&["run", "--plan", "p", "--rate", "0"], "(0, 400] Hz"),
            (
                &["run", "--plan", "p", "--position-timeout", "inf"],
                "finite",
            ),
            (&["run", "--plan", "p", "--gcs-sysid", "0"], "--gcs-sysid"),
            (&["tune", "m.toml", "--loop-delay", "-1"], "[0, 2] s"),
            (&["tune", "m.toml", "--link-loss", "2"], "[0, 1]"),
        ] {
            let e = parse(args).err().map(|e| e.to_string()).unwrap_or_default();
            assert!(e.contains(needle), "{args:?}: {e}");
        }
    }
}
