//! What the "log" step of the loop writes: one iteration's metrics.csv row (also its
//! TensorBoard event and progress line, see [`crate::output`]) from the run's counters,
//! the update's statistics and the iteration's times.

use crate::algo::learner::UpdateStats;
use crate::algo::rollout_buffer::RolloutBuffer;
use crate::train::progress::Progress;
use common::metrics::Row;

/// Time spent in one iteration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Timings {
    /// Seconds gathering the batch.
    pub collect_s: f64,
    /// Seconds in the update.
    pub update_s: f64,
    /// Batch steps over the iteration's whole time.
    pub steps_per_sec: f64,
}

/// Return, forward velocity and fall rate of the window of recent episodes (none before
/// the first finished episode).
pub(crate) fn window_stats(p: &Progress) -> (Option<f64>, Option<f64>, Option<f64>) {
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
pub(crate) fn metrics_row(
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
        reproducible: progress.reproducible(),
        diverged_episodes: progress.last_batch_diverged,
        push_max_newtons: progress.last_batch_push_max_newtons,
        pushes: progress
            .last_batch_push_max_newtons
            .map(|_| progress.last_batch_pushes),
        foreign_config_chunks: progress.foreign_config_chunks(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::trpo::step::TrpoStats;
    use crate::algo::value_fit::ValueFitStats;
    use crate::output::progress_line::progress_line;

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
        assert!(row.reproducible);
        let mut p = progress.clone();
        p.not_reproducible(|| "an actor was lost".into());
        p.not_reproducible(|| unreachable!("said once"));
        assert!(!metrics_row(&p, &RolloutBuffer::new(3, 2), &stats(), &t).reproducible);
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
}
