//! The rollout worker behind `actor run`: waits for weights, collects its share of the
//! batch with the current policy version straight into a loaned iceoryx2 sample (with
//! `actor.envs` environments in lockstep, one segment each; see `collect.rs`), sends it, and
//! repeats. Episodes continue across chunks.

use crate::rollout::collect::Rollout;
use common::config::Config;
use common::msg::{ChunkLayout, WEIGHTS_FLAG_STOP};
use common::normalizer::RunningNorm;
use common::transport::ActorPorts;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

#[derive(Debug, clap::Args)]
pub struct RunArgs {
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
}

/// `actor run`: loads the config, stops on SIGINT/SIGTERM/SIGHUP, and works until the learner
/// stops or goes away. `GO1TRPO_FAIL_AFTER_CHUNKS=N` makes it panic after N chunks (the
/// crash-recovery tests).
impl RunArgs {
    /// The prefix of this worker's log lines.
    pub fn log_name(&self) -> String {
        format!("actor {}", self.id)
    }
}

pub fn run(args: &RunArgs) -> anyhow::Result<()> {
    let path = args
        .config
        .clone()
        .unwrap_or_else(|| common::config::run_config_path(&args.run));
    let mut cfg = Config::load(&path)?;
    if let Some(e) = args.envs {
        cfg.actor.envs = e;
        cfg.validate(std::path::Path::new("--envs"))?;
    }
    let stop = stop_on_signals()?;
    let fail_after = std::env::var("GO1TRPO_FAIL_AFTER_CHUNKS")
        .ok()
        .and_then(|v| v.parse().ok());
    let id = args.id;
    let exit = run_worker(&cfg, &args.run, id, args.seed, stop, fail_after)?;
    tracing::info!("exiting ({exit:?})");
    Ok(())
}

/// The signals that stop an actor cleanly: SIGHUP too (a closed terminal, or a session
/// ending), which would otherwise kill it mid-chunk.
pub(crate) const STOP_SIGNALS: [i32; 3] = [
    signal_hook::consts::SIGINT,
    signal_hook::consts::SIGTERM,
    signal_hook::consts::SIGHUP,
];

/// A flag that SIGINT, SIGTERM and SIGHUP set.
pub(crate) fn stop_on_signals() -> anyhow::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in STOP_SIGNALS {
        signal_hook::flag::register(sig, stop.clone())?;
    }
    Ok(stop)
}

/// How long an actor keeps waiting without seeing a live learner before it exits.
pub(crate) const LEARNER_GRACE: Duration = Duration::from_secs(10);

/// Longest time between two heartbeats: while the actor waits, while it collects a long
/// chunk, and while weights keep coming that ask nothing of it (the `every` of
/// `ActorPorts::heartbeat_if_due`, which keeps the time of the last beat).
pub(crate) const HEARTBEAT_EVERY: Duration = Duration::from_millis(500);

/// Policy weights of one version, copied out of shared memory once per iteration.
struct Weights {
    version: u64,
    steps: usize,
    params: Vec<f64>,
    /// The learner's normalizer statistics, bit for bit.
    norm: RunningNorm,
}

impl Weights {
    /// A version this actor was asked nothing of (or cannot use): it only marks the version
    /// as seen.
    fn idle(version: u64, cfg: &Config) -> Self {
        Self {
            version,
            steps: 0,
            params: Vec::new(),
            norm: RunningNorm::from_config(cfg.obs_dim(), &cfg.obs_norm),
        }
    }
}

/// Why the worker stopped.
#[derive(Debug, PartialEq, Eq)]
pub(crate) enum WorkerExit {
    /// SIGINT/SIGTERM/SIGHUP.
    Signal,
    /// The learner published the stop flag.
    LearnerStopped,
    /// No live learner for [`LEARNER_GRACE`].
    LearnerGone,
}

/// True while process `pid` exists and is not a zombie.
pub(crate) fn pid_alive(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(s) => !s
            .rsplit_once(") ")
            .is_some_and(|(_, rest)| rest.starts_with('Z')),
        Err(_) => false,
    }
}

/// Opens the actor's ports. The learner creates the run's services (and sizes them); an actor
/// started by hand before its learner waits for them up to [`LEARNER_GRACE`], sleeping between
/// tries. `None` when a signal arrived meanwhile. Every chunk sent through them carries the
/// digest of `cfg`, the config this actor really runs (not the one it was pointed at: a
/// swapped file shows).
pub(crate) fn open_ports(
    run: &str,
    id: u32,
    max_chunk: ChunkLayout,
    cfg: &Config,
    stop: &AtomicBool,
) -> anyhow::Result<Option<ActorPorts>> {
    let digest = cfg.chunk_digest();
    let since = Instant::now();
    let mut told = false;
    loop {
        match ActorPorts::open(run, id, max_chunk, digest) {
            Ok(p) => return Ok(Some(p)),
            Err(e) if e.is_missing_service() && since.elapsed() < LEARNER_GRACE => {
                if !told {
                    tracing::info!("run {run} has no learner yet; waiting for it");
                    told = true;
                }
            }
            Err(e) if e.is_missing_service() => {
                return Err(anyhow::anyhow!(
                    "{e} (no learner created the services of run {run} within {} s)",
                    LEARNER_GRACE.as_secs()
                ));
            }
            Err(e) => return Err(e.into()),
        }
        if stop.load(Ordering::Relaxed) {
            return Ok(None);
        }
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// Run actor `id` of run `run` until the learner stops or goes away, or a signal
/// arrives. `fail_after_chunks` makes the worker panic (test hook for crash recovery).
pub(crate) fn run_worker(
    cfg: &Config,
    run: &str,
    id: u32,
    seed: u64,
    stop: Arc<AtomicBool>,
    fail_after_chunks: Option<u64>,
) -> anyhow::Result<WorkerExit> {
    let obs_dim = cfg.obs_dim();
    let act_dim = cfg.act_dim();
    let max_chunk = ChunkLayout {
        steps: cfg.trpo.batch_steps,
        obs_dim,
        act_dim,
    };
    let Some(mut ports) = open_ports(run, id, max_chunk, cfg, &stop)? else {
        return Ok(WorkerExit::Signal);
    };
    let mut rollout = Rollout::new(cfg, seed, cfg.actor.envs)?;
    let num_params = rollout.policy().num_params();
    let mut weights: Option<Weights> = None;
    let mut env_steps: u64 = 0;
    let mut chunks_sent: u64 = 0;
    let mut last_learner_seen = Instant::now();
    let mut last_liveness_check = Instant::now();
    // report at once: the learner starts its next actors when this one is up
    ports.heartbeat(0, 0)?;
    tracing::info!(
        "joined run {run} (pid {}, seed {seed}, {} env{}; room for {} actors)",
        std::process::id(),
        rollout.envs(),
        if rollout.envs() == 1 { "" } else { "s" },
        ports.capacity().actors
    );
    loop {
        if stop.load(Ordering::Relaxed) {
            return Ok(WorkerExit::Signal);
        }
        // weights that come more often than the wait below times out, none asking this actor
        // for steps, must not silence it: a learner hears of an actor it did not start only
        // from its heartbeats (a learner resumed after this actor joined the one before never
        // asks it for steps, and publishes every few hundred milliseconds on its own actors;
        // see `ActorPorts::heartbeat_if_due`)
        ports.heartbeat_if_due(
            weights.as_ref().map_or(0, |w| w.version),
            env_steps,
            HEARTBEAT_EVERY,
        )?;
        let newer_than = weights.as_ref().map(|w| w.version);
        let got = ports.wait_weights(newer_than, Duration::from_millis(500))?;
        let Some(w) = got else {
            // Idle: tell the learner we are alive, and check that it is.
            let version = weights.as_ref().map_or(0, |w| w.version);
            ports.heartbeat(version, env_steps)?;
            if last_liveness_check.elapsed() >= Duration::from_secs(1) {
                last_liveness_check = Instant::now();
                // the learner named in its weights, cheaply; iceoryx2's node list (which
                // reads every node of the machine) only when that one is gone or unknown
                let known = ports
                    .latest_weights()?
                    .map_or(0, |w| w.header().learner_pid);
                if (known != 0 && pid_alive(known)) || ports.learner_alive()? {
                    last_learner_seen = Instant::now();
                } else if last_learner_seen.elapsed() >= LEARNER_GRACE {
                    return Ok(WorkerExit::LearnerGone);
                }
            }
            continue;
        };
        last_learner_seen = Instant::now();
        if w.header().flags & WEIGHTS_FLAG_STOP != 0 {
            return Ok(WorkerExit::LearnerStopped);
        }
        let steps = w.share_of(std::process::id());
        if steps == 0 {
            // not asked for steps of this version: no need to copy the weights
            weights = Some(Weights::idle(w.version(), cfg));
            continue;
        }
        if !w.is_consistent() || w.params().len() != num_params || w.obs_mean().len() != obs_dim {
            tracing::warn!(
                "ignoring weights version {} with a layout that does not fit this config",
                w.version()
            );
            weights = Some(Weights::idle(w.version(), cfg));
            continue;
        }
        let cur = Weights {
            version: w.version(),
            steps,
            params: w.params().to_vec(),
            norm: RunningNorm::with_stats(
                &cfg.obs_norm,
                w.header().obs_count,
                w.obs_mean(),
                w.obs_m2(),
            ),
        };
        rollout.set_push_max_newtons(w.header().push_max_newtons);
        rollout.set_terrain_max_m(w.header().terrain_max_m);
        rollout.set_command_ramp(w.header().command_ramp);
        let mut chunk = ports.loan_chunk(cur.steps)?;
        let counts = {
            let mut b = chunk.blocks_mut();
            // long chunks keep the heartbeat going (hand-started actors are judged by it)
            let mut beat = |done: usize| {
                ports
                    .heartbeat_if_due(cur.version, env_steps + done as u64, HEARTBEAT_EVERY)
                    .map(|_| ())
            };
            rollout.collect(cfg, &cur.params, &cur.norm, &mut b, &mut beat)?
        };
        env_steps += cur.steps as u64;
        let h = chunk.header_mut();
        h.policy_version = cur.version;
        h.episodes_finished = counts.falls + counts.truncations;
        h.falls = counts.falls;
        h.truncations = counts.truncations;
        h.segments = counts.segments;
        h.diverged = counts.diverged;
        h.pushes = counts.pushes;
        ports.send_chunk(chunk)?;
        ports.heartbeat(cur.version, env_steps)?;
        chunks_sent += 1;
        weights = Some(cur);
        if fail_after_chunks.is_some_and(|n| chunks_sent >= n) {
            panic!(
                "actor {id}: injected failure after {chunks_sent} chunks (GO1TRPO_FAIL_AFTER_CHUNKS)"
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::Ordering;

    #[test]
    fn sighup_sets_the_stop_flag_instead_of_killing_the_actor() {
        let stop = stop_on_signals().unwrap();
        assert!(!stop.load(Ordering::SeqCst));
        // without a handler SIGHUP's default action ends this test process
        signal_hook::low_level::raise(signal_hook::consts::SIGHUP).unwrap();
        assert!(stop.load(Ordering::SeqCst));
    }
}
