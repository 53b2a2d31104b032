//! Running observation normalization: mean and variance merged over batches
//! (Chan et al.'s parallel form of Welford's update), clipped normalized output.
//!
//! Owned by the learner, shipped to the actors with the weights (count, mean and M2, so an
//! actor holds the very same statistics), stored in checkpoints. With
//! [`NormUpdate::PerStep`] an actor's copy also takes in each observation before it
//! normalizes it, as Stable-Baselines3's `VecNormalize` does during a rollout; the learner
//! replays that from the chunk's raw observations ([`RunningNorm::observe_and_normalize`]
//! on both sides), so the two agree bit for bit. Either way the learner merges the whole
//! batch into its own statistics after the update.

use crate::config::{NormConfig, NormUpdate};
use serde::{Deserialize, Serialize};

/// Added to the variance before the square root so constant features do not divide by 0.
pub const VAR_EPS: f64 = 1e-8;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunningNorm {
    enabled: bool,
    clip: f64,
    count: u64,
    mean: Vec<f64>,
    /// Sum of squared deviations from the mean (Welford's M2).
    m2: Vec<f64>,
}

/// Why normalizer statistics read from a file were refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NormError {
    #[error(
        "observation normalizer has {means} means and {m2} variance sums, the config's observation needs {dim}"
    )]
    Dims { means: usize, m2: usize, dim: usize },
    #[error(
        "observation normalizer (enabled {enabled}, clip {clip}) differs from its config (enabled {cfg_enabled}, clip {cfg_clip})"
    )]
    Settings {
        enabled: bool,
        clip: f64,
        cfg_enabled: bool,
        cfg_clip: f64,
    },
    #[error("observation normalizer holds non-finite or negative statistics")]
    NonFinite,
    #[error("observation normalizer has statistics but a count of 0")]
    StatsWithoutCount,
}

impl RunningNorm {
    /// An enabled normalizer over `dim` features with output clipped to ±`clip`.
    pub fn new(dim: usize, clip: f64) -> Self {
        Self {
            enabled: true,
            clip,
            count: 0,
            mean: vec![0.0; dim],
            m2: vec![0.0; dim],
        }
    }

    /// From the config; when `enabled` is false, [`normalize`] copies its input unchanged.
    pub fn from_config(dim: usize, cfg: &NormConfig) -> Self {
        Self {
            enabled: cfg.enabled,
            ..Self::new(dim, cfg.clip)
        }
    }

    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Checks a normalizer read from a file: `dim` features, as many M2 sums as means,
    /// the clip of `cfg`, finite means, finite non-negative M2 and an empty state when the
    /// count is 0.
    pub fn check(&self, dim: usize, cfg: &NormConfig) -> Result<(), NormError> {
        if self.mean.len() != dim || self.m2.len() != dim {
            return Err(NormError::Dims {
                means: self.mean.len(),
                m2: self.m2.len(),
                dim,
            });
        }
        if self.enabled != cfg.enabled || self.clip != cfg.clip {
            return Err(NormError::Settings {
                enabled: self.enabled,
                clip: self.clip,
                cfg_enabled: cfg.enabled,
                cfg_clip: cfg.clip,
            });
        }
        if self.mean.iter().any(|m| !m.is_finite())
            || self.m2.iter().any(|v| !v.is_finite() || *v < 0.0)
        {
            return Err(NormError::NonFinite);
        }
        if self.count == 0
            && (self.mean.iter().any(|&m| m != 0.0) || self.m2.iter().any(|&v| v != 0.0))
        {
            return Err(NormError::StatsWithoutCount);
        }
        Ok(())
    }

    pub fn count(&self) -> u64 {
        self.count
    }

    pub fn enabled(&self) -> bool {
        self.enabled
    }

    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// Sum of squared deviations from the mean per feature (Welford's M2).
    pub fn m2(&self) -> &[f64] {
        &self.m2
    }

    /// A normalizer holding the statistics `(count, mean, m2)` (as shipped with the
    /// weights), enabled and clipped as `cfg` says.
    pub fn with_stats(cfg: &NormConfig, count: u64, mean: &[f64], m2: &[f64]) -> Self {
        assert_eq!(mean.len(), m2.len());
        Self {
            enabled: cfg.enabled,
            clip: cfg.clip,
            count,
            mean: mean.to_vec(),
            m2: m2.to_vec(),
        }
    }

    /// Take in one observation (Welford): n ← n + 1, δ = x − μ, μ ← μ + δ/n,
    /// M2 ← M2 + δ (x − μ).
    pub fn push(&mut self, x: &[f64]) {
        assert_eq!(x.len(), self.dim());
        self.count += 1;
        let n = self.count as f64;
        for ((m, m2), &xj) in self.mean.iter_mut().zip(&mut self.m2).zip(x) {
            let d = xj - *m;
            *m += d / n;
            *m2 += d * (xj - *m);
        }
    }

    /// One observation during collection: with [`NormUpdate::PerStep`] (and normalization
    /// on) take `raw` in first, then normalize it into `out`. Actors and the learner's
    /// replay both go through here.
    pub fn observe_and_normalize(&mut self, update: NormUpdate, raw: &[f64], out: &mut [f64]) {
        if self.enabled && update == NormUpdate::PerStep {
            self.push(raw);
        }
        self.normalize_into(raw, out);
    }

    /// Population variance per feature (1 before any data, so normalization is the identity).
    pub fn var(&self, j: usize) -> f64 {
        if self.count == 0 {
            1.0
        } else {
            self.m2[j] / self.count as f64
        }
    }

    /// Merge the statistics `(n_b, mean_b, m2_b)` of another sample set:
    /// δ = μ_b − μ_a, μ = μ_a + δ n_b / n, M2 = M2_a + M2_b + δ² n_a n_b / n.
    fn merge_stats(&mut self, n_b: u64, mean_b: &[f64], m2_b: &[f64]) {
        if n_b == 0 {
            return;
        }
        let n_a = self.count as f64;
        let nb = n_b as f64;
        let n = n_a + nb;
        for j in 0..self.mean.len() {
            let d = mean_b[j] - self.mean[j];
            self.mean[j] += d * nb / n;
            self.m2[j] += m2_b[j] + d * d * n_a * nb / n;
        }
        self.count += n_b;
    }

    /// Merge another normalizer's statistics (e.g. one per actor).
    pub fn merge(&mut self, other: &RunningNorm) {
        assert_eq!(self.dim(), other.dim());
        self.merge_stats(other.count, &other.mean, &other.m2);
    }

    /// Add a batch of raw samples stored row after row (`rows.len()` a multiple of `dim`).
    /// The batch's own mean and M2 are computed in two passes, then merged.
    pub fn update(&mut self, rows: &[f64]) {
        let d = self.dim();
        assert_eq!(rows.len() % d, 0, "batch length not a multiple of dim");
        let n = rows.len() / d;
        if n == 0 {
            return;
        }
        let mut mean = vec![0.0; d];
        for r in rows.chunks_exact(d) {
            mean.iter_mut().zip(r).for_each(|(m, x)| *m += x);
        }
        mean.iter_mut().for_each(|m| *m /= n as f64);
        let mut m2 = vec![0.0; d];
        for r in rows.chunks_exact(d) {
            for j in 0..d {
                let e = r[j] - mean[j];
                m2[j] += e * e;
            }
        }
        self.merge_stats(n as u64, &mean, &m2);
    }

    /// This normalizer's settings (as in the config it was made from; the `update`
    /// timing belongs to the collection, not to the statistics: the default here).
    pub fn settings(&self) -> NormConfig {
        NormConfig {
            enabled: self.enabled,
            clip: self.clip,
            ..NormConfig::default()
        }
    }

    /// [`normalize`] with this normalizer's current statistics, without allocating:
    /// element for element the same operations as with [`RunningNorm::shipped_mean`] and
    /// [`RunningNorm::shipped_std`].
    pub fn normalize_into(&self, raw: &[f64], out: &mut [f64]) {
        assert_eq!(raw.len(), self.dim());
        assert_eq!(raw.len(), out.len());
        if !self.enabled {
            out.copy_from_slice(raw);
            return;
        }
        for j in 0..raw.len() {
            let (mean, std) = self.shipped(j);
            out[j] = scaled(raw[j], mean, std, self.clip);
        }
    }

    /// Feature `j`'s (μ, σ = sqrt(var + ε)) as normalization uses them ((0, 1) before any
    /// data).
    fn shipped(&self, j: usize) -> (f64, f64) {
        if self.count == 0 {
            (0.0, 1.0)
        } else {
            (self.mean[j], (self.var(j) + VAR_EPS).sqrt())
        }
    }

    /// The per-feature mean μ the actors subtract (0 before any data).
    pub fn shipped_mean(&self) -> Vec<f64> {
        (0..self.dim()).map(|j| self.shipped(j).0).collect()
    }

    /// The per-feature σ = sqrt(var + ε) the actors divide by (1 before any data).
    pub fn shipped_std(&self) -> Vec<f64> {
        (0..self.dim()).map(|j| self.shipped(j).1).collect()
    }
}

/// The one observation normalization: the actors apply it with the statistics shipped with
/// the weights, the learner to its batch with the same statistics
/// ([`RunningNorm::shipped_mean`], [`RunningNorm::shipped_std`]), so both agree bit for bit:
/// clip((raw − μ) / σ, ±clip) into `out`, or `raw` unchanged when normalization is off.
/// No allocation.
pub fn normalize(cfg: &NormConfig, raw: &[f64], mean: &[f64], std: &[f64], out: &mut [f64]) {
    assert_eq!(raw.len(), out.len());
    if !cfg.enabled {
        out.copy_from_slice(raw);
        return;
    }
    for j in 0..raw.len() {
        out[j] = scaled(raw[j], mean[j], std[j], cfg.clip);
    }
}

/// clip((x − μ)/σ, ±clip): the formula of [`normalize`] and [`RunningNorm::normalize_into`].
fn scaled(x: f64, mean: f64, std: f64, clip: f64) -> f64 {
    ((x - mean) / std).clamp(-clip, clip)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn batched_merge_equals_two_pass_statistics() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let d = 3;
        let data: Vec<f64> = (0..d * 1000)
            .map(|i| 1e3 + (i % d) as f64 * 5.0 + rng.random_range(-2.0..2.0) * (1 + i % d) as f64)
            .collect();
        let mut norm = RunningNorm::new(d, 5.0);
        // uneven batches, including an empty one
        let mut start = 0;
        for len in [1, 0, 7, 250, 742] {
            norm.update(&data[start * d..(start + len) * d]);
            start += len;
        }
        assert_eq!(start, 1000);
        assert_eq!(norm.count(), 1000);
        for j in 0..d {
            let col: Vec<f64> = data.iter().skip(j).step_by(d).copied().collect();
            let m = col.iter().sum::<f64>() / 1000.0;
            let v = col.iter().map(|x| (x - m).powi(2)).sum::<f64>() / 1000.0;
            assert!((norm.mean()[j] - m).abs() < 1e-9);
            assert!((norm.var(j) - v).abs() < 1e-9 * (1.0 + v));
        }
        // merging two normalizers is the same as one over all data
        let mut a = RunningNorm::new(d, 5.0);
        let mut b = RunningNorm::new(d, 5.0);
        a.update(&data[..300 * d]);
        b.update(&data[300 * d..]);
        a.merge(&b);
        for j in 0..d {
            assert!((a.mean()[j] - norm.mean()[j]).abs() < 1e-9);
            assert!((a.var(j) - norm.var(j)).abs() < 1e-9);
        }
    }

    fn normalize_into(norm: &RunningNorm, raw: &[f64], out: &mut [f64]) {
        let (mean, std) = (norm.shipped_mean(), norm.shipped_std());
        normalize(&norm.settings(), raw, &mean, &std, out);
        // the method gives the very same bits
        let mut again = vec![f64::NAN; out.len()];
        norm.normalize_into(raw, &mut again);
        assert_eq!(again, out);
    }

    #[test]
    fn normalizes_and_clips() {
        let mut norm = RunningNorm::new(2, 3.0);
        let mut out = [0.0; 2];
        normalize_into(&norm, &[2.0, -1.0], &mut out);
        assert_eq!(out, [2.0, -1.0], "identity before any data");
        norm.update(&[0.0, 10.0, 2.0, 10.0, 4.0, 10.0]); // mean (2, 10), var (8/3, 0)
        normalize_into(&norm, &[4.0, 10.0], &mut out);
        assert!((out[0] - 2.0 / (8.0f64 / 3.0 + VAR_EPS).sqrt()).abs() < 1e-12);
        assert_eq!(out[1], 0.0);
        normalize_into(&norm, &[100.0, 9.0], &mut out);
        assert_eq!(out, [3.0, -3.0]);
        let off = RunningNorm::from_config(
            2,
            &NormConfig {
                enabled: false,
                clip: 1.0,
                ..NormConfig::default()
            },
        );
        normalize_into(&off, &[100.0, 9.0], &mut out);
        assert_eq!(out, [100.0, 9.0]);
    }

    /// The shipped statistics reproduce the normalizer's own formula bit for bit, before
    /// and after data, so actor and learner see the same numbers.
    #[test]
    fn shipped_statistics_normalize_bit_for_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut norm = RunningNorm::new(5, 4.0);
        for round in 0..3 {
            let raw: Vec<f64> = (0..5).map(|_| rng.random_range(-30.0..30.0)).collect();
            let mut out = [0.0; 5];
            normalize_into(&norm, &raw, &mut out);
            for j in 0..5 {
                let z = if norm.count() == 0 {
                    raw[j]
                } else {
                    (raw[j] - norm.mean()[j]) / (norm.var(j) + VAR_EPS).sqrt()
                };
                assert_eq!(
                    out[j].to_bits(),
                    z.clamp(-4.0, 4.0).to_bits(),
                    "round {round}"
                );
            }
            let batch: Vec<f64> = (0..50).map(|_| rng.random_range(-3.0..9.0)).collect();
            norm.update(&batch);
        }
    }

    #[test]
    fn one_at_a_time_equals_the_batch_statistics_and_per_step_normalizes_after_taking_in() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let d = 2;
        let data: Vec<f64> = (0..d * 500)
            .map(|i| 3.0 * (i % d) as f64 + rng.random_range(-1.0..1.0))
            .collect();
        let mut start = RunningNorm::new(d, 5.0);
        start.update(&data[..100 * d]);
        let mut batch = start.clone();
        batch.update(&data[100 * d..]);
        let cfg = NormConfig::default();
        let mut one = RunningNorm::with_stats(&cfg, start.count(), start.mean(), start.m2());
        assert_eq!(one, start);
        for r in data[100 * d..].chunks_exact(d) {
            one.push(r);
        }
        assert_eq!(one.count(), batch.count());
        for j in 0..d {
            assert!((one.mean()[j] - batch.mean()[j]).abs() < 1e-12);
            assert!((one.var(j) - batch.var(j)).abs() < 1e-12);
        }
        // per step: the first observation of an empty normalizer maps to 0 (it is the mean)
        let mut fresh = RunningNorm::new(d, 5.0);
        let mut out = [9.0; 2];
        fresh.observe_and_normalize(NormUpdate::PerStep, &[4.0, -2.0], &mut out);
        assert_eq!((fresh.count(), out), (1, [0.0, 0.0]));
        // per batch: nothing is taken in
        let mut frozen = start.clone();
        frozen.observe_and_normalize(NormUpdate::PerBatch, &data[..d], &mut out);
        assert_eq!(frozen, start);
        let mut expect = [0.0; 2];
        start.normalize_into(&data[..d], &mut expect);
        assert_eq!(out, expect);
    }

    #[test]
    fn serde_round_trip() {
        let mut norm = RunningNorm::new(2, 5.0);
        norm.update(&[1.0, 2.0, 3.0, 5.0]);
        let s = serde_json::to_string(&norm).unwrap();
        let back: RunningNorm = serde_json::from_str(&s).unwrap();
        assert_eq!(back, norm);
    }
}
