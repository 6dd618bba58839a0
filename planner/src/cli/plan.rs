//! `planner plan` and `planner compare` (under construction).
#[derive(Debug, clap::Args)]
pub struct PlanArgs {}
#[derive(Debug, clap::Args)]
pub struct CompareArgs {}
pub fn run_plan(_a: PlanArgs, _quiet: bool) -> anyhow::Result<()> {
    anyhow::bail!("plan: under construction")
}
pub fn run_compare(_a: CompareArgs, _quiet: bool) -> anyhow::Result<()> {
    anyhow::bail!("compare: under construction")
}
