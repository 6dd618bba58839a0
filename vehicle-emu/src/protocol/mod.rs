//! What the vehicle says and hears over MAVLink, sans I/O on simulated time: one handler a message family, each
//! taking what it is sent (`handle(from, msg, now, …)`, replies into an [`outbox::Outbox`], what the vehicle must
//! do returned to the sim) and, where it has timers, `poll(now, …)` from the sim's clock.
//!
//! - `rc`: MANUAL_CONTROL, RC_CHANNELS_OVERRIDE, the GCS's HEARTBEAT (only from SYSID_MYGCS);
//! - `commands`: COMMAND_LONG/INT and SET_MODE decoded to a command for the vehicle, answered with COMMAND_ACK;
//! - `position_target`: SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT as ArduSub's GUIDED takes them;
//! - `params`: PARAM_REQUEST_LIST (a paced stream), PARAM_REQUEST_READ (a limit per instant), PARAM_SET;
//! - `mission_store`: the MISSION_* upload, download and clear, with the upload's resend and timeout;
//! - `streams`: the telemetry schedules per link, REQUEST_DATA_STREAM, and the message builders;
//! - `sensors`: the sonars' OBSTACLE_DISTANCE and DISTANCE_SENSOR, as BlueOS sends them (builders only);
//! - `lockstep`: SIM_LOCKSTEP's client, its open sample and whether time must hold;
//! - `signing`: SETUP_SIGNING, handed to the server to install;
//! - `timesync`: TIMESYNC requests;
//! - `outbox`: the sender, the addressing rule and the outbox, shared by all of them (a leaf).
//!
//! The sim composes them with the autopilot and the model; the server alone owns sockets and the wall clock.

pub mod commands;
pub mod lockstep;
pub mod mission_store;
pub mod outbox;
pub mod params;
pub mod position_target;
pub mod rc;
pub mod sensors;
pub mod signing;
pub mod streams;
pub mod timesync;
