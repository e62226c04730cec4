//! The simulator's pace per scene: [`ptwl_sim::throughput`], re-exported so
//! the runner reads one module per section.

pub use ptwl_sim::throughput::{Throughput, measure, scene_names};
