//! subsweep coverage planner: workspace → minimum-turn decomposition → sweeps →
//! obstacle-aware transitions → generalized TSP → one coverage path.
//!
//! Each stage is one module with one trait; [`pipeline::plan`] composes them in one
//! visible place. Plain data types live in [`types`].

pub mod cli;
pub mod coverage;
pub mod decompose;
pub mod edge_pass;
pub mod fleet;
pub mod freespace;
pub mod gtsp;
pub mod margin;
pub mod pipeline;
pub mod replan;
pub mod sortie;
pub mod svg;
pub mod sweep;
pub mod timing;
pub mod transition;
pub mod types;
pub mod width;
pub mod workspace;

pub use types::*;
