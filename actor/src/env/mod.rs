//! One simulated Go1 trotting on flat ground (or, with `[perturb.terrain]`, rough ground). [`Go1Env`] (`go1_env.rs`) resets it and takes
//! the 20 Hz control step; the pieces of that step have a file each:
//!
//! - `model.rs`: loading the MJCF and applying the config's simulation settings;
//! - `mujoco_log.rs`: MuJoCo's warnings through `tracing`, rate-limited;
//! - `action.rs`: policy output Δa to joint targets (the residual law, eq. 14);
//! - `pd.rs`: the PD law, joint targets to clipped motor torques;
//! - [`observation`]: the state vector (and the heading-free orientation, ours);
//! - `command.rs`: the velocity command of `[command]` and its redraws (ours);
//! - `reward.rs`: the reward, eq. 15, and the command-tracking reward (ours);
//! - [`pushes`]: push schedules on the trunk (evaluation and training);
//! - `randomization.rs`: the per-episode draw of `[perturb]` and applying it to the model;
//! - `obs_noise.rs`: observation noise of `[perturb.obs_noise]`;
//! - `training_pushes.rs`: the training pushes of `[perturb.pushes]`, sized by the curriculum;
//! - `terrain.rs`: the rough ground of `[perturb.terrain]`, a heightfield drawn at every reset.

mod action;
mod command;
#[cfg(test)]
mod gait_reward_tests;
mod go1_env;
mod model;
mod mujoco_log;
mod obs_noise;
pub mod observation;
#[cfg(test)]
mod orientation_tests;
mod pd;
#[cfg(test)]
mod perturbed_env_tests;
pub mod pushes;
mod randomization;
mod reward;
mod terrain;
#[cfg(test)]
mod terrain_tests;
mod training_pushes;

pub use go1_env::{Go1Env, HOME_HEIGHT, StepOutcome};
pub use model::EnvError;
pub use randomization::EpisodeDraw;
