//! One simulated Go1 trotting on flat ground. [`Go1Env`] (`go1_env.rs`) resets it and takes
//! the 20 Hz control step; the pieces of that step have a file each:
//!
//! - `model.rs`: loading the MJCF and applying the config's simulation settings;
//! - `mujoco_log.rs`: MuJoCo's warnings through `tracing`, rate-limited;
//! - `action.rs`: policy output Δa to joint targets (the residual law, eq. 14);
//! - `pd.rs`: the PD law, joint targets to clipped motor torques;
//! - [`observation`]: the state vector;
//! - `reward.rs`: the reward, eq. 15.

mod action;
mod go1_env;
mod model;
mod mujoco_log;
pub mod observation;
mod pd;
mod reward;

pub use go1_env::{Go1Env, HOME_HEIGHT, StepOutcome};
pub use model::EnvError;
