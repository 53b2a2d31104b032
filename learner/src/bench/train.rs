//! `learner bench-train`: end-to-end training speed against the physics limit of the
//! machine, both measured in one run. It trains the config in a scratch run directory for
//! `--seconds` after a warm-up (actor start, first batches), and measures the
//! single-environment speed (the actor binary's `bench --with-policy`: one MuJoCo Go1,
//! the observation normalizer and the policy forward, no IPC) once before and once after
//! the training; the physics limit is cores × the mean of the two. The learner's own CPU
//! time over the measured window says how much of the machine the update took from the
//! actors. With `--rounds N` it alternates N trainings with N + 1 single-environment
//! measurements (each round's physics limit from the measurements on both sides of it)
//! and reports the median round, so a VM whose speed drifts within a minute does not
//! decide the ratio by one measurement.

use crate::bench::rollout::single_process;
use crate::supervise::supervisor::actor_binary;
use crate::train::{TrainArgs, train};
use common::config::Config;
use nix::sys::resource::{UsageWho, getrusage};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

#[derive(Debug, Clone, clap::Args)]
pub struct BenchTrainArgs {
    /// Experiment config (TOML) to train.
    #[arg(long)]
    pub config: PathBuf,
    /// Seconds of training measured (after the warm-up).
    #[arg(long, default_value_t = 30.0)]
    pub seconds: f64,
    /// Seconds of training before the measured window.
    #[arg(long, default_value_t = 5.0)]
    pub warmup: f64,
    /// Seconds of each single-environment measurement (one before, one after training).
    #[arg(long, default_value_t = 5.0)]
    pub single_seconds: f64,
    /// Actor processes (default: the number of cores, as `learner train`).
    #[arg(long)]
    pub actors: Option<usize>,
    /// Threads of the TRPO step (default: as `learner train`).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Environment steps per actor and batch (as `learner train --steps-per-actor`).
    #[arg(long)]
    pub steps_per_actor: Option<usize>,
    /// Rounds of training, each from a fresh run, between single-environment measurements;
    /// the report is the round of median ratio, with every round's figures beside it.
    #[arg(long, default_value_t = 1)]
    pub rounds: usize,
}

#[derive(Debug, Serialize)]
pub struct BenchTrainResult {
    pub config: String,
    pub cores: usize,
    pub actors: usize,
    pub batch_steps: usize,
    /// Env steps per second of training over the measured window (metrics.csv rows).
    pub train_env_steps_per_sec: f64,
    /// Single-environment env steps/s (mean of the measurements before and after).
    pub single_env_steps_per_sec: f64,
    pub single_env_steps_per_sec_before: f64,
    pub single_env_steps_per_sec_after: f64,
    /// cores × single_env_steps_per_sec.
    pub physics_limit_env_steps_per_sec: f64,
    /// train_env_steps_per_sec / physics_limit_env_steps_per_sec.
    pub ratio: f64,
    /// Iterations in the measured window.
    pub iterations: usize,
    pub seconds: f64,
    /// Mean seconds per iteration: collecting (actors stepping, the value fit of the
    /// previous iteration beside them) and the update between two batches (TRPO step).
    pub collect_s: f64,
    pub update_s: f64,
    /// The learner's CPU seconds per iteration (all its threads) over the window, and as a
    /// share of the machine (cores × wall time).
    pub learner_cpu_s_per_iteration: f64,
    pub learner_cpu_share: f64,
    /// The learner's CPU microseconds per collected env step (all its threads).
    pub learner_cpu_us_per_sample: f64,
}

/// The report: the median round's figures, the range of the ratio, then every round's
/// full figures in round order (the median one among them).
#[derive(Debug, Serialize)]
pub struct BenchTrainReport<'a> {
    #[serde(flatten)]
    pub median: &'a BenchTrainResult,
    pub ratio_min: f64,
    pub ratio_max: f64,
    pub rounds: &'a [BenchTrainResult],
}

/// CPU seconds of this process so far, all threads (user and system).
pub(crate) fn cpu_seconds() -> f64 {
    getrusage(UsageWho::RUSAGE_SELF)
        .map(|u| {
            let t = |tv: nix::sys::time::TimeVal| tv.tv_sec() as f64 + tv.tv_usec() as f64 * 1e-6;
            t(u.user_time()) + t(u.system_time())
        })
        .unwrap_or(f64::NAN)
}

/// (env_steps, wall_time_s, collect_s, update_s) of every row of a metrics.csv.
fn read_rows(path: &Path) -> anyhow::Result<Vec<[f64; 4]>> {
    let mut r =
        csv::Reader::from_path(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let head = r.headers()?.clone();
    let col = |name: &str| {
        head.iter()
            .position(|h| h == name)
            .ok_or_else(|| anyhow::anyhow!("{}: no column {name}", path.display()))
    };
    let idx = [
        col("env_steps")?,
        col("wall_time_s")?,
        col("collect_s")?,
        col("update_s")?,
    ];
    let mut rows = Vec::new();
    for rec in r.records() {
        let rec = rec.map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let mut v = [0.0; 4];
        for (k, &i) in idx.iter().enumerate() {
            v[k] = rec[i]
                .parse()
                .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        }
        rows.push(v);
    }
    Ok(rows)
}

pub fn run(args: &BenchTrainArgs) -> anyhow::Result<()> {
    if !(args.seconds > 0.0 && args.warmup >= 0.0 && args.single_seconds > 0.0) {
        return Err(anyhow::anyhow!(
            "--seconds and --single-seconds must be positive, --warmup ≥ 0"
        ));
    }
    if args.rounds == 0 {
        return Err(anyhow::anyhow!("--rounds must be at least 1"));
    }
    let cfg = Config::load(&args.config)?;
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let actors = args.actors.unwrap_or(cores);
    let actor = actor_binary()?;

    let mut before = single_process(&actor, &args.config, args.single_seconds)?;
    let mut results = Vec::with_capacity(args.rounds);
    for round in 0..args.rounds {
        let (r, after) = one_round(args, &cfg, cores, actors, &actor, before)?;
        if args.rounds > 1 {
            eprintln!(
                "learner: bench-train round {}/{}: ratio {:.3} ({:.0} env steps/s against {} x {:.0})",
                round + 1,
                args.rounds,
                r.ratio,
                r.train_env_steps_per_sec,
                cores,
                r.single_env_steps_per_sec
            );
        }
        results.push(r);
        before = after;
    }
    let ratio_min = results
        .iter()
        .map(|r| r.ratio)
        .fold(f64::INFINITY, f64::min);
    let ratio_max = results
        .iter()
        .map(|r| r.ratio)
        .fold(f64::NEG_INFINITY, f64::max);
    // the median round (the lower middle one of an even count), the rounds kept in order
    let mut by_ratio: Vec<usize> = (0..results.len()).collect();
    by_ratio.sort_by(|&a, &b| results[a].ratio.total_cmp(&results[b].ratio));
    let report = BenchTrainReport {
        median: &results[by_ratio[(results.len() - 1) / 2]],
        ratio_min,
        ratio_max,
        rounds: &results,
    };
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}

/// One training window from a fresh run, then the single-environment measurement after
/// it; `before` is the one before it. Returns the round's figures and that measurement.
fn one_round(
    args: &BenchTrainArgs,
    cfg: &Config,
    cores: usize,
    actors: usize,
    actor: &Path,
    before: f64,
) -> anyhow::Result<(BenchTrainResult, f64)> {
    let dir = std::env::temp_dir().join(format!("go1trpo-bench-train-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let train_args = TrainArgs {
        config: Some(args.config.clone()),
        actors: Some(actors),
        iterations: Some(usize::MAX / 2),
        run_dir: dir.clone(),
        resume: false,
        init_from: None,
        seed: None,
        progress_every: 5.0,
        actor_timeout: crate::train::args::HEARTBEAT_TIMEOUT.as_secs_f64(),
        min_share: crate::train::args::MIN_SHARE,
        actor_bin: Some(actor.to_path_buf()),
        threads: args.threads,
        steps_per_actor: args.steps_per_actor,
        snapshot_every: None,
    };
    // The timer ends the training like SIGTERM does, after the warm-up and the window,
    // and reads the learner's CPU time at both ends of the window.
    let term = Arc::new(AtomicBool::new(false));
    let (warm, window) = (args.warmup, args.seconds);
    let timer = {
        let term = term.clone();
        std::thread::spawn(move || {
            let t0 = Instant::now();
            std::thread::sleep(Duration::from_secs_f64(warm));
            let (c0, w0) = (cpu_seconds(), t0.elapsed().as_secs_f64());
            std::thread::sleep(Duration::from_secs_f64(window));
            let (c1, w1) = (cpu_seconds(), t0.elapsed().as_secs_f64());
            term.store(true, Ordering::SeqCst);
            (c1 - c0, w1 - w0)
        })
    };
    let trained = train(&train_args, term.clone());
    term.store(true, Ordering::SeqCst);
    let (cpu_s, cpu_wall_s) = timer
        .join()
        .map_err(|_| anyhow::anyhow!("timer thread panicked"))?;
    trained?;
    let rows = read_rows(&dir.join("metrics.csv"));
    let _ = std::fs::remove_dir_all(&dir);
    let rows = rows?;

    let after = single_process(actor, &args.config, args.single_seconds)?;

    // The window: from the last row before the warm-up ended to the last row.
    let first = rows
        .iter()
        .rposition(|r| r[1] <= args.warmup)
        .ok_or_else(|| {
            anyhow::anyhow!("no iteration finished during the warm-up: lengthen --warmup")
        })?;
    let window_rows = &rows[first + 1..];
    let (Some(a), Some(b)) = (rows.get(first), rows.last()) else {
        return Err(anyhow::anyhow!("no rows"));
    };
    if window_rows.is_empty() || b[1] <= a[1] {
        return Err(anyhow::anyhow!(
            "no iteration finished in the window: lengthen --seconds"
        ));
    }
    let iterations = window_rows.len();
    let seconds = b[1] - a[1];
    let mean = |k: usize| window_rows.iter().map(|r| r[k]).sum::<f64>() / iterations as f64;
    let single = 0.5 * (before + after);
    let train_sps = (b[0] - a[0]) / seconds;
    let limit = cores as f64 * single;
    let mut batch_cfg = cfg.trpo.clone();
    if args.steps_per_actor.is_some() {
        batch_cfg.steps_per_actor = args.steps_per_actor;
    }
    let batch_steps = batch_cfg.batch_for(actors)?;
    let cpu_per_window = cpu_s * seconds / cpu_wall_s;
    let r = BenchTrainResult {
        config: args.config.display().to_string(),
        cores,
        actors,
        batch_steps,
        train_env_steps_per_sec: train_sps,
        single_env_steps_per_sec: single,
        single_env_steps_per_sec_before: before,
        single_env_steps_per_sec_after: after,
        physics_limit_env_steps_per_sec: limit,
        ratio: train_sps / limit,
        iterations,
        seconds,
        collect_s: mean(2),
        update_s: mean(3),
        learner_cpu_s_per_iteration: cpu_per_window / iterations as f64,
        learner_cpu_share: cpu_s / (cpu_wall_s * cores as f64),
        learner_cpu_us_per_sample: cpu_per_window / (b[0] - a[0]) * 1e6,
    };
    Ok((r, after))
}
