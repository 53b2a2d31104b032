//! TRPO, GAE, value fit, supervision and checkpoints.
pub mod adam;
pub mod bench;
pub mod bench_rollout;
pub mod cg;
pub mod fvp;
pub mod gae;
pub mod metrics;
pub mod plot;
pub mod rollout_buffer;
pub mod runner;
pub mod supervisor;
pub mod surrogate;
pub mod tensorboard;
pub mod trpo;
pub mod update;
pub mod value_fit;
