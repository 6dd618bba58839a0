//! A mission from start to ending: the drivers that fly it (`run` over a MAVLink link, `simloop` against an
//! in-process emulator) and condition (10) on its plan (`tune`).

pub mod run;
pub mod simloop;
pub mod tune;
