//! What a training run carries from iteration to iteration and across a resume: the
//! counters ([`Progress`]), the checkpoint that holds them with the learner's state
//! ([`TrainCheckpoint`]), how a run starts (fresh or resumed, refused before anything is
//! touched) and the "save" step of the loop.

use crate::algorithm::{Learner, LearnerState};
use crate::episode_window::EpisodeWindow;
use crate::rollout_buffer::RolloutBuffer;
use common::checkpoint;
use common::config::Config;
use common::policy_snapshot::PolicySnapshot;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Counters that survive a resume.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    pub iteration: u64,
    pub env_steps: u64,
    pub policy_version: u64,
    pub wall_time_s: f64,
    pub actor_seed_next: u64,
    pub actor_restarts: u64,
    pub actors_lost: u64,
    /// Lost children that were killed and replaced (part of `actors_lost`).
    pub actors_killed: u64,
    /// Shares of lost actors asked again from the others.
    pub shares_reassigned: u64,
    pub stale_chunks_dropped: u64,
    pub malformed_chunks_dropped: u64,
    /// The most recent finished episodes.
    pub recent_episodes: EpisodeWindow,
}

impl Progress {
    /// The counters of a fresh run of `cfg`.
    pub fn fresh(cfg: &Config) -> Self {
        Self {
            actor_seed_next: cfg.run.seed.wrapping_mul(1000).wrapping_add(1),
            ..Default::default()
        }
    }

    /// One more iteration done on `batch`: its steps counted, its finished episodes added
    /// to the window of the training curve.
    pub fn record_iteration(&mut self, batch: &RolloutBuffer) {
        self.iteration += 1;
        self.env_steps += batch.len() as u64;
        for e in &batch.episodes {
            self.recent_episodes.push(e);
        }
    }
}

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
    pub fn of(cfg: &Config, learner: &Learner, progress: &Progress) -> Self {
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
pub fn save(
    path: &Path,
    cfg: &Config,
    learner: &Learner,
    progress: &Progress,
) -> Result<(), String> {
    checkpoint::save_atomic(path, &TrainCheckpoint::of(cfg, learner, progress))
        .map_err(|e| e.to_string())
}

/// Load a training checkpoint (of the current format, or of formats 3 and 4, their config
/// converted: see `PolicySnapshot::load_with`) and validate its content (see
/// `checkpoint_check`).
pub fn load_checkpoint(path: &Path) -> Result<TrainCheckpoint, String> {
    let (policy, (learner, progress)) =
        PolicySnapshot::load_with::<(LearnerState, Progress)>(path).map_err(|e| e.to_string())?;
    let ck = TrainCheckpoint {
        policy,
        learner,
        progress,
    };
    crate::checkpoint_check::validate(path, &ck)?;
    Ok(ck)
}

/// Config, learner and counters a run starts from: those of `ckpt_path` when resuming (the
/// policy versions continue from a new block, see [`resumed_version`]), else a fresh
/// learner for the config at `config` with `seed` as its run seed. Refuses a resume
/// without a checkpoint and a fresh run over one, before anything is written.
pub fn start(
    ckpt_path: &Path,
    resume: bool,
    config: Option<&Path>,
    seed: Option<u64>,
) -> Result<(Config, Learner, Progress), String> {
    if resume {
        if !ckpt_path.exists() {
            return Err(format!(
                "--resume: no checkpoint at {}",
                ckpt_path.display()
            ));
        }
        let ck = load_checkpoint(ckpt_path)?;
        let cfg = ck.policy.config.clone();
        let learner = Learner::from_state(&cfg, ck.learner)
            .map_err(|e| format!("checkpoint {}: {e}", ckpt_path.display()))?;
        let mut progress = ck.progress;
        progress.policy_version = resumed_version(progress.policy_version);
        Ok((cfg, learner, progress))
    } else {
        let path = config.ok_or("--config is required")?;
        let mut cfg = Config::load(path).map_err(|e| e.to_string())?;
        if let Some(s) = seed {
            cfg.run.seed = s;
        }
        if ckpt_path.exists() {
            return Err(format!(
                "{} already holds a checkpoint: pass --resume to continue it, or choose another --run-dir",
                ckpt_path.parent().unwrap_or(Path::new(".")).display()
            ));
        }
        let learner = Learner::new(&cfg);
        Ok((cfg.clone(), learner, Progress::fresh(&cfg)))
    }
}

/// The first policy version of a resumed learner: the start of the next block of 2³²
/// versions. A learner killed with -9 may have published versions past its last
/// checkpoint, with parameters the resumed one never had; their chunks (from an actor
/// that was stopped meanwhile, say) then fall below the new versions and are stale.
pub fn resumed_version(checkpointed: u64) -> u64 {
    ((checkpointed >> 32) + 1) << 32
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::config::workspace_root;
    use std::path::PathBuf;

    fn scratch(tag: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("go1trpo-train-state-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn config_file() -> PathBuf {
        workspace_root().join("configs/residual_trpo.toml")
    }

    #[test]
    fn a_format_3_checkpoint_resumes_with_one_env_per_actor() {
        use common::config::{
            NormConfig, PolicyConfig, PriorConfig, RewardConfig, RunConfig, SimConfig, TrpoConfig,
            ValueConfig,
        };
        use common::normalizer::RunningNorm;
        // format 3's layout: the config without its `actor` section
        #[derive(Serialize)]
        struct V3<'a> {
            config: (
                &'a SimConfig,
                &'a PriorConfig,
                &'a PolicyConfig,
                &'a RewardConfig,
                &'a TrpoConfig,
                &'a ValueConfig,
                &'a NormConfig,
                &'a RunConfig,
            ),
            iteration: u64,
            env_steps: u64,
            policy_params: &'a [f64],
            obs_norm: &'a RunningNorm,
            learner: &'a LearnerState,
            progress: &'a Progress,
        }
        let dir = scratch("v3");
        let ck = dir.join("checkpoint.ckpt");
        let (cfg, learner, mut progress) =
            start(&ck, false, Some(&config_file()), Some(4)).unwrap();
        progress.policy_version = 5;
        let st = &learner.state;
        let v3 = V3 {
            config: (
                &cfg.sim,
                &cfg.prior,
                &cfg.policy,
                &cfg.reward,
                &cfg.trpo,
                &cfg.value,
                &cfg.obs_norm,
                &cfg.run,
            ),
            iteration: 0,
            env_steps: 0,
            policy_params: &st.policy_params,
            obs_norm: &st.obs_norm,
            learner: st,
            progress: &progress,
        };
        checkpoint::save_atomic_with_version(&ck, &v3, 3).unwrap();
        let (cfg3, learner3, progress3) = start(&ck, true, None, None).unwrap();
        assert_eq!(cfg3, cfg);
        assert_eq!(cfg3.actor.envs, 1);
        assert_eq!(learner3.state, learner.state);
        assert_eq!(progress3.policy_version, 1 << 32);
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn a_fresh_run_takes_the_seed_and_a_resume_continues_the_saved_run() {
        let dir = scratch("start");
        let ck = dir.join("checkpoint.ckpt");
        let err = start(&ck, true, None, None).unwrap_err();
        assert!(err.contains("no checkpoint"), "{err}");
        let (cfg, mut learner, mut progress) =
            start(&ck, false, Some(&config_file()), Some(3)).unwrap();
        assert_eq!(cfg.run.seed, 3);
        assert_eq!(progress, Progress::fresh(&cfg));
        assert_eq!(progress.actor_seed_next, 3001);
        progress.iteration = 7;
        learner.state.iteration = 7;
        progress.env_steps = 5600;
        progress.policy_version = 9;
        save(&ck, &cfg, &learner, &progress).unwrap();
        let err = start(&ck, false, Some(&config_file()), None).unwrap_err();
        assert!(err.contains("already holds a checkpoint"), "{err}");
        let (cfg2, learner2, progress2) = start(&ck, true, None, Some(99)).unwrap();
        assert_eq!(cfg2, cfg, "a resume keeps the checkpoint's config and seed");
        assert_eq!(learner2.state, learner.state);
        assert_eq!(progress2.iteration, 7);
        assert_eq!(progress2.policy_version, 1 << 32);
        let back = load_checkpoint(&ck).unwrap();
        assert_eq!(back, TrainCheckpoint::of(&cfg, &learner, &progress));
        assert_eq!(back.policy.iteration, 7);
        assert_eq!(back.policy.env_steps, 5600);
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn a_committed_format_3_checkpoint_loads_for_a_resume() {
        let ck = workspace_root().join("results/checkpoints/residual_trpo.ckpt");
        let back = load_checkpoint(&ck).unwrap();
        assert_eq!(back.policy.config.actor.envs, 1);
        assert!(back.progress.iteration > 0);
    }

    #[test]
    fn resumed_versions_start_a_new_block() {
        assert_eq!(resumed_version(0), 1 << 32);
        assert_eq!(resumed_version(12), 1 << 32);
        assert_eq!(resumed_version((1 << 32) + 5), 2 << 32);
    }

    #[test]
    fn an_iteration_counts_its_steps_and_episodes() {
        let mut p = Progress::default();
        p.record_iteration(&RolloutBuffer::new(3, 2));
        assert_eq!(
            (p.iteration, p.env_steps, p.recent_episodes.len()),
            (1, 0, 0)
        );
        // 60 steps with an episode ending every 25: two finished episodes
        p.record_iteration(&crate::rollout_buffer::test_buffer(3, 2, 60, 1));
        assert_eq!(
            (p.iteration, p.env_steps, p.recent_episodes.len()),
            (2, 60, 2)
        );
    }
}
