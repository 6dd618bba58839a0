//! What a flight leaves behind and shows while it flies: control.csv (`csvlog`),
//! report.json and report.svg (`report`), funnel.svg (`funnel_svg`), the terminal progress
//! line (`progress`), the thrust that reached the vehicle read back from its frames
//! (`delivered`), and the writer thread that keeps them off the control path
//! (`recorder`); a campaign's campaign.svg (`campaign_svg`). Each file is written whole or not
//! at all (`atomic`).

pub mod atomic;
pub mod campaign_svg;
pub mod csvlog;
pub mod delivered;
pub mod funnel_svg;
pub mod progress;
pub mod recorder;
pub mod report;
