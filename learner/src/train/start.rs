//! How a run starts: fresh from a config file and a seed, or resumed from its checkpoint
//! (with the policy versions continuing from a new block), refused before anything is
//! touched when the two do not fit the run directory, or when a resume is given a config
//! or a seed other than its checkpoint's.

use crate::algo::Learner;
use crate::train::checkpoint::load_checkpoint;
use crate::train::progress::Progress;
use common::config::Config;
use std::path::Path;

/// `--run-dir` names a directory, or nothing yet (it is created later).
pub(crate) fn check_run_dir(dir: &Path) -> anyhow::Result<()> {
    match std::fs::metadata(dir) {
        Ok(m) if m.is_dir() => Ok(()),
        Ok(m) => Err(anyhow::anyhow!(
            "--run-dir {} is {}, not a directory",
            dir.display(),
            if m.is_file() {
                "a file"
            } else {
                "something else"
            }
        )),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(anyhow::anyhow!("--run-dir {}: {e}", dir.display())),
    }
}

/// Config, learner and counters a run starts from: those of `ckpt_path` when resuming (the
/// policy versions continue from a new block, see [`resumed_version`]), else a fresh
/// learner for the config at `config` with `seed` as its run seed. Refuses a resume
/// without a checkpoint and a fresh run over one, before anything is written. A resume
/// keeps its checkpoint's config and seed: a `config` or `seed` given with it is refused
/// unless it gives the same (`steps_per_actor`, the `--steps-per-actor` a resume may
/// change, counts as part of the given config).
pub(crate) fn start(
    ckpt_path: &Path,
    resume: bool,
    config: Option<&Path>,
    seed: Option<u64>,
    steps_per_actor: Option<usize>,
    init_from: Option<&Path>,
) -> anyhow::Result<(Config, Learner, Progress)> {
    if resume && let Some(from) = init_from {
        return Err(anyhow::anyhow!(
            "--init-from {} starts a fresh run from another run's networks; --resume continues \
             this run's own checkpoint: give one of them",
            from.display()
        ));
    }
    if resume {
        if !ckpt_path.exists() {
            return Err(anyhow::anyhow!(
                "--resume: no checkpoint at {}",
                ckpt_path.display()
            ));
        }
        let ck = load_checkpoint(ckpt_path)?;
        let cfg = ck.policy.config.clone();
        same_as_checkpoint(&cfg, config, seed, steps_per_actor)?;
        cfg.check_model(ckpt_path)?;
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
        let learner = match init_from {
            None => Learner::new(&cfg),
            Some(from) => warm_start(&cfg, from)?,
        };
        Ok((cfg.clone(), learner, Progress::fresh(&cfg)))
    }
}

/// A fresh learner for `cfg` with the policy, value net and observation statistics of the
/// training checkpoint at `from` (`--init-from`). Refuses a checkpoint whose policy is of
/// another mode (residual or vanilla: the same numbers would mean other actions) or
/// whose networks or state do not fit `cfg`, naming the file.
fn warm_start(cfg: &Config, from: &Path) -> anyhow::Result<Learner> {
    let ck = load_checkpoint(from)?;
    let theirs = &ck.policy.config.policy;
    if theirs.mode != cfg.policy.mode {
        return Err(anyhow::anyhow!(
            "--init-from {}: its policy is {:?}, the config's is {:?}; a warm start needs the same mode",
            from.display(),
            theirs.mode,
            cfg.policy.mode
        ));
    }
    let (iteration, steps) = (ck.progress.iteration, ck.progress.env_steps);
    let learner = Learner::warm_start(cfg, ck.learner)
        .map_err(|e| anyhow::anyhow!("--init-from {}: {e}", from.display()))?;
    tracing::info!(
        "warm start from {} (its iteration {iteration}, {steps} env steps): policy, value net and observation statistics",
        from.display()
    );
    Ok(learner)
}

/// Refuses a `--seed` or `--config` given with `--resume` that differs from the
/// checkpoint's, naming both values.
fn same_as_checkpoint(
    ck: &Config,
    config: Option<&Path>,
    seed: Option<u64>,
    steps_per_actor: Option<usize>,
) -> anyhow::Result<()> {
    const HOW: &str = "a resume continues with its checkpoint's config and seed: drop the \
                       option, or start a fresh run in another --run-dir";
    if let Some(s) = seed
        && s != ck.run.seed
    {
        return Err(anyhow::anyhow!(
            "--resume: --seed {s} differs from the checkpoint's seed {}; {HOW}",
            ck.run.seed
        ));
    }
    let Some(path) = config else { return Ok(()) };
    // what a fresh run would have made of this file and these options
    let mut given = Config::load(path)?;
    if let Some(s) = seed {
        given.run.seed = s;
    }
    if let Some(s) = steps_per_actor {
        given.trpo.steps_per_actor = Some(s);
    }
    if given.trpo.steps_per_actor.is_some() && given.trpo.steps_per_actor == ck.trpo.steps_per_actor
    {
        // the batch follows from the actors, the checkpoint's from its run's
        given.trpo.batch_steps = ck.trpo.batch_steps;
    }
    let diffs = config_diffs(ck, &given)?;
    if diffs.is_empty() {
        return Ok(());
    }
    let name = path.display();
    let shown: Vec<String> = diffs
        .iter()
        .take(5)
        .map(|(k, c, g)| format!("{k}: checkpoint {c}, {name} {g}"))
        .collect();
    let more = match diffs.len() {
        n if n > 5 => format!("; and {} more", n - 5),
        _ => String::new(),
    };
    Err(anyhow::anyhow!(
        "--resume: --config {name} differs from the checkpoint's config ({}{more}); {HOW}",
        shown.join("; ")
    ))
}

/// The keys whose values differ between two configs, with the values of `a` and of `b`
/// (`unset` where a key is absent), in key order.
fn config_diffs(a: &Config, b: &Config) -> anyhow::Result<Vec<(String, String, String)>> {
    fn walk(
        prefix: &str,
        a: Option<&toml::Value>,
        b: Option<&toml::Value>,
        out: &mut Vec<(String, String, String)>,
    ) {
        match (a, b) {
            (Some(toml::Value::Table(x)), Some(toml::Value::Table(y))) => {
                let keys: std::collections::BTreeSet<&String> = x.keys().chain(y.keys()).collect();
                for k in keys {
                    let key = if prefix.is_empty() {
                        k.clone()
                    } else {
                        format!("{prefix}.{k}")
                    };
                    walk(&key, x.get(k), y.get(k), out);
                }
            }
            (x, y) if x != y => {
                let show = |v: Option<&toml::Value>| v.map_or("unset".into(), |v| v.to_string());
                out.push((prefix.to_string(), show(x), show(y)));
            }
            _ => {}
        }
    }
    let (a, b) = (toml::Value::try_from(a)?, toml::Value::try_from(b)?);
    let mut out = Vec::new();
    walk("", Some(&a), Some(&b), &mut out);
    Ok(out)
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
        let err = start(&ck, true, None, None, None, None)
            .unwrap_err()
            .to_string();
        assert!(err.contains("no checkpoint"), "{err}");
        let (cfg, mut learner, mut progress) =
            start(&ck, false, Some(&config_file()), Some(3), None, None).unwrap();
        assert_eq!(cfg.run.seed, 3);
        assert_eq!(progress, Progress::fresh(&cfg));
        assert_eq!(progress.actor_seed_next, 3001);
        progress.iteration = 7;
        learner.state.iteration = 7;
        progress.env_steps = 5600;
        progress.policy_version = 9;
        save(&ck, &cfg, &learner, &progress).unwrap();
        let err = start(&ck, false, Some(&config_file()), None, None, None)
            .unwrap_err()
            .to_string();
        assert!(err.contains("already holds a checkpoint"), "{err}");
        let (cfg2, learner2, progress2) = start(&ck, true, None, Some(3), None, None).unwrap();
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
    fn a_resume_refuses_another_seed_or_config_naming_both_values() {
        let dir = scratch("resume-args");
        let ck = dir.join("checkpoint.ckpt");
        let (cfg, learner, progress) =
            start(&ck, false, Some(&config_file()), Some(3), None, None).unwrap();
        save(&ck, &cfg, &learner, &progress).unwrap();
        let err = start(&ck, true, None, Some(4), None, None)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("--seed 4") && err.contains("checkpoint's seed 3"),
            "{err}"
        );
        // the same file and seed are the checkpoint's config: accepted
        start(&ck, true, Some(&config_file()), Some(3), None, None).unwrap();
        // the file alone has run.seed 0, not the checkpoint's 3
        let err = start(&ck, true, Some(&config_file()), None, None, None)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("run.seed: checkpoint 3") && err.contains("residual_trpo.toml 0"),
            "{err}"
        );
        let other = dir.join("other.toml");
        let text = std::fs::read_to_string(config_file()).unwrap();
        let max_kl = cfg.trpo.max_kl;
        let changed = text.replacen("max_kl = 0.01", "max_kl = 0.5", 1);
        assert_ne!(changed, text);
        std::fs::write(&other, changed).unwrap();
        let err = start(&ck, true, Some(&other), Some(3), None, None)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains(&format!("trpo.max_kl: checkpoint {max_kl}, "))
                && err.contains("other.toml 0.5")
                && !err.contains("run.seed"),
            "{err}"
        );
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn a_resume_refuses_a_checkpoint_whose_model_is_missing_here() {
        let dir = scratch("resume-model");
        let ck = dir.join("checkpoint.ckpt");
        let (mut cfg, learner, progress) =
            start(&ck, false, Some(&config_file()), None, None, None).unwrap();
        cfg.sim.model = "assets/go1/moved_away.xml".into();
        save(&ck, &cfg, &learner, &progress).unwrap();
        let err = start(&ck, true, None, None, None, None)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("checkpoint.ckpt")
                && err.contains("sim.model")
                && err.contains("moved_away.xml"),
            "{err}"
        );
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn a_warm_start_takes_the_networks_and_statistics_and_starts_counting_afresh() {
        let dir = scratch("warm");
        let from = dir.join("from.ckpt");
        let (cfg, mut learner, mut progress) =
            start(&from, false, Some(&config_file()), Some(3), None, None).unwrap();
        learner.state.iteration = 7;
        learner
            .state
            .policy_params
            .iter_mut()
            .for_each(|p| *p += 0.25);
        learner.state.value_params[0] = 9.0;
        learner.state.obs_norm.update(&vec![1.0; cfg.obs_dim()]);
        progress.iteration = 7;
        save(&from, &cfg, &learner, &progress).unwrap();
        let ck = dir.join("run").join("checkpoint.ckpt");
        let (cfg2, warm, progress2) =
            start(&ck, false, Some(&config_file()), Some(5), None, Some(&from)).unwrap();
        assert_eq!(cfg2.run.seed, 5);
        assert_eq!(progress2, Progress::fresh(&cfg2));
        assert_eq!(warm.state.iteration, 0);
        assert_eq!(warm.state.policy_params, learner.state.policy_params);
        assert_eq!(warm.state.value_params, learner.state.value_params);
        assert_eq!(warm.state.obs_norm, learner.state.obs_norm);
        // Adam and the shuffles as a fresh learner of seed 5 has them
        let fresh = start(&ck, false, Some(&config_file()), Some(5), None, None)
            .unwrap()
            .1;
        assert_eq!(warm.state.value_adam, fresh.state.value_adam);
        assert_eq!(warm.state.rng, fresh.state.rng);
        // not with --resume
        let err = start(&ck, true, None, None, None, Some(&from))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("--init-from") && err.contains("--resume"),
            "{err}"
        );
        // another mode, other sizes: refused, naming the file
        for (name, why) in [
            ("vanilla_trpo.toml", "a warm start needs the same mode"),
            ("residual_trpo_commanded.toml", "parameters, config needs"),
        ] {
            let other = workspace_root().join("configs").join(name);
            let err = start(&ck, false, Some(&other), None, None, Some(&from))
                .unwrap_err()
                .to_string();
            assert!(
                err.contains("from.ckpt") && err.contains(why),
                "{name}: {err}"
            );
        }
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn a_run_dir_that_is_a_file_is_named_as_such() {
        let dir = scratch("run-dir-file");
        let file = dir.join("runfile");
        std::fs::write(&file, b"").unwrap();
        let err = check_run_dir(&file).unwrap_err().to_string();
        assert_eq!(
            err,
            format!("--run-dir {} is a file, not a directory", file.display())
        );
        check_run_dir(&dir).unwrap();
        check_run_dir(&dir.join("not-yet")).unwrap();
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
