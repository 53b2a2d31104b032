//! The batch one update reads: the transitions of one iteration as matrices and vectors,
//! built by the rollout buffer from its chunks and checked against the networks' sizes
//! before the update.

use crate::algo::gae::Transitions;
use faer::Mat;

/// N transitions in time order; several actor chunks may be concatenated.
///
/// Row i of every field describes step t_i: observation s_t, raw Gaussian sample Δa_t (the
/// unclipped action whose log-probability the actor returned), reward r_t, and the state
/// s'_t reached by the step **before any reset**. Observations are already normalized with
/// the normalizer that was shipped with the weights that produced the batch.
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    /// N × obs_dim, normalized s_t.
    pub obs: Mat<f64>,
    /// N × obs_dim, normalized s'_t (before reset).
    pub next_obs: Mat<f64>,
    /// N × act_dim, Δa_t as sampled (before clipping to ±α).
    pub actions: Mat<f64>,
    /// log π(Δa_t | s_t) reported by the actor (diagnostic: compared to the learner's own).
    pub behaviour_logp: Vec<f64>,
    pub rewards: Vec<f64>,
    /// The robot fell at step t (no bootstrap).
    pub terminated: Vec<bool>,
    /// Step t hit the episode limit (bootstrap with V(s'_t)).
    pub truncated: Vec<bool>,
    /// Step t is the last of an actor's chunk (bootstrap with V(s'_t)).
    pub chunk_end: Vec<bool>,
}

/// A batch whose blocks do not have the shapes of the networks.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BatchShapeError {
    #[error("empty batch")]
    Empty,
    #[error("{name} is {rows}×{cols}, expected {n}×{c}")]
    Matrix {
        name: &'static str,
        rows: usize,
        cols: usize,
        n: usize,
        c: usize,
    },
    #[error("{name} has {len} entries, expected {n}")]
    Column {
        name: &'static str,
        len: usize,
        n: usize,
    },
}

impl Batch {
    pub fn len(&self) -> usize {
        self.obs.nrows()
    }

    /// The batch as GAE reads it (eq. 6), with V(s_t) and V(s'_t) of its rows.
    pub fn transitions<'a>(&'a self, values: &'a [f64], next_values: &'a [f64]) -> Transitions<'a> {
        Transitions {
            rewards: &self.rewards,
            values,
            next_values,
            terminated: &self.terminated,
            truncated: &self.truncated,
            chunk_end: &self.chunk_end,
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Check shapes against the architecture.
    pub fn validate(&self, obs_dim: usize, act_dim: usize) -> Result<(), BatchShapeError> {
        let n = self.len();
        if n == 0 {
            return Err(BatchShapeError::Empty);
        }
        let shape = |name: &'static str, m: &Mat<f64>, c: usize| {
            if m.nrows() != n || m.ncols() != c {
                Err(BatchShapeError::Matrix {
                    name,
                    rows: m.nrows(),
                    cols: m.ncols(),
                    n,
                    c,
                })
            } else {
                Ok(())
            }
        };
        shape("obs", &self.obs, obs_dim)?;
        shape("next_obs", &self.next_obs, obs_dim)?;
        shape("actions", &self.actions, act_dim)?;
        for (name, len) in [
            ("behaviour_logp", self.behaviour_logp.len()),
            ("rewards", self.rewards.len()),
            ("terminated", self.terminated.len()),
            ("truncated", self.truncated.len()),
            ("chunk_end", self.chunk_end.len()),
        ] {
            if len != n {
                return Err(BatchShapeError::Column { name, len, n });
            }
        }
        Ok(())
    }
}
