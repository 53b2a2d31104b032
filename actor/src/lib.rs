//! The MuJoCo Go1 environment and everything that steps it, one folder per layer:
//!
//! - [`env`](mod@env): one simulated Go1 — model loading, the action mapping (eq. 14), the PD law,
//!   the observation and the reward (eq. 15);
//! - [`rollout`]: the rollout worker of `actor run` (E environments in lockstep writing
//!   chunks for the learner) and the synthetic sender of `actor synth`;
//! - [`eval`]: whole-episode evaluation — the prior baseline, `actor eval` with its pushes
//!   and gait metrics, and `actor render`;
//! - [`bench`](mod@bench): `actor bench`, env speed against bare MuJoCo;
//! - [`host`]: `actor host`, which becomes `go1-bridge host` (actors for a learner on
//!   another host).
//!
//! Imports run one way: `env` uses nothing of this crate; `rollout` and `eval` use `env`;
//! `bench` uses `env` and `rollout`.
//!
//! Errors: the environment and the rollout return typed errors ([`env::EnvError`]; a
//! chunk's collection fails only with its heartbeat's error); the commands (each module's
//! `run`, evaluation, rendering, the benchmark) return `anyhow::Result`. Diagnostics go
//! through `tracing` (`common::log`).
pub mod bench;
pub mod env;
pub mod eval;
pub mod host;
pub mod rollout;
