//! `learner bench-rollout`: rollout throughput of N actor processes over iceoryx2
//! against the same environment and policy stepped in one process with no IPC (the actor
//! binary's `bench --with-policy`, so the learner links no simulator), both measured in
//! one run. The learner republishes the weights as soon as a batch
//! is complete (no update), so the figure is collection speed alone.

use crate::algo::learner::Learner;
use crate::supervise::supervisor::{Supervisor, actor_binary};
use common::config::Config;
use common::msg::{ChunkExpect, WEIGHTS_FLAG_STOP, WeightsHeader};
use serde::Serialize;
use std::path::{Path, PathBuf};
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

/// Env + normalization + policy forward in one process, as an actor does it: the actor
/// binary's `bench --with-policy`, whose last line is JSON with `env_steps_per_sec`.
pub(crate) fn single_process(actor: &Path, cfg_path: &Path, seconds: f64) -> anyhow::Result<f64> {
    let out = std::process::Command::new(actor)
        .arg("bench")
        .arg("--with-policy")
        .arg("--config")
        .arg(cfg_path)
        .arg("--seconds")
        .arg(seconds.to_string())
        .stderr(std::process::Stdio::inherit())
        .output()
        .map_err(|e| anyhow::anyhow!("{}: {e}", actor.display()))?;
    if !out.status.success() {
        return Err(anyhow::anyhow!(
            "{} bench failed: {}",
            actor.display(),
            out.status
        ));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let last = text.lines().last().unwrap_or_default();
    let v: serde_json::Value = serde_json::from_str(last)
        .map_err(|e| anyhow::anyhow!("actor bench printed `{last}`: {e}"))?;
    v["env_steps_per_sec"]
        .as_f64()
        .ok_or_else(|| anyhow::anyhow!("actor bench printed no env_steps_per_sec: `{last}`"))
}

pub fn run(args: &BenchRolloutArgs) -> anyhow::Result<()> {
    let cap = common::transport::Capacity::for_children(args.actors)?;
    let cfg = Config::load(&args.config)?;
    let learner = Learner::new(&cfg);
    let actor = actor_binary()?;
    let single = single_process(&actor, &args.config, args.seconds)?;

    let (dir, cfg_path, run, ports) = crate::train::session::scratch_run(
        "bench-rollout",
        &cfg,
        learner.policy.num_params(),
        cap,
    )?;
    let (obs_dim, act_dim) = (cfg.obs_dim(), cfg.act_dim());
    let mut sup = Supervisor::new(actor, &run, &cfg_path, &dir.join("logs"), args.actors, 100);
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
    publish(version, 0)?;
    let deadline = Instant::now() + Duration::from_secs_f64(args.seconds + 60.0);
    loop {
        if Instant::now() > deadline {
            return Err(anyhow::anyhow!("actors did not deliver in time"));
        }
        sup.poll()?;
        let Some(chunk) = ports.wait_chunk(Duration::from_millis(200))? else {
            continue;
        };
        let expect = ChunkExpect {
            policy_version: version,
            obs_dim,
            act_dim,
            max_steps: cfg.trpo.batch_steps,
            config_digest: cfg.chunk_digest(),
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
            publish(version, 0)?;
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
    println!("{}", serde_json::to_string(&r)?);
    Ok(())
}
