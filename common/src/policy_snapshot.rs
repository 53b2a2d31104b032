//! What it takes to run a trained policy: the experiment config, the flat policy
//! parameters and the observation normalizer. It stands at the front of every training
//! checkpoint, so `actor eval` reads a training checkpoint without knowing the learner's
//! state (see [`crate::checkpoint::load_prefix`]).

use crate::config::Config;
use crate::normalizer::RunningNorm;
use serde::{Deserialize, Serialize};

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
    /// The per-feature σ the actors divide by: exactly what `RunningNorm::normalize_into`
    /// uses, so that actor and learner normalize bit for bit alike.
    pub fn obs_std(norm: &RunningNorm) -> Vec<f64> {
        (0..norm.dim())
            .map(|j| {
                if norm.count() == 0 {
                    1.0
                } else {
                    (norm.var(j) + crate::normalizer::VAR_EPS).sqrt()
                }
            })
            .collect()
    }

    /// The per-feature mean the actors subtract (0 before any data).
    pub fn obs_mean(norm: &RunningNorm) -> Vec<f64> {
        if norm.count() == 0 {
            vec![0.0; norm.dim()]
        } else {
            norm.mean().to_vec()
        }
    }
}
