//! What a flight leaves behind and shows while it flies: control.csv (`csvlog`),
//! report.json and report.svg (`report`), funnel.svg (`funnel_svg`), the terminal progress
//! line (`progress`), and the writer thread that keeps them off the control path
//! (`recorder`).

pub mod csvlog;
pub mod funnel_svg;
pub mod progress;
pub mod recorder;
pub mod report;
