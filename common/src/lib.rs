//! Shared pieces: config, trot prior, networks, messages and checkpoints.
pub mod checkpoint;
pub mod config;
pub mod gaussian;
pub mod mlp;
pub mod msg;
pub mod normalizer;
pub mod policy_snapshot;
pub mod prior;
pub mod transport;
