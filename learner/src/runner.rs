//! `learner train`: the orchestration of a run. Publishes weights, gathers one batch of
//! the current policy version from the actors, runs the update (GAE, value fit, TRPO),
//! logs metrics, checkpoints, and supervises the actor processes. Reads top to bottom
//! like Algorithm 1, with the process plumbing around it.

use crate::crew::Crew;
use crate::deadline::Timing;
use crate::episode_window::EpisodeWindow;
use crate::metrics::{MetricsWriter, Row};
use crate::rollout_buffer::RolloutBuffer;
use crate::supervisor::{Supervisor, actor_binary};
use crate::update::{Learner, LearnerState};
use common::checkpoint;
use common::config::{Config, run_config_path};
use common::msg::{ChunkExpect, ChunkLayout, WEIGHTS_FLAG_STOP, WeightsHeader, WeightsLayout};
use common::policy_snapshot::PolicySnapshot;
use common::transport::{LearnerPorts, cleanup_dead_nodes};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Default of `--actor-timeout`: an actor silent this long is lost (see `deadline`).
pub const HEARTBEAT_TIMEOUT: Duration = Duration::from_secs(2);

/// A batch that has not grown for this long is asked for again (top-up).
pub const STALL_TOP_UP: Duration = Duration::from_secs(10);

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

/// A training checkpoint. The policy snapshot comes first so that `actor eval` can
/// read it alone.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainCheckpoint {
    pub policy: PolicySnapshot,
    pub learner: LearnerState,
    pub progress: Progress,
}

/// Arguments of `learner train`.
#[derive(Debug, Clone, clap::Args)]
pub struct TrainArgs {
    /// Experiment config (TOML). With --resume, the checkpoint's config is used.
    #[arg(long, required_unless_present = "resume")]
    pub config: Option<PathBuf>,
    /// Actor processes to start and supervise (default: the number of cores; 0: only
    /// actors started by hand with `actor run`).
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
}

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

fn window_stats(p: &Progress) -> (Option<f64>, Option<f64>, Option<f64>) {
    match p.recent_episodes.stats() {
        Some(s) => (
            Some(s.mean_return),
            Some(s.mean_forward_velocity),
            Some(s.fall_rate),
        ),
        None => (None, None, None),
    }
}

fn fmt_opt(x: Option<f64>, prec: usize) -> String {
    x.map(|v| format!("{v:.prec$}"))
        .unwrap_or_else(|| "-".into())
}

fn save(path: &Path, cfg: &Config, learner: &Learner, progress: &Progress) -> Result<(), String> {
    let ck = TrainCheckpoint {
        policy: PolicySnapshot {
            config: cfg.clone(),
            iteration: progress.iteration,
            env_steps: progress.env_steps,
            policy_params: learner.state.policy_params.clone(),
            obs_norm: learner.state.obs_norm.clone(),
        },
        learner: learner.state.clone(),
        progress: progress.clone(),
    };
    checkpoint::save_atomic(path, &ck).map_err(|e| e.to_string())
}

/// The learner's iceoryx2 ports of run `run`, sized for `cfg` and a policy of
/// `n_params` parameters.
pub fn open_ports(run: &str, cfg: &Config, n_params: usize) -> Result<LearnerPorts, String> {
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
    )
    .map_err(|e| e.to_string())
}

/// Load a training checkpoint and validate its content (see `checkpoint_check`).
pub fn load_checkpoint(path: &Path) -> Result<TrainCheckpoint, String> {
    let ck: TrainCheckpoint = checkpoint::load(path).map_err(|e| e.to_string())?;
    crate::checkpoint_check::validate(path, &ck)?;
    Ok(ck)
}

/// Run a training. `term` is set by SIGINT/SIGTERM.
pub fn train(args: &TrainArgs, term: Arc<AtomicBool>) -> Result<Summary, String> {
    let run_dir = &args.run_dir;
    let ckpt_path = run_dir.join("checkpoint.ckpt");
    // ---- config and state: fresh or resumed; refuse before touching anything ----
    let (cfg, mut learner, mut progress) = if args.resume {
        if !ckpt_path.exists() {
            return Err(format!(
                "--resume: no checkpoint at {}",
                ckpt_path.display()
            ));
        }
        let ck = load_checkpoint(&ckpt_path)?;
        let cfg = ck.policy.config.clone();
        let learner = Learner::from_state(&cfg, ck.learner)
            .map_err(|e| format!("checkpoint {}: {e}", ckpt_path.display()))?;
        let mut progress = ck.progress;
        progress.policy_version = resumed_version(progress.policy_version);
        (cfg, learner, progress)
    } else {
        let path = args.config.as_ref().ok_or("--config is required")?;
        let mut cfg = Config::load(path).map_err(|e| e.to_string())?;
        if let Some(s) = args.seed {
            cfg.run.seed = s;
        }
        if ckpt_path.exists() {
            return Err(format!(
                "{} already holds a checkpoint: pass --resume to continue it, or choose another --run-dir",
                run_dir.display()
            ));
        }
        let progress = Progress {
            actor_seed_next: cfg.run.seed.wrapping_mul(1000).wrapping_add(1),
            ..Default::default()
        };
        (cfg.clone(), Learner::new(&cfg), progress)
    };
    let total_iterations = args.iterations.unwrap_or(cfg.trpo.iterations) as u64;
    if !(args.actor_timeout.is_finite() && args.actor_timeout > 0.0) {
        return Err(format!(
            "--actor-timeout must be a positive number of seconds, got {}",
            args.actor_timeout
        ));
    }
    // 0 actors: the learner waits for actors started by hand
    let actors = args.actors.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    std::fs::create_dir_all(run_dir).map_err(|e| format!("{}: {e}", run_dir.display()))?;
    // one learner per run directory, from here until the process ends
    let _lock = crate::run_lock::RunLock::acquire(run_dir)?;
    if !args.resume && ckpt_path.exists() {
        return Err(format!("{} already holds a checkpoint", run_dir.display()));
    }
    let run = run_name(run_dir);

    // ---- publish the config for actors ----
    let cfg_text = toml::to_string(&cfg).map_err(|e| format!("cannot write the config: {e}"))?;
    let run_cfg = run_dir.join("config.toml");
    std::fs::write(&run_cfg, &cfg_text).map_err(|e| format!("{}: {e}", run_cfg.display()))?;
    let shared_cfg = run_config_path(&run);
    if let Some(d) = shared_cfg.parent() {
        std::fs::create_dir_all(d).map_err(|e| format!("{}: {e}", d.display()))?;
    }
    std::fs::write(&shared_cfg, &cfg_text).map_err(|e| format!("{}: {e}", shared_cfg.display()))?;

    // ---- shared memory: clean up after dead processes, then open our ports ----
    let (cleaned, _) = cleanup_dead_nodes(&run).map_err(|e| e.to_string())?;
    if cleaned > 0 {
        eprintln!("learner: removed stale shared-memory resources of {cleaned} dead node(s)");
    }
    let (obs_dim, act_dim) = (cfg.obs_dim(), cfg.act_dim());
    let ports = open_ports(&run, &cfg, learner.policy.num_params())?;
    let mut metrics = MetricsWriter::open(
        &run_dir.join("metrics.csv"),
        args.resume.then_some(progress.iteration),
    )?;
    metrics.attach_tensorboard(
        &run_dir.join("tb"),
        args.resume.then_some(progress.env_steps),
    )?;

    // ---- actors ----
    let sup = Supervisor::new(
        actor_binary()?,
        &run,
        &run_cfg,
        &run_dir.join("logs"),
        actors,
        progress.actor_seed_next,
    );
    let timing = Timing::from_timeout(Duration::from_secs_f64(args.actor_timeout));
    let mut crew = Crew::new(sup, timing, &run);
    crew.start()?;
    eprintln!(
        "learner: run {run} in {} with {actors} actor(s); iterations {}..{total_iterations}; more actors: actor run --run {run} --id <K>",
        run_dir.display(),
        progress.iteration + 1
    );

    let mut buffer = RolloutBuffer::new(obs_dim, act_dim);
    let started = Instant::now();
    let wall_before = progress.wall_time_s;
    let mut last_print: Option<Instant> = None;
    let mut first_return: Option<f64> = None;
    let mut interrupted = false;
    let checkpoint_every = cfg.run.checkpoint_every as u64;

    'training: while progress.iteration < total_iterations {
        // ---- line 4: collect trajectories with the current policy ----
        let iter_start = Instant::now();
        let norm = &learner.state.obs_norm;
        // Every publication gets a new version. A top-up (more steps asked for the same
        // parameters, after an actor was lost) gets one too, and chunks of every version
        // since `first_version` are of the current parameters: on-policy.
        let publish = |version: u64, need: usize, live: usize| {
            ports.publish_weights_with(
                WeightsHeader {
                    version,
                    steps_per_actor: need.div_ceil(live.max(1)) as u32,
                    obs_count: norm.count(),
                    ..Default::default()
                },
                &learner.state.policy_params,
                norm.mean(),
                norm.m2(),
            )
        };
        progress.policy_version += 1;
        let first_version = progress.policy_version;
        let share = cfg.trpo.batch_steps.div_ceil(crew.live().max(1));
        publish(first_version, cfg.trpo.batch_steps, crew.live()).map_err(|e| e.to_string())?;
        crew.assign(first_version, share);
        let mut last_progress = Instant::now();
        buffer.clear();
        while buffer.len() < cfg.trpo.batch_steps {
            if term.load(Ordering::Relaxed) {
                eprintln!(
                    "learner: signal received; abandoning iteration {}",
                    progress.iteration + 1
                );
                interrupted = true;
                break 'training;
            }
            // children reaped and replaced, heartbeats read, every actor judged
            let lost_actor = crew.tend(&ports, &mut progress)?;
            // A lost actor's share, or a batch that stopped growing, is asked for again.
            if lost_actor || last_progress.elapsed() >= STALL_TOP_UP {
                let need = cfg.trpo.batch_steps - buffer.len();
                progress.policy_version += 1;
                if lost_actor {
                    progress.shares_reassigned += 1;
                }
                eprintln!(
                    "learner: asking the actors for the missing {need} steps (version {})",
                    progress.policy_version
                );
                publish(progress.policy_version, need, crew.live()).map_err(|e| e.to_string())?;
                crew.assign(progress.policy_version, need.div_ceil(crew.live().max(1)));
                last_progress = Instant::now();
            }
            let Some(chunk) = ports
                .wait_chunk(Duration::from_millis(200))
                .map_err(|e| e.to_string())?
            else {
                continue;
            };
            let got = chunk.header().policy_version;
            let pid = chunk.header().actor_pid;
            if crew.is_void(pid, got) {
                // from an actor judged lost after this version went out: its share was
                // asked of the others
                progress.stale_chunks_dropped += 1;
                eprintln!(
                    "learner: dropped a late chunk of version {got} from lost actor {} (pid {pid})",
                    chunk.header().actor_id
                );
                continue;
            }
            let expect = ChunkExpect {
                policy_version: if (first_version..=progress.policy_version).contains(&got) {
                    got
                } else {
                    progress.policy_version
                },
                obs_dim,
                act_dim,
                max_steps: cfg.trpo.batch_steps,
            };
            match chunk.validate(&expect) {
                Ok(view) => {
                    buffer.push(&view);
                    crew.delivered(pid, got, view.layout.steps);
                    last_progress = Instant::now();
                }
                Err(e) if e.is_stale() => progress.stale_chunks_dropped += 1,
                Err(e) => {
                    progress.malformed_chunks_dropped += 1;
                    eprintln!(
                        "learner: dropped a malformed chunk from actor {} (pid {}): {e}",
                        chunk.header().actor_id,
                        chunk.header().actor_pid
                    );
                }
            }
        }

        // ---- lines 5–9: GAE, value fit, TRPO step ----
        let collect_s = iter_start.elapsed().as_secs_f64();
        let update_start = Instant::now();
        let batch = buffer.to_batch(&learner.state.obs_norm, cfg.obs_norm.update);
        let stats = learner.update(&batch);
        learner.state.obs_norm.update(buffer.raw_obs());
        let update_s = update_start.elapsed().as_secs_f64();
        progress.iteration += 1;
        progress.env_steps += buffer.len() as u64;

        // ---- bookkeeping: episodes, metrics, progress, checkpoint ----
        for e in &buffer.episodes {
            progress.recent_episodes.push(e);
        }
        let (mean_return, mean_vel, fall_rate) = window_stats(&progress);
        if first_return.is_none() {
            first_return = mean_return;
        }
        progress.wall_time_s = wall_before + started.elapsed().as_secs_f64();
        progress.actor_seed_next = crew.next_seed();
        let steps_per_sec = buffer.len() as f64 / iter_start.elapsed().as_secs_f64();
        metrics.append(&Row {
            iteration: progress.iteration,
            env_steps: progress.env_steps,
            wall_time_s: progress.wall_time_s,
            steps_per_sec,
            episodes: buffer.episodes.len() as u64,
            mean_return,
            mean_forward_velocity: mean_vel,
            fall_rate,
            kl: stats.trpo.kl,
            surrogate_improvement: stats.trpo.improvement,
            line_search_steps: stats.trpo.line_search_steps,
            step_accepted: stats.trpo.accepted,
            value_loss: stats.value.loss_after,
            entropy: stats.trpo.entropy,
            explained_variance: stats.explained_variance,
            batch_steps: buffer.len(),
            chunks: buffer.chunks,
            stale_chunks_dropped: progress.stale_chunks_dropped,
            malformed_chunks_dropped: progress.malformed_chunks_dropped,
            actor_restarts: progress.actor_restarts,
            actors_lost: progress.actors_lost,
            actors_killed: progress.actors_killed,
            shares_reassigned: progress.shares_reassigned,
            logp_gap: stats.behaviour_logp_gap,
            collect_s,
            update_s,
        })?;
        let due = last_print.is_none_or(|t| t.elapsed().as_secs_f64() >= args.progress_every)
            || progress.iteration == total_iterations;
        if due {
            last_print = Some(Instant::now());
            println!(
                "iter {:>5}/{total_iterations}  steps {:>9}  {:>6.0} steps/s  return {:>7}  vel {:>6}  falls {:>5}  kl {:.4}  actors {}",
                progress.iteration,
                progress.env_steps,
                steps_per_sec,
                fmt_opt(mean_return, 1),
                fmt_opt(mean_vel, 3),
                fmt_opt(fall_rate, 2),
                stats.trpo.kl,
                crew.live(),
            );
        }
        if progress.iteration % checkpoint_every == 0 {
            save(&ckpt_path, &cfg, &learner, &progress)?;
        }
    }

    // ---- shutdown: checkpoint, stop the actors ----
    progress.wall_time_s = wall_before + started.elapsed().as_secs_f64();
    progress.actor_seed_next = crew.next_seed();
    save(&ckpt_path, &cfg, &learner, &progress)?;
    let norm = &learner.state.obs_norm;
    let _ = ports.publish_weights_with(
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
    crew.stop_all(Duration::from_secs(3));
    let _ = std::fs::remove_file(&shared_cfg);
    let (mean_return, mean_forward_velocity, fall_rate) = window_stats(&progress);
    Ok(Summary {
        run,
        run_dir: run_dir.clone(),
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

/// The first policy version of a resumed learner: the start of the next block of 2³²
/// versions. A learner killed with -9 may have published versions past its last
/// checkpoint, with parameters the resumed one never had; their chunks (from an actor
/// that was stopped meanwhile, say) then fall below the new versions and are stale.
pub fn resumed_version(checkpointed: u64) -> u64 {
    ((checkpointed >> 32) + 1) << 32
}
