//! What a mission is configured with: one struct per TOML section, each field one key (`deny_unknown_fields`),
//! units and ranges in the field docs, the defaults compiled in. The shipped `params/` files show every key with
//! its default, and the tests below check file and struct against each other key by key.
//!
//! - `controller`: the controller file (`params/controller/ppc.toml`: `[ppc]`, `[guidance]`, `[latency]`,
//!   section 4.3's values) and a mission file's `[controller]`;
//! - `mission`: the mission file (`params/missions/*.toml`; without `workspace`, `defaults.toml`): the
//!   workspace, `[planner]` (`planner::pipeline::PlanOptions`) and the sections below; what was read, for the
//!   report;
//! - `vehicle` (`[vehicle]`, `[vehicle.actuator]`), `emulator` (`[emulator]`), `timeouts` (`[timeouts]`),
//!   `dive` (`[dive]`), `failsafe` (`[failsafe]`); `[watchdog]` is `crate::control::WatchdogParams`, beside
//!   the watchdog it sets.

mod check;
pub mod controller;
pub mod dive;
pub mod emulator;
pub mod failsafe;
pub mod filter;
pub mod jumps;
pub mod mission;
pub mod takeover;
pub mod timeouts;
pub mod vehicle;

#[cfg(test)]
mod tests;
