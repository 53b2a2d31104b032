//! The MuJoCo Go1 environment and everything that steps it: the rollout worker, evaluation
//! and gait metrics, rendering, and the env benchmark.
pub mod action;
pub mod bench;
pub mod env;
pub mod episodes;
pub mod eval;
pub mod gait_metrics;
pub mod model;
pub mod observation;
pub mod pd;
pub mod render;
pub mod reward;
pub mod worker;
