//! What a mission is configured with: the controller's parameter file (`controller`, section 4.3's values) and
//! the mission file that names the workspace, the planner options, the vehicle and the emulator (`mission`).

pub mod controller;
pub mod mission;
