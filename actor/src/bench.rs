//! `actor bench`: environment steps/s against bare mj_step/s of the same model on the
//! same trajectory, measured in one run.
//!
//! The env runs the prior for `seconds`; every mj_step call inside it is timed, so
//! `physics_steps_per_sec` is bare MuJoCo speed on exactly the states the env visits,
//! and `overhead` is the share of time spent outside mj_step (prior, PD law, reward,
//! observation, contact checks).
//!
//! With `--with-policy` it times instead what an actor does per step without IPC:
//! normalization, a sampled action of a freshly initialized policy and the env step; the
//! single-process baseline that `learner bench-rollout` compares its actor processes to.

use crate::env::Go1Env;
use crate::rollout::collect::Rollout;
use common::config::{ActionMode, Config};
use common::gaussian::GaussianPolicy;
use common::normalizer::{RunningNorm, normalize};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Debug, clap::Args)]
pub struct BenchArgs {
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
}

/// `actor bench`: runs the measurement asked for and prints it as JSON.
pub fn run(args: &BenchArgs) -> anyhow::Result<()> {
    let cfg = Config::load(&args.config)?;
    let json = if let Some(envs) = &args.envs {
        serde_json::to_string(&bench_envs(&cfg, args.seconds, envs)?)
    } else if args.with_policy {
        serde_json::to_string(&bench_with_policy(&cfg, args.seconds)?)
    } else {
        serde_json::to_string(&bench(&cfg, args.seconds)?)
    };
    println!("{}", json?);
    Ok(())
}

#[derive(Debug, Serialize)]
pub(crate) struct BenchResult {
    pub(crate) physics_steps_per_sec: f64,
    pub(crate) env_steps_per_sec: f64,
    /// 1 − frame_skip · env_steps_per_sec / physics_steps_per_sec.
    pub(crate) overhead: f64,
    pub(crate) frame_skip: usize,
    pub(crate) env_steps: usize,
    pub(crate) seconds: f64,
}

pub(crate) fn bench(cfg: &Config, seconds: f64) -> anyhow::Result<BenchResult> {
    let mut cfg = cfg.clone();
    cfg.policy.mode = ActionMode::PriorOnly;
    let mut env = Go1Env::new(&cfg, 0)?;
    env.enable_physics_timer();
    let delta = vec![0.0; cfg.act_dim()];
    let mut env_steps = 0usize;
    let mut physics_steps = 0usize;
    let t0 = Instant::now();
    let budget = Duration::from_secs_f64(seconds.max(0.2));
    while t0.elapsed() < budget {
        for _ in 0..20 {
            let before = env.physics_steps();
            if env.step(&delta).done() {
                env.reset();
            }
            physics_steps += env.physics_steps() - before;
            env_steps += 1;
        }
    }
    let total = t0.elapsed().as_secs_f64();
    let physics_steps_per_sec = physics_steps as f64 / env.physics_time().as_secs_f64();
    let env_steps_per_sec = env_steps as f64 / total;
    Ok(BenchResult {
        physics_steps_per_sec,
        env_steps_per_sec,
        overhead: 1.0 - cfg.sim.frame_skip as f64 * env_steps_per_sec / physics_steps_per_sec,
        frame_skip: cfg.sim.frame_skip,
        env_steps,
        seconds: total,
    })
}

#[derive(Debug, Serialize)]
pub(crate) struct PolicyBenchResult {
    /// Env steps/s with normalization and the policy's sampled action each step.
    pub(crate) env_steps_per_sec: f64,
    pub(crate) env_steps: u64,
    pub(crate) seconds: f64,
}

/// Env + normalization + policy forward in one process, as an actor does it, with the
/// initial policy of a run of seed 7 and the normalizer before any data.
pub(crate) fn bench_with_policy(cfg: &Config, seconds: f64) -> anyhow::Result<PolicyBenchResult> {
    let mut env = Go1Env::new(cfg, 7)?;
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let policy = GaussianPolicy::from_config(cfg.obs_dim(), cfg.act_dim(), &cfg.policy);
    let params = policy.init_with(&mut rng, cfg.policy.init_log_std, cfg.policy.init);
    let mut ws = policy.workspace();
    let norm = RunningNorm::from_config(cfg.obs_dim(), &cfg.obs_norm);
    let (mean, std) = (norm.shipped_mean(), norm.shipped_std());
    let mut z = vec![0.0; cfg.obs_dim()];
    let mut a = vec![0.0; cfg.act_dim()];
    let mut steps = 0u64;
    let t0 = Instant::now();
    while t0.elapsed().as_secs_f64() < seconds {
        for _ in 0..50 {
            normalize(&cfg.obs_norm, env.obs(), &mean, &std, &mut z);
            policy.act(&params, &z, &mut ws, &mut rng, true, &mut a);
            if env.step(&a).done() {
                env.reset();
            }
        }
        steps += 50;
    }
    let secs = t0.elapsed().as_secs_f64();
    Ok(PolicyBenchResult {
        env_steps_per_sec: steps as f64 / secs,
        env_steps: steps,
        seconds: secs,
    })
}

/// One E of [`bench_envs`].
#[derive(Debug, Serialize)]
pub(crate) struct EnvsBenchRow {
    pub(crate) envs: usize,
    /// Env steps/s of the whole process (all E environments together).
    pub(crate) env_steps_per_sec: f64,
    /// env_steps_per_sec / that of the first E listed.
    pub(crate) ratio: f64,
    pub(crate) env_steps: u64,
    pub(crate) seconds: f64,
}

#[derive(Debug, Serialize)]
pub(crate) struct EnvsBenchResult {
    /// Steps of each collected chunk (the share of an actor of a 2-actor batch).
    pub(crate) share_steps: usize,
    /// Measurement rounds; each round collects a chunk with every E in turn, so that a
    /// load that changes during the run weighs on every E alike.
    pub(crate) rounds: usize,
    pub(crate) results: Vec<EnvsBenchRow>,
}

/// What an actor process of `actor.envs = E` does per chunk without IPC, for each E of
/// `envs` in one run: [`Rollout::collect`] of a share of half a batch into a chunk
/// body (normalization with per-step statistics as configured, E environments in
/// lockstep with one forward pass over the E states per step), with the initial policy
/// of a run of seed 7.
pub(crate) fn bench_envs(
    cfg: &Config,
    seconds: f64,
    envs: &[usize],
) -> anyhow::Result<EnvsBenchResult> {
    use common::msg::ChunkLayout;
    if envs.is_empty() || envs.contains(&0) {
        return Err(anyhow::anyhow!(
            "--envs needs one or more environment counts, each at least 1"
        ));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let policy = GaussianPolicy::from_config(cfg.obs_dim(), cfg.act_dim(), &cfg.policy);
    let params = policy.init_with(&mut rng, cfg.policy.init_log_std, cfg.policy.init);
    let norm = RunningNorm::from_config(cfg.obs_dim(), &cfg.obs_norm);
    let share = cfg.trpo.batch_steps.div_ceil(2).max(1);
    let layout = ChunkLayout {
        steps: share,
        obs_dim: cfg.obs_dim(),
        act_dim: cfg.act_dim(),
    };
    let mut body = vec![0.0; layout.len()];
    let mut rollouts = envs
        .iter()
        .map(|&e| Rollout::new(cfg, 7, e))
        .collect::<Result<Vec<_>, _>>()?;
    let mut time = vec![Duration::ZERO; envs.len()];
    let mut rounds = 0;
    let t0 = Instant::now();
    while rounds == 0 || t0.elapsed().as_secs_f64() < seconds {
        for (r, t) in rollouts.iter_mut().zip(time.iter_mut()) {
            let start = Instant::now();
            let mut b = layout.view_mut(&mut body);
            r.collect(cfg, &params, &norm, &mut b, &mut |_| anyhow::Ok(()))?;
            *t += start.elapsed();
        }
        rounds += 1;
    }
    let steps = (rounds * share) as u64;
    let speed = |t: &Duration| steps as f64 / t.as_secs_f64();
    let first = speed(&time[0]);
    Ok(EnvsBenchResult {
        share_steps: share,
        rounds,
        results: envs
            .iter()
            .zip(&time)
            .map(|(&e, t)| EnvsBenchRow {
                envs: e,
                env_steps_per_sec: speed(t),
                ratio: speed(t) / first,
                env_steps: steps,
                seconds: t.as_secs_f64(),
            })
            .collect(),
    })
}
