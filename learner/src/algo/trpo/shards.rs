//! The TRPO step's thread pool: the batch split into T contiguous row blocks ("shards"),
//! one thread each. Everything the step needs is a sum over samples: the surrogate of eq. 2
//! and its gradient, the Fisher-vector product of eq. 4 and the mean KL of eq. 3. Each shard
//! computes its partial sum on its rows (normalized by the whole batch's size), and the
//! partial sums are added in shard order, so the result is deterministic for a batch and a
//! thread count. With T = 1 every number is computed exactly as on one thread, bit for bit.
//!
//! The threads are a [`Pool`] started once with the learner; every operation (a gradient,
//! one F v, one line-search candidate) hands each of them one shard.

use crate::algo::trpo::fvp::{Fisher, every_kth_row};
use crate::algo::trpo::surrogate::{PolicyBatch, log_probs, ratio_sum};
use common::config::Precision;
use common::gaussian::GaussianPolicy;
use common::mlp::{Real, Tape};
use faer::{Mat, MatRef};
use rayon::prelude::*;
use std::sync::Arc;

/// The pool's threads could not be started.
#[derive(Debug, thiserror::Error)]
#[error("cannot start {threads} TRPO threads: {source}")]
pub(crate) struct PoolError {
    threads: usize,
    source: rayon::ThreadPoolBuildError,
}

/// The TRPO step's worker threads, started once and kept (a rayon pool: new threads for
/// every operation would each warm up their matrix-product buffers again). One thread:
/// everything runs on the caller.
#[derive(Debug, Clone)]
pub(crate) struct Pool {
    threads: usize,
    pool: Option<Arc<rayon::ThreadPool>>,
}

impl Pool {
    /// A pool of `threads` threads (at least 1).
    pub(crate) fn new(threads: usize) -> Result<Self, PoolError> {
        let threads = threads.max(1);
        let pool = if threads == 1 {
            None
        } else {
            Some(Arc::new(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .thread_name(|i| format!("trpo-{i}"))
                    .build()
                    .map_err(|source| PoolError { threads, source })?,
            ))
        };
        Ok(Self { threads, pool })
    }

    /// No extra thread.
    pub(crate) fn single() -> Self {
        Self {
            threads: 1,
            pool: None,
        }
    }

    pub(crate) fn threads(&self) -> usize {
        self.threads
    }

    /// Runs `f` on every element of `parts`, each as one task of the pool.
    pub(crate) fn run_parts<P: Send, F: Fn(&mut P) + Sync>(&self, parts: &mut [P], f: F) {
        match (&self.pool, parts.len()) {
            (_, 0) => {}
            (None, _) | (_, 1) => parts.iter_mut().for_each(f),
            (Some(pool), _) => pool.install(|| {
                parts.par_iter_mut().with_max_len(1).for_each(&f);
            }),
        }
    }
}

/// Row ranges of `n` rows in `t` contiguous blocks (t clamped to 1..=n).
pub(crate) fn row_blocks(n: usize, t: usize) -> Vec<std::ops::Range<usize>> {
    let t = block_count(n, t);
    (0..t).map(|s| row_block(n, t, s)).collect()
}

/// How many blocks [`row_blocks`] makes of `n` rows for `t` threads.
pub(crate) fn block_count(n: usize, t: usize) -> usize {
    t.clamp(1, n.max(1))
}

/// Block `s` of [`row_blocks`]`(n, t)`, for t = [`block_count`]`(n, t)`.
pub(crate) fn row_block(n: usize, t: usize, s: usize) -> std::ops::Range<usize> {
    s * n / t..(s + 1) * n / t
}

/// One shard: its rows of the batch and its scratch.
struct Part<'a> {
    batch: PolicyBatch<'a>,
    tape: Tape,
    lp: Vec<f64>,
    /// Its share of the surrogate's numerator Σ ratio · Â.
    ratio_sum: f64,
    /// Its share of the gradient (already divided by the whole batch's size).
    grad: Vec<f64>,
    /// π_old's means on its rows (from the gradient pass).
    old_mean: Mat<f64>,
    /// Σ over its rows of (μ_old − μ_new)², per action dimension (last candidate).
    sq: Vec<f64>,
    /// Its rows' observations, tape and network gradient in f32 (an f32 gradient pass).
    x32: Mat<f32>,
    tape32: Tape<f32>,
    grad32: Vec<f32>,
}

/// The batch of one TRPO step, split over `threads` shards.
pub(crate) struct Shards<'a> {
    pool: &'a Pool,
    policy: &'a GaussianPolicy,
    n: usize,
    obs: MatRef<'a, f64>,
    parts: Vec<Part<'a>>,
    /// The parts' f32 (f64) tapes hold the forward pass of the last gradient, at its θ_old.
    f32_tapes_at_old: bool,
    f64_tapes_at_old: bool,
}

impl<'a> Shards<'a> {
    pub(crate) fn new(pool: &'a Pool, policy: &'a GaussianPolicy, batch: &PolicyBatch<'a>) -> Self {
        let n = batch.len();
        let parts = row_blocks(n, pool.threads())
            .into_iter()
            .map(|r| Part {
                batch: PolicyBatch {
                    obs: batch.obs.subrows(r.start, r.len()),
                    actions: batch.actions.subrows(r.start, r.len()),
                    old_logp: &batch.old_logp[r.clone()],
                    advantages: &batch.advantages[r.clone()],
                },
                tape: Tape::default(),
                lp: vec![0.0; r.len()],
                ratio_sum: 0.0,
                grad: vec![0.0; policy.num_params()],
                old_mean: Mat::new(),
                sq: vec![0.0; policy.act_dim()],
                x32: Mat::new(),
                tape32: Tape::default(),
                grad32: Vec::new(),
            })
            .collect();
        Self {
            pool,
            policy,
            n,
            obs: batch.obs,
            parts,
            f32_tapes_at_old: false,
            f64_tapes_at_old: false,
        }
    }

    /// L(θ_old) of eq. 2 and its gradient into `grad`, at θ_old = `old`; keeps π_old's means
    /// for [`Shards::candidate`].
    #[cfg(test)]
    pub(crate) fn surrogate_and_grad(&mut self, old: &[f64], grad: &mut [f64]) -> f64 {
        self.surrogate_and_grad_in(old, grad, Precision::F64)
    }

    /// [`Shards::surrogate_and_grad`] with the network's forward and backward passes in
    /// `precision` (`trpo.gradient_precision`); the ratios, weights, log σ gradient and the
    /// sums over shards stay f64, and π_old's means are kept in f64.
    pub(crate) fn surrogate_and_grad_in(
        &mut self,
        old: &[f64],
        grad: &mut [f64],
        precision: Precision,
    ) -> f64 {
        let (policy, n) = (self.policy, self.n);
        self.f32_tapes_at_old = precision == Precision::F32;
        self.f64_tapes_at_old = precision == Precision::F64;
        if precision == Precision::F32 {
            let net: Vec<f32> = policy.split(old).0.iter().map(|&x| x as f32).collect();
            let k = policy.mlp().num_params();
            self.pool.run_parts(&mut self.parts, |p| {
                let obs = p.batch.obs;
                if p.x32.nrows() != obs.nrows() {
                    p.x32 = Mat::from_fn(obs.nrows(), obs.ncols(), |i, j| obs[(i, j)] as f32);
                }
                p.grad32.resize(k, 0.0);
                let (_, g_ls) = p.grad.split_at_mut(k);
                p.ratio_sum = crate::algo::trpo::surrogate::surrogate_and_grad_part_in(
                    policy,
                    old,
                    &net,
                    &p.batch,
                    p.x32.as_ref(),
                    n,
                    &mut p.tape32,
                    &mut p.grad32,
                    g_ls,
                );
                for (g, &x) in p.grad.iter_mut().zip(&p.grad32) {
                    *g = x as f64;
                }
                let out = policy.mlp().output(&p.tape32);
                p.old_mean = Mat::from_fn(out.nrows(), out.ncols(), |i, j| out[(i, j)] as f64);
            });
            return self.sum_grads(grad);
        }
        self.pool.run_parts(&mut self.parts, |p| {
            p.ratio_sum = crate::algo::trpo::surrogate::surrogate_and_grad_part(
                policy,
                old,
                &p.batch,
                n,
                &mut p.tape,
                &mut p.grad,
            );
            p.old_mean = policy.mlp().output(&p.tape).to_owned();
        });
        self.sum_grads(grad)
    }

    /// The parts' gradients summed in shard order into `grad`; returns L of eq. 2.
    fn sum_grads(&self, grad: &mut [f64]) -> f64 {
        let n = self.n;
        grad.copy_from_slice(&self.parts[0].grad);
        for p in &self.parts[1..] {
            grad.iter_mut().zip(&p.grad).for_each(|(g, x)| *g += x);
        }
        self.sum_ratio() / n as f64
    }

    fn sum_ratio(&self) -> f64 {
        let mut s = self.parts[0].ratio_sum;
        for p in &self.parts[1..] {
            s += p.ratio_sum;
        }
        s
    }

    /// The undamped Fisher of the mean KL at `old` (eq. 4), on every `k`-th state of the
    /// batch, its passes in `precision`. With k = 1 it reuses the forward passes of the last
    /// [`Shards::surrogate_and_grad_in`] when that ran in the same precision (it must have
    /// been at `old`); otherwise it runs its own.
    pub fn fisher<'b>(
        &mut self,
        old: &'b [f64],
        k: usize,
        precision: Precision,
    ) -> ShardedFisher<'b>
    where
        'a: 'b,
    {
        let policy: &'b GaussianPolicy = self.policy;
        let net = policy.mlp().num_params();
        let pool = self.pool;
        if precision == Precision::F32 && k == 1 && self.f32_tapes_at_old {
            // The f32 gradient pass already ran the forward pass on these rows at `old`.
            self.f32_tapes_at_old = false;
            let parts = self
                .parts
                .iter_mut()
                .map(|p| Fisher::for_shard(policy, old, std::mem::take(&mut p.tape32), self.n))
                .collect();
            return ShardedFisher::F32(Summed {
                pool,
                parts,
                net,
                out: Vec::new(),
            });
        }
        if precision == Precision::F32 {
            let sub;
            let rows = if k == 1 {
                self.obs
            } else {
                sub = every_kth_row(self.obs, k);
                sub.as_ref()
            };
            let total = rows.nrows();
            let blocks = row_blocks(total, self.parts.len());
            let mut fishers: Vec<Option<Fisher<'b, f32>>> = blocks.iter().map(|_| None).collect();
            let mut jobs: Vec<_> = blocks.into_iter().zip(fishers.iter_mut()).collect();
            pool.run_parts(&mut jobs, |(r, slot)| {
                let x = rows.subrows(r.start, r.len());
                **slot = Some(Fisher::for_rows(policy, old, x, total));
            });
            let parts = fishers.into_iter().map(|f| f.expect("filled")).collect();
            return ShardedFisher::F32(Summed {
                pool,
                parts,
                net,
                out: Vec::new(),
            });
        }
        let parts = if k == 1 && self.f64_tapes_at_old {
            self.f64_tapes_at_old = false;
            self.parts
                .iter_mut()
                .map(|p| Fisher::for_shard(policy, old, std::mem::take(&mut p.tape), self.n))
                .collect()
        } else {
            let sub = every_kth_row(self.obs, k);
            let blocks = row_blocks(sub.nrows(), self.parts.len());
            let total = sub.nrows();
            let mut fishers: Vec<Option<Fisher<'b>>> = blocks.iter().map(|_| None).collect();
            let mut jobs: Vec<_> = blocks.into_iter().zip(fishers.iter_mut()).collect();
            pool.run_parts(&mut jobs, |(r, slot)| {
                let mut tape = Tape::default();
                let x = sub.as_ref().subrows(r.start, r.len());
                policy.mlp().forward(policy.split(old).0, x, &mut tape);
                **slot = Some(Fisher::for_shard(policy, old, tape, total));
            });
            fishers.into_iter().map(|f| f.expect("filled")).collect()
        };
        ShardedFisher::F64(Summed {
            pool,
            parts,
            net,
            out: Vec::new(),
        })
    }

    /// Surrogate L(θ) and mean KL(π_old ‖ π_θ) of eq. 3 at `params`.
    pub(crate) fn candidate(&mut self, params: &[f64], old_log_std: &[f64]) -> (f64, f64) {
        let (policy, n) = (self.policy, self.n);
        self.pool.run_parts(&mut self.parts, |p| {
            let (net, log_std) = policy.split(params);
            let mean = policy.mlp().forward(net, p.batch.obs, &mut p.tape);
            log_probs(mean, log_std, p.batch.actions, &mut p.lp);
            p.ratio_sum = ratio_sum(&p.lp, &p.batch);
            crate::algo::trpo::kl::squared_mean_gaps(p.old_mean.as_ref(), mean, &mut p.sq);
        });
        let mut sq = self.parts[0].sq.clone();
        for p in &self.parts[1..] {
            sq.iter_mut().zip(&p.sq).for_each(|(a, b)| *a += b);
        }
        let (_, log_std) = policy.split(params);
        let kl = crate::algo::trpo::kl::mean_kl_from_gaps(n, &sq, old_log_std, log_std);
        (self.sum_ratio() / n as f64, kl)
    }
}

/// F v summed over shards (network part) plus the log σ block, undamped, in f64 or f32.
pub enum ShardedFisher<'a> {
    F64(Summed<'a, f64>),
    F32(Summed<'a, f32>),
}

impl ShardedFisher<'_> {
    /// F v into `out` (no damping).
    pub fn apply(&mut self, v: &[f64], out: &mut [f64]) {
        match self {
            Self::F64(f) => f.apply(v, out),
            Self::F32(f) => f.apply(v, out),
        }
    }
}

/// The shards' Fishers of one precision, their products summed in shard order.
pub struct Summed<'a, T: Real> {
    pool: &'a Pool,
    parts: Vec<Fisher<'a, T>>,
    net: usize,
    out: Vec<Vec<f64>>,
}

impl<T: Real> Summed<'_, T> {
    fn apply(&mut self, v: &[f64], out: &mut [f64]) {
        let k = self.net;
        if self.parts.len() == 1 {
            self.parts[0].apply(v, out);
            return;
        }
        self.out
            .resize_with(self.parts.len(), || vec![0.0; v.len()]);
        let mut jobs: Vec<_> = self.parts.iter_mut().zip(self.out.iter_mut()).collect();
        self.pool.run_parts(&mut jobs, |(f, o)| f.apply(v, o));
        out.copy_from_slice(&self.out[0]);
        for o in &self.out[1..] {
            out[..k].iter_mut().zip(&o[..k]).for_each(|(a, b)| *a += b);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::trpo::surrogate::tests::fixture;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn row_blocks_cover_the_rows_in_order() {
        assert_eq!(row_blocks(10, 3), vec![0..3, 3..6, 6..10]);
        assert_eq!(row_blocks(2, 5), vec![0..1, 1..2]);
        assert_eq!(row_blocks(7, 0), vec![0..7]);
    }

    /// Gradient, F v (every subsample) and candidate surrogate and KL on T shards agree
    /// with one shard to rounding.
    #[test]
    fn every_sum_matches_one_shard() {
        let f = fixture(11, 41);
        let pol = &f.policy;
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let v: Vec<f64> = (0..pol.num_params())
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let cand: Vec<f64> = f
            .params
            .iter()
            .map(|p| p + 0.01 * rng.random_range(-1.0..1.0))
            .collect();
        let close = |a: &[f64], b: &[f64]| {
            for (x, y) in a.iter().zip(b) {
                assert!((x - y).abs() < 1e-13 * (1.0 + y.abs()), "{x} vs {y}");
            }
        };
        let eval = |threads: usize, k: usize| {
            let batch = f.batch();
            let pool = Pool::new(threads).unwrap();
            let mut s = Shards::new(&pool, pol, &batch);
            let mut g = vec![0.0; pol.num_params()];
            let l = s.surrogate_and_grad(&f.params, &mut g);
            let (_, ls) = pol.split(&f.params);
            let mut fv = vec![0.0; v.len()];
            {
                let mut fisher = s.fisher(&f.params, k, Precision::F64);
                fisher.apply(&v, &mut fv);
            }
            let (c, kl) = s.candidate(&cand, ls);
            (l, g, fv, c, kl)
        };
        for k in [1, 3] {
            let (l1, g1, fv1, c1, kl1) = eval(1, k);
            for t in [2, 4, 41, 60] {
                let (l, g, fv, c, kl) = eval(t, k);
                close(&[l, c, kl], &[l1, c1, kl1]);
                close(&g, &g1);
                close(&fv, &fv1);
            }
        }
    }

    /// The f32 Fisher's products agree with the f64 one's to f32 rounding, on any thread
    /// count and subsample, and are deterministic for a thread count.
    #[test]
    fn f32_fisher_follows_the_f64_fisher() {
        let f = fixture(11, 41);
        let pol = &f.policy;
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let v: Vec<f64> = (0..pol.num_params())
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let fv = |threads: usize, k: usize, precision: Precision| {
            let batch = f.batch();
            let pool = Pool::new(threads).unwrap();
            let mut s = Shards::new(&pool, pol, &batch);
            let mut g = vec![0.0; pol.num_params()];
            s.surrogate_and_grad(&f.params, &mut g);
            let mut out = vec![0.0; v.len()];
            s.fisher(&f.params, k, precision).apply(&v, &mut out);
            out
        };
        for k in [1, 3] {
            let exact = fv(1, k, Precision::F64);
            let norm = exact.iter().map(|x| x * x).sum::<f64>().sqrt();
            for t in [1, 2, 5] {
                let a = fv(t, k, Precision::F32);
                assert_eq!(a, fv(t, k, Precision::F32), "deterministic for {t} threads");
                let err = a
                    .iter()
                    .zip(&exact)
                    .map(|(x, y)| (x - y).powi(2))
                    .sum::<f64>()
                    .sqrt();
                assert!(
                    err < 1e-5 * norm,
                    "k {k}, {t} threads: {err} vs norm {norm}"
                );
            }
        }
    }

    /// The f32 gradient pass agrees with the f64 one to f32 rounding on any thread count,
    /// is deterministic for a thread count, keeps π_old's means for the KL check (a
    /// candidate at θ_old has KL ≈ 0) and leaves the f32 Fisher the same products, bit for
    /// bit, as a Fisher that runs its own f32 forward pass.
    #[test]
    fn f32_gradient_follows_the_f64_gradient() {
        let f = fixture(12, 41);
        let pol = &f.policy;
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let v: Vec<f64> = (0..pol.num_params())
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        let batch = f.batch();
        let run = |threads: usize, precision: Precision| {
            let pool = Pool::new(threads).unwrap();
            let mut s = Shards::new(&pool, pol, &batch);
            let mut g = vec![0.0; pol.num_params()];
            let l = s.surrogate_and_grad_in(&f.params, &mut g, precision);
            let mut fv = vec![0.0; v.len()];
            s.fisher(&f.params, 1, Precision::F32).apply(&v, &mut fv);
            let (_, ls) = pol.split(&f.params);
            let (c, kl) = s.candidate(&f.params, ls);
            (l, g, fv, c, kl)
        };
        let (l64, g64, _, _, _) = run(1, Precision::F64);
        let norm = g64.iter().map(|x| x * x).sum::<f64>().sqrt();
        for t in [1, 2, 5] {
            let (l, g, fv, c, kl) = run(t, Precision::F32);
            assert_eq!(g, run(t, Precision::F32).1, "deterministic for {t} threads");
            let err = g
                .iter()
                .zip(&g64)
                .map(|(x, y)| (x - y).powi(2))
                .sum::<f64>()
                .sqrt();
            assert!(err < 1e-5 * norm, "{t} threads: {err} vs norm {norm}");
            assert!(err > 0.0, "the f32 pass ran in f32");
            assert!((l - l64).abs() < 1e-5 * (1.0 + l64.abs()), "{l} vs {l64}");
            assert!(
                (c - l).abs() < 1e-5 * (1.0 + l.abs()) && kl < 1e-10,
                "{c} {kl}"
            );
            // the reused f32 tapes give the Fisher of an f64 gradient pass's own f32 pass
            let own = run(t, Precision::F64).2;
            assert_eq!(fv, own, "{t} threads");
        }
    }

    /// A Fisher-vector product allocates nothing once the Fisher is set up, in f64 and f32:
    /// 20 products allocate as often as one.
    #[test]
    fn fisher_products_allocate_nothing_per_product() {
        use crate::algo::test_support::allocations_in;
        let f = fixture(11, 41);
        let pol = &f.policy;
        let v = vec![0.1; pol.num_params()];
        for precision in [Precision::F64, Precision::F32] {
            let count = |products: usize| {
                let batch = f.batch();
                let pool = Pool::single();
                let mut s = Shards::new(&pool, pol, &batch);
                let mut g = vec![0.0; pol.num_params()];
                s.surrogate_and_grad(&f.params, &mut g);
                let mut fisher = s.fisher(&f.params, 1, precision);
                let mut out = vec![0.0; v.len()];
                fisher.apply(&v, &mut out);
                allocations_in(|| {
                    for _ in 0..products {
                        fisher.apply(&v, &mut out);
                    }
                })
                .0
            };
            assert_eq!(count(20), count(1), "{precision:?}");
            assert_eq!(count(1), 0, "{precision:?}");
        }
    }
}
