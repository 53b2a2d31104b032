//! The learner process: the TRPO learner and its update (GAE, value fit, TRPO step), the
//! training loop (collect, update, log, save), actor supervision, checkpoints, metrics,
//! export and benchmarks. It simulates nothing and links no MuJoCo: the actors do that.
//!
//! One folder per layer; each imports only from the layers listed before it:
//!
//! - [`algo`]: the [`algo::Learner`] and its storage, GAE, value fit, Adam, and the TRPO
//!   step ([`algo`]`::trpo`). Knows nothing of processes or files.
//! - [`supervise`]: the actor processes of a run, started, judged and replaced.
//! - [`output`]: what a run and a trained policy leave on disk and on screen: the
//!   progress line, metrics.csv, TensorBoard events, the exported policy.
//! - [`train`]: `learner train`, the [`train::Trainer`] that runs collect → update → log
//!   → save, with its resume state and the run-directory lock.
//! - [`bench`]: the `learner bench*` subcommands.
//!
//! Errors: the components (`algo`, `supervise`, checkpoints, the run lock, metrics and
//! event files) return typed errors (`thiserror` enums naming the file and the problem);
//! the command layer (`train`'s run, `bench`, `export::run`) returns `anyhow::Result` and
//! adds context. Diagnostics go through `tracing` (`common::log`).
pub mod algo;
pub mod bench;
pub mod output;
pub mod supervise;
pub mod train;
