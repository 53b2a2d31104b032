//! Shared pieces: config, the robot's numbers, trot prior, networks, observation
//! normalization, statistics, messages, checkpoints, the metrics.csv row, the learning-curve
//! data and (feature `plot`) every picture.
#![forbid(unsafe_code)]
pub mod checkpoint;
pub mod command;
pub mod config;
pub mod curves;
pub mod gait;
pub mod gaussian;
pub mod go1;
pub mod log;
pub mod metrics;
pub mod mlp;
pub mod msg;
pub mod normalizer;
pub mod perturb;
#[cfg(feature = "plot")]
pub mod plot;
pub mod policy_snapshot;
pub mod prior;
pub mod private;
pub mod stats;
pub mod transport;
