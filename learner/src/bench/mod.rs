//! The `learner bench*` subcommands: the cost of one update ([`update`]), rollout
//! throughput over IPC ([`rollout`]), the learner's ingest capacity ([`ingest`]) and
//! end-to-end training speed against the physics limit ([`train`]).

pub mod ingest;
pub mod rollout;
pub mod train;
pub mod update;
