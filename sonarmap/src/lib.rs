//! The receiving side of a sonar over standard MAVLink, for the companion: what a vehicle's
//! OBSTACLE_DISTANCE (a scanning sonar, 72 bins) and DISTANCE_SENSOR (an echosounder or a
//! single-beam rangefinder) say, placed in the vehicle's local NED frame with the
//! navigation's estimate, accumulated into an occupancy map, and turned into the obstacle
//! polygons a replanner takes (`planner::replan::DiscoveredObstacle`: a ring and a
//! clearance).
//!
//! Pipeline, one module a stage:
//! - [`decode`]: a message and the estimate's pose at its time → a [`decode::Scan`] of beams
//!   (bearing in NED, width, hit at a range or clear to the maximum) or an echosounder
//!   reading; pure, no state.
//! - [`map`]: [`map::ObstacleMap`], a sparse log-odds grid that each scan updates with an
//!   inverse sonar model (free up to the echo, occupied at it, nothing behind), the bands
//!   widened by the navigation's position and heading uncertainty.
//! - [`extract`]: clusters of occupied cells → convex hulls, extended behind what was seen
//!   into water not yet seen free (a sonar sees only the faces towards it), with the
//!   clearance (the vehicle's half-size plus the navigation's uncertainty).
//!
//! Why a crate of its own: the companion must not import the emulator's internals (a real
//! vehicle's messages drive this code), and it is not part of the MAVLink edge (`mavedge`
//! carries frames and knows nothing of what they mean). It depends on `mavlink` (the
//! message types, with `mav2-message-extensions` for OBSTACLE_DISTANCE's `frame`,
//! `increment_f` and `angle_offset`) and `geo` (convex hulls) only.
//!
//! Frames: x north, y east (metres), headings in radians clockwise from north seen from above
//! (ArduPilot's yaw), body FRD for sensor mounts.

pub mod decode;
pub mod extract;
pub mod map;

pub use decode::{Beam, BeamResult, DecodeError, EchoReading, Pose, RangeReading, Scan};
pub use extract::MapObstacle;
pub use map::{MapParams, ObstacleMap};

#[cfg(test)]
mod tests;
