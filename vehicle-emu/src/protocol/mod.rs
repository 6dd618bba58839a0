//! What the vehicle says and hears over MAVLink, on simulated time: the mission store (`mission_store`), the
//! telemetry streams (`streams`) and the sonars' messages (`sensors`).

pub mod mission_store;
pub mod sensors;
pub mod streams;
