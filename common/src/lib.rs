//! Shared pieces: config, trot prior, networks, messages and checkpoints.
pub mod config;
pub mod msg;
pub mod mlp;
pub mod checkpoint;
pub mod normalizer;
pub mod gaussian;
