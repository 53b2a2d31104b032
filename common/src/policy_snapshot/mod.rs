//! What it takes to run a trained policy: the experiment config, the flat policy
//! parameters and the observation normalizer. It stands at the front of every training
//! checkpoint, so `actor eval` reads a training checkpoint without knowing the learner's
//! state (see [`crate::checkpoint::load_prefix`]).

use crate::checkpoint::{CheckpointError, load_prefix, load_prefix_of_version};
use crate::config::{
    ActorConfig, Config, ConfigError, LearnerConfig, NormConfig, NormUpdate, PolicyConfig,
    PriorConfig, RewardConfig, RunConfig, SimConfig, TrpoConfig, ValueConfig,
};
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

/// Format 3's snapshot: the same but for the config's `actor` section, which it did not
/// have (one environment per actor). Public so that a format-3 training checkpoint can be
/// resumed.
#[derive(Debug, Deserialize)]
pub struct PolicySnapshotV3 {
    config: ConfigV3,
    iteration: u64,
    env_steps: u64,
    policy_params: Vec<f64>,
    obs_norm: RunningNorm,
}

#[derive(Debug, Deserialize)]
struct ConfigV3 {
    sim: SimConfig,
    prior: PriorConfig,
    policy: PolicyConfig,
    reward: RewardConfig,
    trpo: TrpoConfig,
    value: ValueConfig,
    obs_norm: NormConfig,
    run: RunConfig,
}

impl From<PolicySnapshotV3> for PolicySnapshot {
    fn from(s: PolicySnapshotV3) -> Self {
        let c = s.config;
        Self {
            config: Config {
                sim: c.sim,
                prior: c.prior,
                policy: c.policy,
                reward: c.reward,
                trpo: c.trpo,
                value: c.value,
                obs_norm: c.obs_norm,
                run: c.run,
                actor: ActorConfig::default(),
                learner: LearnerConfig::default(),
            },
            iteration: s.iteration,
            env_steps: s.env_steps,
            policy_params: s.policy_params,
            obs_norm: s.obs_norm,
        }
    }
}

/// Format 2's snapshot: the same but for the config's `obs_norm`, which had no `update`
/// (its statistics changed once per batch).
#[derive(Deserialize)]
struct SnapshotV2 {
    config: ConfigV2,
    iteration: u64,
    env_steps: u64,
    policy_params: Vec<f64>,
    obs_norm: RunningNorm,
}

#[derive(Deserialize)]
struct ConfigV2 {
    sim: SimConfig,
    prior: PriorConfig,
    policy: PolicyConfig,
    reward: RewardConfig,
    trpo: TrpoConfig,
    value: ValueConfig,
    obs_norm: NormConfigV2,
    run: RunConfig,
}

#[derive(Deserialize)]
struct NormConfigV2 {
    enabled: bool,
    clip: f64,
}

/// Format 2 read as format 3 (its normalizer changed once per batch), then as today's.
impl From<SnapshotV2> for PolicySnapshot {
    fn from(s: SnapshotV2) -> Self {
        let c = s.config;
        PolicySnapshotV3 {
            config: ConfigV3 {
                sim: c.sim,
                prior: c.prior,
                policy: c.policy,
                reward: c.reward,
                trpo: c.trpo,
                value: c.value,
                obs_norm: NormConfig {
                    enabled: c.obs_norm.enabled,
                    clip: c.obs_norm.clip,
                    update: NormUpdate::PerBatch,
                },
                run: c.run,
            },
            iteration: s.iteration,
            env_steps: s.env_steps,
            policy_params: s.policy_params,
            obs_norm: s.obs_norm,
        }
        .into()
    }
}

impl PolicySnapshot {
    /// The snapshot at the front of a training checkpoint of the current format, of format 3
    /// (whose config is read with `actor.envs = 1`) or of format 2 (read with
    /// `obs_norm.update = "per_batch"` as well, what it did). Not validated: see
    /// [`PolicySnapshot::validate`].
    pub fn load(path: &Path) -> Result<Self, CheckpointError> {
        match load_prefix::<Self>(path) {
            Err(CheckpointError::WrongVersion { found: 3, .. }) => {
                load_prefix_of_version::<PolicySnapshotV3>(path, 3).map(Self::from)
            }
            Err(CheckpointError::WrongVersion { found: 2, .. }) => {
                load_prefix_of_version::<SnapshotV2>(path, 2).map(Self::from)
            }
            other => other,
        }
    }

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
    let snap = PolicySnapshot::load(checkpoint).map_err(|e| e.to_string())?;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::checkpoint::save_atomic_with_version;
    use serde::Serialize;

    /// Format 2's layout, written the way format-2 builds wrote it.
    #[derive(Serialize)]
    struct WriteV2<'a> {
        config: WriteConfigV2<'a>,
        iteration: u64,
        env_steps: u64,
        policy_params: &'a [f64],
        obs_norm: &'a RunningNorm,
    }

    #[derive(Serialize)]
    struct WriteConfigV2<'a> {
        sim: &'a SimConfig,
        prior: &'a PriorConfig,
        policy: &'a PolicyConfig,
        reward: &'a RewardConfig,
        trpo: &'a TrpoConfig,
        value: &'a ValueConfig,
        obs_norm: (bool, f64),
        run: &'a RunConfig,
    }

    #[test]
    fn a_format_3_snapshot_loads_with_one_env_per_actor() {
        #[derive(Serialize)]
        struct WriteV3<'a> {
            config: WriteConfigV3<'a>,
            iteration: u64,
            env_steps: u64,
            policy_params: &'a [f64],
            obs_norm: &'a RunningNorm,
        }
        #[derive(Serialize)]
        struct WriteConfigV3<'a> {
            sim: &'a SimConfig,
            prior: &'a PriorConfig,
            policy: &'a PolicyConfig,
            reward: &'a RewardConfig,
            trpo: &'a TrpoConfig,
            value: &'a ValueConfig,
            obs_norm: &'a NormConfig,
            run: &'a RunConfig,
        }
        let dir = std::env::temp_dir().join(format!("go1trpo-snap-v3-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut c = Config::default();
        c.obs_norm.update = NormUpdate::PerStep;
        let norm = RunningNorm::from_config(c.obs_dim(), &c.obs_norm);
        let params = vec![0.5; 5];
        let v3 = WriteV3 {
            config: WriteConfigV3 {
                sim: &c.sim,
                prior: &c.prior,
                policy: &c.policy,
                reward: &c.reward,
                trpo: &c.trpo,
                value: &c.value,
                obs_norm: &c.obs_norm,
                run: &c.run,
            },
            iteration: 3,
            env_steps: 2400,
            policy_params: &params,
            obs_norm: &norm,
        };
        let path = dir.join("v3.ckpt");
        save_atomic_with_version(&path, &v3, 3).unwrap();
        let snap = PolicySnapshot::load(&path).unwrap();
        assert_eq!(snap.config, c);
        assert_eq!(snap.config.actor.envs, 1);
        assert_eq!((snap.iteration, &snap.policy_params), (3, &params));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_format_2_snapshot_loads_with_per_batch_updates_and_format_1_is_refused() {
        let dir = std::env::temp_dir().join(format!("go1trpo-snap-v2-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let c = Config::default();
        let mut norm = RunningNorm::from_config(c.obs_dim(), &c.obs_norm);
        norm.update(&vec![0.5; c.obs_dim() * 3]);
        let params = vec![0.25; 7];
        let v2 = WriteV2 {
            config: WriteConfigV2 {
                sim: &c.sim,
                prior: &c.prior,
                policy: &c.policy,
                reward: &c.reward,
                trpo: &c.trpo,
                value: &c.value,
                obs_norm: (c.obs_norm.enabled, 4.0),
                run: &c.run,
            },
            iteration: 12,
            env_steps: 9600,
            policy_params: &params,
            obs_norm: &norm,
        };
        let path = dir.join("v2.ckpt");
        save_atomic_with_version(&path, &v2, 2).unwrap();
        let snap = PolicySnapshot::load(&path).unwrap();
        assert_eq!(snap.config.obs_norm.update, NormUpdate::PerBatch);
        assert_eq!(snap.config.obs_norm.clip, 4.0);
        assert_eq!(
            (snap.iteration, snap.env_steps, &snap.policy_params),
            (12, 9600, &params)
        );
        assert_eq!(snap.obs_norm, norm);
        save_atomic_with_version(&path, &v2, 1).unwrap();
        let e = PolicySnapshot::load(&path).unwrap_err().to_string();
        assert!(e.contains("v2.ckpt"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
