//! Typed payloads exchanged between the learner and the actors over iceoryx2.
//!
//! Every message is an iceoryx2 publish-subscribe sample whose payload is a flat `[f64]` slice and
//! whose user header is one of the `#[repr(C)]` structs below. The slice layout of each message is
//! described by a layout type ([`WeightsLayout`], [`ChunkLayout`]) that hands out typed views over
//! the raw slice, so the actor writes a chunk straight into a loaned sample and the learner reads
//! its blocks in place: no intermediate buffer and no serialization on the data path.
//!
//! Chunk contract (checked by [`validate_chunk`]):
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

/// Header flag: the learner is shutting down; actors should exit cleanly.
pub const WEIGHTS_FLAG_STOP: u32 = 1;

/// User header of a weights sample. Body: `params[n_policy_params]`, `mean[obs_dim]`,
/// `m2[obs_dim]` (see [`WeightsLayout`]): with `obs_count`, the learner's normalizer
/// statistics exactly (`normalizer::RunningNorm::with_stats`); then the share table,
/// `n_shares` pairs `(pid, steps)`: the steps each listed actor process is asked for.
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("go1trpo::WeightsHeader.v3")]
#[repr(C)]
pub struct WeightsHeader {
    /// Policy version; chunks collected with these weights carry it back.
    pub version: u64,
    /// Wall-clock (`CLOCK_REALTIME`) nanoseconds at publication; diagnostics only.
    pub sent_at_ns: u64,
    /// Observations behind the normalizer statistics in the body (0: none yet).
    pub obs_count: u64,
    /// Number of flat policy parameters at the start of the body.
    pub n_policy_params: u32,
    /// Observation dimension (length of `mean` and of `m2`).
    pub obs_dim: u32,
    /// Action dimension of the policy.
    pub act_dim: u32,
    /// Steps each actor should collect for this version when there is no share table
    /// (`n_shares` 0); with a table, an actor it does not list collects nothing.
    pub steps_per_actor: u32,
    /// Bit set of `WEIGHTS_FLAG_*`.
    pub flags: u32,
    /// Entries of the share table after `m2`.
    pub n_shares: u32,
    /// Process id of the learner (0: unknown), so that an actor can tell that it is alive.
    pub learner_pid: u32,
    /// Reserved, zero.
    pub reserved: u32,
}

/// User header of a trajectory chunk. Body: see [`ChunkLayout`].
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("go1trpo::ChunkHeader.v3")]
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
}

/// Liveness beacon an actor publishes periodically (see `transport`).
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("go1trpo::Heartbeat")]
#[repr(C)]
pub struct Heartbeat {
    /// Monotonic per-actor counter.
    pub seq: u64,
    /// Policy version the actor currently collects with (0 before the first weights).
    pub policy_version: u64,
    /// Total environment steps taken by this actor since it started.
    pub env_steps: u64,
    /// Id of the actor.
    pub actor_id: u32,
    /// Process id of the actor.
    pub pid: u32,
}

/// Layout of a weights body: `params | mean | m2`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WeightsLayout {
    /// Number of flat policy parameters.
    pub n_policy_params: usize,
    /// Observation dimension.
    pub obs_dim: usize,
}

impl WeightsLayout {
    /// Total number of f64 in the body.
    pub fn len(&self) -> usize {
        self.n_policy_params + 2 * self.obs_dim
    }

    /// True when the body would be empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Range of the policy parameters.
    pub fn params(&self) -> Range<usize> {
        0..self.n_policy_params
    }

    /// Range of the observation-normalization mean.
    pub fn mean(&self) -> Range<usize> {
        self.n_policy_params..self.n_policy_params + self.obs_dim
    }

    /// Range of the observation-normalization sums of squared deviations (M2).
    pub fn m2(&self) -> Range<usize> {
        self.n_policy_params + self.obs_dim..self.len()
    }

    /// Layout announced by a header.
    pub fn of(header: &WeightsHeader) -> Self {
        Self {
            n_policy_params: header.n_policy_params as usize,
            obs_dim: header.obs_dim as usize,
        }
    }
}

/// Number of parameters of a fully connected network with the given layer sizes
/// (weights and biases), e.g. `[36, 128, 128, 12]`.
pub fn mlp_param_count(sizes: &[usize]) -> usize {
    sizes.windows(2).map(|w| w[0] * w[1] + w[1]).sum()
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
    /// (use [`validate_chunk`] for untrusted input).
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

/// What the learner expects of a chunk.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChunkExpect {
    /// The current policy version.
    pub policy_version: u64,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimension.
    pub act_dim: usize,
    /// Largest acceptable step count.
    pub max_steps: usize,
}

/// Why a received chunk was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ChunkError {
    /// Collected with another policy version (on-policy TRPO drops it).
    #[error("chunk has policy version {got}, expected {expected}")]
    WrongVersion {
        /// Version in the header.
        got: u64,
        /// Current version.
        expected: u64,
    },
    /// A dimension in the header differs from the expected one.
    #[error("chunk header {field} = {got}, expected {expected}")]
    DimMismatch {
        /// `"obs_dim"` or `"act_dim"`.
        field: &'static str,
        /// Value in the header.
        got: usize,
        /// Expected value.
        expected: usize,
    },
    /// Zero steps, or more than allowed.
    #[error("chunk header steps = {steps}, allowed 1..={max}")]
    BadStepCount {
        /// Steps in the header.
        steps: usize,
        /// Largest acceptable count.
        max: usize,
    },
    /// Payload length does not match the header's layout.
    #[error("chunk payload has {got} values, header implies {expected}")]
    LengthMismatch {
        /// Actual payload length.
        got: usize,
        /// Length the header implies.
        expected: usize,
    },
    /// A NaN or infinite value in a block.
    #[error("chunk {block:?}[{index}] is not finite")]
    NonFinite {
        /// Block holding the value.
        block: Block,
        /// Index inside the block.
        index: usize,
    },
    /// A flag that is neither 0 nor 1.
    #[error("chunk {block:?}[{index}] = {value} is not a 0/1 flag")]
    BadFlag {
        /// `Terminated` or `Truncated`.
        block: Block,
        /// Step index.
        index: usize,
        /// The value found.
        value: f64,
    },
    /// Both terminated and truncated set on one step.
    #[error("chunk step {step} is both terminated and truncated")]
    BothFlags {
        /// Step index.
        step: usize,
    },
    /// The segment ends disagree with the header, or the last step ends no segment.
    #[error("chunk segments: {problem}")]
    BadSegments {
        /// What is wrong.
        problem: String,
    },
    /// Episode counts in the header disagree with the flags.
    #[error("chunk header {field} = {header} disagrees with the body ({counted})")]
    BadStats {
        /// Header field name.
        field: &'static str,
        /// Value in the header.
        header: f64,
        /// Value counted from the body.
        counted: f64,
    },
    /// Episode statistics at a step that ends no episode, or an episode length that is not a
    /// positive integer.
    #[error("chunk step {step}: episode statistics (length {length}) {problem}")]
    BadEpisode {
        /// Step index.
        step: usize,
        /// The length found.
        length: f64,
        /// What is wrong.
        problem: &'static str,
    },
}

impl ChunkError {
    /// True for a chunk of an older version: a normal event to be counted, not a fault.
    pub fn is_stale(&self) -> bool {
        matches!(self, ChunkError::WrongVersion { got, expected } if got < expected)
    }
}

/// Checks a received chunk against the header it carries and what the learner expects, and
/// returns views over its blocks. Structure is checked first (dims, steps, length), then the
/// version, then the values (all finite, flags 0/1 and exclusive, statistics consistent).
pub fn validate_chunk<'a>(
    header: &ChunkHeader,
    body: &'a [f64],
    expect: &ChunkExpect,
) -> Result<ChunkView<'a>, ChunkError> {
    let layout = ChunkLayout::of(header);
    if layout.obs_dim != expect.obs_dim {
        return Err(ChunkError::DimMismatch {
            field: "obs_dim",
            got: layout.obs_dim,
            expected: expect.obs_dim,
        });
    }
    if layout.act_dim != expect.act_dim {
        return Err(ChunkError::DimMismatch {
            field: "act_dim",
            got: layout.act_dim,
            expected: expect.act_dim,
        });
    }
    if layout.steps == 0 || layout.steps > expect.max_steps {
        return Err(ChunkError::BadStepCount {
            steps: layout.steps,
            max: expect.max_steps,
        });
    }
    if body.len() != layout.len() {
        return Err(ChunkError::LengthMismatch {
            got: body.len(),
            expected: layout.len(),
        });
    }
    if header.policy_version != expect.policy_version {
        return Err(ChunkError::WrongVersion {
            got: header.policy_version,
            expected: expect.policy_version,
        });
    }
    let view = layout.view(body);
    for block in Block::ALL {
        if let Some(index) = body[layout.range(block)]
            .iter()
            .position(|v| !v.is_finite())
        {
            return Err(ChunkError::NonFinite { block, index });
        }
    }
    let mut falls = 0u64;
    let mut truncations = 0u64;
    let mut segments = 0u64;
    for step in 0..layout.steps {
        segments += flag(Block::SegmentEnd, step, view.segment_end[step])? as u64;
        let term = flag(Block::Terminated, step, view.terminated[step])?;
        let trunc = flag(Block::Truncated, step, view.truncated[step])?;
        if term && trunc {
            return Err(ChunkError::BothFlags { step });
        }
        falls += term as u64;
        truncations += trunc as u64;
        let length = view.episode_length[step];
        if term || trunc {
            if !(length >= 1.0 && length.fract() == 0.0) {
                return Err(ChunkError::BadEpisode {
                    step,
                    length,
                    problem: "of an ended episode: the length is not a positive integer",
                });
            }
        } else if length != 0.0
            || view.episode_return[step] != 0.0
            || view.episode_velocity[step] != 0.0
        {
            return Err(ChunkError::BadEpisode {
                step,
                length,
                problem: "at a step that ends no episode",
            });
        }
    }
    if view.segment_end[layout.steps - 1] != 1.0 {
        return Err(ChunkError::BadSegments {
            problem: format!("the last step ({}) ends no segment", layout.steps - 1),
        });
    }
    if header.segments as u64 != segments {
        return Err(ChunkError::BadSegments {
            problem: format!(
                "header segments = {}, the body marks {segments} segment ends",
                header.segments
            ),
        });
    }
    let stats = [
        ("falls", header.falls as u64, falls),
        ("truncations", header.truncations as u64, truncations),
        (
            "episodes_finished",
            header.episodes_finished as u64,
            falls + truncations,
        ),
    ];
    for (field, h, counted) in stats {
        if h != counted {
            return Err(ChunkError::BadStats {
                field,
                header: h as f64,
                counted: counted as f64,
            });
        }
    }
    Ok(view)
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

fn flag(block: Block, index: usize, value: f64) -> Result<bool, ChunkError> {
    if value == 0.0 {
        Ok(false)
    } else if value == 1.0 {
        Ok(true)
    } else {
        Err(ChunkError::BadFlag {
            block,
            index,
            value,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const L: ChunkLayout = ChunkLayout {
        steps: 3,
        obs_dim: 2,
        act_dim: 1,
    };

    fn expect() -> ChunkExpect {
        ChunkExpect {
            policy_version: 7,
            obs_dim: 2,
            act_dim: 1,
            max_steps: 10,
        }
    }

    /// A valid chunk: every value encodes its block and position; step 1 falls.
    fn valid() -> (ChunkHeader, Vec<f64>) {
        let mut body = vec![0.0; L.len()];
        let mut v = L.view_mut(&mut body);
        for t in 0..L.steps {
            v.obs_row(t).copy_from_slice(&[t as f64, 10.0 + t as f64]);
            v.next_obs_row(t)
                .copy_from_slice(&[100.0 + t as f64, 110.0 + t as f64]);
            v.action_row(t)[0] = 200.0 + t as f64;
            v.logp[t] = -1.0 - t as f64;
            v.rewards[t] = 0.5 * t as f64;
        }
        v.terminated[1] = 1.0;
        v.end_episode(1, 3.5, 0.25, 40);
        let segments = mark_segments(v.segment_end, &[3]);
        let header = ChunkHeader {
            policy_version: 7,
            steps: 3,
            obs_dim: 2,
            act_dim: 1,
            episodes_finished: 1,
            falls: 1,
            segments,
            ..Default::default()
        };
        (header, body)
    }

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

    #[test]
    fn mutable_and_shared_views_agree_with_offsets() {
        let (_, body) = valid();
        let v = L.view(&body);
        assert_eq!(v.obs_row(2), &[2.0, 12.0]);
        assert_eq!(v.next_obs_row(0), &[100.0, 110.0]);
        assert_eq!(v.action_row(1), &[201.0]);
        assert_eq!(body[L.offset(Block::Actions) + 2], 202.0);
        assert_eq!(body[L.offset(Block::Logp) + 1], -2.0);
        assert_eq!(body[L.offset(Block::Terminated) + 1], 1.0);
        assert_eq!(v.truncated, &[0.0, 0.0, 0.0]);
    }

    #[test]
    fn weights_layout_matches_paper_network() {
        // 34 + 2 inputs -> 128 -> 128 -> 12, plus 12 log-sigmas, plus mean and std of 36.
        let n = mlp_param_count(&[36, 128, 128, 12]) + 12;
        assert_eq!(n, 36 * 128 + 128 + 128 * 128 + 128 + 128 * 12 + 12 + 12);
        let w = WeightsLayout {
            n_policy_params: n,
            obs_dim: 36,
        };
        assert_eq!(w.len(), n + 72);
        assert_eq!(w.mean(), n..n + 36);
        assert_eq!(w.m2(), n + 36..n + 72);
    }

    #[test]
    fn valid_chunk_is_accepted() {
        let (h, body) = valid();
        let v = validate_chunk(&h, &body, &expect()).unwrap();
        assert_eq!(v.rewards, &[0.0, 0.5, 1.0]);
        let eps: Vec<EpisodeRecord> = v.episodes().collect();
        assert_eq!(
            eps,
            [EpisodeRecord {
                ret: 3.5,
                forward_velocity: 0.25,
                length: 40,
                fell: true
            }]
        );
    }

    #[test]
    fn episode_statistics_must_sit_at_episode_ends() {
        // statistics at a step that ends nothing
        let (h, mut body) = valid();
        body[L.offset(Block::EpisodeReturn) + 2] = 1.0;
        assert!(matches!(
            validate_chunk(&h, &body, &expect()),
            Err(ChunkError::BadEpisode { step: 2, .. })
        ));
        // an ended episode without a length, or with a fractional one
        for bad in [0.0, 2.5, -3.0] {
            let (h, mut body) = valid();
            body[L.offset(Block::EpisodeLength) + 1] = bad;
            assert!(matches!(
                validate_chunk(&h, &body, &expect()),
                Err(ChunkError::BadEpisode { step: 1, .. })
            ));
        }
    }

    #[test]
    fn wrong_version_is_rejected_and_old_is_stale() {
        let (mut h, body) = valid();
        h.policy_version = 6;
        let e = validate_chunk(&h, &body, &expect()).unwrap_err();
        assert_eq!(
            e,
            ChunkError::WrongVersion {
                got: 6,
                expected: 7
            }
        );
        assert!(e.is_stale());
        h.policy_version = 8;
        assert!(!validate_chunk(&h, &body, &expect()).unwrap_err().is_stale());
    }

    #[test]
    fn wrong_sizes_are_rejected() {
        let (h, body) = valid();
        let mut h2 = h;
        h2.obs_dim = 3;
        assert!(matches!(
            validate_chunk(&h2, &body, &expect()),
            Err(ChunkError::DimMismatch {
                field: "obs_dim",
                ..
            })
        ));
        let mut h2 = h;
        h2.act_dim = 2;
        assert!(matches!(
            validate_chunk(&h2, &body, &expect()),
            Err(ChunkError::DimMismatch {
                field: "act_dim",
                ..
            })
        ));
        let mut h2 = h;
        h2.steps = 0;
        assert!(matches!(
            validate_chunk(&h2, &body, &expect()),
            Err(ChunkError::BadStepCount { steps: 0, .. })
        ));
        let mut h2 = h;
        h2.steps = 11;
        assert!(matches!(
            validate_chunk(&h2, &body, &expect()),
            Err(ChunkError::BadStepCount { steps: 11, .. })
        ));
        let mut h2 = h;
        h2.steps = 2;
        assert_eq!(
            validate_chunk(&h2, &body, &expect()).unwrap_err(),
            ChunkError::LengthMismatch {
                got: 39,
                expected: 26
            }
        );
        assert!(matches!(
            validate_chunk(&h, &body[..38], &expect()),
            Err(ChunkError::LengthMismatch { got: 38, .. })
        ));
    }

    #[test]
    fn non_finite_values_are_rejected_with_their_block() {
        for (block, i, bad) in [
            (Block::Obs, 5, f64::NAN),
            (Block::NextObs, 0, f64::INFINITY),
            (Block::Actions, 2, f64::NAN),
            (Block::Logp, 1, f64::NEG_INFINITY),
            (Block::Rewards, 2, f64::NAN),
            (Block::Terminated, 0, f64::NAN),
            (Block::EpisodeVelocity, 1, f64::INFINITY),
        ] {
            let (h, mut body) = valid();
            body[L.offset(block) + i] = bad;
            assert_eq!(
                validate_chunk(&h, &body, &expect()).unwrap_err(),
                ChunkError::NonFinite { block, index: i }
            );
        }
    }

    #[test]
    fn bad_flags_are_rejected() {
        let (h, mut body) = valid();
        body[L.offset(Block::Truncated) + 2] = 0.5;
        assert_eq!(
            validate_chunk(&h, &body, &expect()).unwrap_err(),
            ChunkError::BadFlag {
                block: Block::Truncated,
                index: 2,
                value: 0.5
            }
        );
        let (h, mut body) = valid();
        body[L.offset(Block::Truncated) + 1] = 1.0;
        assert_eq!(
            validate_chunk(&h, &body, &expect()).unwrap_err(),
            ChunkError::BothFlags { step: 1 }
        );
    }

    #[test]
    fn segments_are_contiguous_and_must_match_the_header() {
        // two environments: steps 0–1 of one (it falls at 1), step 2 of the other
        let (mut h, mut body) = valid();
        h.segments = mark_segments(L.view_mut(&mut body).segment_end, &[2, 1]);
        assert_eq!(h.segments, 2);
        let v = validate_chunk(&h, &body, &expect()).unwrap();
        assert_eq!(v.segment_end, &[0.0, 1.0, 1.0]);
        assert_eq!(v.segments().collect::<Vec<_>>(), [0..2, 2..3]);
        // the header must count the segment ends
        for wrong in [0, 1, 3] {
            let mut h2 = h;
            h2.segments = wrong;
            assert!(matches!(
                validate_chunk(&h2, &body, &expect()),
                Err(ChunkError::BadSegments { .. })
            ));
        }
        // the last step always ends a segment
        let (h, mut body) = valid();
        body[L.offset(Block::SegmentEnd) + 2] = 0.0;
        body[L.offset(Block::SegmentEnd) + 1] = 1.0;
        let e = validate_chunk(&h, &body, &expect()).unwrap_err();
        assert!(e.to_string().contains("last step"), "{e}");
        // a flag, 0 or 1
        let (h, mut body) = valid();
        body[L.offset(Block::SegmentEnd)] = 0.5;
        assert_eq!(
            validate_chunk(&h, &body, &expect()).unwrap_err(),
            ChunkError::BadFlag {
                block: Block::SegmentEnd,
                index: 0,
                value: 0.5
            }
        );
    }

    #[test]
    fn episode_counts_must_match_flags() {
        let (mut h, body) = valid();
        h.falls = 0;
        assert!(matches!(
            validate_chunk(&h, &body, &expect()),
            Err(ChunkError::BadStats { field: "falls", .. })
        ));
        let (mut h, body) = valid();
        h.episodes_finished = 2;
        assert!(matches!(
            validate_chunk(&h, &body, &expect()),
            Err(ChunkError::BadStats {
                field: "episodes_finished",
                ..
            })
        ));
    }
}
