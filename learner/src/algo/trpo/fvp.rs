//! Fisher-vector product without forming F (Sec. II-D, eq. 4).
//!
//! For the Gaussian policy the Fisher of the mean KL at θ_old is F = (1/N) Σ_i J_iᵀ M J_i,
//! J_i the Jacobian of (μ(s_i), log σ) w.r.t. θ and M = diag(1/σ²) on the mean part, 2 on
//! each log σ, no cross terms. Since log σ is state-independent, F is block diagonal:
//! F v = [ (1/N) J_μᵀ diag(1/σ²) J_μ v_net ; 2 v_logσ ]. J_μ v_net is one forward-mode pass
//! and J_μᵀ u one reverse-mode pass over the batch, both reusing the forward pass at θ_old.
//! Damping adds `damping · v`.
//!
//! # Subsampling
//!
//! [`Fisher::subsampled`] estimates F on the states 0, k, 2k, … of the batch only
//! (`trpo.fisher_subsample` = k; the mean then runs over those ⌈N/k⌉ states), the standard
//! TRPO practice (Schulman et al. 2015 compute the products on a fraction of the batch).
//! F is an average over states of a positive semi-definite per-state term, so the
//! subsample mean is an unbiased estimate of it and stays PSD (with damping: PD). Only the
//! curvature model of CG is subsampled: the gradient g, the surrogate and the measured KL
//! of the line search use the whole batch, so the accepted step still satisfies the KL
//! limit on all states. k = 1 is the exact batch Fisher.

use common::gaussian::GaussianPolicy;
use common::mlp::{Real, Tape};
use faer::{Mat, MatRef};

/// Rows 0, k, 2k, … of `x` (⌈N/k⌉ of them).
pub(crate) fn every_kth_row(x: MatRef<'_, f64>, k: usize) -> Mat<f64> {
    assert!(k >= 1);
    let rows = x.nrows().div_ceil(k);
    Mat::from_fn(rows, x.ncols(), |i, j| x[(i * k, j)])
}

/// F (plus damping) at fixed parameters on a fixed batch of observations, its passes in the
/// float type `T` (f64 by default; f32 with `learner.fisher_precision = "f32"`: v and F v
/// cross in f64, the network passes run in f32).
pub struct Fisher<'a, T: Real = f64> {
    policy: &'a GaussianPolicy,
    /// The mean network's parameters in `T`.
    net: Vec<T>,
    tape: Tape<T>,
    /// 1 / (σ_j² N).
    weight: Vec<T>,
    u: Mat<T>,
    damping: f64,
    /// v's network part and F v's in `T`.
    v_t: Vec<T>,
    out_t: Vec<T>,
}

impl<'a> Fisher<'a, f64> {
    /// Runs the forward pass at `params` on `obs`.
    pub(crate) fn new(
        policy: &'a GaussianPolicy,
        params: &'a [f64],
        obs: MatRef<'_, f64>,
        damping: f64,
    ) -> Self {
        let mut tape = Tape::default();
        policy.mlp().forward(policy.split(params).0, obs, &mut tape);
        Self::from_forward(policy, params, tape, damping)
    }

    /// F on the rows 0, k, 2k, … of `obs` (see the module docs); k = 1 is [`Fisher::new`].
    pub(crate) fn subsampled(
        policy: &'a GaussianPolicy,
        params: &'a [f64],
        obs: MatRef<'_, f64>,
        damping: f64,
        k: usize,
    ) -> Self {
        assert!(k >= 1, "subsample step must be at least 1");
        if k == 1 {
            Self::new(policy, params, obs, damping)
        } else {
            Self::new(policy, params, every_kth_row(obs, k).as_ref(), damping)
        }
    }

    /// Reuses `tape`, which must hold the forward pass of the mean network at `params`.
    pub(crate) fn from_forward(
        policy: &'a GaussianPolicy,
        params: &'a [f64],
        tape: Tape,
        damping: f64,
    ) -> Self {
        let n = policy.mlp().output(&tape).nrows();
        Self::with_mean_over(policy, params, tape, n, damping)
    }
}

impl<'a, T: Real> Fisher<'a, T> {
    /// The share of one block of rows (forward pass on `tape`, at `params` converted to
    /// `T`) of the Fisher of a batch of `n_total` rows: the network part of
    /// [`Fisher::apply`] is that block's sum divided by `n_total` (summing the blocks'
    /// products gives the batch's); the log σ part and the damping are the whole's.
    pub fn for_shard(
        policy: &'a GaussianPolicy,
        params: &[f64],
        tape: Tape<T>,
        n_total: usize,
    ) -> Self {
        Self::with_mean_over(policy, params, tape, n_total, 0.0)
    }

    /// A block of rows `obs` (in f64) of a batch of `n_total` rows, its forward pass run
    /// here in `T`.
    pub fn for_rows(
        policy: &'a GaussianPolicy,
        params: &[f64],
        obs: MatRef<'_, f64>,
        n_total: usize,
    ) -> Self {
        let net: Vec<T> = policy
            .split(params)
            .0
            .iter()
            .map(|&x| T::from_f64(x))
            .collect();
        let x = Mat::<T>::from_fn(obs.nrows(), obs.ncols(), |i, j| T::from_f64(obs[(i, j)]));
        let mut tape = Tape::default();
        policy.mlp().forward(&net, x.as_ref(), &mut tape);
        Self::with_mean_over(policy, params, tape, n_total, 0.0)
    }

    fn with_mean_over(
        policy: &'a GaussianPolicy,
        params: &[f64],
        tape: Tape<T>,
        n: usize,
        damping: f64,
    ) -> Self {
        let (net, log_std) = policy.split(params);
        let rows = policy.mlp().output(&tape).nrows();
        assert!(n > 0 && rows > 0);
        let weight = log_std
            .iter()
            .map(|ls| T::from_f64((-2.0 * ls).exp() / n as f64))
            .collect();
        Self {
            policy,
            net: net.iter().map(|&x| T::from_f64(x)).collect(),
            u: Mat::zeros(rows, policy.act_dim()),
            tape,
            weight,
            damping,
            v_t: vec![T::ZERO; net.len()],
            out_t: vec![T::ZERO; net.len()],
        }
    }

    /// (F + damping I) v into `out`.
    pub(crate) fn apply(&mut self, v: &[f64], out: &mut [f64]) {
        let mlp = self.policy.mlp();
        let k = mlp.num_params();
        assert_eq!(v.len(), self.policy.num_params());
        assert_eq!(out.len(), v.len());
        for (t, &x) in self.v_t.iter_mut().zip(&v[..k]) {
            *t = T::from_f64(x);
        }
        let jv = mlp.jvp(&self.net, &mut self.tape, &self.v_t);
        for (j, &w) in self.weight.iter().enumerate() {
            let src = jv.col(j);
            for (d, s) in self.u.col_as_slice_mut(j).iter_mut().zip(src.iter()) {
                *d = w * *s;
            }
        }
        let (o_net, o_ls) = out.split_at_mut(k);
        mlp.backward(&self.net, &mut self.tape, self.u.as_ref(), &mut self.out_t);
        for (o, &t) in o_net.iter_mut().zip(&self.out_t) {
            *o = t.to_f64();
        }
        for (o, vi) in o_ls.iter_mut().zip(&v[k..]) {
            *o = 2.0 * vi;
        }
        if self.damping != 0.0 {
            out.iter_mut()
                .zip(v)
                .for_each(|(o, vi)| *o += self.damping * vi);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::trpo::surrogate::tests::fixture;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// F = (1/|S|) Σ_{i∈S} J_iᵀ M J_i from per-sample Jacobians, S = the rows `rows`.
    fn explicit_fisher(
        pol: &GaussianPolicy,
        params: &[f64],
        obs: MatRef<'_, f64>,
        rows: &[usize],
    ) -> Vec<Vec<f64>> {
        let mlp = pol.mlp();
        let (net, ls) = pol.split(params);
        let (k, p, a) = (mlp.num_params(), pol.num_params(), pol.act_dim());
        let n = rows.len();
        let mut fisher = vec![vec![0.0; p]; p];
        let mut tape = Tape::default();
        let mut row = vec![0.0; k];
        for &i in rows {
            let x = Mat::from_fn(1, pol.obs_dim(), |_, c| obs[(i, c)]);
            mlp.forward(net, x.as_ref(), &mut tape);
            let mut jac = vec![vec![0.0; k]; a];
            for (j, jr) in jac.iter_mut().enumerate() {
                let e = Mat::from_fn(1, a, |_, c| if c == j { 1.0 } else { 0.0 });
                mlp.backward(net, &mut tape, e.as_ref(), &mut row);
                jr.copy_from_slice(&row);
            }
            for j in 0..a {
                let m = (-2.0 * ls[j]).exp() / n as f64;
                for r in 0..k {
                    for c in 0..k {
                        fisher[r][c] += m * jac[j][r] * jac[j][c];
                    }
                }
            }
        }
        for j in 0..a {
            fisher[k + j][k + j] = 2.0;
        }
        fisher
    }

    fn assert_applies(fisher: &[Vec<f64>], damping: f64, v: &[f64], fv: &[f64]) {
        for r in 0..v.len() {
            let expect: f64 =
                fisher[r].iter().zip(v).map(|(x, y)| x * y).sum::<f64>() + damping * v[r];
            assert!(
                (fv[r] - expect).abs() < 1e-11 * (1.0 + expect.abs()),
                "row {r}: {} vs {expect}",
                fv[r]
            );
        }
    }

    #[test]
    fn matches_explicit_fisher_from_per_sample_jacobians() {
        let f = fixture(3, 6);
        let pol = &f.policy;
        let all: Vec<usize> = (0..6).collect();
        let fisher = explicit_fisher(pol, &f.params, f.obs.as_ref(), &all);
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let v: Vec<f64> = (0..pol.num_params())
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let damping = 0.1;
        let mut fv = vec![0.0; v.len()];
        Fisher::new(pol, &f.params, f.obs.as_ref(), damping).apply(&v, &mut fv);
        assert_applies(&fisher, damping, &v, &fv);
    }

    #[test]
    fn subsampled_fisher_is_the_full_one_for_k1_and_the_explicit_subsample_one_otherwise() {
        let f = fixture(11, 10);
        let pol = &f.policy;
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let v: Vec<f64> = (0..pol.num_params())
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let damping = 0.1;
        let apply = |k: usize| {
            let mut fv = vec![0.0; v.len()];
            Fisher::subsampled(pol, &f.params, f.obs.as_ref(), damping, k).apply(&v, &mut fv);
            fv
        };
        // k = 1: bit for bit the full-batch product
        let mut full = vec![0.0; v.len()];
        Fisher::new(pol, &f.params, f.obs.as_ref(), damping).apply(&v, &mut full);
        assert_eq!(apply(1), full);
        // k = 3 on 10 states: rows 0, 3, 6, 9 (the last partial stride included)
        let sub = explicit_fisher(pol, &f.params, f.obs.as_ref(), &[0, 3, 6, 9]);
        let fv3 = apply(3);
        assert_applies(&sub, damping, &v, &fv3);
        // k = 4: rows 0, 4, 8; a different matrix, so the test can tell the two apart
        let sub4 = explicit_fisher(pol, &f.params, f.obs.as_ref(), &[0, 4, 8]);
        assert_applies(&sub4, damping, &v, &apply(4));
        let mlp_k = pol.mlp().num_params();
        assert!(
            fv3[..mlp_k]
                .iter()
                .zip(&full[..mlp_k])
                .any(|(a, b)| (a - b).abs() > 1e-6 * (1.0 + b.abs())),
            "subsampling changed nothing: the test cannot tell"
        );
        // k ≥ N: only state 0
        let one = explicit_fisher(pol, &f.params, f.obs.as_ref(), &[0]);
        assert_applies(&one, damping, &v, &apply(25));
    }

    /// ∇_θ of the mean KL(π_old ‖ π_θ) by hand: ∂/∂μ = (μ − μ_old)/σ² / N,
    /// ∂/∂log σ = Σ_i (1 − (σ_old² + (μ_old − μ)²)/σ²) / N.
    fn grad_mean_kl(
        pol: &GaussianPolicy,
        old: &[f64],
        new: &[f64],
        obs: MatRef<'_, f64>,
    ) -> Vec<f64> {
        let mlp = pol.mlp();
        let mut t_old = Tape::default();
        let mut t_new = Tape::default();
        let (on, ols) = pol.split(old);
        let (nn, nls) = pol.split(new);
        let mo = mlp.forward(on, obs, &mut t_old).to_owned();
        let mn = mlp.forward(nn, obs, &mut t_new).to_owned();
        let n = obs.nrows();
        let mut g = vec![0.0; pol.num_params()];
        let mut d = Mat::<f64>::zeros(n, pol.act_dim());
        for j in 0..pol.act_dim() {
            let (vo, vn) = ((2.0 * ols[j]).exp(), (2.0 * nls[j]).exp());
            let mut gls = 0.0;
            for i in 0..n {
                let e = mn[(i, j)] - mo[(i, j)];
                d[(i, j)] = e / vn / n as f64;
                gls += (1.0 - (vo + e * e) / vn) / n as f64;
            }
            g[mlp.num_params() + j] = gls;
        }
        let k = mlp.num_params();
        mlp.backward(nn, &mut t_new, d.as_ref(), &mut g[..k]);
        g
    }

    #[test]
    fn matches_finite_differences_of_the_mean_kl_gradient() {
        let f = fixture(5, 20);
        let pol = &f.policy;
        let p = pol.num_params();
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let v: Vec<f64> = (0..p).map(|_| rng.random_range(-1.0..1.0)).collect();
        let eps = 1e-5;
        let plus: Vec<f64> = f.params.iter().zip(&v).map(|(a, b)| a + eps * b).collect();
        let minus: Vec<f64> = f.params.iter().zip(&v).map(|(a, b)| a - eps * b).collect();
        let gp = grad_mean_kl(pol, &f.params, &plus, f.obs.as_ref());
        let gm = grad_mean_kl(pol, &f.params, &minus, f.obs.as_ref());
        // the gradient vanishes at θ_old
        let g0 = grad_mean_kl(pol, &f.params, &f.params, f.obs.as_ref());
        assert!(g0.iter().all(|x| x.abs() < 1e-14));
        let mut fv = vec![0.0; p];
        Fisher::new(pol, &f.params, f.obs.as_ref(), 0.0).apply(&v, &mut fv);
        let scale = fv.iter().map(|x| x.abs()).fold(0.0, f64::max);
        for r in 0..p {
            let fd = (gp[r] - gm[r]) / (2.0 * eps);
            assert!(
                (fd - fv[r]).abs() < 1e-6 * scale,
                "row {r}: fd {fd} vs {}",
                fv[r]
            );
        }
    }
}
