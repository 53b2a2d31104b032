//! `actor synth`: a rollout worker that simulates nothing. It speaks the protocol of
//! `actor run` (joins the run, reports, answers each weights version with a chunk of the
//! steps asked of it) but sends ready-made chunks, built once per chunk length, so that
//! `learner bench-ingest` measures what the learner can take in, not what MuJoCo can step.

use crate::rollout::worker::{
    HEARTBEAT_EVERY, LEARNER_GRACE, WorkerExit, open_ports, pid_alive, stop_on_signals,
};
use common::config::Config;
use common::msg::{Block, ChunkLayout, WEIGHTS_FLAG_STOP};
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

#[derive(Debug, clap::Args)]
pub struct SynthArgs {
    /// Run name.
    #[arg(long)]
    run: String,
    /// Actor id, unique within the run.
    #[arg(long)]
    id: u32,
    /// Ignored (the chunks are the same for every seed); accepted as `run` takes it.
    #[arg(long, default_value_t = 0)]
    #[allow(dead_code)]
    seed: u64,
    /// Experiment config (its dimensions and batch size); default: the run's.
    #[arg(long)]
    config: Option<PathBuf>,
}

impl SynthArgs {
    /// The prefix of this worker's log lines.
    pub fn log_name(&self) -> String {
        format!("actor {} (synthetic)", self.id)
    }
}

/// `actor synth`: loads the config, stops on SIGINT/SIGTERM/SIGHUP, and sends chunks until the
/// learner stops or goes away.
pub fn run(args: &SynthArgs) -> anyhow::Result<()> {
    let path = args
        .config
        .clone()
        .unwrap_or_else(|| common::config::run_config_path(&args.run));
    let cfg = Config::load(&path)?;
    let stop = stop_on_signals()?;
    let id = args.id;
    let exit = run_synthetic(&cfg, &args.run, id, stop)?;
    tracing::info!("exiting ({exit:?})");
    Ok(())
}

/// A valid chunk body of `layout`: finite observations and actions, log-probabilities and
/// rewards, no episode ends (so the episode blocks are 0), one segment.
pub(crate) fn template(layout: ChunkLayout) -> Vec<f64> {
    let mut body = vec![0.0; layout.len()];
    for block in [Block::Obs, Block::NextObs, Block::Actions] {
        for (i, x) in body[layout.range(block)].iter_mut().enumerate() {
            *x = ((i % 97) as f64 * 0.01).sin();
        }
    }
    body[layout.range(Block::Logp)].fill(-5.0);
    body[layout.range(Block::Rewards)].fill(1.0);
    if let Some(last) = layout.range(Block::SegmentEnd).last() {
        body[last] = 1.0; // one segment
    }
    body
}

/// Runs synthetic actor `id` of run `run` until the learner stops or goes away, or a signal
/// arrives.
pub(crate) fn run_synthetic(
    cfg: &Config,
    run: &str,
    id: u32,
    stop: Arc<AtomicBool>,
) -> anyhow::Result<WorkerExit> {
    let dims = ChunkLayout {
        steps: cfg.trpo.batch_steps,
        obs_dim: cfg.obs_dim(),
        act_dim: cfg.act_dim(),
    };
    let Some(mut ports) = open_ports(run, id, dims, cfg, &stop)? else {
        return Ok(WorkerExit::Signal);
    };
    ports.heartbeat(0, 0)?;
    let pid = std::process::id();
    let mut bodies: HashMap<usize, Vec<f64>> = HashMap::new();
    let mut last: Option<u64> = None;
    let mut steps_sent = 0u64;
    let mut learner_seen = Instant::now();
    let mut learner_pid = 0;
    loop {
        if stop.load(Ordering::Relaxed) {
            return Ok(WorkerExit::Signal);
        }
        // weights that keep coming without asking this actor for steps must not silence it
        // (as in the worker; see `ActorPorts::heartbeat_if_due`)
        ports.heartbeat_if_due(last.unwrap_or(0), steps_sent, HEARTBEAT_EVERY)?;
        let got = ports.wait_weights(last, Duration::from_millis(500))?;
        let Some(w) = got else {
            ports.heartbeat(last.unwrap_or(0), steps_sent)?;
            // the learner named in the weights (no node listing: hundreds of these run)
            if learner_pid != 0 && pid_alive(learner_pid) {
                learner_seen = Instant::now();
            } else if learner_seen.elapsed() >= LEARNER_GRACE {
                return Ok(WorkerExit::LearnerGone);
            }
            continue;
        };
        learner_seen = Instant::now();
        learner_pid = w.header().learner_pid;
        if w.header().flags & WEIGHTS_FLAG_STOP != 0 {
            return Ok(WorkerExit::LearnerStopped);
        }
        let (version, steps) = (w.version(), w.share_of(pid));
        last = Some(version);
        if steps == 0 {
            continue;
        }
        let body = bodies
            .entry(steps)
            .or_insert_with(|| template(ChunkLayout { steps, ..dims }));
        let mut chunk = ports.loan_chunk_from(steps, body)?;
        chunk.header_mut().policy_version = version;
        ports.send_chunk(chunk)?;
        steps_sent += steps as u64;
        ports.heartbeat(version, steps_sent)?;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::msg::{ChunkExpect, ChunkHeader, validate_chunk};

    #[test]
    fn the_ready_made_chunk_is_valid() {
        let layout = ChunkLayout {
            steps: 3,
            obs_dim: 34,
            act_dim: 12,
        };
        let body = template(layout);
        let header = ChunkHeader {
            policy_version: 4,
            steps: 3,
            obs_dim: 34,
            act_dim: 12,
            segments: 1,
            ..Default::default()
        };
        let expect = ChunkExpect {
            policy_version: 4,
            obs_dim: 34,
            act_dim: 12,
            max_steps: 800,
            config_digest: [0; 20],
        };
        let view = validate_chunk(&header, &body, &expect).unwrap();
        assert_eq!(view.layout.steps, 3);
        assert!(view.logp.iter().all(|&x| x == -5.0));
    }
}
