//! `learner bench-rollout`: rollout throughput of N actor processes over iceoryx2
//! against the same environment and policy stepped in this process with no IPC,
//! both measured in one run. The learner republishes the weights as soon as a batch
//! is complete (no update), so the figure is collection speed alone.

use crate::supervisor::{Supervisor, actor_binary};
use crate::update::Learner;
use actor::env::Go1Env;
use actor::worker::normalize;
use common::config::Config;
use common::msg::{ChunkExpect, WEIGHTS_FLAG_STOP, WeightsHeader};
use common::policy_snapshot::PolicySnapshot;
use common::transport::cleanup_dead_nodes;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Debug, Clone, clap::Args)]
pub struct BenchRolloutArgs {
    /// Experiment config (TOML).
    #[arg(long)]
    pub config: PathBuf,
    /// Actor processes.
    #[arg(long, default_value_t = 2)]
    pub actors: usize,
    /// Seconds for each of the two measurements.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
}

#[derive(Debug, Serialize)]
pub struct BenchRolloutResult {
    pub actors: usize,
    pub env_steps_per_sec: f64,
    pub env_steps_per_sec_single_process: f64,
    /// env_steps_per_sec / env_steps_per_sec_single_process.
    pub ratio: f64,
    pub batches: u64,
    pub seconds: f64,
}

/// Env + normalization + policy forward in one process, as an actor does it.
fn single_process(cfg: &Config, learner: &Learner, seconds: f64) -> Result<f64, String> {
    let mut env = Go1Env::new(cfg, 7)?;
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut ws = learner.policy.workspace();
    let norm = &learner.state.obs_norm;
    let (mean, std) = (
        PolicySnapshot::obs_mean(norm),
        PolicySnapshot::obs_std(norm),
    );
    let mut z = vec![0.0; cfg.obs_dim()];
    let mut a = vec![0.0; cfg.act_dim()];
    let mut steps = 0u64;
    let t0 = Instant::now();
    while t0.elapsed().as_secs_f64() < seconds {
        for _ in 0..50 {
            normalize(cfg, env.obs(), &mean, &std, &mut z);
            learner.policy.act(
                &learner.state.policy_params,
                &z,
                &mut ws,
                &mut rng,
                true,
                &mut a,
            );
            if env.step(&a).done() {
                env.reset();
            }
        }
        steps += 50;
    }
    Ok(steps as f64 / t0.elapsed().as_secs_f64())
}

pub fn run(args: &BenchRolloutArgs) -> Result<(), String> {
    let cfg = Config::load(&args.config).map_err(|e| e.to_string())?;
    let learner = Learner::new(&cfg);
    let single = single_process(&cfg, &learner, args.seconds)?;

    let dir = std::env::temp_dir().join(format!("go1trpo-bench-rollout-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let cfg_path = dir.join("config.toml");
    std::fs::write(&cfg_path, toml::to_string(&cfg).map_err(|e| e.to_string())?)
        .map_err(|e| format!("{}: {e}", cfg_path.display()))?;
    let run = format!("bench-rollout-{}", std::process::id());
    cleanup_dead_nodes(&run).map_err(|e| e.to_string())?;
    let (obs_dim, act_dim) = (cfg.obs_dim(), cfg.act_dim());
    let ports = crate::runner::open_ports(&run, &cfg, learner.policy.num_params())?;
    let mut sup = Supervisor::new(
        actor_binary()?,
        &run,
        &cfg_path,
        &dir.join("logs"),
        args.actors,
        100,
    );
    sup.start_missing()?;
    let norm = &learner.state.obs_norm;
    let publish = |version: u64, flags: u32| {
        ports.publish_weights_with(
            WeightsHeader {
                version,
                steps_per_actor: cfg.trpo.batch_steps.div_ceil(args.actors.max(1)) as u32,
                flags,
                obs_count: norm.count(),
                ..Default::default()
            },
            &learner.state.policy_params,
            norm.mean(),
            norm.m2(),
        )
    };
    // Warm-up: one full batch, so process start and model loading are not timed.
    let mut version = 1;
    let mut got = 0usize;
    let mut total = 0u64;
    let mut batches = 0u64;
    let mut t0 = Instant::now();
    let mut warm = true;
    publish(version, 0).map_err(|e| e.to_string())?;
    let deadline = Instant::now() + Duration::from_secs_f64(args.seconds + 60.0);
    loop {
        if Instant::now() > deadline {
            return Err("actors did not deliver in time".into());
        }
        sup.poll()?;
        let Some(chunk) = ports
            .wait_chunk(Duration::from_millis(200))
            .map_err(|e| e.to_string())?
        else {
            continue;
        };
        let expect = ChunkExpect {
            policy_version: version,
            obs_dim,
            act_dim,
            max_steps: cfg.trpo.batch_steps,
        };
        if let Ok(v) = chunk.validate(&expect) {
            got += v.layout.steps;
        }
        drop(chunk);
        if got >= cfg.trpo.batch_steps {
            if warm {
                warm = false;
                t0 = Instant::now();
            } else {
                total += got as u64;
                batches += 1;
            }
            got = 0;
            version += 1;
            if t0.elapsed().as_secs_f64() >= args.seconds && !warm && batches > 0 {
                break;
            }
            publish(version, 0).map_err(|e| e.to_string())?;
        }
    }
    let secs = t0.elapsed().as_secs_f64();
    let _ = publish(version + 1, WEIGHTS_FLAG_STOP);
    sup.stop_all(Duration::from_secs(3));
    let _ = std::fs::remove_dir_all(&dir);
    let multi = total as f64 / secs;
    let r = BenchRolloutResult {
        actors: args.actors,
        env_steps_per_sec: multi,
        env_steps_per_sec_single_process: single,
        ratio: multi / single,
        batches,
        seconds: secs,
    };
    println!("{}", serde_json::to_string(&r).map_err(|e| e.to_string())?);
    Ok(())
}
