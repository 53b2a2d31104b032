//! What it takes to run a trained policy: the experiment config, the flat policy
//! parameters and the observation normalizer. It stands at the front of every training
//! checkpoint, so `actor eval` reads a training checkpoint without knowing the learner's
//! state (see [`crate::checkpoint::load_prefix`]).

use crate::config::{Config, ConfigError};
use crate::gaussian::GaussianPolicy;
use crate::msg::mlp_param_count;
use crate::normalizer::RunningNorm;
use serde::{Deserialize, Serialize};
use std::path::Path;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicySnapshot {
    pub config: Config,
    /// Completed TRPO iterations when the snapshot was taken.
    pub iteration: u64,
    /// Environment steps used for training so far.
    pub env_steps: u64,
    /// Mean-MLP parameters then log σ (see `gaussian`).
    pub policy_params: Vec<f64>,
    pub obs_norm: RunningNorm,
}

impl PolicySnapshot {
    /// Checks a snapshot read from `file` (a checkpoint that passed its checksum): the
    /// embedded config by the rules of a config file, then the policy parameters and the
    /// normalizer against the sizes that config gives. The config comes first: the sizes
    /// are meaningless, and building networks may fail, before it is known to be valid.
    pub fn validate(&self, file: &Path) -> Result<(), String> {
        let at = |what: String| format!("checkpoint {}: {what}", file.display());
        self.config.validate(file).map_err(|e| match e {
            ConfigError::Invalid { key, message, .. } => {
                at(format!("embedded config: key `{key}`: {message}"))
            }
            other => at(format!("embedded config: {other}")),
        })?;
        let cfg = &self.config;
        let (obs, act) = (cfg.obs_dim(), cfg.act_dim());
        let mut sizes = vec![obs];
        sizes.extend(&cfg.policy.hidden);
        sizes.push(act);
        let need = mlp_param_count(&sizes) + act;
        if self.policy_params.len() != need {
            return Err(at(format!(
                "{} policy parameters, the config's network {sizes:?} with {act} log σ has {need}",
                self.policy_params.len()
            )));
        }
        if self.policy_params.iter().any(|p| !p.is_finite()) {
            return Err(at("policy parameters are not all finite".into()));
        }
        self.obs_norm.check(obs, &cfg.obs_norm).map_err(at)
    }
}

/// A trained policy ready to act: network, flat parameters and the normalizer statistics the
/// actors used during training.
pub struct TrainedPolicy {
    pub policy: GaussianPolicy,
    pub params: Vec<f64>,
    pub obs_mean: Vec<f64>,
    pub obs_std: Vec<f64>,
    /// Training iterations and env steps behind the snapshot.
    pub iteration: u64,
    pub env_steps: u64,
}

/// Read the policy snapshot at the front of a training checkpoint: its config and policy.
pub fn load_policy(checkpoint: &Path) -> Result<(Config, TrainedPolicy), String> {
    let snap: PolicySnapshot =
        crate::checkpoint::load_prefix(checkpoint).map_err(|e| e.to_string())?;
    snap.validate(checkpoint)?;
    let cfg = snap.config;
    let policy = GaussianPolicy::from_config(cfg.obs_dim(), cfg.act_dim(), &cfg.policy);
    if snap.policy_params.len() != policy.num_params() {
        return Err(format!(
            "checkpoint {}: {} policy parameters, but its config's network has {}",
            checkpoint.display(),
            snap.policy_params.len(),
            policy.num_params()
        ));
    }
    let obs_mean = snap.obs_norm.shipped_mean();
    let obs_std = snap.obs_norm.shipped_std();
    if obs_mean.len() != cfg.obs_dim() {
        return Err(format!(
            "checkpoint {}: normalizer of dimension {}, observation of {}",
            checkpoint.display(),
            obs_mean.len(),
            cfg.obs_dim()
        ));
    }
    Ok((
        cfg,
        TrainedPolicy {
            policy,
            params: snap.policy_params,
            obs_mean,
            obs_std,
            iteration: snap.iteration,
            env_steps: snap.env_steps,
        },
    ))
}
