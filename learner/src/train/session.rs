//! The process plumbing of a run, set up before the first iteration and taken down after
//! the last ([`Session`]): the run-directory lock, the config the actors read, the
//! shared-memory ports, the metrics files and the supervised actors; and the run name
//! and ports of the benchmarks' throw-away runs.

use crate::algo::Learner;
use crate::output::metrics::MetricsWriter;
use crate::supervise::crew::Crew;
use crate::supervise::judge::Timing;
use crate::supervise::supervisor::{Supervisor, actor_binary};
use crate::train::args::TrainArgs;
use crate::train::progress::Progress;
use crate::train::run_lock::RunLock;
use common::config::{Config, run_config_path};
use common::msg::{ChunkLayout, WEIGHTS_FLAG_STOP, WeightsHeader, WeightsLayout};
use common::transport::{Capacity, LearnerPorts, cleanup_dead_nodes, cleanup_dead_runs};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The iceoryx2 run name of a run directory: its name plus a hash of its full path,
/// so two runs never share services and a resumed run finds its own.
pub fn run_name(run_dir: &Path) -> String {
    let full = std::fs::canonicalize(run_dir).unwrap_or_else(|_| run_dir.to_path_buf());
    let mut h: u64 = 0xcbf2_9ce4_8422_2325; // FNV-1a
    for b in full.to_string_lossy().bytes() {
        h = (h ^ b as u64).wrapping_mul(0x0100_0000_01b3);
    }
    let base: String = full
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .take(40)
        .collect();
    format!("{base}-{:08x}", h as u32)
}

/// The run name of this process's training session, once it has one: what a learner that
/// exits at once (a second SIGINT) cleans up after ([`remove_shared_files`]).
static SESSION_RUN: std::sync::OnceLock<String> = std::sync::OnceLock::new();

/// Removes what this process's training run shares outside its run directory: its
/// iceoryx2 files (/dev/shm and the run's iceoryx2 root) and the published config. For a
/// learner about to exit without dropping its ports; nothing before a session opened.
pub fn remove_shared_files() {
    if let Some(run) = SESSION_RUN.get() {
        let _ = common::transport::remove_run_files(run);
        let cfg = run_config_path(run);
        let _ = std::fs::remove_file(&cfg);
        if let Some(d) = cfg.parent() {
            let _ = std::fs::remove_dir(d);
        }
    }
}

/// Publishes `cfg_text` for the actors of run `run` that are started by hand without
/// `--config`, at [`run_config_path`]: inside the user's private directory, each directory
/// on the way private (0700, ours, no symbolic link) and the file created anew (0600) without
/// following a link. Returns its path.
pub(crate) fn publish_config(run: &str, cfg_text: &str) -> anyhow::Result<PathBuf> {
    let path = run_config_path(run);
    let user = common::private::user_dir()?;
    let runs = user.join("runs");
    common::private::private_dir(&runs)?;
    if let Some(d) = path.parent() {
        common::private::private_dir(d)?;
    }
    common::private::write_new(&path, cfg_text.as_bytes())?;
    Ok(path)
}

/// A throw-away run for the benchmarks: a temporary directory `go1trpo-<tag>-<pid>` holding
/// `cfg` as config.toml, the run name `<tag>-<pid>` with dead nodes of it cleaned up, and
/// its learner ports. Returns (directory, config path, run name, ports).
pub(crate) fn scratch_run(
    tag: &str,
    cfg: &Config,
    n_params: usize,
    cap: Capacity,
) -> anyhow::Result<(PathBuf, PathBuf, String, LearnerPorts)> {
    let pid = std::process::id();
    let dir = std::env::temp_dir().join(format!("go1trpo-{tag}-{pid}"));
    std::fs::create_dir_all(&dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
    let cfg_path = dir.join("config.toml");
    std::fs::write(&cfg_path, toml::to_string(cfg)?)
        .map_err(|e| anyhow::anyhow!("{}: {e}", cfg_path.display()))?;
    let run = format!("{tag}-{pid}");
    cleanup_dead_nodes(&run)?;
    let ports = open_ports(&run, cfg, n_params, cap)?;
    Ok((dir, cfg_path, run, ports))
}

/// The learner's iceoryx2 ports of run `run`, sized for `cfg`, a policy of `n_params`
/// parameters and the actors of `cap`.
pub(crate) fn open_ports(
    run: &str,
    cfg: &Config,
    n_params: usize,
    cap: Capacity,
) -> anyhow::Result<LearnerPorts> {
    let (obs_dim, act_dim) = (cfg.obs_dim(), cfg.act_dim());
    Ok(LearnerPorts::open(
        run,
        WeightsLayout {
            n_policy_params: n_params,
            obs_dim,
        },
        ChunkLayout {
            steps: cfg.trpo.batch_steps,
            obs_dim,
            act_dim,
        },
        cap,
    )?)
}

/// The process plumbing of a run, set up before the first iteration and taken down
/// after the last.
pub(crate) struct Session {
    pub run: String,
    /// Held until the process ends (the kernel releases it on any death).
    _lock: RunLock,
    /// The config file the actors read (removed at the end).
    shared_cfg: PathBuf,
    pub ports: LearnerPorts,
    pub metrics: MetricsWriter,
    pub crew: Crew,
}

impl Session {
    /// Lock the run directory, remove the temporary files of checkpoint writes that died,
    /// publish the config for the actors, clean up after dead processes of this run, open the ports and the metrics files (a resume drops the
    /// rows past its checkpoint), then start `actors` supervised actors.
    pub(crate) fn open(
        args: &TrainArgs,
        cfg: &Config,
        learner: &Learner,
        progress: &Progress,
        actors: usize,
    ) -> anyhow::Result<Self> {
        let run_dir = &args.run_dir;
        let ckpt_path = run_dir.join("checkpoint.ckpt");
        // (the learner's umask makes what it creates 0700/0600)
        std::fs::create_dir_all(run_dir)
            .map_err(|e| anyhow::anyhow!("{}: {e}", run_dir.display()))?;
        // a run directory of an older build, or made by hand, is closed to other users
        let opened = common::private::tighten_tree(run_dir)?;
        if opened > 0 {
            tracing::info!(
                "made {opened} file(s) and directories of {} private to their owner",
                run_dir.display()
            );
        }
        // one learner per run directory, from here until the process ends
        let lock = RunLock::acquire(run_dir)?;
        // a learner killed mid-write left its checkpoint's temporary file
        for stale in common::checkpoint::remove_stale_temporaries(run_dir)? {
            tracing::info!(
                "removed {}, left by a checkpoint write that never finished",
                stale.display()
            );
        }
        if !args.resume && ckpt_path.exists() {
            return Err(anyhow::anyhow!(
                "{} already holds a checkpoint",
                run_dir.display()
            ));
        }
        let run = run_name(run_dir);
        let _ = SESSION_RUN.set(run.clone());

        // ---- publish the config for actors ----
        let cfg_text =
            toml::to_string(cfg).map_err(|e| anyhow::anyhow!("cannot write the config: {e}"))?;
        let run_cfg = run_dir.join("config.toml");
        common::private::write_new(&run_cfg, cfg_text.as_bytes())?;
        let shared_cfg = publish_config(&run, &cfg_text)?;

        // ---- shared memory: clean up after dead processes (of any run of this user: a run
        // killed with SIGKILL leaves its shared memory behind), then open our ports ----
        let (cleaned, _) = cleanup_dead_runs()?;
        if cleaned > 0 {
            tracing::info!("removed stale shared-memory resources of {cleaned} dead node(s)");
        }
        let ports = open_ports(
            &run,
            cfg,
            learner.policy.num_params(),
            Capacity::for_children(actors)?,
        )?;
        let mut metrics = MetricsWriter::open(
            &run_dir.join("metrics.csv"),
            args.resume.then_some(progress.iteration),
            cfg.perturb.pushes.is_some(),
        )?;
        metrics.attach_tensorboard(
            &run_dir.join("tb"),
            args.resume.then_some(progress.env_steps),
        )?;

        // ---- actors ----
        let bin = match &args.actor_bin {
            Some(b) => b.clone(),
            None => actor_binary()?,
        };
        let sup = Supervisor::new(
            bin,
            &run,
            &run_cfg,
            &run_dir.join("logs"),
            actors,
            progress.actor_seed_next,
        );
        let timing = Timing::from_timeout(Duration::from_secs_f64(args.actor_timeout));
        let mut crew = Crew::new(sup, timing, &run);
        crew.start()?;
        Ok(Self {
            run,
            _lock: lock,
            shared_cfg,
            ports,
            metrics,
            crew,
        })
    }

    /// Publish the stop flag with the final parameters, stop the actors and remove the
    /// shared config file.
    pub(crate) fn close(mut self, learner: &Learner, progress: &Progress) {
        let norm = &learner.state.obs_norm;
        let _ = self.ports.publish_weights_with(
            WeightsHeader {
                version: progress.policy_version + 1,
                flags: WEIGHTS_FLAG_STOP,
                obs_count: norm.count(),
                ..Default::default()
            },
            &learner.state.policy_params,
            norm.mean(),
            norm.m2(),
        );
        self.crew.stop_all(Duration::from_secs(3));
        drop(self.ports);
        // the node counter and the root of a run whose every node has gone
        let _ = common::transport::remove_run_files_if_idle(&self.run);
        let _ = std::fs::remove_file(&self.shared_cfg);
        if let Some(d) = self.shared_cfg.parent() {
            let _ = std::fs::remove_dir(d);
        }
    }
}
