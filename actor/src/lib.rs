//! The MuJoCo Go1 environment and everything that steps it: the rollout worker, evaluation
//! and gait metrics, rendering, the env benchmark, and the synthetic sender of
//! `learner bench-ingest`.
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
pub mod rollout;
pub mod synthetic;
pub mod worker;
