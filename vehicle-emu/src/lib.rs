//! vehicle-emu: an ArduSub-equivalent BlueROV2 (vectored six-thruster frame) that speaks
//! MAVLink 2 over UDP.
//!
//! The vehicle ([`model`]: physics, thrusters, environment) and the autopilot's behaviour
//! ([`autopilot`]: modes, failsafes, ArduPilot parameters) meet only at the mixer
//! ([`model::mixer`]): normalised axis demands in, six PWMs out. [`protocol`] is what the
//! vehicle says and hears over MAVLink. [`sim`] steps both as a pure function of state, inputs and
//! `dt`; [`server`] is the only place that reads the wall clock or touches sockets. The
//! MAVLink edge (endpoints, decoding, signing, peer locking) is the shared `mavedge` crate.
//! [`sitl_json`] is the same vehicle model as ArduPilot SITL's JSON physics backend, for the
//! real ArduSub firmware.

pub mod autopilot;
pub mod model;
pub mod protocol;
pub mod server;
pub mod sim;
pub mod sitl_json;
