//! The "log" step of the loop: one iteration's metrics.csv row (and TensorBoard event),
//! and the progress line printed at most every `--progress-every` seconds.

use crate::algorithm::UpdateStats;
use crate::metrics::Row;
use crate::rollout_buffer::RolloutBuffer;
use crate::train_state::Progress;
use std::time::Instant;

/// Time spent in one iteration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timings {
    /// Seconds gathering the batch.
    pub collect_s: f64,
    /// Seconds in the update.
    pub update_s: f64,
    /// Batch steps over the iteration's whole time.
    pub steps_per_sec: f64,
}

/// Return, forward velocity and fall rate of the window of recent episodes (none before
/// the first finished episode).
pub fn window_stats(p: &Progress) -> (Option<f64>, Option<f64>, Option<f64>) {
    match p.recent_episodes.stats() {
        Some(s) => (
            Some(s.mean_return),
            Some(s.mean_forward_velocity),
            Some(s.fall_rate),
        ),
        None => (None, None, None),
    }
}

/// The metrics.csv row of the iteration that `progress` has just counted, on `batch`.
pub fn metrics_row(
    progress: &Progress,
    batch: &RolloutBuffer,
    stats: &UpdateStats,
    t: &Timings,
) -> Row {
    let (mean_return, mean_forward_velocity, fall_rate) = window_stats(progress);
    Row {
        iteration: progress.iteration,
        env_steps: progress.env_steps,
        wall_time_s: progress.wall_time_s,
        steps_per_sec: t.steps_per_sec,
        episodes: batch.episodes.len() as u64,
        mean_return,
        mean_forward_velocity,
        fall_rate,
        kl: stats.trpo.kl,
        surrogate_improvement: stats.trpo.improvement,
        line_search_steps: stats.trpo.line_search_steps,
        step_accepted: stats.trpo.accepted,
        value_loss: stats.value.loss_after,
        entropy: stats.trpo.entropy,
        explained_variance: stats.explained_variance,
        batch_steps: batch.len(),
        chunks: batch.chunks,
        stale_chunks_dropped: progress.stale_chunks_dropped,
        malformed_chunks_dropped: progress.malformed_chunks_dropped,
        actor_restarts: progress.actor_restarts,
        actors_lost: progress.actors_lost,
        actors_killed: progress.actors_killed,
        shares_reassigned: progress.shares_reassigned,
        logp_gap: stats.behaviour_logp_gap,
        collect_s: t.collect_s,
        update_s: t.update_s,
        // filled in by the loop from the crew's count
        chunks_lost: 0,
        heartbeats_lost: 0,
    }
}

fn fmt_opt(x: Option<f64>, prec: usize) -> String {
    x.map(|v| format!("{v:.prec$}"))
        .unwrap_or_else(|| "-".into())
}

/// The progress line of a row, out of `total` iterations, with `actors` live actors.
pub fn progress_line(row: &Row, total: u64, actors: usize) -> String {
    format!(
        "iter {:>5}/{total}  steps {:>9}  {:>6.0} steps/s  return {:>7}  vel {:>6}  falls {:>5}  kl {:.4}  actors {actors}",
        row.iteration,
        row.env_steps,
        row.steps_per_sec,
        fmt_opt(row.mean_return, 1),
        fmt_opt(row.mean_forward_velocity, 3),
        fmt_opt(row.fall_rate, 2),
        row.kl,
    )
}

/// When the progress line is due: the first iteration, then every `every` seconds, and
/// the last iteration of the run.
#[derive(Debug)]
pub struct ProgressPrinter {
    every_s: f64,
    total: u64,
    last: Option<Instant>,
}

impl ProgressPrinter {
    pub fn new(every_s: f64, total: u64) -> Self {
        Self {
            every_s,
            total,
            last: None,
        }
    }

    /// Whether to print after `iteration`; if so, the clock restarts.
    pub fn due(&mut self, iteration: u64) -> bool {
        let due = self
            .last
            .is_none_or(|t| t.elapsed().as_secs_f64() >= self.every_s)
            || iteration == self.total;
        if due {
            self.last = Some(Instant::now());
        }
        due
    }

    /// Print the progress line of `row` if it is due.
    pub fn maybe_print(&mut self, row: &Row, actors: usize) {
        if self.due(row.iteration) {
            println!("{}", progress_line(row, self.total, actors));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trpo::TrpoStats;
    use crate::value_fit::ValueFitStats;

    fn stats() -> UpdateStats {
        UpdateStats {
            iteration: 4,
            batch: 0,
            trpo: TrpoStats {
                surrogate_before: 0.0,
                surrogate_after: 0.25,
                improvement: 0.25,
                expected_improvement: 0.3,
                kl: 0.0071,
                full_step_kl: 0.02,
                line_search_steps: 2,
                accepted: true,
                entropy: -3.5,
                step_norm: 0.1,
                grad_norm: 1.0,
                cg_iterations: 10,
                cg_residual: 1e-9,
            },
            value: ValueFitStats {
                loss_before: 12.0,
                loss_after: 8.5,
                minibatch_steps: 60,
            },
            mean_advantage: 0.0,
            mean_return: 40.0,
            explained_variance: 0.75,
            behaviour_logp_gap: 1e-15,
        }
    }

    #[test]
    fn a_row_holds_the_counters_the_update_and_the_times() {
        let progress = Progress {
            iteration: 5,
            env_steps: 4000,
            wall_time_s: 12.5,
            actor_restarts: 1,
            actors_lost: 2,
            actors_killed: 1,
            shares_reassigned: 3,
            stale_chunks_dropped: 4,
            malformed_chunks_dropped: 5,
            ..Default::default()
        };
        let t = Timings {
            collect_s: 0.1,
            update_s: 0.02,
            steps_per_sec: 6000.0,
        };
        let row = metrics_row(&progress, &RolloutBuffer::new(3, 2), &stats(), &t);
        assert_eq!(
            (row.iteration, row.env_steps, row.wall_time_s),
            (5, 4000, 12.5)
        );
        assert_eq!(row.mean_return, None, "no episode finished yet");
        assert_eq!((row.kl, row.surrogate_improvement), (0.0071, 0.25));
        assert_eq!((row.line_search_steps, row.step_accepted), (2, true));
        assert_eq!(
            (row.value_loss, row.entropy, row.explained_variance),
            (8.5, -3.5, 0.75)
        );
        assert_eq!(row.logp_gap, 1e-15);
        assert_eq!((row.batch_steps, row.chunks, row.episodes), (0, 0, 0));
        assert_eq!(
            (
                row.actor_restarts,
                row.actors_lost,
                row.actors_killed,
                row.shares_reassigned
            ),
            (1, 2, 1, 3)
        );
        assert_eq!(
            (row.stale_chunks_dropped, row.malformed_chunks_dropped),
            (4, 5)
        );
        assert_eq!(
            (row.collect_s, row.update_s, row.steps_per_sec),
            (0.1, 0.02, 6000.0)
        );
        assert_eq!(
            progress_line(&row, 300, 2),
            "iter     5/300  steps      4000    6000 steps/s  return       -  vel      -  falls     -  kl 0.0071  actors 2"
        );
        let row = Row {
            mean_return: Some(1234.56),
            mean_forward_velocity: Some(0.4567),
            fall_rate: Some(0.25),
            ..row
        };
        assert!(
            progress_line(&row, 300, 2).contains("return  1234.6  vel  0.457  falls  0.25"),
            "{}",
            progress_line(&row, 300, 2)
        );
    }

    #[test]
    fn progress_is_printed_first_then_by_the_clock_and_at_the_end() {
        let mut p = ProgressPrinter::new(3600.0, 10);
        assert!(p.due(1));
        assert!(!p.due(2));
        assert!(!p.due(9));
        assert!(p.due(10));
        let mut every = ProgressPrinter::new(0.0, 10);
        assert!((1..=10).all(|i| every.due(i)));
    }
}
