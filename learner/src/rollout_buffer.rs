//! Storage of one iteration's on-policy batch: chunks of the current version are copied
//! out of shared memory as they arrive (so their samples go back to the actors at once)
//! and turned into a normalized [`Batch`] for the update.

use crate::algorithm::Batch;
use common::msg::{ChunkView, EpisodeRecord};
use common::normalizer::{RunningNorm, normalize};
use faer::Mat;

#[derive(Debug)]
pub struct RolloutBuffer {
    obs_dim: usize,
    act_dim: usize,
    obs: Vec<f64>,
    next_obs: Vec<f64>,
    actions: Vec<f64>,
    logp: Vec<f64>,
    rewards: Vec<f64>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    chunk_end: Vec<bool>,
    pub chunks: usize,
    /// The episodes that finished in the stored chunks, in arrival order.
    pub episodes: Vec<EpisodeRecord>,
}

impl RolloutBuffer {
    pub fn new(obs_dim: usize, act_dim: usize) -> Self {
        Self {
            obs_dim,
            act_dim,
            obs: Vec::new(),
            next_obs: Vec::new(),
            actions: Vec::new(),
            logp: Vec::new(),
            rewards: Vec::new(),
            terminated: Vec::new(),
            truncated: Vec::new(),
            chunk_end: Vec::new(),
            chunks: 0,
            episodes: Vec::new(),
        }
    }

    /// Steps stored.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// Forget everything (keeps the allocations).
    pub fn clear(&mut self) {
        self.obs.clear();
        self.next_obs.clear();
        self.actions.clear();
        self.logp.clear();
        self.rewards.clear();
        self.terminated.clear();
        self.truncated.clear();
        self.chunk_end.clear();
        self.chunks = 0;
        self.episodes.clear();
    }

    /// Append a validated chunk. Its last step is a chunk end (GAE bootstraps there).
    pub fn push(&mut self, c: &ChunkView<'_>) {
        let t = c.layout.steps;
        self.obs.extend_from_slice(c.obs);
        self.next_obs.extend_from_slice(c.next_obs);
        self.actions.extend_from_slice(c.actions);
        self.logp.extend_from_slice(c.logp);
        self.rewards.extend_from_slice(c.rewards);
        self.terminated
            .extend(c.terminated.iter().map(|&x| x == 1.0));
        self.truncated.extend(c.truncated.iter().map(|&x| x == 1.0));
        self.chunk_end.extend((0..t).map(|i| i + 1 == t));
        self.chunks += 1;
        self.episodes.extend(c.episodes());
    }

    /// Raw observations, row-major (for the normalizer update).
    pub fn raw_obs(&self) -> &[f64] {
        &self.obs
    }

    /// The update's batch, observations normalized with `norm` (the statistics that
    /// were shipped with the weights that collected it).
    pub fn to_batch(&self, norm: &RunningNorm) -> Batch {
        let (n, d, a) = (self.len(), self.obs_dim, self.act_dim);
        let (settings, mean, std) = (norm.settings(), norm.shipped_mean(), norm.shipped_std());
        let normalized = |raw: &[f64]| {
            let mut m = Mat::<f64>::zeros(n, d);
            let mut row = vec![0.0; d];
            for i in 0..n {
                normalize(&settings, &raw[i * d..(i + 1) * d], &mean, &std, &mut row);
                for j in 0..d {
                    m[(i, j)] = row[j];
                }
            }
            m
        };
        Batch {
            obs: normalized(&self.obs),
            next_obs: normalized(&self.next_obs),
            actions: Mat::from_fn(n, a, |i, j| self.actions[i * a + j]),
            behaviour_logp: self.logp.clone(),
            rewards: self.rewards.clone(),
            terminated: self.terminated.clone(),
            truncated: self.truncated.clone(),
            chunk_end: self.chunk_end.clone(),
        }
    }
}

/// A buffer of one chunk of `steps` made-up steps (an episode ends every 25 steps), for
/// tests of what consumes a batch.
#[cfg(test)]
pub(crate) fn test_buffer(
    obs_dim: usize,
    act_dim: usize,
    steps: usize,
    seed: u64,
) -> RolloutBuffer {
    use common::msg::ChunkLayout;
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut draw = |n: usize| -> Vec<f64> { (0..n).map(|_| rng.random_range(-1.0..1.0)).collect() };
    let (obs, next_obs, actions) = (
        draw(steps * obs_dim),
        draw(steps * obs_dim),
        draw(steps * act_dim),
    );
    let (logp, rewards) = (
        draw(steps).iter().map(|x| x - 3.0).collect::<Vec<_>>(),
        draw(steps),
    );
    let ends: Vec<f64> = (0..steps)
        .map(|t| if t % 25 == 24 { 1.0 } else { 0.0 })
        .collect();
    let zeros = vec![0.0; steps];
    let lengths: Vec<f64> = ends.iter().map(|e| e * 25.0).collect();
    let view = ChunkView {
        layout: ChunkLayout {
            steps,
            obs_dim,
            act_dim,
        },
        obs: &obs,
        next_obs: &next_obs,
        actions: &actions,
        logp: &logp,
        rewards: &rewards,
        terminated: &zeros,
        truncated: &ends,
        episode_return: &ends,
        episode_velocity: &zeros,
        episode_length: &lengths,
    };
    let mut b = RolloutBuffer::new(obs_dim, act_dim);
    b.push(&view);
    b
}
