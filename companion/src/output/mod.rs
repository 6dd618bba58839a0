//! What a flight leaves behind and shows while it flies: control.csv (`csvlog`), report.json and report.svg
//! (`report`), funnel.svg (`funnel_svg`) and the terminal progress line (`progress`).

pub mod csvlog;
pub mod funnel_svg;
pub mod progress;
pub mod report;
