//! The MuJoCo Go1 environment and the rollout worker.
pub mod gait_metrics;
pub mod plots;
