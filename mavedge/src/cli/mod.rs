//! What the binaries on the MAVLink edge (companion, vehicle-emu, subsweep-relay) do
//! alike at start-up, so a vehicle-side process behaves the same whichever it is: logging,
//! argument parsing, and the value parsers of their flags ([`values`]).

use std::io::IsTerminal;

pub mod values;

/// Logs to stderr (`RUST_LOG`, default `info`), coloured only on a terminal. A closed
/// stderr (a dropped SSH session) must not stop a flight: tracing's default reports its
/// write errors with `eprintln!`, which panics there, so those reports are off.
pub fn init_tracing() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .log_internal_errors(false)
        .init();
}

/// Parses the command line with negative numbers allowed everywhere, so that `-1` reaches
/// the value checks (and their clear errors) instead of being taken for an unknown flag.
pub fn parse<C: clap::Parser>() -> C {
    let cmd = command::<C>();
    C::from_arg_matches(&cmd.get_matches()).unwrap_or_else(|e| e.exit())
}

/// [`parse`] of `args` (the program name first), returning clap's error instead of exiting: for tests.
pub fn try_parse_from<C: clap::Parser, I, T>(args: I) -> Result<C, clap::Error>
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    C::from_arg_matches(&command::<C>().try_get_matches_from(args)?)
}

/// The command of `C` as [`parse`] reads it.
pub fn command<C: clap::CommandFactory>() -> clap::Command {
    with_negative_numbers(C::command())
}

fn with_negative_numbers(c: clap::Command) -> clap::Command {
    c.allow_negative_numbers(true)
        .mut_subcommands(with_negative_numbers)
}
