//! Rollouts for training:
//!
//! - [`collect`]: an actor's E environments stepped in lockstep into one chunk;
//! - [`worker`]: `actor run`, the process that answers each weights version of the
//!   learner with such a chunk;
//! - [`synthetic`]: `actor synth`, the same protocol with ready-made chunks.

pub mod collect;
pub mod synthetic;
pub mod worker;
