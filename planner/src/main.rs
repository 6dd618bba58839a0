fn main() -> std::process::ExitCode {
    // Negative numbers reach the value checks (and their clear errors) instead of being
    // taken for unknown flags.
    let cmd = with_negative_numbers(<planner::cli::Cli as clap::CommandFactory>::command());
    let cli = <planner::cli::Cli as clap::FromArgMatches>::from_arg_matches(&cmd.get_matches())
        .unwrap_or_else(|e| e.exit());
    planner::cli::init_tracing(cli.quiet);
    match planner::cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("planner: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn with_negative_numbers(c: clap::Command) -> clap::Command {
    c.allow_negative_numbers(true)
        .mut_subcommands(with_negative_numbers)
}
