//! Whole-episode evaluation, one file each:
//!
//! - [`episodes`]: episodes spread over threads, reduced to Table I statistics;
//! - [`prior`]: `actor prior`, the trot prior alone;
//! - `controller.rs`: the evaluated policy (or the prior alone) driving an episode, with
//!   its pushes (`pushes.rs`: when, which way, how hard) and a per-step trace;
//! - [`gait_metrics`]: the gait qualities of one episode as numbers;
//! - [`robustness`]: which push preceded each fall, and the policy's operating point;
//! - [`robustness_suite`]: `actor robustness`, each perturbation alone, a row each;
//! - [`evaluate`](mod@evaluate): `actor eval`, all of the above for a checkpoint or the prior;
//! - [`render`]: `actor render`, one episode filmed to MP4 or GIF (`--command` to follow one);
//! - [`command_grid`]: `actor eval --command-grid`, tracking errors over a grid of commands;
//! - [`gait_classifier`]: which gait of the library the foot contacts match.

pub mod command_grid;
mod controller;
pub mod episodes;
pub mod evaluate;
pub mod gait_classifier;
pub mod gait_metrics;
pub mod prior;
pub mod render;
pub mod robustness;
pub mod robustness_suite;

/// The push schedules, shared with training (`crate::env::pushes`).
pub use crate::env::pushes;

pub use evaluate::{
    EvalOptions, EvalReport, TrainedPolicy, evaluate, evaluate_both, load_policy, resolve,
};
