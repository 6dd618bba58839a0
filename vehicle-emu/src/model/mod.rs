//! The vehicle as water and hardware see it: the 6-DOF rigid body in water (`physics`), the T200 thrusters
//! (`thrusters`, with per-thruster overrides in `params`) and the battery that feeds them (`battery`), the vectored frame's motor factors (`mixer`), currents and the floor (`environment`), what the
//! autopilot believes of its position beside the truth (`navigation`: DVL, heading, fixes, an EKF-like estimator),
//! the vehicle file that parameterises them (`params`), the world beside the workspace (`world`: obstacles, floor,
//! contact) and the sonars that see it (`sonar`), stepped together after the physics (`surroundings`).
//! Everything here is a pure function of state, inputs and `dt`.

pub mod battery;
pub mod environment;
pub mod mixer;
pub mod navigation;
pub mod params;
pub mod physics;
pub mod sonar;
pub mod surroundings;
pub mod thrusters;
pub mod world;
