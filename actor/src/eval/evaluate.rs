//! Evaluation behind `actor eval`: a trained policy (its mean action, or sampled with
//! `stochastic`) or the prior alone, run for N episodes spread over threads, reduced to the
//! paper's Table I statistics, the gait metrics of [`crate::eval::gait_metrics`] and, with pushes,
//! the push survival rate.
//!
//! Episode k uses the environment seed `seed + k`, and its action noise and push schedule are
//! drawn from generators seeded from that same number, so a report depends on the seed only,
//! not on the number of threads.
//!
//! Pushes: see `pushes.rs`.

use crate::env::Go1Env;
use crate::eval::controller::{EvalController, Trace};
use crate::eval::episodes::{self, EpisodeSummary, TableStats, cores, run_episode, table_stats};
use crate::eval::gait_classifier::{GaitClassification, PairSums};
use crate::eval::gait_metrics::{GaitMetrics, mean_over_episodes};
use crate::eval::pushes::{PushDirection, push_schedule};
use crate::eval::robustness::{
    EpisodePushes, OperatingPoint, OperatingSums, PushAttribution, episode_pushes, push_attribution,
};
use common::config::{ActionMode, Config};
use common::plot::gait::{gait_diagram, joint_trajectories};
use serde::Serialize;
use std::path::{Path, PathBuf};

pub use common::policy_snapshot::{TrainedPolicy, load_policy};

/// Seconds of the first episode drawn by `--plots`.
pub(crate) const PLOT_SECONDS: f64 = 5.0;

#[derive(Debug, clap::Args)]
pub struct EvalArgs {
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
    /// Direction of every push relative to the trunk's heading, with --push-newtons
    /// (random: each push draws one of the four; a forced direction keeps the push times).
    #[arg(long, value_enum, default_value_t = PushDirection::Random)]
    push_direction: PushDirection,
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
    /// With a commanded config: hold each command of the grid vx ∈ {-0.5, 0, 0.5, 1},
    /// vy ∈ {-0.3, 0, 0.3}, wz ∈ {-1, 0, 1} for --grid-episodes episodes and report the
    /// tracking error per command (JSON on stdout, a markdown table on stderr).
    #[arg(long, conflicts_with_all = ["both", "push_newtons", "stochastic"])]
    command_grid: bool,
    /// Episodes per command of --command-grid.
    #[arg(long, default_value_t = 2)]
    grid_episodes: usize,
    /// Seconds per episode of --command-grid (default: the config's episode length).
    #[arg(long)]
    grid_seconds: Option<f64>,
    /// Also write grid.json and grid.md of --command-grid into this directory.
    #[arg(long)]
    grid_out: Option<PathBuf>,
}

/// `actor eval`: evaluates and prints the report (or, with `--both`, the two) as JSON.
pub fn run(args: &EvalArgs) -> anyhow::Result<()> {
    let (cfg, policy) = resolve(
        args.checkpoint.as_deref(),
        args.config.as_deref(),
        args.prior_only,
    )?;
    if args.command_grid {
        return run_grid(args, &cfg, policy.as_ref());
    }
    let opts = EvalOptions {
        episodes: args.episodes,
        seed: args.seed,
        stochastic: args.stochastic,
        push_newtons: args.push_newtons,
        push_direction: args.push_direction,
        threads: args.threads.unwrap_or_else(cores),
        plots: args.plots.clone(),
    };
    let json = if args.both {
        let policy = policy
            .as_ref()
            .ok_or_else(|| anyhow::anyhow!("--both needs --checkpoint"))?;
        serde_json::to_string(&evaluate_both(&cfg, policy, &opts)?)
    } else {
        serde_json::to_string(&evaluate(&cfg, policy.as_ref(), &opts)?)
    };
    println!("{}", json?);
    Ok(())
}

/// `actor eval --command-grid`.
fn run_grid(args: &EvalArgs, cfg: &Config, policy: Option<&TrainedPolicy>) -> anyhow::Result<()> {
    use crate::eval::command_grid::{evaluate_grid, table};
    let steps = match args.grid_seconds {
        None => cfg.sim.episode_steps,
        Some(s) if s.is_finite() && s > 0.0 => ((s / cfg.control_dt()).round() as usize).max(1),
        Some(s) => return Err(anyhow::anyhow!("--grid-seconds must be positive, got {s}")),
    };
    let threads = args.threads.unwrap_or_else(cores);
    let report = evaluate_grid(cfg, policy, args.grid_episodes, steps, args.seed, threads)?;
    let json = serde_json::to_string_pretty(&report)?;
    let md = table(&report);
    if let Some(dir) = &args.grid_out {
        std::fs::create_dir_all(dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
        for (name, text) in [("grid.json", &json), ("grid.md", &md)] {
            let path = dir.join(name);
            std::fs::write(&path, text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        }
    }
    eprint!("{md}");
    println!("{json}");
    Ok(())
}

/// What to evaluate and how.
#[derive(Debug, Clone)]
pub struct EvalOptions {
    pub episodes: usize,
    /// Seed of episode 0 (episode k uses seed + k).
    pub seed: u64,
    /// Sample Δa from the policy instead of taking its mean.
    pub stochastic: bool,
    /// Push force in N; `None`: no pushes.
    pub push_newtons: Option<f64>,
    /// Which way the pushes point (heading-relative); `Random` by default.
    pub push_direction: PushDirection,
    pub threads: usize,
    /// Write gait_diagram.png and joint_trajectories.png of episode 0 here.
    pub plots: Option<PathBuf>,
}

/// Result of one evaluated episode.
struct EpisodeResult {
    summary: EpisodeSummary,
    gait: GaitMetrics,
    gait_pairs: PairSums,
    pushes: usize,
    operating: OperatingSums,
    attribution: EpisodePushes,
    /// Kept for episode 0 only (the plots).
    trace: Option<Trace>,
}

/// `actor eval --both`: the same episodes (seeds) with the mean action and with sampled
/// actions, since the paper does not say which its Table I used.
#[derive(Debug, Clone, Serialize)]
pub struct BothReport {
    pub mean_action: EvalReport,
    pub stochastic: EvalReport,
}

/// [`evaluate`] twice, mean action then sampled (plots, if asked for, of the mean action).
pub fn evaluate_both(
    cfg: &Config,
    policy: &TrainedPolicy,
    opts: &EvalOptions,
) -> anyhow::Result<BothReport> {
    let mean_action = evaluate(
        cfg,
        Some(policy),
        &EvalOptions {
            stochastic: false,
            ..opts.clone()
        },
    )?;
    let stochastic = evaluate(
        cfg,
        Some(policy),
        &EvalOptions {
            stochastic: true,
            plots: None,
            ..opts.clone()
        },
    )?;
    Ok(BothReport {
        mean_action,
        stochastic,
    })
}

/// The report `actor eval` prints as JSON.
#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    /// `trained` or `prior_only`.
    pub controller: &'static str,
    pub seed: u64,
    pub stochastic: bool,
    #[serde(flatten)]
    pub table: TableStats,
    /// Gait metrics, each the mean over episodes (see `gait_metrics`).
    #[serde(flatten)]
    pub gait: GaitMetrics,
    /// Ours (issue 23): the preset of the gait library the foot contacts match, pooled over
    /// the episodes (`gait_classifier`).
    pub gait_classification: GaitClassification,
    /// Episodes that ended by divergence (counted as falls too).
    pub diverged: usize,
    pub mean_episode_steps: f64,
    pub push_newtons: Option<f64>,
    /// Fraction of episodes that did not fall, with pushes.
    pub push_survival_rate: Option<f64>,
    pub mean_pushes_per_episode: Option<f64>,
    /// With pushes: the direction option (`random`, or the one forced).
    pub push_direction: Option<PushDirection>,
    /// With pushes: which push preceded each fall, and survival per push direction.
    pub push_attribution: Option<PushAttribution>,
    /// Trunk height, roll and pitch, stance and residual saturation over all steps.
    pub operating_point: OperatingPoint,
    /// Training iterations and env steps of the checkpoint (none for the prior alone).
    pub checkpoint_iteration: Option<u64>,
    pub checkpoint_env_steps: Option<u64>,
    pub env_steps_per_sec: f64,
}

/// Evaluate `policy` (or, with `None`, Δa = 0 in the config's mode) under `cfg`.
pub fn evaluate(
    cfg: &Config,
    policy: Option<&TrainedPolicy>,
    opts: &EvalOptions,
) -> anyhow::Result<EvalReport> {
    if opts.episodes == 0 {
        return Err(anyhow::anyhow!("--episodes must be at least 1"));
    }
    if let Some(f) = opts.push_newtons
        && !(f.is_finite() && f >= 0.0)
    {
        return Err(anyhow::anyhow!(
            "--push-newtons must be finite and >= 0, got {f}"
        ));
    }
    let dt = cfg.control_dt();
    let alpha =
        (policy.is_some() && cfg.policy.mode == ActionMode::Residual).then_some(cfg.policy.alpha);
    let t0 = std::time::Instant::now();
    let results = episodes::spread(opts.episodes, opts.threads, |k| {
        let episode_seed = opts.seed.wrapping_add(k as u64);
        let mut env = Go1Env::new(cfg, episode_seed)?;
        let pushes = opts.push_newtons.map_or_else(Vec::new, |f| {
            push_schedule(
                episode_seed,
                cfg.sim.episode_steps,
                dt,
                f,
                opts.push_direction,
            )
        });
        let mut ctrl =
            EvalController::new(cfg, policy, opts.stochastic, episode_seed).with_pushes(pushes);
        let summary = run_episode(&mut env, &mut ctrl);
        let pushes = ctrl.pushes_started;
        let samples = ctrl.trace.samples();
        let operating = OperatingSums::of(&samples, alpha);
        let attribution = episode_pushes(
            episode_seed,
            ctrl.started_pushes(),
            summary.steps,
            summary.fell,
            &samples,
            dt,
            alpha,
        );
        let t = ctrl.trace;
        let gait = GaitMetrics::of_episode(&t.contacts, &t.joint_pos, &t.base_xy, &t.foot_z, dt);
        let gait_pairs = PairSums::of_episode(&t.contacts, dt);
        Ok(EpisodeResult {
            summary,
            gait,
            gait_pairs,
            pushes,
            operating,
            attribution,
            trace: (k == 0).then_some(t),
        })
    })?;
    let secs = t0.elapsed().as_secs_f64();
    let summaries: Vec<EpisodeSummary> = results.iter().map(|r| r.summary).collect();
    let gaits: Vec<GaitMetrics> = results.iter().map(|r| r.gait).collect();
    let steps: usize = summaries.iter().map(|s| s.steps).sum();
    let table = table_stats(&summaries);
    let n = results.len() as f64;
    let mut operating = OperatingSums::default();
    let mut gait_pairs = PairSums::default();
    for r in &results {
        operating.add(&r.operating);
        gait_pairs.add(&r.gait_pairs);
    }
    let attribution: Vec<EpisodePushes> = results.iter().map(|r| r.attribution.clone()).collect();
    if let Some(dir) = &opts.plots
        && let Some(trace) = results[0].trace.as_ref()
    {
        write_plots(dir, trace, dt)?;
    }
    Ok(EvalReport {
        controller: if policy.is_some() {
            "trained"
        } else {
            "prior_only"
        },
        seed: opts.seed,
        stochastic: opts.stochastic,
        push_survival_rate: opts.push_newtons.map(|_| 1.0 - table.fall_rate),
        mean_pushes_per_episode: opts
            .push_newtons
            .map(|_| results.iter().map(|r| r.pushes).sum::<usize>() as f64 / n),
        push_newtons: opts.push_newtons,
        push_direction: opts.push_newtons.map(|_| opts.push_direction),
        push_attribution: opts
            .push_newtons
            .map(|_| push_attribution(&attribution, dt)),
        operating_point: operating.finish(),
        table,
        gait: mean_over_episodes(&gaits).expect("at least one episode"),
        gait_classification: gait_pairs.classify(),
        diverged: summaries.iter().filter(|s| s.diverged).count(),
        mean_episode_steps: steps as f64 / n,
        checkpoint_iteration: policy.map(|p| p.iteration),
        checkpoint_env_steps: policy.map(|p| p.env_steps),
        env_steps_per_sec: steps as f64 / secs,
    })
}

/// gait_diagram.png (first [`PLOT_SECONDS`]) and joint_trajectories.png (FR leg: prior,
/// executed target and measured angle, same span) of one episode.
pub(crate) fn write_plots(dir: &Path, trace: &Trace, dt: f64) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?;
    gait_diagram(
        &dir.join("gait_diagram.png"),
        &trace.contacts,
        dt,
        PLOT_SECONDS,
    )?;
    let n = ((PLOT_SECONDS / dt).round() as usize).min(trace.joint_pos.len());
    let leg =
        |v: &[[f64; 12]]| -> Vec<[f64; 3]> { v[..n].iter().map(|q| [q[0], q[1], q[2]]).collect() };
    joint_trajectories(
        &dir.join("joint_trajectories.png"),
        dt,
        &leg(&trace.prior_targets),
        &leg(&trace.executed_targets),
        Some(&leg(&trace.joint_pos)),
    )?;
    Ok(())
}

/// Config and policy of an `actor eval` invocation: from the checkpoint, or the prior alone
/// (mode [`ActionMode::PriorOnly`]) under the checkpoint's or the given config. The config's
/// training perturbations (`[perturb]`) are dropped: an evaluation is of the nominal robot,
/// with only the pushes it is asked for (`actor robustness` sets one perturbation at a time).
pub fn resolve(
    checkpoint: Option<&Path>,
    config: Option<&Path>,
    prior_only: bool,
) -> anyhow::Result<(Config, Option<TrainedPolicy>)> {
    let (mut cfg, policy) = resolve_as_trained(checkpoint, config, prior_only)?;
    cfg.perturb = Default::default();
    Ok((cfg, policy))
}

fn resolve_as_trained(
    checkpoint: Option<&Path>,
    config: Option<&Path>,
    prior_only: bool,
) -> anyhow::Result<(Config, Option<TrainedPolicy>)> {
    match (checkpoint, config, prior_only) {
        (Some(ck), None, false) => {
            let (cfg, p) = load_policy(ck)?;
            Ok((cfg, Some(p)))
        }
        (Some(ck), None, true) => {
            let (mut cfg, _) = load_policy(ck)?;
            cfg.policy.mode = ActionMode::PriorOnly;
            Ok((cfg, None))
        }
        (None, Some(path), true) => {
            let mut cfg = Config::load(path)?;
            cfg.policy.mode = ActionMode::PriorOnly;
            Ok((cfg, None))
        }
        (None, Some(_), false) => Err(anyhow::anyhow!(
            "--config is only for --prior-only; a checkpoint carries its own config"
        )),
        (Some(_), Some(_), _) => Err(anyhow::anyhow!(
            "give --checkpoint or --config, not both (a checkpoint carries its config)"
        )),
        (None, None, _) => Err(anyhow::anyhow!(
            "give --checkpoint FILE, or --prior-only --config FILE"
        )),
    }
}
