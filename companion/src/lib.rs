//! companion: flies a subsweep plan on an ArduSub vehicle over MAVLink with the paper's
//! prescribed-performance controller and reference modification.
//!
//! The modules follow the data flow: [`cli`] (the binary's arguments and subcommands) → [`config`] (parameter and mission files) → [`control`] (the pure control
//! step: guidance, the law, the actuator model) → [`link`] (the vehicle connection: state, commands, setpoint
//! encodings, TIMESYNC, lockstep, origin, mission upload) → [`mission`] (the drivers that sequence a flight, and
//! condition (10) in `tune`) → [`output`] (control.csv, report.json/svg, progress).

pub mod cli;
pub mod config;
pub mod control;
pub mod link;
pub mod mission;
pub mod output;
#[cfg(test)]
mod testkit;
pub mod web;
/// The .tlog writer and reader live in the shared edge.
pub use mavedge::tlog;
