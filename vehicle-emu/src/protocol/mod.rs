//! What the vehicle says and hears over MAVLink, on simulated time: the mission store (`mission_store`) and the
//! telemetry streams (`streams`).

pub mod mission_store;
pub mod streams;
