//! `learner bench-ingest`: how many env steps per second of validated chunks the learner
//! takes in from N actor processes when simulation costs nothing. The children run
//! `actor synth`, which answers each weights version at once with a ready-made valid chunk
//! (the learner itself links no simulator). The learner does what it does in training short
//! of the update: it publishes a version with a share table (the batch split exactly over
//! the N actors), receives, validates and copies every chunk into a rollout buffer, reads
//! the heartbeats, and publishes the next version as soon as the batch is full.

use crate::algo::rollout_buffer::RolloutBuffer;
use crate::supervise::judge::split_shares;
use crate::supervise::supervisor::{Supervisor, actor_binary};
use common::config::{Config, workspace_root};
use common::msg::{ChunkExpect, WEIGHTS_FLAG_STOP, WeightsHeader};
use common::transport::Capacity;
use serde::Serialize;
use std::collections::BTreeSet;
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Debug, Clone, clap::Args)]
pub struct BenchIngestArgs {
    /// Actor processes (`actor synth`).
    #[arg(long, default_value_t = 8)]
    pub actors: usize,
    /// Seconds measured (after every actor has reported).
    #[arg(long, default_value_t = 5.0)]
    pub seconds: f64,
    /// Experiment config (dimensions and batch size; default: configs/residual_trpo.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

#[derive(Debug, Serialize)]
pub struct BenchIngestResult {
    pub actors: usize,
    pub batch_steps: usize,
    /// Env steps of validated chunks per second.
    pub validated_steps_per_sec: f64,
    pub validated_chunks_per_sec: f64,
    pub batches: u64,
    pub seconds: f64,
    /// Chunks that failed validation (0 expected).
    pub invalid_chunks: u64,
    /// Chunks and heartbeats found missing (sequence gaps; 0 expected).
    pub chunks_lost: u64,
    pub heartbeats_lost: u64,
    /// Seconds until all actors had reported.
    pub startup_s: f64,
    /// Load average (1 min) at the end, from /proc/loadavg.
    pub load_average: Option<f64>,
}

fn load_average() -> Option<f64> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

pub fn run(args: &BenchIngestArgs) -> anyhow::Result<()> {
    let cap = Capacity::for_children(args.actors)?;
    if args.actors == 0 {
        return Err(anyhow::anyhow!("--actors must be at least 1"));
    }
    let cfg_path = args
        .config
        .clone()
        .unwrap_or_else(|| workspace_root().join("configs/residual_trpo.toml"));
    let cfg = Config::load(&cfg_path)?;
    let learner = crate::algo::learner::Learner::new(&cfg);
    let (dir, run_cfg, run, ports) =
        crate::train::session::scratch_run("bench-ingest", &cfg, learner.policy.num_params(), cap)?;
    let mut sup = Supervisor::new(
        actor_binary()?,
        &run,
        &run_cfg,
        &dir.join("logs"),
        args.actors,
        1,
    )
    .subcommand("synth");
    let (obs_dim, act_dim, batch) = (cfg.obs_dim(), cfg.act_dim(), cfg.trpo.batch_steps);
    // once, as `learner train` does per batch: the digest serializes the config and hashes it
    let config_digest = cfg.chunk_digest();
    let norm = &learner.state.obs_norm;
    let publish = |version: u64, flags: u32, table: &[(u32, usize)]| {
        ports.publish_weights_shared(
            WeightsHeader {
                version,
                flags,
                obs_count: norm.count(),
                ..Default::default()
            },
            &learner.state.policy_params,
            norm.mean(),
            norm.m2(),
            table,
        )
    };
    let t_start = Instant::now();
    let give_up = t_start + Duration::from_secs_f64(args.seconds + 120.0 + args.actors as f64);
    // every actor up first: process starts are not timed
    let mut pids = BTreeSet::new();
    let tend = |sup: &mut Supervisor, pids: &mut BTreeSet<u32>| -> anyhow::Result<()> {
        for e in sup.poll()? {
            if let crate::supervise::supervisor::ActorEvent::Died { id, status, .. } = e {
                return Err(anyhow::anyhow!("synthetic actor {id} died ({status})"));
            }
        }
        ports.drain_heartbeats(|hb| {
            sup.mark_up(hb.pid);
            pids.insert(hb.pid);
        })?;
        Ok(())
    };
    // weights asking nothing (no table, 0 steps each), so that the actors know the learner
    publish(0, 0, &[])?;
    sup.start_missing()?;
    while pids.len() < args.actors {
        if Instant::now() > give_up {
            return Err(anyhow::anyhow!(
                "only {} of {} actors reported",
                pids.len(),
                args.actors
            ));
        }
        tend(&mut sup, &mut pids)?;
        let _ = ports.wait_chunk(Duration::from_millis(100))?;
    }
    let startup_s = t_start.elapsed().as_secs_f64();
    let pid_list: Vec<u32> = pids.iter().copied().collect();
    let table: Vec<(u32, usize)> = pid_list
        .iter()
        .copied()
        .zip(split_shares(batch, pid_list.len(), 1))
        .collect();
    let mut buffer = RolloutBuffer::new(obs_dim, act_dim);
    let (mut version, mut batches, mut chunks, mut steps, mut invalid) =
        (1u64, 0u64, 0u64, 0u64, 0u64);
    let _ = ports.take_losses();
    publish(version, 0, &table)?;
    let t0 = Instant::now();
    while t0.elapsed().as_secs_f64() < args.seconds {
        if Instant::now() > give_up {
            return Err(anyhow::anyhow!("the actors stopped delivering"));
        }
        let Some(chunk) = ports.wait_chunk(Duration::from_millis(200))? else {
            tend(&mut sup, &mut pids)?;
            continue;
        };
        let expect = ChunkExpect {
            policy_version: version,
            obs_dim,
            act_dim,
            max_steps: batch,
            config_digest,
        };
        match chunk.validate(&expect) {
            Ok(view) => {
                buffer.push(&view);
                chunks += 1;
                steps += view.layout.steps as u64;
            }
            Err(_) => invalid += 1,
        }
        drop(chunk);
        if buffer.len() >= batch {
            batches += 1;
            buffer.clear();
            tend(&mut sup, &mut pids)?;
            version += 1;
            publish(version, 0, &table)?;
        }
    }
    let secs = t0.elapsed().as_secs_f64();
    let (mut chunks_lost, mut heartbeats_lost) = (0, 0);
    for l in ports.take_losses() {
        match l.kind {
            common::transport::LossKind::Chunk => chunks_lost += l.count,
            common::transport::LossKind::Heartbeat => heartbeats_lost += l.count,
        }
    }
    let _ = publish(version + 1, WEIGHTS_FLAG_STOP, &[]);
    sup.stop_all(Duration::from_secs(3));
    let _ = std::fs::remove_dir_all(&dir);
    let r = BenchIngestResult {
        actors: args.actors,
        batch_steps: batch,
        validated_steps_per_sec: steps as f64 / secs,
        validated_chunks_per_sec: chunks as f64 / secs,
        batches,
        seconds: secs,
        invalid_chunks: invalid,
        chunks_lost,
        heartbeats_lost,
        startup_s,
        load_average: load_average(),
    };
    println!("{}", serde_json::to_string(&r)?);
    Ok(())
}
