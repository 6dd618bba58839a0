//! vehicle-emu: an ArduSub-equivalent BlueROV2 (vectored six-thruster frame) that speaks
//! MAVLink 2 over UDP.
//!
//! Physics ([`physics`], [`thrusters`], [`environment`]) and autopilot behaviour
//! ([`autopilot`], [`failsafe`]) meet only at the mixer ([`mixer`]): normalised axis
//! demands in, six PWMs out. [`sim`] steps both as a pure function of state, inputs and
//! `dt`; [`server`] is the only place that reads the wall clock or touches sockets. The
//! MAVLink edge (endpoints, decoding, signing, peer locking) is the shared `mavedge` crate.

pub mod autopilot;
pub mod environment;
pub mod failsafe;
pub mod mission_store;
pub mod mixer;
pub mod param_table;
pub mod params;
pub mod physics;
pub mod server;
pub mod sim;
pub mod streams;
pub mod thrusters;
