//! A mission from start to ending: the one [`supervisor`] (sans I/O: events in, commands
//! out) that sequences every flight, the two drivers that run it (`run` over a MAVLink
//! link, `simloop` against an in-process emulator), how it ended (`outcome`), the control
//! path's latency (`latency`), and condition (10) on its plan (`tune`).

pub mod latency;
pub mod outcome;
pub mod replanning;
pub mod run;
pub mod simloop;
pub mod supervisor;
pub mod tune;
