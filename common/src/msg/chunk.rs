//! A trajectory chunk: its header, the layout of its body ([`Block`]s, [`ChunkLayout`]) and
//! the typed views over a body, for reading in place and for writing in place.
//!
//! Chunk contract (checked by [`validate_chunk`](super::validate_chunk)):
//! * `terminated[t] = 1` when step `t` ended the episode by a fall (no bootstrap), `truncated[t] = 1`
//!   when it ended by the time limit (bootstrap from `next_obs[t]`). A step is never both: a fall
//!   on the last allowed step counts as terminated.
//! * `falls` = number of terminated steps, `truncations` = number of truncated steps,
//!   `episodes_finished = falls + truncations`.
//! * At a step that ends an episode (terminated or truncated), `episode_return[t]`,
//!   `episode_velocity[t]` and `episode_length[t]` hold that episode's return, mean forward
//!   velocity and length in steps (≥ 1, an integer; the episode may have started in an earlier
//!   chunk); at every other step all three are 0. So each finished episode reaches the learner
//!   whole, and the training curve is a window over real episodes.
//! * The steps are cut into `segments` ≥ 1 contiguous segments, one for each environment of
//!   the sending actor that took steps (an actor may step several in lockstep): each holds
//!   consecutive steps of one environment, and `segment_end[t] = 1` marks a segment's last
//!   step (so always the chunk's last step), 0 elsewhere. The learner treats a segment end
//!   as a chunk end: GAE bootstraps there and the per-step normalizer replay restarts from
//!   the shipped statistics, since the next step belongs to another environment.

use core::ops::Range;
use iceoryx2::prelude::ZeroCopySend;

/// User header of a trajectory chunk. Body: see [`ChunkLayout`].
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("go1trpo::ChunkHeader.v5")]
#[repr(C)]
pub struct ChunkHeader {
    /// Policy version the actions were sampled with.
    pub policy_version: u64,
    /// Per-actor chunk sequence number (0, 1, 2, ... since the actor started).
    pub seq: u64,
    /// Wall-clock (`CLOCK_REALTIME`) nanoseconds at send; diagnostics only.
    pub sent_at_ns: u64,
    /// Id of the sending actor.
    pub actor_id: u32,
    /// Process id of the sending actor.
    pub actor_pid: u32,
    /// Number of steps T in the body.
    pub steps: u32,
    /// Observation dimension.
    pub obs_dim: u32,
    /// Action dimension.
    pub act_dim: u32,
    /// Episodes that ended in this chunk (`falls + truncations`).
    pub episodes_finished: u32,
    /// Episodes that ended by termination (fall).
    pub falls: u32,
    /// Episodes that ended by the time limit.
    pub truncations: u32,
    /// Contiguous per-environment segments of the body (the ones of `segment_end`).
    pub segments: u32,
    /// Episodes that ended because the simulation diverged (part of `falls`).
    pub diverged: u32,
    /// Training pushes (`[perturb.pushes]`) that started in this chunk's steps.
    pub pushes: u32,
    /// [`Config::chunk_digest`](crate::config::Config::chunk_digest) of the config the
    /// actor produced the chunk under; the learner refuses a chunk whose digest is not its
    /// own.
    pub config_digest: [u8; 20],
}

/// One contiguous block of a chunk body.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Block {
    /// `obs[T × obs_dim]`, raw (unnormalized) observations before each step.
    Obs,
    /// `next_obs[T × obs_dim]`, state after each step, before any reset.
    NextObs,
    /// `actions[T × act_dim]`, the raw sampled Δa the log-probability refers to.
    Actions,
    /// `logp[T]`, log-probability of each action under the sampling policy.
    Logp,
    /// `rewards[T]`.
    Rewards,
    /// `terminated[T]`, 0 or 1.
    Terminated,
    /// `truncated[T]`, 0 or 1.
    Truncated,
    /// `episode_return[T]`: the return of the episode that ended at step t, else 0.
    EpisodeReturn,
    /// `episode_velocity[T]`: its mean forward velocity (m/s), else 0.
    EpisodeVelocity,
    /// `episode_length[T]`: its length in steps, else 0.
    EpisodeLength,
    /// `segment_end[T]`: 1 at the last step of an environment's segment, else 0.
    SegmentEnd,
}

impl Block {
    /// All blocks in body order.
    pub const ALL: [Block; 11] = [
        Block::Obs,
        Block::NextObs,
        Block::Actions,
        Block::Logp,
        Block::Rewards,
        Block::Terminated,
        Block::Truncated,
        Block::EpisodeReturn,
        Block::EpisodeVelocity,
        Block::EpisodeLength,
        Block::SegmentEnd,
    ];
}

/// Layout of a chunk body: `obs | next_obs | actions | logp | rewards | terminated | truncated |
/// episode_return | episode_velocity | episode_length | segment_end`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChunkLayout {
    /// Number of steps T.
    pub steps: usize,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimension.
    pub act_dim: usize,
}

impl ChunkLayout {
    /// Number of f64 per step.
    pub fn per_step(&self) -> usize {
        2 * self.obs_dim + self.act_dim + 8
    }

    /// Total number of f64 in the body.
    pub fn len(&self) -> usize {
        self.steps * self.per_step()
    }

    /// True when the body would be empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Number of f64 in one block.
    pub fn block_len(&self, block: Block) -> usize {
        match block {
            Block::Obs | Block::NextObs => self.steps * self.obs_dim,
            Block::Actions => self.steps * self.act_dim,
            _ => self.steps,
        }
    }

    /// Offset of a block in the body.
    pub fn offset(&self, block: Block) -> usize {
        Block::ALL
            .iter()
            .take_while(|b| **b != block)
            .map(|b| self.block_len(*b))
            .sum()
    }

    /// Range of a block in the body.
    pub fn range(&self, block: Block) -> Range<usize> {
        let o = self.offset(block);
        o..o + self.block_len(block)
    }

    /// Layout announced by a header.
    pub fn of(header: &ChunkHeader) -> Self {
        Self {
            steps: header.steps as usize,
            obs_dim: header.obs_dim as usize,
            act_dim: header.act_dim as usize,
        }
    }

    /// Read-only views over a body. Panics if `body.len() != self.len()`
    /// (use [`validate_chunk`](super::validate_chunk) for untrusted input).
    pub fn view<'a>(&self, body: &'a [f64]) -> ChunkView<'a> {
        assert_eq!(body.len(), self.len(), "chunk body length");
        let r = |b| &body[self.range(b)];
        ChunkView {
            layout: *self,
            obs: r(Block::Obs),
            next_obs: r(Block::NextObs),
            actions: r(Block::Actions),
            logp: r(Block::Logp),
            rewards: r(Block::Rewards),
            terminated: r(Block::Terminated),
            truncated: r(Block::Truncated),
            episode_return: r(Block::EpisodeReturn),
            episode_velocity: r(Block::EpisodeVelocity),
            episode_length: r(Block::EpisodeLength),
            segment_end: r(Block::SegmentEnd),
        }
    }

    /// Mutable views over a body, for writing a chunk in place. Panics if
    /// `body.len() != self.len()`.
    pub fn view_mut<'a>(&self, body: &'a mut [f64]) -> ChunkViewMut<'a> {
        assert_eq!(body.len(), self.len(), "chunk body length");
        let (obs, rest) = body.split_at_mut(self.block_len(Block::Obs));
        let (next_obs, rest) = rest.split_at_mut(self.block_len(Block::NextObs));
        let (actions, rest) = rest.split_at_mut(self.block_len(Block::Actions));
        let (logp, rest) = rest.split_at_mut(self.steps);
        let (rewards, rest) = rest.split_at_mut(self.steps);
        let (terminated, rest) = rest.split_at_mut(self.steps);
        let (truncated, rest) = rest.split_at_mut(self.steps);
        let (episode_return, rest) = rest.split_at_mut(self.steps);
        let (episode_velocity, rest) = rest.split_at_mut(self.steps);
        let (episode_length, segment_end) = rest.split_at_mut(self.steps);
        ChunkViewMut {
            layout: *self,
            obs,
            next_obs,
            actions,
            logp,
            rewards,
            terminated,
            truncated,
            episode_return,
            episode_velocity,
            episode_length,
            segment_end,
        }
    }
}

/// Read-only views of the blocks of a chunk body.
#[derive(Debug, Clone, Copy)]
pub struct ChunkView<'a> {
    /// The layout the views were cut with.
    pub layout: ChunkLayout,
    /// `obs[T × obs_dim]`, row-major.
    pub obs: &'a [f64],
    /// `next_obs[T × obs_dim]`, row-major.
    pub next_obs: &'a [f64],
    /// `actions[T × act_dim]`, row-major.
    pub actions: &'a [f64],
    /// `logp[T]`.
    pub logp: &'a [f64],
    /// `rewards[T]`.
    pub rewards: &'a [f64],
    /// `terminated[T]`.
    pub terminated: &'a [f64],
    /// `truncated[T]`.
    pub truncated: &'a [f64],
    /// `episode_return[T]` (see the module docs).
    pub episode_return: &'a [f64],
    /// `episode_velocity[T]`.
    pub episode_velocity: &'a [f64],
    /// `episode_length[T]`.
    pub episode_length: &'a [f64],
    /// `segment_end[T]`.
    pub segment_end: &'a [f64],
}

impl<'a> ChunkView<'a> {
    /// Observation before step `t`.
    pub fn obs_row(&self, t: usize) -> &'a [f64] {
        let d = self.layout.obs_dim;
        &self.obs[t * d..(t + 1) * d]
    }

    /// State after step `t`.
    pub fn next_obs_row(&self, t: usize) -> &'a [f64] {
        let d = self.layout.obs_dim;
        &self.next_obs[t * d..(t + 1) * d]
    }

    /// Action of step `t`.
    pub fn action_row(&self, t: usize) -> &'a [f64] {
        let d = self.layout.act_dim;
        &self.actions[t * d..(t + 1) * d]
    }

    /// The step ranges of the chunk's segments (one environment each), in body order.
    pub fn segments(&self) -> impl Iterator<Item = Range<usize>> + '_ {
        let mut start = 0;
        (0..self.layout.steps)
            .filter(|&t| self.segment_end[t] == 1.0)
            .map(move |t| {
                let r = start..t + 1;
                start = t + 1;
                r
            })
    }

    /// The episodes that ended in this chunk, in body order (time order within a segment).
    pub fn episodes(&self) -> impl Iterator<Item = EpisodeRecord> + '_ {
        (0..self.layout.steps)
            .filter(|&t| self.terminated[t] == 1.0 || self.truncated[t] == 1.0)
            .map(|t| EpisodeRecord {
                ret: self.episode_return[t],
                forward_velocity: self.episode_velocity[t],
                length: self.episode_length[t] as u64,
                fell: self.terminated[t] == 1.0,
            })
    }
}

/// One finished episode as a chunk reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeRecord {
    /// Undiscounted return.
    pub ret: f64,
    /// Mean forward velocity over the episode (m/s).
    pub forward_velocity: f64,
    /// Steps.
    pub length: u64,
    /// Ended by a fall (terminated) rather than the time limit.
    pub fell: bool,
}

/// Mutable views of the blocks of a chunk body.
#[derive(Debug)]
pub struct ChunkViewMut<'a> {
    /// The layout the views were cut with.
    pub layout: ChunkLayout,
    /// `obs[T × obs_dim]`, row-major.
    pub obs: &'a mut [f64],
    /// `next_obs[T × obs_dim]`, row-major.
    pub next_obs: &'a mut [f64],
    /// `actions[T × act_dim]`, row-major.
    pub actions: &'a mut [f64],
    /// `logp[T]`.
    pub logp: &'a mut [f64],
    /// `rewards[T]`.
    pub rewards: &'a mut [f64],
    /// `terminated[T]`.
    pub terminated: &'a mut [f64],
    /// `truncated[T]`.
    pub truncated: &'a mut [f64],
    /// `episode_return[T]` (see the module docs).
    pub episode_return: &'a mut [f64],
    /// `episode_velocity[T]`.
    pub episode_velocity: &'a mut [f64],
    /// `episode_length[T]`.
    pub episode_length: &'a mut [f64],
    /// `segment_end[T]`.
    pub segment_end: &'a mut [f64],
}

impl ChunkViewMut<'_> {
    /// Observation before step `t`.
    pub fn obs_row(&mut self, t: usize) -> &mut [f64] {
        let d = self.layout.obs_dim;
        &mut self.obs[t * d..(t + 1) * d]
    }

    /// State after step `t`.
    pub fn next_obs_row(&mut self, t: usize) -> &mut [f64] {
        let d = self.layout.obs_dim;
        &mut self.next_obs[t * d..(t + 1) * d]
    }

    /// Action of step `t`.
    pub fn action_row(&mut self, t: usize) -> &mut [f64] {
        let d = self.layout.act_dim;
        &mut self.actions[t * d..(t + 1) * d]
    }

    /// Record the episode that ended at step `t` (whose flag the caller sets).
    pub fn end_episode(&mut self, t: usize, ret: f64, forward_velocity: f64, length: u64) {
        self.episode_return[t] = ret;
        self.episode_velocity[t] = forward_velocity;
        self.episode_length[t] = length as f64;
    }
}

/// Mark the chunk's steps as the given consecutive segment lengths (each ≥ 1, summing to
/// the chunk's steps) and return the number of segments, for the header's `segments`.
pub fn mark_segments(segment_end: &mut [f64], lengths: &[usize]) -> u32 {
    assert_eq!(
        lengths.iter().sum::<usize>(),
        segment_end.len(),
        "segment lengths must cover the chunk"
    );
    segment_end.fill(0.0);
    let mut end = 0;
    for &len in lengths {
        assert!(len >= 1, "empty segment");
        end += len;
        segment_end[end - 1] = 1.0;
    }
    lengths.len() as u32
}

#[cfg(test)]
mod tests {
    use super::*;

    const L: ChunkLayout = ChunkLayout {
        steps: 3,
        obs_dim: 2,
        act_dim: 1,
    };

    #[test]
    fn chunk_offsets_are_contiguous_blocks() {
        // per step: obs 2 + next_obs 2 + action 1 + logp, reward, term, trunc + 3 episode
        // + segment end = 13
        assert_eq!(L.per_step(), 13);
        assert_eq!(L.len(), 39);
        let expected = [
            (0, 6),
            (6, 12),
            (12, 15),
            (15, 18),
            (18, 21),
            (21, 24),
            (24, 27),
            (27, 30),
            (30, 33),
            (33, 36),
            (36, 39),
        ];
        for (block, (a, b)) in Block::ALL.iter().zip(expected) {
            assert_eq!(L.range(*block), a..b, "{block:?}");
        }
    }
}
