//! `actor`: the Go1 environment's command line — the rollout worker (`run`), the prior
//! baseline, evaluation, rendering and the speed benchmark.

use actor::{bench, episodes, eval, render, synthetic, worker};
use clap::{Parser, Subcommand};
use common::config::{ActionMode, Config};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

#[derive(Parser)]
#[command(
    name = "actor",
    version,
    about = "Go1 trotting environment: prior baseline, benchmark, rollout worker, evaluation"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Roll out the trot prior alone (Δa = 0) and print Table I statistics as JSON.
    Prior {
        /// Experiment config (TOML).
        #[arg(long)]
        config: PathBuf,
        /// Number of episodes.
        #[arg(long, default_value_t = 10)]
        episodes: usize,
        /// Seed of the first episode (episode k uses seed + k).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Threads (default: the number of cores).
        #[arg(long)]
        threads: Option<usize>,
    },
    /// One rollout worker of a running learner (`learner train` starts these itself;
    /// start more by hand to add cores to a running training).
    Run {
        /// Run name (the learner prints it; services are named per run).
        #[arg(long)]
        run: String,
        /// Actor id, unique within the run.
        #[arg(long)]
        id: u32,
        /// Seed of this actor's environment and action noise.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Experiment config; default: the one the learner of this run published.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Environments stepped in lockstep by this process (overrides the config's
        /// `actor.envs`).
        #[arg(long)]
        envs: Option<usize>,
    },
    /// A rollout worker that simulates nothing: it answers each weights version with a
    /// valid ready-made chunk of the steps asked of it (`learner bench-ingest` starts these).
    Synth {
        /// Run name.
        #[arg(long)]
        run: String,
        /// Actor id, unique within the run.
        #[arg(long)]
        id: u32,
        /// Ignored (the chunks are the same for every seed); accepted as `run` takes it.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Experiment config (its dimensions and batch size); default: the run's.
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Render one evaluation episode (the policy's mean action) offscreen to an H.264
    /// MP4 or a GIF, with a camera tracking the trunk from the side; prints JSON.
    Render {
        /// Training checkpoint; its config is used.
        #[arg(long)]
        checkpoint: Option<PathBuf>,
        /// Output file, FILE.mp4 or FILE.gif.
        #[arg(long)]
        out: PathBuf,
        /// Seconds of simulated time (the video is shorter if the robot falls).
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        #[arg(long, default_value_t = 640)]
        width: u32,
        #[arg(long, default_value_t = 360)]
        height: u32,
        /// Frames per second (default: the control rate; must divide it).
        #[arg(long)]
        fps: Option<f64>,
        /// Environment seed of the episode.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Render the prior alone (Δa = 0): with --config, or with a checkpoint's config.
        #[arg(long)]
        prior_only: bool,
        /// Experiment config (TOML), with --prior-only.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Push the trunk with this force (N), as `actor eval --push-newtons`.
        #[arg(long)]
        push_newtons: Option<f64>,
    },
    /// Measure env steps/s against bare mj_step/s of the same model; prints JSON.
    Bench {
        #[arg(long)]
        config: PathBuf,
        /// Measurement time in seconds.
        #[arg(long, default_value_t = 5.0)]
        seconds: f64,
        /// Instead: env steps/s of a rollout as an actor does it (normalization and a
        /// freshly initialized policy's sampled action each step), with no IPC; the
        /// baseline of `learner bench-rollout`.
        #[arg(long)]
        with_policy: bool,
        /// With --with-policy: env steps/s of one process stepping E environments in
        /// lockstep (batched policy forward), for each E of the comma-separated list,
        /// measured in turns in one run, e.g. `--envs 1,2,4,8`.
        #[arg(long, value_delimiter = ',', requires = "with_policy")]
        envs: Option<Vec<usize>>,
    },
    /// Evaluate a training checkpoint (its mean action unless --stochastic), or the prior
    /// alone with --prior-only: Table I statistics, gait metrics and, with
    /// --push-newtons, the push survival rate; the last line printed is one JSON object.
    Eval {
        /// Training checkpoint (RUN_DIR/checkpoint.ckpt); its config is used.
        #[arg(long)]
        checkpoint: Option<PathBuf>,
        /// Number of episodes.
        #[arg(long, default_value_t = 100)]
        episodes: usize,
        /// Seed of the first episode (episode k uses seed + k).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Sample Δa from the policy instead of taking its mean.
        #[arg(long)]
        stochastic: bool,
        /// Evaluate the same episodes twice, with the mean action and with sampled actions:
        /// one JSON object with the sections `mean_action` and `stochastic`.
        #[arg(long, conflicts_with_all = ["stochastic", "prior_only"])]
        both: bool,
        /// Push the trunk with this force (N): random forward/backward/left/right pushes
        /// of 0.2 s every 2–4 s.
        #[arg(long)]
        push_newtons: Option<f64>,
        /// Evaluate the prior alone (Δa = 0): with --config, or with a checkpoint's config.
        #[arg(long)]
        prior_only: bool,
        /// Experiment config (TOML), with --prior-only.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Threads (default: the number of cores).
        #[arg(long)]
        threads: Option<usize>,
        /// Write gait_diagram.png and joint_trajectories.png of the first episode here.
        #[arg(long)]
        plots: Option<PathBuf>,
    },
}

fn cores() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

fn run(cli: Cli) -> Result<(), String> {
    match cli.cmd {
        Cmd::Prior {
            config,
            episodes,
            seed,
            threads,
        } => {
            let mut cfg = Config::load(&config).map_err(|e| e.to_string())?;
            cfg.policy.mode = ActionMode::PriorOnly;
            let t0 = std::time::Instant::now();
            let eps = episodes::run_episodes(
                &cfg,
                episodes,
                seed,
                threads.unwrap_or_else(cores),
                |_| episodes::ZeroController,
            )?;
            let secs = t0.elapsed().as_secs_f64();
            let summaries: Vec<_> = eps.into_iter().map(|(s, _)| s).collect();
            let steps: usize = summaries.iter().map(|s| s.steps).sum();
            let stats = episodes::table_stats(&summaries);
            let mut json = serde_json::to_value(&stats).map_err(|e| e.to_string())?;
            json["env_steps_per_sec"] = (steps as f64 / secs).into();
            println!("{json}");
        }
        Cmd::Run {
            run,
            id,
            seed,
            config,
            envs,
        } => {
            let path = config.unwrap_or_else(|| common::config::run_config_path(&run));
            let mut cfg = Config::load(&path).map_err(|e| e.to_string())?;
            if let Some(e) = envs {
                cfg.actor.envs = e;
                cfg.validate(std::path::Path::new("--envs"))
                    .map_err(|e| e.to_string())?;
            }
            let stop = Arc::new(AtomicBool::new(false));
            for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
                signal_hook::flag::register(sig, stop.clone()).map_err(|e| e.to_string())?;
            }
            let fail_after = std::env::var("GO1TRPO_FAIL_AFTER_CHUNKS")
                .ok()
                .and_then(|v| v.parse().ok());
            let exit = worker::run_worker(&cfg, &run, id, seed, stop, fail_after)?;
            eprintln!("actor {id}: exiting ({exit:?})");
        }
        Cmd::Synth {
            run,
            id,
            seed: _,
            config,
        } => {
            let path = config.unwrap_or_else(|| common::config::run_config_path(&run));
            let cfg = Config::load(&path).map_err(|e| e.to_string())?;
            let stop = Arc::new(AtomicBool::new(false));
            for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
                signal_hook::flag::register(sig, stop.clone()).map_err(|e| e.to_string())?;
            }
            let exit = synthetic::run_synthetic(&cfg, &run, id, stop)?;
            eprintln!("actor {id} (synthetic): exiting ({exit:?})");
        }
        Cmd::Eval {
            checkpoint,
            episodes,
            seed,
            stochastic,
            both,
            push_newtons,
            prior_only,
            config,
            threads,
            plots,
        } => {
            let (cfg, policy) =
                eval::resolve(checkpoint.as_deref(), config.as_deref(), prior_only)?;
            let opts = eval::EvalOptions {
                episodes,
                seed,
                stochastic,
                push_newtons,
                threads: threads.unwrap_or_else(cores),
                plots,
            };
            let json = if both {
                let policy = policy.as_ref().ok_or("--both needs --checkpoint")?;
                serde_json::to_string(&eval::evaluate_both(&cfg, policy, &opts)?)
            } else {
                serde_json::to_string(&eval::evaluate(&cfg, policy.as_ref(), &opts)?)
            };
            println!("{}", json.map_err(|e| e.to_string())?);
        }
        Cmd::Render {
            checkpoint,
            out,
            seconds,
            width,
            height,
            fps,
            seed,
            prior_only,
            config,
            push_newtons,
        } => {
            let (cfg, policy) =
                eval::resolve(checkpoint.as_deref(), config.as_deref(), prior_only)?;
            let opts = render::RenderOptions {
                out,
                seconds,
                width,
                height,
                seed,
                fps,
                push_newtons,
            };
            let report = render::render(&cfg, policy.as_ref(), &opts)?;
            println!(
                "{}",
                serde_json::to_string(&report).map_err(|e| e.to_string())?
            );
        }
        Cmd::Bench {
            config,
            seconds,
            with_policy,
            envs,
        } => {
            let cfg = Config::load(&config).map_err(|e| e.to_string())?;
            let json = if let Some(envs) = envs {
                serde_json::to_string(&bench::bench_envs(&cfg, seconds, &envs)?)
            } else if with_policy {
                serde_json::to_string(&bench::bench_with_policy(&cfg, seconds)?)
            } else {
                serde_json::to_string(&bench::bench(&cfg, seconds)?)
            };
            println!("{}", json.map_err(|e| e.to_string())?);
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("actor: error: {e}");
            ExitCode::FAILURE
        }
    }
}
