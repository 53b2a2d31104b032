//! Synthetic data for the update: a made-up [`Batch`] of the shapes a config gives, for
//! `learner bench` and the learner's tests. Not training data: nothing here is simulated.

use crate::algo::batch::Batch;
use common::config::Config;
use faer::Mat;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A batch of `n` random transitions shaped for `cfg`: observations in ±1 (as normalized),
/// actions of the size of the residual, rewards like eq. 15, a fall every 97 steps and a
/// chunk end every 400.
pub(crate) fn synthetic_batch(cfg: &Config, n: usize, seed: u64) -> Batch {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (d, a) = (cfg.obs_dim(), cfg.act_dim());
    Batch {
        obs: Mat::from_fn(n, d, |_, _| rng.random_range(-1.0..1.0)),
        next_obs: Mat::from_fn(n, d, |_, _| rng.random_range(-1.0..1.0)),
        actions: Mat::from_fn(n, a, |_, _| rng.random_range(-0.3..0.3)),
        behaviour_logp: vec![0.0; n],
        rewards: (0..n).map(|_| rng.random_range(0.5..2.5)).collect(),
        terminated: (0..n).map(|i| i % 97 == 96).collect(),
        truncated: vec![false; n],
        chunk_end: (0..n).map(|i| i % 400 == 399 || i + 1 == n).collect(),
    }
}
