//! The MuJoCo Go1 environment and the rollout worker.
pub mod action;
pub mod bench;
pub mod env;
pub mod episodes;
pub mod eval;
pub mod gait_metrics;
pub mod model;
pub mod observation;
pub mod pd;
pub mod plots;
pub mod render;
pub mod reward;
pub mod worker;
