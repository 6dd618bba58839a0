//! companion: flies a subsweep plan on an ArduSub vehicle over MAVLink with the paper's
//! prescribed-performance controller and reference modification.
//!
//! `link` (vehicle connection) · `vehicle` (its state, fed by messages) · `command`
//! (COMMAND_LONG/ACK protocol) · `setpoint` (demand encodings) · `ppc` (controller, a pure function of state,
//! time and setpoint) · `guidance` (waypoint sequencing / moving target) · `run` (the
//! control loop) · `report` (logs, tlog, report.json/svg) · `funnel_svg` (funnel.svg).

pub mod actuator;
pub mod command;
pub mod control;
pub mod csvlog;
pub mod funnel_svg;
pub mod guidance;
pub mod invariants;
pub mod link;
pub mod lockstep;
pub mod mission;
pub mod origin;
pub mod params;
pub mod ppc;
pub mod progress;
pub mod report;
pub mod run;
pub mod setpoint;
pub mod simloop;
#[cfg(test)]
mod testkit;
/// The .tlog writer and reader live in the shared edge.
pub use mavedge::tlog;
pub mod timesync;
pub mod tune;
pub mod upload;
pub mod vehicle;
