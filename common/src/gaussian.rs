//! Diagonal Gaussian maths and the Gaussian policy: MLP mean, state-independent log σ.
//!
//! Policy parameter layout: one flat vector `[mlp params (see `mlp`) | log σ (act_dim)]`,
//! so a TRPO step on the whole vector updates log σ too (Sec. III-D: "learned standard
//! deviation σ", Δa ~ N(μ_θ(s), diag(σ²))).

use crate::config::{NetInit, PolicyConfig};
use crate::mlp::{Mlp, Workspace};
use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use std::ops::Range;

/// ln(2π).
pub const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// log N(x; μ, diag(σ²)) = Σ_j −(x_j − μ_j)² / (2σ_j²) − log σ_j − ½ ln 2π.
pub fn log_prob(x: &[f64], mean: &[f64], log_std: &[f64]) -> f64 {
    debug_assert!(x.len() == mean.len() && x.len() == log_std.len());
    x.iter()
        .zip(mean)
        .zip(log_std)
        .map(|((&x, &m), &ls)| {
            let z = (x - m) * (-ls).exp();
            -0.5 * z * z - ls - 0.5 * LN_2PI
        })
        .sum()
}

/// Differential entropy Σ_j (log σ_j + ½ ln(2πe)).
pub fn entropy(log_std: &[f64]) -> f64 {
    log_std.iter().map(|ls| ls + 0.5 * (LN_2PI + 1.0)).sum()
}

/// KL(p ‖ q) for diagonal Gaussians p = N(μ_p, σ_p²), q = N(μ_q, σ_q²):
/// Σ_j log(σ_q/σ_p) + (σ_p² + (μ_p − μ_q)²) / (2σ_q²) − ½.
pub fn kl(mean_p: &[f64], log_std_p: &[f64], mean_q: &[f64], log_std_q: &[f64]) -> f64 {
    let mut s = 0.0;
    for j in 0..mean_p.len() {
        let d = mean_p[j] - mean_q[j];
        let vq = (2.0 * log_std_q[j]).exp();
        let vp = (2.0 * log_std_p[j]).exp();
        s += log_std_q[j] - log_std_p[j] + (vp + d * d) / (2.0 * vq) - 0.5;
    }
    s
}

/// Gaussian policy architecture; parameters are passed as `&[f64]` (e.g. straight from
/// shared memory) to every method.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct GaussianPolicy {
    mean: Mlp,
}

impl GaussianPolicy {
    pub fn new(obs_dim: usize, hidden: &[usize], act_dim: usize) -> Self {
        Self {
            mean: Mlp::new(obs_dim, hidden, act_dim),
        }
    }

    /// Hidden sizes from the config (paper: 128, 128).
    pub fn from_config(obs_dim: usize, act_dim: usize, cfg: &PolicyConfig) -> Self {
        Self::new(obs_dim, &cfg.hidden, act_dim)
    }

    /// The mean network.
    pub fn mlp(&self) -> &Mlp {
        &self.mean
    }

    pub fn obs_dim(&self) -> usize {
        self.mean.input_dim()
    }

    pub fn act_dim(&self) -> usize {
        self.mean.output_dim()
    }

    /// MLP parameters plus one log σ per action dimension.
    pub fn num_params(&self) -> usize {
        self.mean.num_params() + self.act_dim()
    }

    /// Where log σ sits in the flat vector (the end).
    pub fn log_std_range(&self) -> Range<usize> {
        self.mean.num_params()..self.num_params()
    }

    /// Split the flat vector into (mean MLP parameters, log σ).
    pub fn split<'a>(&self, params: &'a [f64]) -> (&'a [f64], &'a [f64]) {
        assert_eq!(params.len(), self.num_params());
        params.split_at(self.mean.num_params())
    }

    /// Deterministic init: MLP with output layer scaled by 0.01 (the residual starts near
    /// zero), log σ = `init_log_std` everywhere.
    pub fn init<R: Rng + ?Sized>(&self, rng: &mut R, init_log_std: f64) -> Vec<f64> {
        self.init_with(rng, init_log_std, NetInit::HeUniform)
    }

    /// [`GaussianPolicy::init`] with the mean network initialized by `init` (output gain
    /// 0.01 either way).
    pub fn init_with<R: Rng + ?Sized>(
        &self,
        rng: &mut R,
        init_log_std: f64,
        init: NetInit,
    ) -> Vec<f64> {
        let mut p = match init {
            NetInit::HeUniform => self.mean.init(rng, 0.01),
            NetInit::Orthogonal => self.mean.init_orthogonal(rng, 0.01),
        };
        p.extend(std::iter::repeat_n(init_log_std, self.act_dim()));
        p
    }

    /// Buffers for the single-state calls.
    pub fn workspace(&self) -> Workspace {
        self.mean.workspace()
    }

    /// μ_θ(s) into `out`, no allocation.
    pub fn mean_into(&self, params: &[f64], obs: &[f64], ws: &mut Workspace, out: &mut [f64]) {
        let (net, _) = self.split(params);
        self.mean.forward_single(net, obs, ws, out);
    }

    /// One control step, no allocation: writes Δa ~ N(μ_θ(s), diag σ²) (or μ_θ(s) when
    /// `stochastic` is false) into `action_out` and returns its log-probability under the
    /// policy. The returned action is the raw Gaussian sample: any clipping to ±α happens
    /// afterwards and must not be stored as the action the log-probability refers to.
    pub fn act<R: Rng + ?Sized>(
        &self,
        params: &[f64],
        obs_normalized: &[f64],
        ws: &mut Workspace,
        rng: &mut R,
        stochastic: bool,
        action_out: &mut [f64],
    ) -> f64 {
        let (net, log_std) = self.split(params);
        self.mean
            .forward_single(net, obs_normalized, ws, action_out);
        sample_around_mean(log_std, rng, stochastic, action_out)
    }

    /// μ_θ(s) of `n` states (`obs_normalized`: n × obs_dim, row-major) into `out`
    /// (n × act_dim), each row bit for bit what [`GaussianPolicy::mean_into`] gives
    /// ([`Mlp::forward_rows`]). Then [`sample_around_mean`] on each row gives what
    /// [`GaussianPolicy::act`] gives.
    pub fn mean_rows(
        &self,
        params: &[f64],
        obs_normalized: &[f64],
        n: usize,
        ws: &mut Workspace,
        out: &mut [f64],
    ) {
        let (net, _) = self.split(params);
        self.mean.forward_rows(net, obs_normalized, n, ws, out);
    }
}

/// Turns the mean μ in `action` into Δa ~ N(μ, diag σ²) (σ = exp `log_std`; μ itself when
/// `stochastic` is false), drawing one standard normal per dimension from `rng` in order,
/// and returns the log-probability of Δa.
pub fn sample_around_mean<R: Rng + ?Sized>(
    log_std: &[f64],
    rng: &mut R,
    stochastic: bool,
    action: &mut [f64],
) -> f64 {
    let mut lp = 0.0;
    for (a, &ls) in action.iter_mut().zip(log_std) {
        let z: f64 = if stochastic {
            rng.sample(StandardNormal)
        } else {
            0.0
        };
        *a += ls.exp() * z;
        lp += -0.5 * z * z - ls - 0.5 * LN_2PI;
    }
    lp
}

impl GaussianPolicy {
    /// Entropy of the policy (state-independent).
    pub fn entropy(&self, params: &[f64]) -> f64 {
        entropy(self.split(params).1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn log_prob_matches_closed_form() {
        // 1-D: N(1; 0.5, 2²): −(0.5)²/(2·4) − ln 2 − ½ ln 2π
        let lp = log_prob(&[1.0], &[0.5], &[2f64.ln()]);
        let expect = -0.25 / 8.0 - 2f64.ln() - 0.5 * (2.0 * std::f64::consts::PI).ln();
        assert!((lp - expect).abs() < 1e-14, "{lp} vs {expect}");
        // 2-D density by the textbook formula (2π)^{-1} (σ1σ2)^{-1} exp(−½ Σ z²)
        let (x, m, s) = ([0.3, -1.0], [0.1, 0.5], [0.7f64, 1.3f64]);
        let z1 = (x[0] - m[0]) / s[0];
        let z2 = (x[1] - m[1]) / s[1];
        let dens = (-0.5 * (z1 * z1 + z2 * z2)).exp() / (2.0 * std::f64::consts::PI * s[0] * s[1]);
        let lp = log_prob(&x, &m, &[s[0].ln(), s[1].ln()]);
        assert!((lp - dens.ln()).abs() < 1e-13);
    }

    #[test]
    fn entropy_matches_closed_form() {
        // ½ ln((2πe)^k det Σ)
        let s = [0.2f64, 1.5, 3.0];
        let ls: Vec<f64> = s.iter().map(|v| v.ln()).collect();
        let det: f64 = s.iter().map(|v| v * v).product();
        let expect = 0.5 * ((2.0 * std::f64::consts::PI * std::f64::consts::E).powi(3) * det).ln();
        assert!((entropy(&ls) - expect).abs() < 1e-13);
    }

    #[test]
    fn kl_zero_for_equal_and_closed_form_for_known() {
        let m = [0.3, -0.2];
        let ls = [0.1, -0.5];
        assert_eq!(kl(&m, &ls, &m, &ls), 0.0);
        // KL(N(0,1) ‖ N(1,2²)) = ln 2 + (1 + 1)/8 − ½
        let v = kl(&[0.0], &[0.0], &[1.0], &[2f64.ln()]);
        let expect = 2f64.ln() + 2.0 / 8.0 - 0.5;
        assert!((v - expect).abs() < 1e-14);
        // the asymmetric direction: KL(N(1,4) ‖ N(0,1)) = −ln 2 + (4 + 1)/2 − ½
        let v = kl(&[1.0], &[2f64.ln()], &[0.0], &[0.0]);
        assert!((v - (-(2f64.ln()) + 2.5 - 0.5)).abs() < 1e-14);
        // Monte-Carlo sanity check of the formula on a 2-D pair
        let (mp, lsp, mq, lsq) = ([0.2, -0.4], [-0.3, 0.2], [0.5, 0.1], [0.1, -0.2]);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let n = 200_000;
        let mut acc = 0.0;
        let mut x = [0.0; 2];
        for _ in 0..n {
            for j in 0..2 {
                let z: f64 = rng.sample(StandardNormal);
                x[j] = mp[j] + f64::exp(lsp[j]) * z;
            }
            acc += log_prob(&x, &mp, &lsp) - log_prob(&x, &mq, &lsq);
        }
        let mc = acc / n as f64;
        let exact = kl(&mp, &lsp, &mq, &lsq);
        assert!((mc - exact).abs() < 0.01, "mc {mc} vs {exact}");
    }

    #[test]
    fn act_samples_with_the_right_moments_and_log_prob() {
        let pol = GaussianPolicy::new(3, &[8], 2);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut p = pol.init(&mut rng, 0.0);
        let r = pol.log_std_range();
        p[r.start] = 0.5f64.ln();
        p[r.start + 1] = 2f64.ln();
        let obs = [0.1, -0.3, 0.7];
        let mut ws = pol.workspace();
        let mut mean = [0.0; 2];
        pol.mean_into(&p, &obs, &mut ws, &mut mean);
        let mut a = [0.0; 2];
        let lp_det = pol.act(&p, &obs, &mut ws, &mut rng, false, &mut a);
        assert_eq!(a, mean);
        assert!((lp_det - log_prob(&mean, &mean, &p[r.clone()])).abs() < 1e-14);
        let n = 100_000;
        let (mut s1, mut s2) = ([0.0; 2], [0.0; 2]);
        for _ in 0..n {
            let lp = pol.act(&p, &obs, &mut ws, &mut rng, true, &mut a);
            assert!((lp - log_prob(&a, &mean, &p[r.clone()])).abs() < 1e-12);
            for j in 0..2 {
                s1[j] += a[j];
                s2[j] += (a[j] - mean[j]).powi(2);
            }
        }
        for (j, sd) in [0.5, 2.0].into_iter().enumerate() {
            assert!((s1[j] / n as f64 - mean[j]).abs() < 4.0 * sd / (n as f64).sqrt());
            assert!(((s2[j] / n as f64).sqrt() - sd).abs() < 0.01 * sd);
        }
    }

    #[test]
    fn log_std_sits_at_the_end() {
        let pol = GaussianPolicy::new(34, &[128, 128], 12);
        let p = pol.init(&mut ChaCha8Rng::seed_from_u64(0), -1.6);
        assert_eq!(p.len(), pol.mlp().num_params() + 12);
        assert!(p[pol.log_std_range()].iter().all(|&v| v == -1.6));
        assert!((pol.entropy(&p) - entropy(&[-1.6; 12])).abs() < 1e-12);
    }
}
