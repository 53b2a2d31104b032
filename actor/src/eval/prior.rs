//! `actor prior`: the trot prior alone (Δa = 0) for N episodes, reduced to Table I
//! statistics with the env steps/s of the run, printed as one JSON object.

use crate::eval::episodes::{self, ZeroController, cores};
use common::config::{ActionMode, Config};
use std::path::PathBuf;

#[derive(Debug, clap::Args)]
pub struct PriorArgs {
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
}

/// Runs the episodes and prints their statistics.
pub fn run(args: &PriorArgs) -> anyhow::Result<()> {
    let mut cfg = Config::load(&args.config)?;
    cfg.policy.mode = ActionMode::PriorOnly;
    let t0 = std::time::Instant::now();
    let eps = episodes::run_episodes(
        &cfg,
        args.episodes,
        args.seed,
        args.threads.unwrap_or_else(cores),
        |_| ZeroController,
    )?;
    let secs = t0.elapsed().as_secs_f64();
    let summaries: Vec<_> = eps.into_iter().map(|(s, _)| s).collect();
    let steps: usize = summaries.iter().map(|s| s.steps).sum();
    let stats = episodes::table_stats(&summaries);
    let mut json = serde_json::to_value(&stats)?;
    json["env_steps_per_sec"] = (steps as f64 / secs).into();
    println!("{json}");
    Ok(())
}
