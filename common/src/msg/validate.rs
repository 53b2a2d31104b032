//! Validation of a received chunk: its structure against its header and what the learner
//! expects ([`ChunkExpect`]), then its values against the chunk contract (see the `chunk`
//! module): why a chunk is refused is a [`ChunkError`].

use super::chunk::{Block, ChunkHeader, ChunkLayout, ChunkView};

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
    /// The learner's [`Config::chunk_digest`](crate::config::Config::chunk_digest).
    pub config_digest: [u8; 20],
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
    /// Produced under another config than the learner's (another reward, model, prior, ...).
    #[error(
        "chunk produced under config digest {}, the learner's is {}",
        crate::config::digest_hex(got),
        crate::config::digest_hex(expected)
    )]
    ForeignConfig {
        /// Digest in the header.
        got: [u8; 20],
        /// The learner's digest.
        expected: [u8; 20],
    },
}

impl ChunkError {
    /// True for a chunk produced under another config than the learner's.
    pub fn is_foreign_config(&self) -> bool {
        matches!(self, ChunkError::ForeignConfig { .. })
    }

    /// True for a chunk of an older version: a normal event to be counted, not a fault.
    pub fn is_stale(&self) -> bool {
        matches!(self, ChunkError::WrongVersion { got, expected } if got < expected)
    }
}

/// Checks a received chunk against the header it carries and what the learner expects, and
/// returns views over its blocks. Structure is checked first (dims, steps, length), then the
/// config digest, then the version, then the values (all finite, flags 0/1 and exclusive, statistics consistent).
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
    if header.config_digest != expect.config_digest {
        return Err(ChunkError::ForeignConfig {
            got: header.config_digest,
            expected: expect.config_digest,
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
    if header.diverged > header.falls {
        return Err(ChunkError::BadStats {
            field: "diverged",
            header: header.diverged as f64,
            counted: falls as f64,
        });
    }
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
    use crate::msg::{EpisodeRecord, mark_segments};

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
            config_digest: DIGEST,
        }
    }

    const DIGEST: [u8; 20] = [7; 20];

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
            config_digest: DIGEST,
            ..Default::default()
        };
        (header, body)
    }

    #[test]
    fn a_chunk_of_another_config_is_refused_before_its_version_counts() {
        let (mut h, body) = valid();
        h.config_digest[19] ^= 1;
        // even of an old version: a foreign chunk is no stale one
        h.policy_version = 3;
        let e = validate_chunk(&h, &body, &expect()).unwrap_err();
        assert!(e.is_foreign_config() && !e.is_stale(), "{e}");
        assert!(e.to_string().contains("0707070707070707"), "{e}");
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
        // diverged episodes are falls: never more of them than falls
        let (mut h, body) = valid();
        h.diverged = 1;
        assert!(validate_chunk(&h, &body, &expect()).is_ok());
        h.diverged = 2;
        assert!(matches!(
            validate_chunk(&h, &body, &expect()),
            Err(ChunkError::BadStats {
                field: "diverged",
                ..
            })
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
