//! The `planner` command line: one file per subcommand, dispatched here.

pub mod decompose;
pub mod gtsp;
pub mod plan;
pub mod replan;

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "planner",
    version,
    about = "Minimum-turn, obstacle-aware coverage path planner"
)]
pub struct Cli {
    /// Suppress progress output (it is also off when stderr is not a terminal).
    #[arg(long, global = true)]
    pub quiet: bool,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Decompose a workspace into cells and fill them with sweeps.
    Decompose(decompose::Args),
    /// Plan a complete coverage path (decomposition, sweeps, transitions, GTSP).
    Plan(plan::PlanArgs),
    /// Compare strategies on one workspace, as the paper's Fig. 9.
    Compare(plan::CompareArgs),
    /// Plan the rest of a survey from where the vehicle is, round discovered obstacles.
    Replan(replan::ReplanArgs),
    /// Fly plans offline through seeded worlds of hidden obstacles, replanning, against
    /// the plan that knew them (issue 18's acceptance figures).
    ReplanTrials(replan::TrialArgs),
    /// Solve a GTSPLIB instance with the built-in GTSP solver.
    Gtsp(gtsp::Args),
    /// Run the GTSP solver over a folder of GTSPLIB instances and print the gap table.
    Bench(gtsp::BenchArgs),
}

/// Runs the command line; errors are printed by `main` and give a non-zero exit.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Decompose(a) => decompose::run(a),
        Command::Plan(a) => plan::run_plan(a, cli.quiet),
        Command::Compare(a) => plan::run_compare(a, cli.quiet),
        Command::Replan(a) => replan::run_replan(a),
        Command::ReplanTrials(a) => replan::run_trials(a, cli.quiet),
        Command::Gtsp(a) => gtsp::run(a, cli.quiet),
        Command::Bench(a) => gtsp::run_bench(a, cli.quiet),
    }
}

/// Logs go to stderr through `tracing`; `RUST_LOG` overrides the level.
pub fn init_tracing(quiet: bool) {
    let default = if quiet { "warn" } else { "info" };
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(default));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}
