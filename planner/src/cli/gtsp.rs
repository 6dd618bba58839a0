//! `planner gtsp` and `planner bench` (under construction).
#[derive(Debug, clap::Args)]
pub struct Args {}
#[derive(Debug, clap::Args)]
pub struct BenchArgs {}
pub fn run(_a: Args, _quiet: bool) -> anyhow::Result<()> {
    anyhow::bail!("gtsp: under construction")
}
pub fn run_bench(_a: BenchArgs, _quiet: bool) -> anyhow::Result<()> {
    anyhow::bail!("bench: under construction")
}
