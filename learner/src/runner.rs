//! `learner train`: the loop of a run, read as rsl_rl's `OnPolicyRunner.learn` reads and as
//! Algorithm 1: collect a batch of the current policy ([`crate::collect`], line 4), update
//! ([`Learner::learn`]: GAE, value fit, TRPO step, lines 5–9), log
//! ([`crate::iteration_log`]) and save ([`crate::train_state`]). Around the loop, the process
//! plumbing: the run-directory lock, the config the actors read, the shared-memory ports,
//! the metrics files and the supervised actors ([`Session`]).

use crate::algorithm::{Learner, ValueFitInFlight};
use crate::collect::{Collected, gather, publish};
use crate::crew::Crew;
use crate::deadline::Timing;
use crate::iteration_log::{ProgressPrinter, Timings, metrics_row, window_stats};
use crate::metrics::MetricsWriter;
use crate::rollout_buffer::RolloutBuffer;
use crate::run_lock::RunLock;
use crate::supervisor::{Supervisor, actor_binary};
use crate::train_state::{save, start};
use crate::value_fit::ValueFitStats;
use common::config::{Config, run_config_path};
use common::metrics::Row as MetricsRow;
use common::msg::{ChunkLayout, WEIGHTS_FLAG_STOP, WeightsHeader, WeightsLayout};
use common::transport::{Capacity, LearnerPorts, cleanup_dead_nodes};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

pub use crate::collect::STALL_TOP_UP;
pub use crate::train_state::{Progress, TrainCheckpoint, load_checkpoint, resumed_version};

/// Default of `--actor-timeout`: an actor silent this long is lost (see `deadline`).
pub const HEARTBEAT_TIMEOUT: Duration = Duration::from_secs(2);

/// Arguments of `learner train`.
#[derive(Debug, Clone, clap::Args)]
pub struct TrainArgs {
    /// Experiment config (TOML). With --resume, the checkpoint's config is used.
    #[arg(long, required_unless_present = "resume")]
    pub config: Option<PathBuf>,
    /// Actor processes to start and supervise (default: the number of cores; 0: only
    /// actors started by hand with `actor run`; at most 256). The run's shared-memory services
    /// are sized for them and 16 more started by hand.
    #[arg(long)]
    pub actors: Option<usize>,
    /// Total iterations of the run (default: the config's trpo.iterations).
    #[arg(long)]
    pub iterations: Option<usize>,
    /// Where metrics.csv, checkpoint.ckpt, config.toml and actor logs go.
    #[arg(long, default_value = "runs/default")]
    pub run_dir: PathBuf,
    /// Continue from DIR/checkpoint.ckpt.
    #[arg(long)]
    pub resume: bool,
    /// Seed (overrides run.seed of the config; ignored with --resume).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Write progress only every this many seconds (0: every iteration).
    #[arg(long, default_value_t = 1.0)]
    pub progress_every: f64,
    /// Seconds of silence (no heartbeat) after which an actor is lost; also the smallest
    /// deadline for its share of a batch (see `deadline`).
    #[arg(long, default_value_t = HEARTBEAT_TIMEOUT.as_secs_f64())]
    pub actor_timeout: f64,
    /// Smallest share of a batch asked of one actor: with more actors than
    /// batch_steps / min_share, each batch goes to that many of them, in turns.
    #[arg(long, default_value_t = MIN_SHARE)]
    pub min_share: usize,
    /// The actor executable (default: $GO1TRPO_ACTOR_BIN, or `actor` next to this one).
    #[arg(long)]
    pub actor_bin: Option<PathBuf>,
    /// Threads of the TRPO step (default: the cores but one, which the value fit takes).
    /// A run is deterministic for its seed and this number.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Environment steps per actor and batch: the batch becomes actors × this
    /// (overrides the config's trpo.steps_per_actor and trpo.batch_steps).
    #[arg(long)]
    pub steps_per_actor: Option<usize>,
    /// Also keep a copy of every checkpoint whose iteration is a multiple of this, as
    /// DIR/snapshots/iter_NNNNNN.ckpt (a multiple of run.checkpoint_every; to evaluate
    /// the run's policy along the way).
    #[arg(long)]
    pub snapshot_every: Option<u64>,
}

/// Default of `--min-share`.
pub const MIN_SHARE: usize = 32;

/// The run's JSON summary (last line printed).
#[derive(Debug, Serialize)]
pub struct Summary {
    pub run: String,
    pub run_dir: PathBuf,
    pub iterations: u64,
    pub env_steps: u64,
    pub wall_time_s: f64,
    pub mean_return: Option<f64>,
    pub mean_forward_velocity: Option<f64>,
    pub fall_rate: Option<f64>,
    pub first_mean_return: Option<f64>,
    pub actor_restarts: u64,
    pub actors_lost: u64,
    pub actors_killed: u64,
    pub shares_reassigned: u64,
    pub stale_chunks_dropped: u64,
    pub malformed_chunks_dropped: u64,
    pub interrupted: bool,
    pub checkpoint: PathBuf,
}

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

/// A throw-away run for the benchmarks: a temporary directory `go1trpo-<tag>-<pid>` holding
/// `cfg` as config.toml, the run name `<tag>-<pid>` with dead nodes of it cleaned up, and
/// its learner ports. Returns (directory, config path, run name, ports).
pub fn scratch_run(
    tag: &str,
    cfg: &Config,
    n_params: usize,
    cap: Capacity,
) -> Result<(PathBuf, PathBuf, String, LearnerPorts), String> {
    let pid = std::process::id();
    let dir = std::env::temp_dir().join(format!("go1trpo-{tag}-{pid}"));
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let cfg_path = dir.join("config.toml");
    std::fs::write(&cfg_path, toml::to_string(cfg).map_err(|e| e.to_string())?)
        .map_err(|e| format!("{}: {e}", cfg_path.display()))?;
    let run = format!("{tag}-{pid}");
    cleanup_dead_nodes(&run).map_err(|e| e.to_string())?;
    let ports = open_ports(&run, cfg, n_params, cap)?;
    Ok((dir, cfg_path, run, ports))
}

/// The learner's iceoryx2 ports of run `run`, sized for `cfg`, a policy of `n_params`
/// parameters and the actors of `cap`.
pub fn open_ports(
    run: &str,
    cfg: &Config,
    n_params: usize,
    cap: Capacity,
) -> Result<LearnerPorts, String> {
    let (obs_dim, act_dim) = (cfg.obs_dim(), cfg.act_dim());
    LearnerPorts::open(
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
    )
    .map_err(|e| e.to_string())
}

/// The process plumbing of a run, set up before the first iteration and taken down
/// after the last.
pub struct Session {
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
    /// Lock the run directory, publish the config for the actors, clean up after dead
    /// processes of this run, open the ports and the metrics files (a resume drops the
    /// rows past its checkpoint), then start `actors` supervised actors.
    pub fn open(
        args: &TrainArgs,
        cfg: &Config,
        learner: &Learner,
        progress: &Progress,
        actors: usize,
    ) -> Result<Self, String> {
        let run_dir = &args.run_dir;
        let ckpt_path = run_dir.join("checkpoint.ckpt");
        std::fs::create_dir_all(run_dir).map_err(|e| format!("{}: {e}", run_dir.display()))?;
        // one learner per run directory, from here until the process ends
        let lock = RunLock::acquire(run_dir)?;
        if !args.resume && ckpt_path.exists() {
            return Err(format!("{} already holds a checkpoint", run_dir.display()));
        }
        let run = run_name(run_dir);

        // ---- publish the config for actors ----
        let cfg_text = toml::to_string(cfg).map_err(|e| format!("cannot write the config: {e}"))?;
        let run_cfg = run_dir.join("config.toml");
        std::fs::write(&run_cfg, &cfg_text).map_err(|e| format!("{}: {e}", run_cfg.display()))?;
        let shared_cfg = run_config_path(&run);
        if let Some(d) = shared_cfg.parent() {
            std::fs::create_dir_all(d).map_err(|e| format!("{}: {e}", d.display()))?;
        }
        std::fs::write(&shared_cfg, &cfg_text)
            .map_err(|e| format!("{}: {e}", shared_cfg.display()))?;

        // ---- shared memory: clean up after dead processes, then open our ports ----
        let (cleaned, _) = cleanup_dead_nodes(&run).map_err(|e| e.to_string())?;
        if cleaned > 0 {
            eprintln!("learner: removed stale shared-memory resources of {cleaned} dead node(s)");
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
    pub fn close(mut self, learner: &Learner, progress: &Progress) {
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
        let _ = std::fs::remove_file(&self.shared_cfg);
    }
}

/// With `--snapshot-every k`: a copy of the checkpoint just written at `iteration`, when k
/// divides it, in DIR/snapshots/ (written to a temporary name, then renamed).
fn keep_snapshot(
    run_dir: &Path,
    ckpt: &Path,
    every: Option<u64>,
    iteration: u64,
) -> Result<(), String> {
    let Some(k) = every else { return Ok(()) };
    if iteration == 0 || iteration % k != 0 {
        return Ok(());
    }
    let dir = run_dir.join("snapshots");
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let dst = dir.join(format!("iter_{iteration:06}.ckpt"));
    let tmp = dst.with_extension("ckpt.tmp");
    std::fs::copy(ckpt, &tmp).map_err(|e| format!("{}: {e}", tmp.display()))?;
    std::fs::rename(&tmp, &dst).map_err(|e| format!("{}: {e}", dst.display()))
}

/// Run a training. `term` is set by SIGINT/SIGTERM.
pub fn train(args: &TrainArgs, term: Arc<AtomicBool>) -> Result<Summary, String> {
    // 0 actors: the learner waits for actors started by hand
    let actors = args.actors.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    // too many actors: refused before anything is read, locked or started
    Capacity::for_children(actors)?;
    let ckpt_path = args.run_dir.join("checkpoint.ckpt");
    // config and state: fresh or resumed; refuse before touching anything
    let (mut cfg, mut learner, mut progress) =
        start(&ckpt_path, args.resume, args.config.as_deref(), args.seed)?;
    // the batch: trpo.batch_steps, or actors × trpo.steps_per_actor
    if let Some(s) = args.steps_per_actor {
        cfg.trpo.steps_per_actor = Some(s);
        cfg.validate(Path::new("--steps-per-actor"))
            .map_err(|e| e.to_string())?;
    }
    cfg.trpo.batch_steps = cfg.trpo.batch_for(actors)?;
    learner.trpo = cfg.trpo.clone();
    let total_iterations = args.iterations.unwrap_or(cfg.trpo.iterations) as u64;
    if args.min_share == 0 {
        return Err("--min-share must be at least 1".into());
    }
    if !(args.actor_timeout.is_finite() && args.actor_timeout > 0.0) {
        return Err(format!(
            "--actor-timeout must be a positive number of seconds, got {}",
            args.actor_timeout
        ));
    }
    learner.trpo_pool = crate::shards::Pool::new(match args.threads {
        Some(0) => return Err("--threads must be at least 1".into()),
        Some(t) => t,
        None => crate::algorithm::default_trpo_threads(),
    })?;
    let mut session = Session::open(args, &cfg, &learner, &progress, actors)?;
    let run = session.run.clone();
    eprintln!(
        "learner: run {run} in {} with {actors} actor(s); iterations {}..{total_iterations}; more actors: actor run --run {run} --id <K>",
        args.run_dir.display(),
        progress.iteration + 1
    );

    let mut buffer = RolloutBuffer::new(cfg.obs_dim(), cfg.act_dim());
    let started = Instant::now();
    let wall_before = progress.wall_time_s;
    let mut printer = ProgressPrinter::new(args.progress_every, total_iterations);
    let mut first_return: Option<f64> = None;
    let mut interrupted = false;
    let checkpoint_every = cfg.run.checkpoint_every as u64;
    if let Some(k) = args.snapshot_every {
        if k == 0 || k % checkpoint_every != 0 {
            return Err(format!(
                "--snapshot-every {k} must be a positive multiple of run.checkpoint_every ({checkpoint_every})"
            ));
        }
    }

    // Iteration k's value fit runs on while the actors collect batch k + 1 (it is needed
    // only for that batch's GAE); its metrics row waits for it. Checkpoints wait for it too.
    let mut in_flight: Option<(ValueFitInFlight, MetricsRow)> = None;
    let mut emit = |mut row: MetricsRow, value: ValueFitStats, session: &mut Session| {
        row.value_loss = value.loss_after;
        if first_return.is_none() {
            first_return = row.mean_return;
        }
        session.metrics.append(&row)?;
        printer.maybe_print(&row, session.crew.live());
        Ok::<(), String>(())
    };

    // A checkpoint due at the end of iteration k is written once batch k + 1 has been asked
    // for (the actors collect meanwhile), from the progress of iteration k.
    let mut checkpoint_due: Option<Progress> = None;

    while progress.iteration < total_iterations {
        // ---- collect (line 4) ----
        let iter_start = Instant::now();
        let Session { ports, crew, .. } = &mut session;
        let first_version = publish(
            ports,
            crew,
            &learner.state,
            &mut progress,
            cfg.trpo.batch_steps,
            args.min_share,
        )?;
        if let Some(at) = checkpoint_due.take() {
            if let Some((fit, row)) = in_flight.take() {
                let value = learner.finish_value_fit(fit);
                emit(row, value, &mut session)?;
            }
            save(&ckpt_path, &cfg, &learner, &at)?;
            keep_snapshot(&args.run_dir, &ckpt_path, args.snapshot_every, at.iteration)?;
        }
        let Session { ports, crew, .. } = &mut session;
        let got = gather(
            ports,
            crew,
            &cfg,
            &learner.state,
            &mut progress,
            &mut buffer,
            &term,
            args.min_share,
            first_version,
        )?;
        if got == Collected::Interrupted {
            interrupted = true;
            break;
        }
        let collect_s = iter_start.elapsed().as_secs_f64();

        // ---- update (lines 5–9; line 6 of the previous iteration finishes first) ----
        let update_start = Instant::now();
        if let Some((fit, row)) = in_flight.take() {
            let value = learner.finish_value_fit(fit);
            emit(row, value, &mut session)?;
        }
        let (stats, fit) = learner.start_learn(&buffer);
        let update_s = update_start.elapsed().as_secs_f64();
        progress.record_iteration(&buffer);
        progress.wall_time_s = wall_before + started.elapsed().as_secs_f64();
        progress.actor_seed_next = session.crew.next_seed();

        // ---- log ----
        let timings = Timings {
            collect_s,
            update_s,
            steps_per_sec: buffer.len() as f64 / iter_start.elapsed().as_secs_f64(),
        };
        let mut row = metrics_row(&progress, &buffer, &stats, &timings);
        let losses = session.crew.take_losses();
        row.chunks_lost = losses.chunks;
        row.heartbeats_lost = losses.heartbeats;
        in_flight = Some((fit, row));

        // ---- save (after the next batch is asked for; at once after the last iteration) ----
        if progress.iteration % checkpoint_every == 0 {
            checkpoint_due = Some(progress.clone());
        }
    }
    if let Some((fit, row)) = in_flight.take() {
        let value = learner.finish_value_fit(fit);
        emit(row, value, &mut session)?;
    }

    // ---- shutdown: checkpoint, stop the actors ----
    progress.wall_time_s = wall_before + started.elapsed().as_secs_f64();
    progress.actor_seed_next = session.crew.next_seed();
    save(&ckpt_path, &cfg, &learner, &progress)?;
    keep_snapshot(
        &args.run_dir,
        &ckpt_path,
        args.snapshot_every,
        progress.iteration,
    )?;
    session.close(&learner, &progress);
    let (mean_return, mean_forward_velocity, fall_rate) = window_stats(&progress);
    Ok(Summary {
        run,
        run_dir: args.run_dir.clone(),
        iterations: progress.iteration,
        env_steps: progress.env_steps,
        wall_time_s: progress.wall_time_s,
        mean_return,
        mean_forward_velocity,
        fall_rate,
        first_mean_return: first_return,
        actor_restarts: progress.actor_restarts,
        actors_lost: progress.actors_lost,
        actors_killed: progress.actors_killed,
        shares_reassigned: progress.shares_reassigned,
        stale_chunks_dropped: progress.stale_chunks_dropped,
        malformed_chunks_dropped: progress.malformed_chunks_dropped,
        interrupted,
        checkpoint: ckpt_path,
    })
}
