use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = planner::cli::Cli::parse();
    planner::cli::init_tracing(cli.quiet);
    match planner::cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("planner: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
