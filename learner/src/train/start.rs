//! How a run starts: fresh from a config file and a seed, or resumed from its checkpoint
//! (with the policy versions continuing from a new block), refused before anything is
//! touched when the two do not fit the run directory.

use crate::algo::Learner;
use crate::train::checkpoint::load_checkpoint;
use crate::train::progress::Progress;
use common::config::Config;
use std::path::Path;

/// Config, learner and counters a run starts from: those of `ckpt_path` when resuming (the
/// policy versions continue from a new block, see [`resumed_version`]), else a fresh
/// learner for the config at `config` with `seed` as its run seed. Refuses a resume
/// without a checkpoint and a fresh run over one, before anything is written.
pub(crate) fn start(
    ckpt_path: &Path,
    resume: bool,
    config: Option<&Path>,
    seed: Option<u64>,
) -> anyhow::Result<(Config, Learner, Progress)> {
    if resume {
        if !ckpt_path.exists() {
            return Err(anyhow::anyhow!(
                "--resume: no checkpoint at {}",
                ckpt_path.display()
            ));
        }
        let ck = load_checkpoint(ckpt_path)?;
        let cfg = ck.policy.config.clone();
        let learner = Learner::from_state(&cfg, ck.learner)
            .map_err(|e| anyhow::anyhow!("checkpoint {}: {e}", ckpt_path.display()))?;
        let mut progress = ck.progress;
        progress.policy_version = resumed_version(progress.policy_version);
        Ok((cfg, learner, progress))
    } else {
        let path = config.ok_or_else(|| anyhow::anyhow!("--config is required"))?;
        let mut cfg = Config::load(path)?;
        if let Some(s) = seed {
            cfg.run.seed = s;
        }
        if ckpt_path.exists() {
            return Err(anyhow::anyhow!(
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
pub(crate) fn resumed_version(checkpointed: u64) -> u64 {
    ((checkpointed >> 32) + 1) << 32
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::checkpoint::{TrainCheckpoint, save};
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
    fn a_fresh_run_takes_the_seed_and_a_resume_continues_the_saved_run() {
        let dir = scratch("start");
        let ck = dir.join("checkpoint.ckpt");
        let err = start(&ck, true, None, None).unwrap_err().to_string();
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
        let err = start(&ck, false, Some(&config_file()), None)
            .unwrap_err()
            .to_string();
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
}
