//! The "collect" step of the loop (Algorithm 1, line 4): publish the current parameters,
//! gather one batch of the current policy version from the actors into the rollout
//! buffer, ask again for the share of a lost actor or of a batch that stopped growing, and
//! drop stale and malformed chunks (those produced under another config among them). The
//! batch is put in actor order at the end
//! ([`RolloutBuffer::arrange`]), so the same seed gives the same batches as long as every
//! share came from the actor first asked (see `Progress::not_reproducible`).

use crate::algo::LearnerState;
use crate::algo::rollout_buffer::RolloutBuffer;
use crate::supervise::crew::Crew;
use crate::train::progress::Progress;
use common::config::Config;
use common::msg::{ChunkExpect, WeightsHeader};
use common::transport::LearnerPorts;
use std::ops::RangeInclusive;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// A batch that has not grown for this long is asked for again (top-up). It grows with every
/// chunk taken in, and with every heartbeat that counts more env steps than the actor's
/// last one: an actor still stepping a long share (3200 steps at a few hundred steps/s on a
/// starved machine) is not a stalled batch.
pub(crate) const STALL_TOP_UP: Duration = Duration::from_secs(10);

/// How a collection ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Collected {
    /// The buffer holds a full batch.
    Batch,
    /// SIGINT/SIGTERM arrived first: the iteration is abandoned.
    Interrupted,
}

/// Steps asked of each of `live` actors for `need` steps (at least one actor counted).
pub(crate) fn steps_per_actor(need: usize, live: usize) -> usize {
    need.div_ceil(live.max(1))
}

/// The version a chunk claiming version `got` must carry to be accepted. Every version
/// published for this batch (`current`: from its first publication to the latest top-up)
/// has the current parameters, so such a chunk is on-policy; any other is held against
/// the latest version and turns out stale.
pub(crate) fn expected_version(current: RangeInclusive<u64>, got: u64) -> u64 {
    if current.contains(&got) {
        got
    } else {
        *current.end()
    }
}

/// What the collect step reads and writes: the run's ports and actors, the parameters
/// to publish (`state`), the run's counters and the buffer the batch goes into.
pub(crate) struct Collector<'a> {
    pub ports: &'a LearnerPorts,
    pub crew: &'a mut Crew,
    pub cfg: &'a Config,
    pub state: &'a LearnerState,
    pub progress: &'a mut Progress,
    pub buffer: &'a mut RolloutBuffer,
    /// Set by SIGINT/SIGTERM.
    pub term: &'a AtomicBool,
    /// Smallest share of a batch asked of one actor (`--min-share`).
    pub min_share: usize,
}

impl Collector<'_> {
    /// Publish the parameters in `state` as a new policy version asking for `need` steps,
    /// with a share table: the steps asked of each actor, in shares of at least `min_share`
    /// steps (see `judge::split_shares`), so that the batch is asked for exactly, however
    /// many actors there are. The statistics go out exactly (count, mean, M2), so an actor
    /// holds the learner's bits; with no actor known yet (only actors started by hand, none
    /// joined), whoever comes takes the whole need. Returns the version.
    pub(crate) fn publish(&mut self, need: usize) -> anyhow::Result<u64> {
        self.progress.policy_version += 1;
        let version = self.progress.policy_version;
        // the push curriculum at the iteration being collected (0-based)
        let push_max = self
            .cfg
            .perturb
            .pushes
            .as_ref()
            .map(|c| c.max_newtons(self.progress.iteration));
        self.progress.batch_push_max_newtons = push_max;
        // and the terrain curriculum's upper roughness bound (the whole range without a ramp)
        let terrain_max = self
            .cfg
            .perturb
            .terrain
            .as_ref()
            .map_or(0.0, |t| t.max_m(self.progress.iteration));
        // and the command curriculum's progress (1 without a ramp)
        let command_ramp = self
            .cfg
            .command
            .as_ref()
            .map_or(1.0, |c| c.ramp_progress(self.progress.iteration));
        let norm = &self.state.obs_norm;
        let plan = self.crew.plan(version, need, self.min_share);
        self.ports.publish_weights_shared(
            WeightsHeader {
                version,
                steps_per_actor: steps_per_actor(need, 1) as u32,
                obs_count: norm.count(),
                push_max_newtons: push_max.unwrap_or(0.0),
                terrain_max_m: terrain_max,
                command_ramp,
                ..Default::default()
            },
            &self.state.policy_params,
            norm.mean(),
            norm.m2(),
            &plan,
        )?;
        Ok(version)
    }

    /// Gather one batch of `cfg.trpo.batch_steps` steps of the parameters in `state` into
    /// `buffer` (cleared first), asked for by the [`Collector::publish`] of version
    /// `first_version`. Every top-up publication takes a new version of the same parameters.
    pub(crate) fn gather(&mut self, first_version: u64) -> anyhow::Result<Collected> {
        let (obs_dim, act_dim) = (self.cfg.obs_dim(), self.cfg.act_dim());
        let batch_steps = self.cfg.trpo.batch_steps;
        let config_digest = self.cfg.chunk_digest();
        let mut last_progress = Instant::now();
        // an actor started by hand sent a chunk of another config: its share is asked again
        let mut refused = false;
        self.buffer.clear();
        while self.buffer.len() < batch_steps {
            if self.term.load(Ordering::Relaxed) {
                tracing::info!(
                    "signal received; abandoning iteration {}",
                    self.progress.iteration + 1
                );
                return Ok(Collected::Interrupted);
            }
            // children reaped and replaced, heartbeats read, every actor judged
            let tended = self.crew.tend(self.ports, self.progress.policy_version)?;
            self.progress.count_supervision(&tended);
            let lost_actor = tended.lost_actor();
            if tended.stepped {
                // an actor is still stepping its share: the batch is growing
                last_progress = Instant::now();
            }
            // A lost actor's share (what the actors still counted on were not asked for), or
            // all that is missing of a batch that stopped growing, is asked for again.
            let stalled = last_progress.elapsed() >= STALL_TOP_UP;
            let need = if stalled {
                batch_steps - self.buffer.len()
            } else {
                (batch_steps - self.buffer.len())
                    .saturating_sub(self.crew.outstanding(first_version))
            };
            if (lost_actor || refused || stalled) && need > 0 {
                refused = false;
                if lost_actor {
                    self.progress.shares_reassigned += 1;
                } else {
                    self.progress.not_reproducible(|| {
                        format!(
                            "the batch stopped growing for {} s and its missing {need} steps were asked again",
                            STALL_TOP_UP.as_secs()
                        )
                    });
                }
                tracing::info!(
                    "asking the actors for the missing {need} steps (version {})",
                    self.progress.policy_version + 1
                );
                self.publish(need)?;
                last_progress = Instant::now();
            }
            let Some(chunk) = self.ports.wait_chunk(Duration::from_millis(200))? else {
                continue;
            };
            let got = chunk.header().policy_version;
            let pid = chunk.header().actor_pid;
            if self.crew.is_void(pid, got) {
                // from an actor judged lost after this version went out: its share was
                // asked of the others
                self.progress.stale_chunks_dropped += 1;
                tracing::info!(
                    "dropped a late chunk of version {got} from lost actor {} (pid {pid})",
                    chunk.header().actor_id
                );
                continue;
            }
            let expect = ChunkExpect {
                policy_version: expected_version(first_version..=self.progress.policy_version, got),
                obs_dim,
                act_dim,
                max_steps: batch_steps,
                config_digest,
            };
            let (finished, diverged, pushes) = (
                chunk.header().episodes_finished as u64,
                chunk.header().diverged as u64,
                chunk.header().pushes as u64,
            );
            match chunk.validate(&expect) {
                Ok(view) => {
                    self.progress.batch_episodes += finished;
                    self.progress.batch_diverged += diverged;
                    self.progress.batch_pushes += pushes;
                    self.buffer.push_from(chunk.header().actor_id, &view);
                    self.crew.delivered(pid, got, view.layout.steps);
                    last_progress = Instant::now();
                }
                Err(e) if e.is_stale() => self.progress.stale_chunks_dropped += 1,
                Err(e) if e.is_foreign_config() => {
                    let id = chunk.header().actor_id;
                    if self.crew.refuse(pid, self.progress.policy_version) {
                        refused = true;
                        self.progress.shares_reassigned += 1;
                        tracing::warn!(
                            "actor {id} (pid {pid}, started by hand) runs another config: no longer counted on; its share is asked of the others"
                        );
                    }
                    if let Some(n) = self.progress.count_foreign_config(id) {
                        tracing::warn!(
                            "refused a chunk from actor {id} (pid {pid}) produced under another config: {e}; \
                             is it running another config file than this run's? \
                             ({n} refused from it so far; said for the first 3, then every 100th)"
                        );
                    }
                }
                Err(e) => {
                    self.progress.malformed_chunks_dropped += 1;
                    tracing::warn!(
                        "dropped a malformed chunk from actor {} (pid {}): {e}",
                        chunk.header().actor_id,
                        chunk.header().actor_pid
                    );
                }
            }
        }
        self.crew.note_losses(self.ports);
        self.buffer.arrange();
        Ok(Collected::Batch)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shares_round_up_and_survive_no_live_actor() {
        assert_eq!(steps_per_actor(800, 2), 400);
        assert_eq!(steps_per_actor(801, 2), 401);
        assert_eq!(steps_per_actor(800, 3), 267);
        assert_eq!(steps_per_actor(800, 0), 800);
    }

    #[test]
    fn chunks_of_any_version_of_this_batch_are_on_policy() {
        assert_eq!(expected_version(5..=7, 5), 5);
        assert_eq!(expected_version(5..=7, 7), 7);
        // older (a previous iteration) or newer (a lost learner's) versions: judged
        // against the latest, and rejected as stale by the chunk check
        assert_eq!(expected_version(5..=7, 4), 7);
        assert_eq!(expected_version(5..=7, 8), 7);
    }
}
