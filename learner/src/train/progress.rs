//! The counters of a training run ([`Progress`]): iterations, environment steps, policy
//! versions, what happened to the actors and the chunks, and the window of recent
//! episodes. They survive a resume inside the checkpoint.

use crate::algo::rollout_buffer::RolloutBuffer;
use crate::supervise::crew::Tended;
use crate::train::episode_window::EpisodeWindow;
use common::config::Config;
use serde::{Deserialize, Serialize};

/// Counters that survive a resume.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Progress {
    pub iteration: u64,
    pub env_steps: u64,
    pub policy_version: u64,
    pub wall_time_s: f64,
    pub actor_seed_next: u64,
    pub actor_restarts: u64,
    pub actors_lost: u64,
    /// Lost children that were killed and replaced (part of `actors_lost`).
    pub actors_killed: u64,
    /// Shares of lost actors asked again from the others.
    pub shares_reassigned: u64,
    pub stale_chunks_dropped: u64,
    pub malformed_chunks_dropped: u64,
    /// The most recent finished episodes.
    pub recent_episodes: EpisodeWindow,
}

impl Progress {
    /// The counters of a fresh run of `cfg`.
    pub(crate) fn fresh(cfg: &Config) -> Self {
        Self {
            actor_seed_next: cfg.run.seed.wrapping_mul(1000).wrapping_add(1),
            ..Default::default()
        }
    }

    /// Count what a round of supervision of the actors saw.
    pub(crate) fn count_supervision(&mut self, t: &Tended) {
        self.actor_restarts += t.actor_restarts;
        self.actors_lost += t.actors_lost;
        self.actors_killed += t.actors_killed;
    }

    /// One more iteration done on `batch`: its steps counted, its finished episodes added
    /// to the window of the training curve.
    pub(crate) fn record_iteration(&mut self, batch: &RolloutBuffer) {
        self.iteration += 1;
        self.env_steps += batch.len() as u64;
        for e in &batch.episodes {
            self.recent_episodes.push(e);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_iteration_counts_its_steps_and_episodes() {
        let mut p = Progress::default();
        p.record_iteration(&RolloutBuffer::new(3, 2));
        assert_eq!(
            (p.iteration, p.env_steps, p.recent_episodes.len()),
            (1, 0, 0)
        );
        // 60 steps with an episode ending every 25: two finished episodes
        p.record_iteration(&crate::algo::test_support::test_buffer(3, 2, 60, 1));
        assert_eq!(
            (p.iteration, p.env_steps, p.recent_episodes.len()),
            (2, 60, 2)
        );
    }
}
