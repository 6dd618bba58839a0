//! A seeded, byte-level fault-injecting UDP relay between two MAVLink processes, and a
//! datagram flooder: the tools behind subsweep's fault tests and figures.
//!
//! - [`faults`]: what a direction does (loss, delay and jitter, reordering, duplication,
//!   corruption) and the blackout windows.
//! - [`engine`]: one direction as a pure state machine with its own seeded RNG and a delay
//!   queue; no sockets, no wall clock.
//! - [`relay`]: the sockets and the one timer; [`relay::RelayReport`] is the `--stats` JSON.
//! - [`flood`]: `subsweep-relay flood`.
//!
//! The relay never parses what it carries: a MAVLink frame is bytes like any other.

pub mod engine;
pub mod faults;
pub mod flood;
pub mod relay;
pub mod stats;

pub use engine::Direction;
pub use faults::{Blackout, Blackouts, Faults};
pub use relay::{Relay, RelayConfig, RelayReport};
