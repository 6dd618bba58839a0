//! `vehicle-emu json`: our BlueROV2 physics as ArduPilot SITL's JSON physics backend
//! (`--model JSON:<ip>`), so the real ArduSub firmware flies the vehicle model.
//!
//! SITL sends a binary servo packet each frame ([`frame`]) and blocks for the answer; the
//! [`backend`] steps the vehicle model (`crate::model`: T200s, 6-DOF physics, currents) by
//! exactly that frame and answers with the JSON SITL reads ([`state`]). It is pure: the UDP
//! socket and the wall clock are in [`crate::server::sitl_json`]. [`params`] is the
//! backend's parameter file (`params/sitl/json.toml`).

pub mod backend;
pub mod frame;
pub mod params;
pub mod state;
