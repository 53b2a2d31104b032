//! What it takes to run a trained policy: the experiment config, the flat policy
//! parameters and the observation normalizer. It stands at the front of every training
//! checkpoint, so `actor eval` reads a training checkpoint without knowing the learner's
//! state (see [`crate::checkpoint::load_prefix`]).
//!
//! Modules: `config_text` (the config as TOML text, how format 5 stores it), `legacy` (the
//! config of formats 2 to 4, stored as bincode, and its conversion).

use crate::checkpoint::{
    self, CheckpointError, load_prefix, load_prefix_of_version, load_with_version,
};
use crate::config::{Config, ConfigError};
use crate::gaussian::GaussianPolicy;
use crate::msg::mlp_param_count;
use crate::normalizer::{NormError, RunningNorm};
use legacy::LegacySnapshot;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

mod config_text;
mod legacy;

/// The config, stored as the TOML text of a config file (see `config_text`), and what it
/// takes to act with the policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicySnapshot {
    #[serde(with = "config_text")]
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
    /// The snapshot at the front of a checkpoint of the current format or of formats 2 to 4
    /// (their config converted by the `legacy` module: format 3 is read with
    /// `actor.envs = 1`, format 2 with `obs_norm.update = "per_batch"` as well, what they
    /// did). Not validated: see [`PolicySnapshot::validate`].
    pub fn load(path: &Path) -> Result<Self, CheckpointError> {
        match load_prefix::<Self>(path) {
            Err(CheckpointError::WrongVersion { found: 4, .. }) => {
                load_prefix_of_version::<LegacySnapshot<4>>(path, 4).map(Self::from)
            }
            Err(CheckpointError::WrongVersion { found: 3, .. }) => {
                load_prefix_of_version::<LegacySnapshot<3>>(path, 3).map(Self::from)
            }
            Err(CheckpointError::WrongVersion { found: 2, .. }) => {
                load_prefix_of_version::<LegacySnapshot<2>>(path, 2).map(Self::from)
            }
            other => other,
        }
    }

    /// A whole checkpoint whose payload is a snapshot followed by an `R` (a training
    /// checkpoint: the learner's state and counters), of the current format or of formats
    /// 3 and 4, their config converted as in [`PolicySnapshot::load`]. Not validated.
    pub fn load_with<R: DeserializeOwned>(path: &Path) -> Result<(Self, R), CheckpointError> {
        fn old<const V: u32, R: DeserializeOwned>(
            path: &Path,
        ) -> Result<(PolicySnapshot, R), CheckpointError> {
            load_with_version::<(LegacySnapshot<V>, R)>(path, V).map(|(s, r)| (s.into(), r))
        }
        match checkpoint::load::<(Self, R)>(path) {
            Err(CheckpointError::WrongVersion { found: 4, .. }) => old::<4, R>(path),
            Err(CheckpointError::WrongVersion { found: 3, .. }) => old::<3, R>(path),
            other => other,
        }
    }

    /// Checks a snapshot read from `file` (a checkpoint that passed its checksum): the
    /// embedded config by the rules of a config file, then the policy parameters and the
    /// normalizer against the sizes that config gives. The config comes first: the sizes
    /// are meaningless, and building networks may fail, before it is known to be valid.
    pub fn validate(&self, file: &Path) -> Result<(), SnapshotError> {
        let file = file.to_path_buf();
        self.config.validate(&file).map_err(|e| match e {
            ConfigError::Invalid { key, message, .. } => SnapshotError::ConfigKey {
                file: file.clone(),
                key,
                message,
            },
            source => SnapshotError::Config {
                file: file.clone(),
                source,
            },
        })?;
        let cfg = &self.config;
        let (obs, act) = (cfg.obs_dim(), cfg.act_dim());
        let mut sizes = vec![obs];
        sizes.extend(&cfg.policy.hidden);
        sizes.push(act);
        let need = mlp_param_count(&sizes) + act;
        if self.policy_params.len() != need {
            return Err(SnapshotError::ParamCount {
                file,
                got: self.policy_params.len(),
                sizes,
                act,
                need,
            });
        }
        if self.policy_params.iter().any(|p| !p.is_finite()) {
            return Err(SnapshotError::NonFinite { file });
        }
        self.obs_norm
            .check(obs, &cfg.obs_norm)
            .map_err(|source| SnapshotError::Normalizer { file, source })
    }
}

/// Why the policy snapshot of a checkpoint was refused; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum SnapshotError {
    /// Unreadable, corrupt or of an unknown format (the message names the file).
    #[error(transparent)]
    Read(#[from] CheckpointError),
    #[error("checkpoint {}: embedded config: key `{key}`: {message}", file.display())]
    ConfigKey {
        file: PathBuf,
        key: String,
        message: String,
    },
    #[error("checkpoint {}: embedded config: {source}", file.display())]
    Config { file: PathBuf, source: ConfigError },
    #[error(
        "checkpoint {}: {got} policy parameters, the config's network {sizes:?} with {act} log σ has {need}",
        file.display()
    )]
    ParamCount {
        file: PathBuf,
        got: usize,
        sizes: Vec<usize>,
        act: usize,
        need: usize,
    },
    #[error("checkpoint {}: policy parameters are not all finite", file.display())]
    NonFinite { file: PathBuf },
    #[error("checkpoint {}: {source}", file.display())]
    Normalizer { file: PathBuf, source: NormError },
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
pub fn load_policy(checkpoint: &Path) -> Result<(Config, TrainedPolicy), SnapshotError> {
    let snap = PolicySnapshot::load(checkpoint)?;
    snap.validate(checkpoint)?;
    let cfg = snap.config;
    let policy = GaussianPolicy::from_config(cfg.obs_dim(), cfg.act_dim(), &cfg.policy);
    // `validate` checked both sizes against the config; the network built from it agrees
    debug_assert_eq!(snap.policy_params.len(), policy.num_params());
    let obs_mean = snap.obs_norm.shipped_mean();
    let obs_std = snap.obs_norm.shipped_std();
    debug_assert_eq!(obs_mean.len(), cfg.obs_dim());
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
    use crate::checkpoint::{FORMAT_VERSION, save_atomic, save_atomic_with_version};
    use crate::config::{ActionMode, ContactModel, NetInit, NormUpdate, Precision, workspace_root};

    fn scratch(tag: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("go1trpo-snap-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    /// A config with every value away from its default (and floats that print long).
    fn unusual() -> Config {
        let mut c = Config::default();
        c.sim.model = "assets/go1/other scene \"x\".xml".into();
        c.sim.timestep = 0.0025;
        c.sim.frame_skip = 20;
        c.sim.episode_steps = 777;
        c.sim.kp = 21.5;
        c.sim.kd = 0.1 + 0.2;
        c.sim.gravity = 9.80665;
        c.sim.friction = 1.0 / 3.0;
        c.sim.contact = ContactModel::EllipticHighImpratio;
        c.sim.solver_iterations = 7;
        c.sim.reset_noise = 1e-300;
        c.prior.frequency = 1.25;
        c.prior.a_hip = -0.0;
        c.prior.psi_calf = std::f64::consts::E;
        c.prior.neutral = [0.1, -0.2, 1e-17];
        c.prior.abduction_sign = [1.0, -1.0, 1.0, -1.0];
        c.policy.mode = ActionMode::VanillaTanh;
        c.policy.alpha = 0.35;
        c.policy.hidden = vec![64, 32, 16];
        c.policy.init_log_std = (0.3f64).ln();
        c.policy.phase_in_state = true;
        c.policy.init = NetInit::Orthogonal;
        c.reward.velocity_weight = 2.5;
        c.reward.target_velocity = 0.9;
        c.reward.velocity_sigma = 0.25;
        c.reward.alive_bonus = 0.0;
        c.trpo.max_kl = 0.02;
        c.trpo.gamma = 0.995;
        c.trpo.lambda = 0.97;
        c.trpo.cg_iterations = 15;
        c.trpo.cg_damping = 0.05;
        c.trpo.line_search_steps = 12;
        c.trpo.batch_steps = 1600;
        c.trpo.iterations = 123;
        c.trpo.normalize_advantages = false;
        c.trpo.fisher_subsample = 1;
        c.trpo.kl_mean_over_action_dims = true;
        c.trpo.line_search_shrink = 0.8;
        c.value.hidden = vec![30, 30];
        c.value.learning_rate = 1e-3;
        c.value.epochs = 3;
        c.value.minibatch = 128;
        c.value.init = NetInit::Orthogonal;
        c.obs_norm.enabled = false;
        c.obs_norm.clip = 10.0;
        c.obs_norm.update = NormUpdate::PerStep;
        c.run.seed = i64::MAX as u64;
        c.run.checkpoint_every = 3;
        c.actor.envs = 8;
        c.learner.value_fit_precision = Precision::F32;
        c
    }

    fn snapshot(config: Config) -> PolicySnapshot {
        let mut obs_norm = RunningNorm::from_config(config.obs_dim(), &config.obs_norm);
        obs_norm.update(&vec![0.5; config.obs_dim() * 3]);
        PolicySnapshot {
            config,
            iteration: 12,
            env_steps: 9600,
            policy_params: vec![0.25, -1e-310, 3.5],
            obs_norm,
        }
    }

    #[test]
    fn a_snapshot_written_and_read_back_is_the_same() {
        let dir = scratch("rt");
        let path = dir.join("rt.ckpt");
        for cfg in [Config::default(), unusual()] {
            let snap = snapshot(cfg);
            save_atomic(&path, &snap).unwrap();
            assert_eq!(PolicySnapshot::load(&path).unwrap(), snap);
            let (back, rest) = PolicySnapshot::load_with::<()>(&path).unwrap();
            assert_eq!((back, rest), (snap, ()));
        }
        // the config is stored as the text of a config file
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(bytes[8..12], FORMAT_VERSION.to_le_bytes());
        let text = config_text::to_text(&unusual()).unwrap();
        assert!(
            text.contains("[trpo]") && text.contains("line_search_shrink = 0.8"),
            "{text}"
        );
        assert!(bytes.windows(text.len()).any(|w| w == text.as_bytes()));
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// A format-5 snapshot with the config text `text`.
    fn with_config_text(path: &Path, text: &str) {
        #[derive(Serialize)]
        struct Raw<'a> {
            config: &'a str,
            iteration: u64,
            env_steps: u64,
            policy_params: Vec<f64>,
            obs_norm: RunningNorm,
        }
        let s = snapshot(Config::default());
        let raw = Raw {
            config: text,
            iteration: s.iteration,
            env_steps: s.env_steps,
            policy_params: s.policy_params,
            obs_norm: s.obs_norm,
        };
        save_atomic(path, &raw).unwrap();
    }

    #[test]
    fn a_corrupt_config_text_is_refused_with_the_file_and_the_problem() {
        let dir = scratch("bad-toml");
        let path = dir.join("bad.ckpt");
        for (text, problem) in [
            ("[trpo\nmax_kl = 0.01\n", "TOML parse error"),
            ("[trpo]\nmax_kl = \"small\"\n", "max_kl"),
            ("[trpo]\nmax_kll = 0.01\n", "max_kll"),
            ("[nonsense]\n", "nonsense"),
        ] {
            with_config_text(&path, text);
            let e = PolicySnapshot::load(&path).unwrap_err().to_string();
            assert!(
                e.contains("bad.ckpt") && e.contains("embedded config") && e.contains(problem),
                "{text:?}: {e}"
            );
            let e = load_policy(&path).err().unwrap().to_string();
            assert!(e.contains("bad.ckpt") && e.contains(problem), "{e}");
        }
        // keys left out take their defaults, as in a config file
        with_config_text(&path, "[trpo]\nmax_kl = 0.02\n");
        let snap = PolicySnapshot::load(&path).unwrap();
        let mut c = Config::default();
        c.trpo.max_kl = 0.02;
        assert_eq!(snap.config, c);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_format_4_snapshot_converts_every_key() {
        // format 4 stored the config structs of its day as bincode
        #[derive(Serialize)]
        struct WriteV4<'a> {
            config: legacy::WriteLegacy<'a>,
            iteration: u64,
            env_steps: u64,
            policy_params: &'a [f64],
            obs_norm: &'a RunningNorm,
            learner: (u64, String),
        }
        let dir = scratch("v4");
        let path = dir.join("v4.ckpt");
        for cfg in [Config::default(), unusual()] {
            let s = snapshot(cfg);
            let v4 = WriteV4 {
                config: legacy::WriteLegacy(4, &s.config),
                iteration: s.iteration,
                env_steps: s.env_steps,
                policy_params: &s.policy_params,
                obs_norm: &s.obs_norm,
                learner: (7, "rest".into()),
            };
            save_atomic_with_version(&path, &v4, 4).unwrap();
            assert_eq!(PolicySnapshot::load(&path).unwrap(), s);
            let (back, rest) = PolicySnapshot::load_with::<(u64, String)>(&path).unwrap();
            assert_eq!((back, rest), (s, (7, "rest".into())));
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_committed_checkpoints_load_and_validate() {
        let mut found = Vec::new();
        let mut dirs = vec![workspace_root().join("results")];
        while let Some(d) = dirs.pop() {
            for e in std::fs::read_dir(&d).unwrap() {
                let p = e.unwrap().path();
                if p.is_dir() {
                    dirs.push(p);
                } else if p.extension().is_some_and(|x| x == "ckpt") {
                    found.push(p);
                }
            }
        }
        assert!(!found.is_empty());
        for p in found {
            let snap = PolicySnapshot::load(&p).unwrap_or_else(|e| panic!("{e}"));
            snap.validate(&p).unwrap_or_else(|e| panic!("{e}"));
            // and they convert to a config that a format-5 checkpoint keeps as it is
            let text = config_text::to_text(&snap.config).unwrap();
            assert_eq!(
                config_text::from_text(&text).unwrap(),
                snap.config,
                "{}",
                p.display()
            );
        }
    }
    /// Format 2's layout, written the way format-2 builds wrote it.
    #[derive(Serialize)]
    struct WriteV2<'a> {
        config: legacy::WriteLegacy<'a>,
        iteration: u64,
        env_steps: u64,
        policy_params: &'a [f64],
        obs_norm: &'a RunningNorm,
    }

    #[test]
    fn a_format_3_snapshot_loads_with_one_env_per_actor() {
        #[derive(Serialize)]
        struct WriteV3<'a> {
            config: legacy::WriteLegacy<'a>,
            iteration: u64,
            env_steps: u64,
            policy_params: &'a [f64],
            obs_norm: &'a RunningNorm,
        }
        let dir = std::env::temp_dir().join(format!("go1trpo-snap-v3-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut c = Config::default();
        c.obs_norm.update = NormUpdate::PerStep;
        let norm = RunningNorm::from_config(c.obs_dim(), &c.obs_norm);
        let params = vec![0.5; 5];
        let v3 = WriteV3 {
            config: legacy::WriteLegacy(3, &c),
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
        let mut c = Config::default();
        c.obs_norm.clip = 4.0;
        let mut norm = RunningNorm::from_config(c.obs_dim(), &c.obs_norm);
        norm.update(&vec![0.5; c.obs_dim() * 3]);
        let params = vec![0.25; 7];
        let v2 = WriteV2 {
            config: legacy::WriteLegacy(2, &c),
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
