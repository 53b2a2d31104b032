//! One TRPO policy step (Sec. II-C/D, eqs. 2–5): gradient g of the surrogate, conjugate
//! gradient for F x = g, maximal step β = sqrt(2δ / xᵀF x) (eq. 5), and a backtracking line
//! search that accepts θ_old + 2^{−k} β x only if the surrogate improves and the measured
//! mean KL(π_old ‖ π_θ) ≤ δ (eq. 3). If no candidate passes, θ_old is restored exactly.
//!
//! The step length 2^{−k} above is the default shrink 0.5; `trpo.line_search_shrink` sets it.
//!
//! **Which KL.** With `trpo.kl_mean_over_action_dims = false` the KL of eq. 3 is that of the
//! act_dim-dimensional Gaussians (summed over dimensions), averaged over the batch. With
//! `true` it is also averaged over the action dimensions (sb3-contrib's convention): the
//! constraint, the measured KL of the line search and the Fisher all carry the factor
//! 1/act_dim, while the CG damping is added in those units. That is the same step as the
//! summed KL with δ · act_dim and damping · act_dim (tested).
//!
//! The Fisher-vector products inside CG use every `trpo.fisher_subsample`-th state (see
//! `fvp`); g, the surrogate and the line-search KL use the whole batch. Each line-search
//! candidate costs one forward pass; π_old's means come from the pass that computed g.

use crate::algo::trpo::cg::conjugate_gradient;
use crate::algo::trpo::shards::{Pool, Shards};
use crate::algo::trpo::surrogate::PolicyBatch;
use common::config::TrpoConfig;
use common::gaussian::GaussianPolicy;
use common::stats::dot;
use serde::{Deserialize, Serialize};

/// What one TRPO step did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrpoStats {
    /// L(θ_old) of eq. 2 (the mean advantage when π_old is the behaviour policy).
    pub surrogate_before: f64,
    /// L(θ_new); equals `surrogate_before` when no step was accepted.
    pub surrogate_after: f64,
    pub improvement: f64,
    /// gᵀ(β x): the improvement predicted by the linear model for the full step.
    pub expected_improvement: f64,
    /// Measured mean KL(π_old ‖ π_new) of the returned parameters (0 if rejected), in the
    /// units of the constraint (per action dimension with `kl_mean_over_action_dims`).
    pub kl: f64,
    /// Measured mean KL of the full step β x (how far the quadratic model was off).
    pub full_step_kl: f64,
    /// Candidates evaluated: k + 1 when the step 2^{−k} β x was accepted; all of them when
    /// none was accepted; 0 when no search direction existed.
    pub line_search_steps: usize,
    pub accepted: bool,
    /// Entropy of the returned policy.
    pub entropy: f64,
    /// ‖θ_new − θ_old‖₂.
    pub step_norm: f64,
    pub grad_norm: f64,
    pub cg_iterations: usize,
    pub cg_residual: f64,
}

/// One TRPO step on `params` (updated in place: every entry, log σ included), on one thread.
#[cfg(test)]
pub(crate) fn trpo_step(
    policy: &GaussianPolicy,
    params: &mut [f64],
    batch: &PolicyBatch<'_>,
    cfg: &TrpoConfig,
) -> TrpoStats {
    trpo_step_in(&Pool::single(), policy, params, batch, cfg)
}

/// [`trpo_step`] with the batch's sums over the threads of `pool` (see `shards`): the same
/// step for any thread count up to rounding, and bit for bit the same for the same count.
pub(crate) fn trpo_step_in(
    pool: &Pool,
    policy: &GaussianPolicy,
    params: &mut [f64],
    batch: &PolicyBatch<'_>,
    cfg: &TrpoConfig,
) -> TrpoStats {
    let n_params = policy.num_params();
    assert_eq!(params.len(), n_params);
    assert!(!batch.is_empty(), "empty batch");
    let old = params.to_vec();
    let mut shards = Shards::new(pool, policy, batch);
    let mut g = vec![0.0; n_params];
    // Step 1: L(θ_old) of eq. 2 and g = ∇L (π_old's means kept for the KL).
    let surr_before = shards.surrogate_and_grad_in(&old, &mut g, cfg.gradient_precision);
    let (_, old_log_std) = policy.split(&old);
    let grad_norm = dot(&g, &g).sqrt();
    let mut stats = TrpoStats {
        surrogate_before: surr_before,
        surrogate_after: surr_before,
        improvement: 0.0,
        expected_improvement: 0.0,
        kl: 0.0,
        full_step_kl: 0.0,
        line_search_steps: 0,
        accepted: false,
        entropy: policy.entropy(&old),
        step_norm: 0.0,
        grad_norm,
        cg_iterations: 0,
        cg_residual: 0.0,
    };
    if !(grad_norm.is_finite() && grad_norm > 0.0) {
        return stats;
    }

    // The KL of eq. 3 is divided by this (see the module docs).
    let kl_div = if cfg.kl_mean_over_action_dims {
        policy.act_dim() as f64
    } else {
        1.0
    };

    // Step 2: F x = g by CG from zero, F damped (eq. 4).
    let mut x = vec![0.0; n_params];
    let mut fx = vec![0.0; n_params];
    let x_f_x = {
        let mut fisher = shards.fisher(&old, cfg.fisher_stride(batch.len()), cfg.fisher_precision);
        let mut damped = |v: &[f64], o: &mut [f64]| {
            fisher.apply(v, o);
            for (oi, vi) in o.iter_mut().zip(v) {
                *oi = *oi / kl_div + cfg.cg_damping * vi;
            }
        };
        let cg = conjugate_gradient(&mut damped, &g, &mut x, cfg.cg_iterations, 1e-10);
        stats.cg_iterations = cg.iterations;
        stats.cg_residual = cg.residual_sq.sqrt();
        damped(&x, &mut fx);
        dot(&x, &fx)
    };
    if !(x_f_x.is_finite() && x_f_x > 0.0) {
        return stats;
    }
    // Step 3: eq. 5.
    let beta = (2.0 * cfg.max_kl / x_f_x).sqrt();
    stats.expected_improvement = beta * dot(&g, &x);

    // Step 4: backtracking line search (eq. 3 measured on the whole batch).
    let mut frac = 1.0;
    for k in 0..cfg.line_search_steps {
        for i in 0..n_params {
            params[i] = old[i] + frac * beta * x[i];
        }
        let (surr, kl) = shards.candidate(params, old_log_std);
        let kl = kl / kl_div;
        if k == 0 {
            stats.full_step_kl = kl;
        }
        stats.line_search_steps = k + 1;
        if surr > surr_before && kl <= cfg.max_kl && surr.is_finite() {
            stats.accepted = true;
            stats.surrogate_after = surr;
            stats.improvement = surr - surr_before;
            stats.kl = kl;
            stats.step_norm = frac * beta * dot(&x, &x).sqrt();
            stats.entropy = policy.entropy(params);
            return stats;
        }
        frac *= cfg.line_search_shrink;
    }
    params.copy_from_slice(&old);
    stats
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::trpo::kl::mean_kl;
    use crate::algo::trpo::surrogate::tests::fixture;
    use crate::algo::trpo::surrogate::{log_probs, surrogate};
    use common::mlp::Tape;

    /// old_logp from the parameters themselves (π_old = current policy).
    fn on_policy_logp(f: &crate::algo::trpo::surrogate::tests::Fixture) -> Vec<f64> {
        let mut tape = Tape::default();
        let (net, ls) = f.policy.split(&f.params);
        let mean = f.policy.mlp().forward(net, f.obs.as_ref(), &mut tape);
        let mut lp = vec![0.0; f.obs.nrows()];
        log_probs(mean, ls, f.actions.as_ref(), &mut lp);
        lp
    }

    #[test]
    fn every_parameter_receives_the_step_including_log_std() {
        let mut f = fixture(7, 64);
        f.old_logp = on_policy_logp(&f);
        let cfg = TrpoConfig::default();
        let mut p = f.params.clone();
        let st = trpo_step(&f.policy, &mut p, &f.batch(), &cfg);
        assert!(st.accepted, "{st:?}");
        assert!(st.improvement > 0.0 && st.kl <= cfg.max_kl && st.kl > 0.0);
        for (k, (a, b)) in p.iter().zip(&f.params).enumerate() {
            assert_ne!(a, b, "parameter {k} did not move");
        }
        let r = f.policy.log_std_range();
        assert!(
            p[r.clone()]
                .iter()
                .zip(&f.params[r])
                .all(|(a, b)| (a - b).abs() > 1e-6)
        );
        // the reported numbers are the measured ones
        let mut tape = Tape::default();
        let after = surrogate(&f.policy, &p, &f.batch(), &mut tape);
        assert!((after - st.surrogate_after).abs() < 1e-12);
        let d: f64 = p
            .iter()
            .zip(&f.params)
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!((d - st.step_norm).abs() < 1e-9 * (1.0 + d));
    }

    #[test]
    fn log_std_grows_when_wide_actions_are_rewarded() {
        // Â_i = Σ_j z_ij² − act_dim with z the standardized action: exploring further pays.
        let mut f = fixture(8, 200);
        f.old_logp = on_policy_logp(&f);
        let mut tape = Tape::default();
        let (net, ls) = f.policy.split(&f.params);
        let mean = f
            .policy
            .mlp()
            .forward(net, f.obs.as_ref(), &mut tape)
            .to_owned();
        let n = f.obs.nrows();
        for i in 0..n {
            f.adv[i] = (0..3)
                .map(|j| ((f.actions[(i, j)] - mean[(i, j)]) / ls[j].exp()).powi(2))
                .sum::<f64>()
                - 3.0;
        }
        let mut p = f.params.clone();
        let st = trpo_step(&f.policy, &mut p, &f.batch(), &TrpoConfig::default());
        assert!(st.accepted);
        let r = f.policy.log_std_range();
        assert!(p[r.clone()].iter().zip(&f.params[r]).all(|(a, b)| a > b));
        assert!(st.entropy > f.policy.entropy(&f.params));
    }

    #[test]
    fn line_search_never_accepts_kl_above_delta_and_restores_exactly() {
        // Without damping and with a large δ the quadratic model overshoots, so the full
        // step's measured KL exceeds δ and the search has to back off.
        let mut overshoots = 0;
        for seed in 0..20 {
            let mut f = fixture(100 + seed, 32);
            f.old_logp = on_policy_logp(&f);
            for max_kl in [0.01, 0.3, 2.0] {
                let cfg = TrpoConfig {
                    max_kl,
                    cg_damping: 0.0,
                    ..TrpoConfig::default()
                };
                let mut p = f.params.clone();
                let st = trpo_step(&f.policy, &mut p, &f.batch(), &cfg);
                if st.full_step_kl > max_kl {
                    overshoots += 1;
                    assert!(!st.accepted || st.line_search_steps > 1);
                }
                if st.accepted {
                    // recompute the KL of what was returned, independently of the stats
                    let mut t0 = Tape::default();
                    let mut t1 = Tape::default();
                    let (n0, l0) = f.policy.split(&f.params);
                    let (n1, l1) = f.policy.split(&p);
                    let m0 = f.policy.mlp().forward(n0, f.obs.as_ref(), &mut t0);
                    let m1 = f.policy.mlp().forward(n1, f.obs.as_ref(), &mut t1);
                    let measured = mean_kl(m0, l0, m1, l1);
                    assert!(measured <= max_kl, "accepted KL {measured} > δ {max_kl}");
                    assert!((measured - st.kl).abs() < 1e-12);
                } else {
                    assert_eq!(p, f.params, "rejected step must restore θ_old bit for bit");
                }
            }
        }
        assert!(overshoots > 0, "the test never exercised a KL rejection");
    }

    #[test]
    fn kl_per_action_dim_is_the_summed_kl_with_scaled_delta_and_damping() {
        let act_dim = 3.0; // the fixture's policy
        let mut accepted = 0;
        for seed in 0..10 {
            let mut f = fixture(200 + seed, 48);
            f.old_logp = on_policy_logp(&f);
            for fisher_subsample in [1, 4] {
                let per_dim = TrpoConfig {
                    kl_mean_over_action_dims: true,
                    fisher_subsample,
                    ..TrpoConfig::default()
                };
                let summed = TrpoConfig {
                    max_kl: per_dim.max_kl * act_dim,
                    cg_damping: per_dim.cg_damping * act_dim,
                    kl_mean_over_action_dims: false,
                    ..per_dim.clone()
                };
                let mut a = f.params.clone();
                let mut b = f.params.clone();
                let sa = trpo_step(&f.policy, &mut a, &f.batch(), &per_dim);
                let sb = trpo_step(&f.policy, &mut b, &f.batch(), &summed);
                assert_eq!(sa.accepted, sb.accepted);
                assert_eq!(sa.line_search_steps, sb.line_search_steps);
                for (x, y) in a.iter().zip(&b) {
                    assert!((x - y).abs() < 1e-9 * (1.0 + y.abs()), "{x} vs {y}");
                }
                if sa.accepted {
                    accepted += 1;
                    // the reported KL is per dimension and within δ; the summed one within act_dim·δ
                    assert!(sa.kl <= per_dim.max_kl);
                    assert!((sa.kl * act_dim - sb.kl).abs() < 1e-9);
                    let mut t0 = Tape::default();
                    let mut t1 = Tape::default();
                    let (n0, l0) = f.policy.split(&f.params);
                    let (n1, l1) = f.policy.split(&a);
                    let m0 = f.policy.mlp().forward(n0, f.obs.as_ref(), &mut t0);
                    let m1 = f.policy.mlp().forward(n1, f.obs.as_ref(), &mut t1);
                    let summed_kl = mean_kl(m0, l0, m1, l1);
                    assert!((summed_kl / act_dim - sa.kl).abs() < 1e-12);
                }
            }
        }
        assert!(
            accepted > 10,
            "too few accepted steps to compare: {accepted}"
        );
    }

    /// An f32 gradient pass changes the step by no more than the f32 Fisher (shipped in the
    /// scale config) does: the same candidates are accepted, the accepted KL (checked in
    /// f64) stays within δ, and the parameters move by under 1 % of the step from the f64
    /// gradient's (CG's 10 truncated iterations amplify g's f32 rounding of about 1e-7),
    /// at most as much as the f32 Fisher moves them from the f64 one.
    #[test]
    fn an_f32_gradient_changes_the_step_no_more_than_the_f32_fisher() {
        use common::config::Precision::{F32, F64};
        let dist = |a: &[f64], b: &[f64]| {
            a.iter()
                .zip(b)
                .map(|(x, y)| (x - y).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        let (mut accepted, mut worst_grad, mut worst_fisher) = (0, 0.0f64, 0.0f64);
        for seed in 0..10 {
            let mut f = fixture(300 + seed, 48);
            f.old_logp = on_policy_logp(&f);
            let cfg = |gradient_precision, fisher_precision| TrpoConfig {
                kl_mean_over_action_dims: true,
                fisher_subsample: 1,
                gradient_precision,
                fisher_precision,
                ..TrpoConfig::default()
            };
            let step = |c: &TrpoConfig| {
                let mut p = f.params.clone();
                let s = trpo_step(&f.policy, &mut p, &f.batch(), c);
                (p, s)
            };
            let (exact, se) = step(&cfg(F64, F64));
            let (f32_fisher, sf) = step(&cfg(F64, F32));
            let (f32_both, sb) = step(&cfg(F32, F32));
            assert_eq!(sf.accepted, sb.accepted, "seed {seed}");
            assert_eq!(sf.line_search_steps, sb.line_search_steps, "seed {seed}");
            if se.accepted && sb.accepted {
                accepted += 1;
                assert!(sb.kl <= cfg(F32, F32).max_kl);
                let rel_grad = dist(&f32_both, &f32_fisher) / sf.step_norm;
                let rel_fisher = dist(&f32_fisher, &exact) / se.step_norm;
                assert!(rel_grad < 1e-2, "seed {seed}: {rel_grad}");
                worst_grad = worst_grad.max(rel_grad);
                worst_fisher = worst_fisher.max(rel_fisher);
            }
        }
        assert!(
            accepted > 5,
            "too few accepted steps to compare: {accepted}"
        );
        assert!(worst_grad <= worst_fisher, "{worst_grad} vs {worst_fisher}");
    }

    #[test]
    fn line_search_shrink_sets_the_candidate_lengths() {
        // Large δ, no damping: the full step overshoots the KL limit and the search backs
        // off. Candidate k has length shrink^k · ‖β x‖, with β x the same for both shrinks.
        let mut backed_off = 0;
        for seed in 0..20 {
            let mut f = fixture(300 + seed, 32);
            f.old_logp = on_policy_logp(&f);
            let full_len = |shrink: f64| {
                let cfg = TrpoConfig {
                    max_kl: 2.0,
                    cg_damping: 0.0,
                    line_search_shrink: shrink,
                    line_search_steps: 40,
                    ..TrpoConfig::default()
                };
                let mut p = f.params.clone();
                let st = trpo_step(&f.policy, &mut p, &f.batch(), &cfg);
                assert!(st.accepted);
                let k = st.line_search_steps as i32 - 1;
                (st.step_norm / shrink.powi(k), k)
            };
            let (a, ka) = full_len(0.5);
            let (b, kb) = full_len(0.8);
            assert!((a - b).abs() < 1e-9 * a, "{a} vs {b}");
            if ka > 0 && kb > 0 {
                backed_off += 1;
                assert!(
                    kb >= ka,
                    "a gentler shrink needs at least as many candidates"
                );
            }
        }
        assert!(backed_off > 0, "the test never exercised a back-off");
    }

    #[test]
    fn no_improvement_possible_restores_params() {
        // Â = 0 everywhere: g = 0, nothing to do, parameters untouched.
        let mut f = fixture(9, 16);
        f.old_logp = on_policy_logp(&f);
        f.adv = vec![0.0; 16];
        let mut p = f.params.clone();
        let st = trpo_step(&f.policy, &mut p, &f.batch(), &TrpoConfig::default());
        assert!(!st.accepted);
        assert_eq!(p, f.params);
        // a batch whose advantages are tiny noise with 1 line-search step: either accepted
        // with improvement or restored exactly
        f.adv = (0..16)
            .map(|i| if i % 2 == 0 { 1e-9 } else { -1e-9 })
            .collect();
        let cfg = TrpoConfig {
            line_search_steps: 1,
            ..TrpoConfig::default()
        };
        let st = trpo_step(&f.policy, &mut p, &f.batch(), &cfg);
        if !st.accepted {
            assert_eq!(p, f.params);
        } else {
            assert!(st.improvement > 0.0);
        }
    }

    #[test]
    fn deterministic() {
        let mut f = fixture(10, 40);
        f.old_logp = on_policy_logp(&f);
        let mut a = f.params.clone();
        let mut b = f.params.clone();
        let sa = trpo_step(&f.policy, &mut a, &f.batch(), &TrpoConfig::default());
        let sb = trpo_step(&f.policy, &mut b, &f.batch(), &TrpoConfig::default());
        assert_eq!(a, b);
        assert_eq!(sa, sb);
    }

    /// The shards' sums agree to 1e-13 (`shards` tests); CG amplifies that rounding on these
    /// small, ill-conditioned fixtures, so the steps agree to 1e-5.
    #[test]
    fn any_thread_count_takes_the_same_step_and_each_count_is_deterministic() {
        let mut compared = 0;
        for seed in 0..6 {
            let mut f = fixture(400 + seed, 37);
            f.old_logp = on_policy_logp(&f);
            for fisher_subsample in [1, 3] {
                let cfg = TrpoConfig {
                    fisher_subsample,
                    max_kl: 0.05,
                    ..TrpoConfig::default()
                };
                let mut one = f.params.clone();
                let s1 = trpo_step(&f.policy, &mut one, &f.batch(), &cfg);
                for threads in [2, 3, 8, 100] {
                    let pool = Pool::new(threads).unwrap();
                    let mut a = f.params.clone();
                    let mut b = f.params.clone();
                    let sa = trpo_step_in(&pool, &f.policy, &mut a, &f.batch(), &cfg);
                    let sb = trpo_step_in(&pool, &f.policy, &mut b, &f.batch(), &cfg);
                    assert_eq!(a, b, "{threads} threads: not deterministic");
                    assert_eq!(sa, sb);
                    assert_eq!(sa.accepted, s1.accepted);
                    assert_eq!(sa.line_search_steps, s1.line_search_steps);
                    assert!(
                        (sa.kl - s1.kl).abs() < 1e-5 * s1.kl,
                        "{threads} threads, subsample {fisher_subsample}: {} vs {}",
                        sa.kl,
                        s1.kl
                    );
                    for (x, y) in a.iter().zip(&one) {
                        assert!((x - y).abs() < 1e-5 * (1.0 + y.abs()), "{x} vs {y}");
                    }
                    compared += s1.accepted as usize;
                }
            }
        }
        assert!(compared > 20, "too few accepted steps compared: {compared}");
    }
}
