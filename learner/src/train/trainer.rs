//! `learner train`: the [`Trainer`] and its loop, read as rsl_rl's `OnPolicyRunner.learn`
//! reads and as Algorithm 1: collect a batch of the current policy ([`Trainer::collect`],
//! line 4), update ([`Trainer::update`]: GAE, value fit, TRPO step, lines 5–9), log
//! ([`Trainer::log`]) and save ([`Trainer::save`]). Around the loop, the process plumbing
//! of a run ([`Session`]).

use crate::algo::Learner;
use crate::algo::learner::{UpdateStats, ValueFitInFlight, default_trpo_threads};
use crate::algo::rollout_buffer::RolloutBuffer;
use crate::algo::trpo::shards::Pool;
use crate::algo::value_fit::ValueFitStats;
use crate::output::progress_line::ProgressPrinter;
use crate::train::checkpoint::save;
use crate::train::collect::{Collected, Collector};
use crate::train::log::{Timings, metrics_row, window_stats};
use crate::train::progress::Progress;
use crate::train::session::Session;
use crate::train::start::{check_run_dir, start};
use common::config::Config;
use common::metrics::Row as MetricsRow;
use common::transport::Capacity;
use serde::Serialize;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

pub use crate::train::args::TrainArgs;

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
    /// Chunks refused for another config's digest (part of `malformed_chunks_dropped`).
    pub foreign_config_chunks: u64,
    pub interrupted: bool,
    pub checkpoint: PathBuf,
}

/// Run a training. `term` is set by SIGINT/SIGTERM.
pub fn train(args: &TrainArgs, term: Arc<AtomicBool>) -> anyhow::Result<Summary> {
    Trainer::new(args, term)?.learn()
}

/// Batches in a row in which every finished episode diverged that stop a run.
pub(crate) const MAX_DIVERGED_BATCHES: u32 = 3;

/// A training run between its start and its summary: the config, the learner and the
/// run's counters, the process plumbing, and what one iteration hands to the next.
pub struct Trainer {
    cfg: Config,
    learner: Learner,
    progress: Progress,
    session: Session,
    buffer: RolloutBuffer,
    /// Set by SIGINT/SIGTERM/SIGHUP.
    term: Arc<AtomicBool>,
    run_dir: PathBuf,
    ckpt_path: PathBuf,
    total_iterations: u64,
    min_share: usize,
    checkpoint_every: u64,
    started: Instant,
    /// The wall time of the run before this process (of the checkpoint resumed from).
    wall_before: f64,
    printer: ProgressPrinter,
    first_return: Option<f64>,
    /// Iteration k's value fit runs on while the actors collect batch k + 1 (it is needed
    /// only for that batch's GAE); its metrics row waits for it. Checkpoints wait for it too.
    in_flight: Option<(ValueFitInFlight, MetricsRow)>,
    /// A checkpoint due at the end of iteration k is written once batch k + 1 has been
    /// asked for (the actors collect meanwhile), from the progress of iteration k.
    checkpoint_due: Option<Progress>,
    /// `--snapshot-every`.
    snapshot_every: Option<u64>,
}

/// With `--snapshot-every k`: a copy of the checkpoint just written at `iteration`, when k
/// divides it, in DIR/snapshots/ (written to a temporary name, then renamed).
fn keep_snapshot(
    run_dir: &std::path::Path,
    ckpt: &std::path::Path,
    every: Option<u64>,
    iteration: u64,
) -> anyhow::Result<()> {
    let Some(k) = every else { return Ok(()) };
    if iteration == 0 || !iteration.is_multiple_of(k) {
        return Ok(());
    }
    let dir = run_dir.join("snapshots");
    std::fs::create_dir_all(&dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
    let dst = dir.join(format!("iter_{iteration:06}.ckpt"));
    let tmp = dst.with_extension("ckpt.tmp");
    std::fs::copy(ckpt, &tmp).map_err(|e| anyhow::anyhow!("{}: {e}", tmp.display()))?;
    std::fs::rename(&tmp, &dst).map_err(|e| anyhow::anyhow!("{}: {e}", dst.display()))
}

impl Trainer {
    /// Everything before the first iteration: the arguments checked, config and state
    /// fresh or resumed (refused before anything is touched), the TRPO step's threads,
    /// then the [`Session`] (lock, ports, metrics files, actors).
    pub fn new(args: &TrainArgs, term: Arc<AtomicBool>) -> anyhow::Result<Self> {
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
        check_run_dir(&args.run_dir)?;
        let (mut cfg, mut learner, progress) = start(
            &ckpt_path,
            args.resume,
            args.config.as_deref(),
            args.seed,
            args.steps_per_actor,
            args.init_from.as_deref(),
        )?;
        // the batch: trpo.batch_steps, or actors × trpo.steps_per_actor
        if let Some(s) = args.steps_per_actor {
            cfg.trpo.steps_per_actor = Some(s);
            cfg.validate(std::path::Path::new("--steps-per-actor"))?;
        }
        cfg.trpo.batch_steps = cfg.trpo.batch_for(actors)?;
        learner.trpo = cfg.trpo.clone();
        if let Some(k) = args.snapshot_every {
            let every = cfg.run.checkpoint_every as u64;
            if k == 0 || !k.is_multiple_of(every) {
                return Err(anyhow::anyhow!(
                    "--snapshot-every {k} must be a positive multiple of run.checkpoint_every ({every})"
                ));
            }
        }
        let total_iterations = args.iterations.unwrap_or(cfg.trpo.iterations) as u64;
        if args.min_share == 0 {
            return Err(anyhow::anyhow!("--min-share must be at least 1"));
        }
        if !(args.actor_timeout.is_finite() && args.actor_timeout > 0.0) {
            return Err(anyhow::anyhow!(
                "--actor-timeout must be a positive number of seconds, got {}",
                args.actor_timeout
            ));
        }
        learner.trpo_pool = Pool::new(match args.threads {
            Some(0) => return Err(anyhow::anyhow!("--threads must be at least 1")),
            Some(t) => t,
            None => default_trpo_threads(),
        })?;
        let session = Session::open(args, &cfg, &learner, &progress, actors)?;
        let run = &session.run;
        tracing::info!(
            "run {run} in {} with {actors} actor(s); iterations {}..{total_iterations}; more actors: actor run --run {run} --id <K>",
            args.run_dir.display(),
            progress.iteration + 1
        );
        Ok(Self {
            buffer: RolloutBuffer::new(cfg.obs_dim(), cfg.act_dim()),
            started: Instant::now(),
            wall_before: progress.wall_time_s,
            printer: ProgressPrinter::new(args.progress_every, total_iterations),
            first_return: None,
            checkpoint_every: cfg.run.checkpoint_every as u64,
            in_flight: None,
            checkpoint_due: None,
            snapshot_every: args.snapshot_every,
            term,
            run_dir: args.run_dir.clone(),
            ckpt_path,
            total_iterations,
            min_share: args.min_share,
            cfg,
            learner,
            progress,
            session,
        })
    }

    /// The loop: collect, update, log, save, until the last iteration or a signal; then
    /// the last checkpoint, the actors stopped, and the run's summary.
    pub fn learn(mut self) -> anyhow::Result<Summary> {
        let mut interrupted = false;
        let mut diverging = false;
        while self.progress.iteration < self.total_iterations {
            // ---- collect (line 4) ----
            let iter_start = Instant::now();
            if self.collect()? == Collected::Interrupted {
                interrupted = true;
                break;
            }
            let collect_s = iter_start.elapsed().as_secs_f64();

            // ---- update (lines 5–9; line 6 of the previous iteration finishes first) ----
            let update_start = Instant::now();
            let (stats, fit) = self.update()?;
            let update_s = update_start.elapsed().as_secs_f64();
            self.count_iteration();

            // ---- log ----
            let timings = Timings {
                collect_s,
                update_s,
                steps_per_sec: self.buffer.len() as f64 / iter_start.elapsed().as_secs_f64(),
            };
            self.log(&stats, fit, &timings);

            // ---- save (after the next batch is asked for; at once after the last iteration) ----
            self.save();
            if self.progress.diverged_streak >= MAX_DIVERGED_BATCHES {
                diverging = true;
                break;
            }
        }
        let streak = self.progress.diverged_streak;
        let summary = self.finish(interrupted)?;
        if diverging {
            anyhow::bail!(
                "every episode of the last {streak} batches ended in a diverged simulation \
                 (non-finite or exploding state); stopped: check the [sim] settings of the config \
                 (metrics.csv: diverged_episodes)"
            );
        }
        Ok(summary)
    }

    /// The "collect" step: ask the actors for a batch of the current parameters, write
    /// the checkpoint due from the previous iteration while they collect, and gather the
    /// batch into the buffer.
    fn collect(&mut self) -> anyhow::Result<Collected> {
        let need = self.cfg.trpo.batch_steps;
        let first_version = self.collector().publish(need)?;
        if let Some(at) = self.checkpoint_due.take() {
            self.land_value_fit()?;
            save(&self.ckpt_path, &self.cfg, &self.learner, &at)?;
            keep_snapshot(
                &self.run_dir,
                &self.ckpt_path,
                self.snapshot_every,
                at.iteration,
            )?;
        }
        self.collector().gather(first_version)
    }

    /// The collect step's view of the run.
    fn collector(&mut self) -> Collector<'_> {
        Collector {
            ports: &self.session.ports,
            crew: &mut self.session.crew,
            cfg: &self.cfg,
            state: &self.learner.state,
            progress: &mut self.progress,
            buffer: &mut self.buffer,
            term: &self.term,
            min_share: self.min_share,
        }
    }

    /// The "update" step: the previous iteration's value fit lands (and its row is
    /// logged), then [`Learner::start_learn`] on the batch; its value fit runs on.
    fn update(&mut self) -> anyhow::Result<(UpdateStats, ValueFitInFlight)> {
        self.land_value_fit()?;
        Ok(self.learner.start_learn(&self.buffer))
    }

    /// The iteration counted in the run's progress.
    fn count_iteration(&mut self) {
        self.progress.record_iteration(&self.buffer);
        self.progress.wall_time_s = self.wall_before + self.started.elapsed().as_secs_f64();
        self.progress.actor_seed_next = self.session.crew.next_seed();
    }

    /// The "log" step: the iteration's metrics row, held until its value fit lands.
    fn log(&mut self, stats: &UpdateStats, fit: ValueFitInFlight, timings: &Timings) {
        let mut row = metrics_row(&self.progress, &self.buffer, stats, timings);
        let losses = self.session.crew.take_losses();
        row.chunks_lost = losses.chunks;
        row.heartbeats_lost = losses.heartbeats;
        self.in_flight = Some((fit, row));
    }

    /// The "save" step: a checkpoint due at the end of this iteration is written by the
    /// next [`Trainer::collect`] once the next batch has been asked for (the last one by
    /// [`Trainer::finish`]).
    fn save(&mut self) {
        if self
            .progress
            .iteration
            .is_multiple_of(self.checkpoint_every)
        {
            self.checkpoint_due = Some(self.progress.clone());
        }
    }

    /// Wait for the value fit in flight, if any, and write its iteration's row.
    fn land_value_fit(&mut self) -> anyhow::Result<()> {
        if let Some((fit, row)) = self.in_flight.take() {
            let value = self.learner.finish_value_fit(fit);
            self.emit(row, value)?;
        }
        Ok(())
    }

    /// Append an iteration's row (metrics.csv, TensorBoard) with its value loss, and print
    /// its progress line when due.
    fn emit(&mut self, mut row: MetricsRow, value: ValueFitStats) -> anyhow::Result<()> {
        row.value_loss = value.loss_after;
        if self.first_return.is_none() {
            self.first_return = row.mean_return;
        }
        self.session.metrics.append(&row)?;
        self.printer.maybe_print(&row, self.session.crew.live());
        Ok(())
    }

    /// Shutdown: the last row and checkpoint, the actors stopped, the summary.
    fn finish(mut self, interrupted: bool) -> anyhow::Result<Summary> {
        self.land_value_fit()?;
        let progress = &mut self.progress;
        progress.wall_time_s = self.wall_before + self.started.elapsed().as_secs_f64();
        progress.actor_seed_next = self.session.crew.next_seed();
        save(&self.ckpt_path, &self.cfg, &self.learner, progress)?;
        keep_snapshot(
            &self.run_dir,
            &self.ckpt_path,
            self.snapshot_every,
            progress.iteration,
        )?;
        let run = self.session.run.clone();
        self.session.close(&self.learner, progress);
        let (mean_return, mean_forward_velocity, fall_rate) = window_stats(progress);
        Ok(Summary {
            run,
            run_dir: self.run_dir,
            iterations: progress.iteration,
            env_steps: progress.env_steps,
            wall_time_s: progress.wall_time_s,
            mean_return,
            mean_forward_velocity,
            fall_rate,
            first_mean_return: self.first_return,
            actor_restarts: progress.actor_restarts,
            actors_lost: progress.actors_lost,
            actors_killed: progress.actors_killed,
            shares_reassigned: progress.shares_reassigned,
            stale_chunks_dropped: progress.stale_chunks_dropped,
            malformed_chunks_dropped: progress.malformed_chunks_dropped,
            foreign_config_chunks: progress.foreign_config_chunks(),
            interrupted,
            checkpoint: self.ckpt_path,
        })
    }
}
