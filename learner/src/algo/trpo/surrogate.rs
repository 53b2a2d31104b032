//! The TRPO surrogate, eq. 2, L(θ) = (1/N) Σ_i exp(log π_θ(a_i|s_i) − log π_old(a_i|s_i)) Â_i,
//! and its gradient by hand-written backpropagation through the Gaussian and the MLP.

use common::gaussian::{GaussianPolicy, LN_2PI};
use common::mlp::{Real, Tape};
use faer::{Mat, MatRef};

/// What the policy update needs from a batch. Rows of `obs` and `actions` are samples.
#[derive(Debug, Clone, Copy)]
pub(crate) struct PolicyBatch<'a> {
    /// Normalized observations, N × obs_dim.
    pub obs: MatRef<'a, f64>,
    /// The raw Gaussian samples Δa, N × act_dim.
    pub actions: MatRef<'a, f64>,
    /// log π_old(a_i|s_i).
    pub old_logp: &'a [f64],
    /// Â_i (normalized or not).
    pub advantages: &'a [f64],
}

impl PolicyBatch<'_> {
    pub(crate) fn len(&self) -> usize {
        self.obs.nrows()
    }

    pub(crate) fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn check(&self, policy: &GaussianPolicy) {
        let n = self.len();
        assert!(n > 0, "empty batch");
        assert_eq!(self.obs.ncols(), policy.obs_dim());
        assert_eq!(
            (self.actions.nrows(), self.actions.ncols()),
            (n, policy.act_dim())
        );
        assert_eq!(self.old_logp.len(), n);
        assert_eq!(self.advantages.len(), n);
    }
}

/// Per-sample log N(a_i; μ_i, diag σ²) for a batch of means (N × act_dim), into `out`.
pub(crate) fn log_probs(
    mean: MatRef<'_, f64>,
    log_std: &[f64],
    actions: MatRef<'_, f64>,
    out: &mut [f64],
) {
    log_probs_in(mean, log_std, actions, out)
}

/// [`log_probs`] of means in `T` (each read as f64; the sums are f64).
fn log_probs_in<T: Real>(
    mean: MatRef<'_, T>,
    log_std: &[f64],
    actions: MatRef<'_, f64>,
    out: &mut [f64],
) {
    let n = mean.nrows();
    assert_eq!(out.len(), n);
    let norm: f64 = log_std.iter().map(|ls| -ls - 0.5 * LN_2PI).sum();
    out.iter_mut().for_each(|o| *o = norm);
    for (j, &ls) in log_std.iter().enumerate() {
        let inv = (-ls).exp();
        let (m, a) = (mean.col(j), actions.col(j));
        for i in 0..n {
            let z = (a[i] - m[i].to_f64()) * inv;
            out[i] -= 0.5 * z * z;
        }
    }
}

/// L(θ) of eq. 2. Leaves the forward pass at `params` on `tape`.
#[cfg(test)]
pub(crate) fn surrogate(
    policy: &GaussianPolicy,
    params: &[f64],
    batch: &PolicyBatch<'_>,
    tape: &mut Tape,
) -> f64 {
    batch.check(policy);
    let (net, log_std) = policy.split(params);
    let mean = policy.mlp().forward(net, batch.obs, tape);
    let mut lp = vec![0.0; batch.len()];
    log_probs(mean, log_std, batch.actions, &mut lp);
    ratio_weighted_mean(&lp, batch)
}

/// The mean over the batch of ratio_i Â_i, ratio_i = exp(log π(a_i) − log π_old(a_i)):
/// L of eq. 2 from the log-probabilities `lp` of the batch's actions.
#[cfg(test)]
pub(crate) fn ratio_weighted_mean(lp: &[f64], batch: &PolicyBatch<'_>) -> f64 {
    ratio_sum(lp, batch) / batch.len() as f64
}

/// Σ_i exp(log π(a_i|s_i) − log π_old(a_i|s_i)) · Â_i, the numerator of eq. 2.
pub(crate) fn ratio_sum(lp: &[f64], batch: &PolicyBatch<'_>) -> f64 {
    lp.iter()
        .zip(batch.old_logp)
        .zip(batch.advantages)
        .map(|((l, o), a)| (l - o).exp() * a)
        .sum()
}

/// L(θ) and ∇_θ L into `grad` (length `policy.num_params()`, log σ part included).
/// With w_i = ratio_i Â_i / N: ∂L/∂μ_ij = w_i (a_ij − μ_ij)/σ_j², backpropagated through the
/// MLP; ∂L/∂log σ_j = Σ_i w_i ((a_ij − μ_ij)²/σ_j² − 1). Leaves the forward pass on `tape`.
#[cfg(test)]
pub(crate) fn surrogate_and_grad(
    policy: &GaussianPolicy,
    params: &[f64],
    batch: &PolicyBatch<'_>,
    tape: &mut Tape,
    grad: &mut [f64],
) -> f64 {
    surrogate_and_grad_part(policy, params, batch, batch.len(), tape, grad) / batch.len() as f64
}

/// The rows of `batch` as one part of a batch of `n` rows: returns their share of the
/// numerator of eq. 2 (Σ ratio · Â over these rows) and writes their share of ∇L (each row
/// weighted 1/n).
pub(crate) fn surrogate_and_grad_part(
    policy: &GaussianPolicy,
    params: &[f64],
    batch: &PolicyBatch<'_>,
    n_total: usize,
    tape: &mut Tape,
    grad: &mut [f64],
) -> f64 {
    let (net, _) = policy.split(params);
    let (g_net, g_ls) = grad.split_at_mut(policy.mlp().num_params());
    surrogate_and_grad_part_in(
        policy, params, net, batch, batch.obs, n_total, tape, g_net, g_ls,
    )
}

/// [`surrogate_and_grad_part`] with the network's passes in `T`: `net` is the network part
/// of `params` in `T`, `x` the batch's observations in `T`; the log-probabilities, ratios
/// and weights stay f64 and ∇L's network part comes out in `T` (into `g_net`), its log σ
/// part in f64 (into `g_ls`). For `T` = f64 this is exactly the f64 computation.
#[allow(clippy::too_many_arguments)]
pub(crate) fn surrogate_and_grad_part_in<T: Real>(
    policy: &GaussianPolicy,
    params: &[f64],
    net: &[T],
    batch: &PolicyBatch<'_>,
    x: MatRef<'_, T>,
    n_total: usize,
    tape: &mut Tape<T>,
    g_net: &mut [T],
    g_ls: &mut [f64],
) -> f64 {
    batch.check(policy);
    let n = batch.len();
    let (_, log_std) = policy.split(params);
    let mlp = policy.mlp();
    let mean = mlp.forward(net, x, tape);
    let mut lp = vec![0.0; n];
    log_probs_in(mean, log_std, batch.actions, &mut lp);
    let value = ratio_sum(&lp, batch);
    let w: Vec<f64> = lp
        .iter()
        .zip(batch.old_logp)
        .zip(batch.advantages)
        .map(|((l, o), a)| (l - o).exp() * a / n_total as f64)
        .collect();
    let act_dim = policy.act_dim();
    let mut d_mean = Mat::<T>::zeros(n, act_dim);
    for (j, &ls) in log_std.iter().enumerate() {
        let inv_var = (-2.0 * ls).exp();
        let (m, a) = (mean.col(j), batch.actions.col(j));
        let dcol = d_mean.col_as_slice_mut(j);
        let mut gls = 0.0;
        for i in 0..n {
            let e = a[i] - m[i].to_f64();
            dcol[i] = T::from_f64(w[i] * e * inv_var);
            gls += w[i] * (e * e * inv_var - 1.0);
        }
        g_ls[j] = gls;
    }
    mlp.backward(net, tape, d_mean.as_ref(), g_net);
    value
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use common::gaussian::log_prob;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    pub(crate) struct Fixture {
        pub policy: GaussianPolicy,
        pub params: Vec<f64>,
        pub obs: Mat<f64>,
        pub actions: Mat<f64>,
        pub old_logp: Vec<f64>,
        pub adv: Vec<f64>,
    }

    pub(crate) fn fixture(seed: u64, n: usize) -> Fixture {
        let policy = GaussianPolicy::new(4, &[6, 5], 3);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut params = policy.init(&mut rng, -0.5);
        // a non-trivial mean so the gradient is not dominated by the 0.01 output scale
        for v in params.iter_mut() {
            *v += rng.random_range(-0.3..0.3);
        }
        let obs = Mat::from_fn(n, 4, |_, _| rng.random_range(-1.5..1.5));
        let actions = Mat::from_fn(n, 3, |_, _| rng.random_range(-1.0..1.0));
        let old_logp = (0..n).map(|_| rng.random_range(-3.0..-1.0)).collect();
        let adv = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
        Fixture {
            policy,
            params,
            obs,
            actions,
            old_logp,
            adv,
        }
    }

    impl Fixture {
        pub(crate) fn batch(&self) -> PolicyBatch<'_> {
            PolicyBatch {
                obs: self.obs.as_ref(),
                actions: self.actions.as_ref(),
                old_logp: &self.old_logp,
                advantages: &self.adv,
            }
        }
    }

    #[test]
    fn batched_log_probs_match_single_sample_formula() {
        let f = fixture(1, 9);
        let mut tape = Tape::default();
        let (net, ls) = f.policy.split(&f.params);
        let mean = f
            .policy
            .mlp()
            .forward(net, f.obs.as_ref(), &mut tape)
            .to_owned();
        let mut lp = vec![0.0; 9];
        log_probs(mean.as_ref(), ls, f.actions.as_ref(), &mut lp);
        for i in 0..9 {
            let a: Vec<f64> = (0..3).map(|j| f.actions[(i, j)]).collect();
            let m: Vec<f64> = (0..3).map(|j| mean[(i, j)]).collect();
            assert!((lp[i] - log_prob(&a, &m, ls)).abs() < 1e-12);
        }
    }

    #[test]
    fn gradient_matches_central_finite_differences() {
        let f = fixture(2, 12);
        let batch = f.batch();
        let mut tape = Tape::default();
        let mut g = vec![0.0; f.policy.num_params()];
        let l0 = surrogate_and_grad(&f.policy, &f.params, &batch, &mut tape, &mut g);
        assert!((l0 - surrogate(&f.policy, &f.params, &batch, &mut tape)).abs() < 1e-14);
        let mut p = f.params.clone();
        let eps = 1e-6;
        let mut max_err: f64 = 0.0;
        for k in 0..p.len() {
            let o = p[k];
            p[k] = o + eps;
            let lp = surrogate(&f.policy, &p, &batch, &mut tape);
            p[k] = o - eps;
            let lm = surrogate(&f.policy, &p, &batch, &mut tape);
            p[k] = o;
            let fd = (lp - lm) / (2.0 * eps);
            max_err = max_err.max((fd - g[k]).abs() / (1e-3 + fd.abs()));
        }
        assert!(max_err < 1e-5, "max relative error {max_err}");
        // log σ entries have a non-zero gradient here (they are part of the vector)
        assert!(g[f.policy.log_std_range()].iter().all(|v| v.abs() > 1e-6));
    }
}
