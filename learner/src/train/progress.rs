//! The counters of a training run ([`Progress`]): iterations, environment steps, policy
//! versions, what happened to the actors and the chunks, and the window of recent
//! episodes. They survive a resume inside the checkpoint; whether the run is still
//! reproducible from its seed does not (a resumed run is reproducible from its checkpoint).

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
    /// Chunks refused as malformed, chunks of another config (see `foreign_by_actor`)
    /// included.
    pub malformed_chunks_dropped: u64,
    /// The most recent finished episodes.
    pub recent_episodes: EpisodeWindow,
    /// Why this run (since its start or the checkpoint it resumed from) is no longer
    /// reproducible from its seed, if it is not: an actor was lost or replaced, one
    /// started by hand joined, or a share was asked again. Not stored in checkpoints.
    #[serde(skip)]
    pub irreproducible: Option<String>,
    /// Finished and diverged episodes of the batch being gathered (from the chunk headers).
    #[serde(skip)]
    pub batch_episodes: u64,
    #[serde(skip)]
    pub batch_diverged: u64,
    /// Diverged episodes of the last recorded batch.
    #[serde(skip)]
    pub last_batch_diverged: u64,
    /// Batches in a row, up to the last recorded, in which every finished episode diverged
    /// (batches that finished no episode leave it as it is). Not stored in checkpoints.
    #[serde(skip)]
    pub diverged_streak: u32,
    /// With `[perturb.pushes]`: the curriculum's largest push of the batch being gathered
    /// (set when it is published), and the training pushes its chunks report.
    #[serde(skip)]
    pub batch_push_max_newtons: Option<f64>,
    #[serde(skip)]
    pub batch_pushes: u64,
    /// The same of the last recorded batch.
    #[serde(skip)]
    pub last_batch_push_max_newtons: Option<f64>,
    #[serde(skip)]
    pub last_batch_pushes: u64,
    /// Chunks refused because they were produced under another config (their digest is
    /// not the learner's), by actor id, since this learner process started. Not stored in
    /// checkpoints.
    #[serde(skip)]
    pub foreign_by_actor: std::collections::BTreeMap<u32, u64>,
}

impl Progress {
    /// The counters of a fresh run of `cfg`.
    pub(crate) fn fresh(cfg: &Config) -> Self {
        Self {
            actor_seed_next: cfg.run.seed.wrapping_mul(1000).wrapping_add(1),
            ..Default::default()
        }
    }

    /// Count what a round of supervision of the actors saw. A lost, replaced or joining
    /// actor makes the run irreproducible ([`Progress::not_reproducible`]).
    pub(crate) fn count_supervision(&mut self, t: &Tended) {
        self.actor_restarts += t.actor_restarts;
        self.actors_lost += t.actors_lost;
        self.actors_killed += t.actors_killed;
        if t.actors_lost > 0 {
            self.not_reproducible(|| "an actor was lost and its share asked of the others".into());
        } else if t.actor_restarts > 0 {
            self.not_reproducible(|| "an actor died and was replaced".into());
        } else if t.actors_joined > 0 {
            self.not_reproducible(|| "an actor started by hand joined".into());
        }
    }

    /// Count a chunk of actor `actor_id` refused for its config digest (also a malformed
    /// chunk) and say whether to warn of it: for an actor's first 3, then every 100th.
    pub(crate) fn count_foreign_config(&mut self, actor_id: u32) -> Option<u64> {
        self.malformed_chunks_dropped += 1;
        let n = self.foreign_by_actor.entry(actor_id).or_insert(0);
        *n += 1;
        (*n <= 3 || n.is_multiple_of(100)).then_some(*n)
    }

    /// Chunks refused for their config digest since this process started.
    pub(crate) fn foreign_config_chunks(&self) -> u64 {
        self.foreign_by_actor.values().sum()
    }

    /// True while the batches so far depend only on the seed (or the checkpoint resumed
    /// from), the actor count and the thread count.
    pub(crate) fn reproducible(&self) -> bool {
        self.irreproducible.is_none()
    }

    /// The run is no longer reproducible, because of `why`: logged once, and every
    /// metrics.csv row from this iteration on says `reproducible` 0.
    pub(crate) fn not_reproducible(&mut self, why: impl FnOnce() -> String) {
        if self.irreproducible.is_some() {
            return;
        }
        let why = why();
        tracing::warn!(
            "from iteration {} this run is no longer reproducible from its seed: {why} (metrics.csv: reproducible = 0)",
            self.iteration + 1
        );
        self.irreproducible = Some(why);
    }

    /// One more iteration done on `batch`: its steps counted, its finished episodes added
    /// to the window of the training curve.
    pub(crate) fn record_iteration(&mut self, batch: &RolloutBuffer) {
        self.iteration += 1;
        self.env_steps += batch.len() as u64;
        if self.batch_diverged > 0 {
            tracing::warn!(
                "{} of the {} episodes that ended in iteration {} ended in a diverged simulation (non-finite or exploding state): check the [sim] settings",
                self.batch_diverged,
                self.batch_episodes,
                self.iteration
            );
        }
        if self.batch_episodes > 0 {
            let all = self.batch_diverged == self.batch_episodes;
            self.diverged_streak = if all { self.diverged_streak + 1 } else { 0 };
        }
        self.last_batch_diverged = self.batch_diverged;
        (self.batch_episodes, self.batch_diverged) = (0, 0);
        self.last_batch_pushes = std::mem::take(&mut self.batch_pushes);
        self.last_batch_push_max_newtons = self.batch_push_max_newtons;
        for e in &batch.episodes {
            self.recent_episodes.push(e);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batches_in_which_every_episode_diverged_are_counted_in_a_row() {
        let mut p = Progress::default();
        let empty = RolloutBuffer::new(3, 2);
        let batch = |p: &mut Progress, finished, diverged| {
            (p.batch_episodes, p.batch_diverged) = (finished, diverged);
            p.record_iteration(&empty);
            (p.diverged_streak, p.last_batch_diverged)
        };
        assert_eq!(batch(&mut p, 10, 10), (1, 10));
        assert_eq!(batch(&mut p, 4, 4), (2, 4));
        // a batch that finished no episode says nothing either way
        assert_eq!(batch(&mut p, 0, 0), (2, 0));
        assert_eq!(batch(&mut p, 5, 5), (3, 5));
        // one healthy episode ends the streak
        assert_eq!(batch(&mut p, 5, 4), (0, 4));
        assert_eq!((p.batch_episodes, p.batch_diverged), (0, 0));
    }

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

    #[test]
    fn a_lost_replaced_or_joining_actor_ends_reproducibility_and_a_checkpoint_does_not_keep_it() {
        for t in [
            Tended {
                actors_lost: 1,
                ..Default::default()
            },
            Tended {
                actor_restarts: 1,
                ..Default::default()
            },
            Tended {
                actors_joined: 1,
                ..Default::default()
            },
        ] {
            let mut p = Progress::default();
            p.count_supervision(&Tended::default());
            assert!(p.reproducible());
            p.count_supervision(&t);
            assert!(!p.reproducible(), "{t:?}");
            // not stored: a run resumed from a checkpoint is reproducible from it
            let bytes = bincode::serde::encode_to_vec(&p, bincode::config::standard()).unwrap();
            let (back, _): (Progress, _) =
                bincode::serde::decode_from_slice(&bytes, bincode::config::standard()).unwrap();
            assert!(back.reproducible());
            assert_eq!(back.actors_lost, p.actors_lost);
        }
    }
}
