//! What a mission is configured with: the controller's parameter file (`controller`, section
//! 4.3's values), the mission file that names the workspace, the planner options, the
//! vehicle and the emulator (`mission`), and the supervisor's sections: `[timeouts]`
//! (`timeouts`), `[dive]` (`dive`) and `[failsafe]` (`failsafe`).

pub mod controller;
pub mod dive;
pub mod failsafe;
pub mod mission;
pub mod timeouts;
