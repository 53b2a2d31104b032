//! The arguments of `learner train` ([`TrainArgs`]) and their defaults.

use std::path::PathBuf;
use std::time::Duration;

/// Default of `--actor-timeout`: an actor silent this long is lost (see `supervise::judge`).
pub(crate) const HEARTBEAT_TIMEOUT: Duration = Duration::from_secs(2);

/// Arguments of `learner train`.
#[derive(Debug, Clone, clap::Args)]
pub struct TrainArgs {
    /// Experiment config (TOML). With --resume, the checkpoint's config is used; a --config
    /// given with it is refused unless it gives that config.
    #[arg(long, required_unless_present = "resume")]
    pub config: Option<PathBuf>,
    /// Actor processes to start and supervise (default: the number of cores; 0: only
    /// actors started by hand with `actor run`; at most 256). The run's shared-memory services
    /// are sized for them and 16 more started by hand.
    #[arg(long)]
    pub actors: Option<usize>,
    /// Total iterations of the run (default: the config's trpo.iterations; at least 1).
    #[arg(long, value_parser = at_least_one_iteration)]
    pub iterations: Option<usize>,
    /// Where metrics.csv, checkpoint.ckpt, config.toml and actor logs go.
    #[arg(long, default_value = "runs/default")]
    pub run_dir: PathBuf,
    /// Continue from DIR/checkpoint.ckpt.
    #[arg(long)]
    pub resume: bool,
    /// Warm start: a fresh run whose policy, value net and observation statistics are
    /// those of this training checkpoint (another run's DIR/checkpoint.ckpt, of the same
    /// policy mode and network sizes); iterations, curricula and the rest start at 0 with
    /// --config. Not with --resume.
    #[arg(long, value_name = "CHECKPOINT", conflicts_with = "resume")]
    pub init_from: Option<PathBuf>,
    /// Seed (overrides run.seed of the config; with --resume, refused unless it is the
    /// checkpoint's).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Write progress only every this many seconds (0: every iteration).
    #[arg(long, default_value_t = 1.0)]
    pub progress_every: f64,
    /// Seconds of silence (no heartbeat) after which an actor is lost; also the smallest
    /// deadline for its share of a batch (see `supervise::judge`). Time the actor waited
    /// for a CPU is not counted.
    #[arg(long, default_value_t = HEARTBEAT_TIMEOUT.as_secs_f64())]
    pub actor_timeout: f64,
    /// Smallest share of a batch asked of one actor: with more actors than
    /// batch_steps / min_share, each batch goes to that many of them, in turns.
    #[arg(long, default_value_t = MIN_SHARE)]
    pub min_share: usize,
    /// The actor executable (default: $GO1TRPO_ACTOR_BIN, or `actor` next to this one).
    #[arg(long)]
    pub actor_bin: Option<PathBuf>,
    /// Threads of the TRPO step (default: the cores but one, which the value fit takes).
    /// A run is deterministic for its seed and this number.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Environment steps per actor and batch: the batch becomes actors × this
    /// (overrides the config's trpo.steps_per_actor and trpo.batch_steps).
    #[arg(long)]
    pub steps_per_actor: Option<usize>,
    /// Also keep a copy of every checkpoint whose iteration is a multiple of this, as
    /// DIR/snapshots/iter_NNNNNN.ckpt (a multiple of run.checkpoint_every; to evaluate
    /// the run's policy along the way).
    #[arg(long)]
    pub snapshot_every: Option<u64>,
}

/// Default of `--min-share`.
pub(crate) const MIN_SHARE: usize = 32;

/// `--iterations`: a positive count. 0 would start the actors for nothing and leave an
/// iteration-0 checkpoint that refuses a fresh run in the directory.
fn at_least_one_iteration(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(0) => Err("must be at least 1 (0 would train nothing)".into()),
        Ok(n) => Ok(n),
        Err(e) => Err(format!("not a count of iterations: {e}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(flatten)]
        args: TrainArgs,
    }

    fn parse(extra: &[&str]) -> Result<TrainArgs, String> {
        let mut argv = vec!["learner", "--config", "c.toml"];
        argv.extend(extra);
        Cli::try_parse_from(argv)
            .map(|c| c.args)
            .map_err(|e| e.to_string())
    }

    #[test]
    fn zero_iterations_are_refused_at_parsing() {
        let e = parse(&["--iterations", "0"]).unwrap_err();
        assert!(
            e.contains("--iterations") && e.contains("at least 1"),
            "{e}"
        );
        assert!(parse(&["--iterations", "x"]).is_err());
        assert_eq!(parse(&["--iterations", "3"]).unwrap().iterations, Some(3));
        assert_eq!(parse(&[]).unwrap().iterations, None);
    }
}
