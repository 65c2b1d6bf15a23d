//! HPM learning: training of the hierarchical proportion models (with burn) and the
//! allocation-free planners that run them in the control loop.
//!
//! - [`kernels`]: f32 inference kernels (dense, MLP, stacked LSTM) on exported weights.
//! - [`gripper`]: gripper events of an episode and the plan's arm-pose error at them.
//! - [`lower_target`]: what the lower MLPs predict (the leader, or its lead over a base).
//! - [`planner`]: the four planners (baseline, learning-, sampling-, playback-based) behind the
//!   [`Planner`](planner::Planner) trait.
//! - [`model`]: model directories (manifest + safetensors), checked loading, planner building.
//! - [`normalise`]: per-channel z-scores.
//! - [`prepare`]: training data preparation (decimation, split, primitive segmentation).
//! - [`roles`]: which demonstrations are target-task and which primitive demonstrations.
//! - `train` (feature `train`, default): training with burn and export to a model directory.
//! - [`synthetic`]: seeded random networks for tests and benchmarks.
//! - [`bench`]: machine limits (peak FMA rate, read bandwidth) for roofline comparisons.
#![deny(missing_docs)]

pub mod bench;
pub mod error;
pub mod gripper;
pub mod kernels;
pub mod lower_target;
pub mod model;
pub mod normalise;
pub mod planner;
pub mod prepare;
pub mod roles;
pub mod synthetic;
#[cfg(feature = "train")]
pub mod train;

pub use error::{LearnError, PlanError};
pub use lower_target::LowerTarget;
pub use planner::{Planner, Proportions};
