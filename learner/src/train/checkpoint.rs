//! A training checkpoint ([`TrainCheckpoint`]): the policy snapshot, the learner's state
//! and the run's counters, written atomically by the "save" step and read back (current
//! format, or formats 3 and 4 converted) for a resume. Its content is validated on load: the file format
//! (magic, version, length, CRC) only proves that the bytes are the ones written; a
//! checkpoint written by another build, or edited and re-checksummed, can still carry a
//! config that a config file would be refused for, or state vectors that do not fit the
//! networks. Everything is checked here before any network is built from it.

use crate::algo::adam::AdamStateError;
use crate::algo::{Learner, LearnerState};
use crate::train::progress::Progress;
use common::checkpoint::{self, CheckpointError};
use common::config::Config;
use common::msg::mlp_param_count;
use common::policy_snapshot::{PolicySnapshot, SnapshotError};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A training checkpoint. The policy snapshot comes first so that `actor eval` can
/// read it alone.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainCheckpoint {
    pub policy: PolicySnapshot,
    pub learner: LearnerState,
    pub progress: Progress,
}

impl TrainCheckpoint {
    /// The checkpoint of a run of `cfg` at `progress`.
    pub(crate) fn of(cfg: &Config, learner: &Learner, progress: &Progress) -> Self {
        Self {
            policy: PolicySnapshot {
                config: cfg.clone(),
                iteration: progress.iteration,
                env_steps: progress.env_steps,
                policy_params: learner.state.policy_params.clone(),
                obs_norm: learner.state.obs_norm.clone(),
            },
            learner: learner.state.clone(),
            progress: progress.clone(),
        }
    }
}

/// The "save" step: write the checkpoint atomically (temporary file, fsync, rename).
pub(crate) fn save(
    path: &Path,
    cfg: &Config,
    learner: &Learner,
    progress: &Progress,
) -> Result<(), CheckpointError> {
    checkpoint::save_atomic(path, &TrainCheckpoint::of(cfg, learner, progress))
}

/// Why a training checkpoint was refused; every variant names the file.
#[derive(Debug, thiserror::Error)]
pub(crate) enum TrainCheckpointError {
    /// Unreadable, corrupt, or its policy snapshot invalid.
    #[error(transparent)]
    Snapshot(#[from] SnapshotError),
    #[error("checkpoint {}: {problem}", file.display())]
    Learner {
        file: PathBuf,
        problem: LearnerProblem,
    },
}

/// What is wrong with the learner state of a checkpoint.
#[derive(Debug, thiserror::Error)]
pub(crate) enum LearnerProblem {
    #[error("policy snapshot and learner state disagree")]
    Disagree,
    #[error("{got} value-net parameters, the config's network {sizes:?} has {need}")]
    ValueParams {
        got: usize,
        sizes: Vec<usize>,
        need: usize,
    },
    #[error("value-net parameters are not all finite")]
    ValueNonFinite,
    #[error(transparent)]
    Adam(#[from] AdamStateError),
    #[error(
        "iteration counts disagree (learner {learner}, policy snapshot {policy}, progress {progress})"
    )]
    Iterations {
        learner: u64,
        policy: u64,
        progress: u64,
    },
    #[error("env step counts disagree (policy snapshot {policy}, progress {progress})")]
    EnvSteps { policy: u64, progress: u64 },
}

/// Load a training checkpoint (of the current format, or of formats 3 and 4, their config
/// converted: see `PolicySnapshot::load_with`) and validate its content ([`validate`]).
pub(crate) fn load_checkpoint(path: &Path) -> Result<TrainCheckpoint, TrainCheckpointError> {
    let (policy, (learner, progress)) =
        PolicySnapshot::load_with::<(LearnerState, Progress)>(path).map_err(SnapshotError::from)?;
    let ck = TrainCheckpoint {
        policy,
        learner,
        progress,
    };
    validate(path, &ck)?;
    Ok(ck)
}

/// Checks `ck`, read from `path`: the policy snapshot (embedded config by the config-file
/// rules, policy parameters, normalizer), then the learner state (value parameters, Adam
/// moments, normalizer) against the sizes the config gives, and the counters against
/// each other. Errors name the file and the problem.
fn validate(path: &Path, ck: &TrainCheckpoint) -> Result<(), TrainCheckpointError> {
    ck.policy.validate(path)?;
    learner_problem(ck).map_err(|problem| TrainCheckpointError::Learner {
        file: path.to_path_buf(),
        problem,
    })
}

/// The learner state's checks of [`validate`].
fn learner_problem(ck: &TrainCheckpoint) -> Result<(), LearnerProblem> {
    let cfg = &ck.policy.config;
    let st = &ck.learner;
    if st.policy_params != ck.policy.policy_params || st.obs_norm != ck.policy.obs_norm {
        return Err(LearnerProblem::Disagree);
    }
    let mut sizes = vec![cfg.obs_dim()];
    sizes.extend(&cfg.value.hidden);
    sizes.push(1);
    let need = mlp_param_count(&sizes);
    if st.value_params.len() != need {
        return Err(LearnerProblem::ValueParams {
            got: st.value_params.len(),
            sizes,
            need,
        });
    }
    if st.value_params.iter().any(|p| !p.is_finite()) {
        return Err(LearnerProblem::ValueNonFinite);
    }
    st.value_adam.check(need)?;
    let p = &ck.progress;
    if st.iteration != p.iteration || ck.policy.iteration != p.iteration {
        return Err(LearnerProblem::Iterations {
            learner: st.iteration,
            policy: ck.policy.iteration,
            progress: p.iteration,
        });
    }
    if ck.policy.env_steps != p.env_steps {
        return Err(LearnerProblem::EnvSteps {
            policy: ck.policy.env_steps,
            progress: p.env_steps,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::checkpoint::save_atomic;

    fn good() -> TrainCheckpoint {
        let mut cfg = Config::default();
        cfg.policy.hidden = vec![8];
        cfg.value.hidden = vec![6, 5];
        let l = Learner::new(&cfg);
        TrainCheckpoint {
            policy: PolicySnapshot {
                config: cfg,
                iteration: 0,
                env_steps: 0,
                policy_params: l.state.policy_params.clone(),
                obs_norm: l.state.obs_norm.clone(),
            },
            learner: l.state,
            progress: Progress::default(),
        }
    }

    /// Writes `ck` as a well-formed checkpoint file (correct magic, version, length and
    /// CRC) and loads it back the way `learner train --resume` does.
    fn load_crafted(tag: &str, ck: &TrainCheckpoint) -> Result<TrainCheckpoint, String> {
        let dir = std::env::temp_dir().join(format!("go1trpo-ckcheck-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(format!("{tag}.ckpt"));
        save_atomic(&path, ck).unwrap();
        // the file itself is fine: it decodes as a checkpoint
        common::checkpoint::load::<TrainCheckpoint>(&path).unwrap();
        let r = load_checkpoint(&path).map_err(|e| e.to_string());
        std::fs::remove_file(&path).ok();
        r
    }

    fn refused(tag: &str, ck: TrainCheckpoint, words: &[&str]) {
        let e = load_crafted(tag, &ck).expect_err(tag);
        assert!(e.contains(&format!("{tag}.ckpt")), "{tag}: {e}");
        for w in words {
            assert!(e.contains(w), "{tag}: {e:?} lacks {w:?}");
        }
    }

    #[test]
    fn a_well_formed_checkpoint_loads() {
        let ck = good();
        assert_eq!(load_crafted("good", &ck).unwrap(), ck);
    }

    #[test]
    fn crafted_checkpoints_with_a_bad_config_are_refused() {
        let mut ck = good();
        ck.policy.config.run.checkpoint_every = 0;
        refused("every0", ck, &["embedded config", "run.checkpoint_every"]);
        let mut ck = good();
        ck.policy.config.policy.hidden = vec![8, 0];
        refused("hidden0", ck, &["embedded config", "policy.hidden"]);
        let mut ck = good();
        ck.policy.config.value.hidden = vec![];
        refused("vhidden", ck, &["embedded config", "value.hidden"]);
        let mut ck = good();
        ck.policy.config.trpo.max_kl = f64::NAN;
        refused("maxkl", ck, &["trpo.max_kl"]);
        let mut ck = good();
        ck.policy.config.trpo.gamma = 1.5;
        refused("gamma", ck, &["trpo.gamma"]);
    }

    #[test]
    fn crafted_checkpoints_with_wrong_lengths_are_refused() {
        // policy parameters (both copies, so only the length is wrong)
        let mut ck = good();
        ck.policy.policy_params.pop();
        ck.learner.policy_params.pop();
        refused("policy", ck, &["policy parameters"]);
        // a network that does not fit the config: snapshot and state from other sizes
        let mut ck = good();
        ck.policy.config.policy.hidden = vec![9];
        refused("arch", ck, &["policy parameters"]);
        // value net
        let mut ck = good();
        ck.learner.value_params.push(0.0);
        refused("value", ck, &["value-net parameters"]);
        // Adam moments: the value net and its optimizer state from a larger network
        let mut ck = good();
        let mut other = ck.policy.config.clone();
        other.value.hidden = vec![7, 5];
        ck.learner.value_adam = Learner::new(&other).state.value_adam;
        refused("adam", ck, &["Adam moments"]);
        // normalizer of another observation size (both copies)
        let mut ck = good();
        let mut other = ck.policy.config.clone();
        other.policy.phase_in_state = true;
        let norm = Learner::new(&other).state.obs_norm;
        ck.policy.obs_norm = norm.clone();
        ck.learner.obs_norm = norm;
        refused("norm", ck, &["observation normalizer"]);
        // counters
        let mut ck = good();
        ck.progress.iteration = 3;
        refused("iter", ck, &["iteration counts"]);
        // non-finite parameters
        let mut ck = good();
        ck.learner.value_params[0] = f64::INFINITY;
        refused("inf", ck, &["not all finite"]);
    }
}
