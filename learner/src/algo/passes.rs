//! The batch-wide forward passes of an update before its value fit and TRPO step
//! (Algorithm 1, line 5 and the start of line 7): V_φ on the batch's states s_t and on the
//! states s'_t that GAE bootstraps from (eq. 6), and log π_old(a_t | s_t) for the
//! surrogate's ratio (eq. 2).
//!
//! Every output row depends on its input row only, so the rows are split into the
//! learner pool's contiguous row blocks, one task each, and each block writes its own
//! rows: the result is deterministic for a batch and a thread count, and in f64 it is the
//! serial pass's bit for bit (faer's products give a row the same sums whatever rows
//! surround it; tested for the paper's networks on 1–16 threads). The value passes run in f64 or, with `learner.gae_precision =
//! "f32"`, in f32 (parameters and rows converted, the values returned in f64); the
//! log-probabilities always in f64. Each block keeps its tapes and buffers across calls,
//! so once they have the batch's shape nothing is allocated.

use crate::algo::trpo::shards::{Pool, block_count, row_block};
use crate::algo::trpo::surrogate::log_probs;
use common::config::Precision;
use common::gaussian::GaussianPolicy;
use common::mlp::{Mlp, Tape};
use faer::{Mat, MatRef};
use std::ops::Range;

/// The reusable scratch of the passes: one block per pool thread.
#[derive(Debug, Clone, Default)]
pub(crate) struct Passes {
    blocks: Vec<Block>,
    /// The value network's parameters in f32 (f32 passes only).
    params32: Vec<f32>,
}

/// One row block's rows, tapes and output.
#[derive(Debug, Clone)]
struct Block {
    rows: Range<usize>,
    /// The value network's passes, in f64 and f32, and the policy's.
    value_tape: Tape<f64>,
    value_tape32: Tape<f32>,
    policy_tape: Tape<f64>,
    /// Its rows in f32 (f32 passes only).
    x32: Mat<f32>,
    out: Vec<f64>,
}

impl Default for Block {
    fn default() -> Self {
        Self {
            rows: 0..0,
            value_tape: Tape::default(),
            value_tape32: Tape::default(),
            policy_tape: Tape::default(),
            x32: Mat::new(),
            out: Vec::new(),
        }
    }
}

impl Passes {
    /// Splits `n` rows into the pool's blocks (kept when the split is unchanged).
    fn split(&mut self, n: usize, pool: &Pool) {
        // the ranges of `row_blocks(n, threads)`, without allocating its vector
        let t = block_count(n, pool.threads());
        if self.blocks.len() != t {
            self.blocks.resize_with(t, Block::default);
        }
        for (s, b) in self.blocks.iter_mut().enumerate() {
            let r = row_block(n, t, s);
            if b.rows != r {
                b.out.resize(r.len(), 0.0);
                b.rows = r;
            }
        }
    }

    /// The blocks' outputs into `out`, in block order.
    fn collect(&self, out: &mut [f64]) {
        for b in &self.blocks {
            out[b.rows.clone()].copy_from_slice(&b.out);
        }
    }

    /// V_φ(x_i) of the scalar network `mlp` at `params` for every row of `x`, into `out`,
    /// its passes in `precision`.
    pub(crate) fn values(
        &mut self,
        pool: &Pool,
        mlp: &Mlp,
        params: &[f64],
        x: MatRef<'_, f64>,
        precision: Precision,
        out: &mut [f64],
    ) {
        assert_eq!(mlp.output_dim(), 1);
        assert_eq!(out.len(), x.nrows());
        if x.nrows() == 0 {
            return;
        }
        self.split(x.nrows(), pool);
        match precision {
            Precision::F64 => pool.run_parts(&mut self.blocks, |b| {
                let rows = x.subrows(b.rows.start, b.rows.len());
                let v = mlp.forward(params, rows, &mut b.value_tape);
                b.out
                    .iter_mut()
                    .zip(v.col(0).iter())
                    .for_each(|(o, &v)| *o = v);
            }),
            Precision::F32 => {
                self.params32.clear();
                self.params32.extend(params.iter().map(|&p| p as f32));
                let p32: &[f32] = &self.params32;
                pool.run_parts(&mut self.blocks, |b| {
                    let (r, d) = (b.rows.clone(), x.ncols());
                    if b.x32.nrows() != r.len() || b.x32.ncols() != d {
                        b.x32 = Mat::zeros(r.len(), d);
                    }
                    for j in 0..d {
                        let src = x.col(j);
                        let dst = b.x32.col_as_slice_mut(j);
                        for (k, i) in r.clone().enumerate() {
                            dst[k] = src[i] as f32;
                        }
                    }
                    let v = mlp.forward(p32, b.x32.as_ref(), &mut b.value_tape32);
                    b.out
                        .iter_mut()
                        .zip(v.col(0).iter())
                        .for_each(|(o, &v)| *o = f64::from(v));
                });
            }
        }
        self.collect(out);
    }

    /// log π(a_i | s_i) of the Gaussian `policy` at `params` for the rows of (`obs`,
    /// `actions`), into `out`, in f64.
    pub(crate) fn log_probs(
        &mut self,
        pool: &Pool,
        policy: &GaussianPolicy,
        params: &[f64],
        obs: MatRef<'_, f64>,
        actions: MatRef<'_, f64>,
        out: &mut [f64],
    ) {
        assert_eq!(out.len(), obs.nrows());
        assert_eq!(actions.nrows(), obs.nrows());
        if obs.nrows() == 0 {
            return;
        }
        self.split(obs.nrows(), pool);
        let (net, log_std) = policy.split(params);
        pool.run_parts(&mut self.blocks, |b| {
            let (s, len) = (b.rows.start, b.rows.len());
            let mean = policy
                .mlp()
                .forward(net, obs.subrows(s, len), &mut b.policy_tape);
            log_probs(mean, log_std, actions.subrows(s, len), &mut b.out);
        });
        self.collect(out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algo::trpo::surrogate::tests::fixture;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A value network with non-trivial parameters and `n` rows of inputs.
    fn value_fixture(n: usize) -> (Mlp, Vec<f64>, Mat<f64>) {
        let mlp = Mlp::new(34, &[128, 128], 1);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut p = mlp.init(&mut rng, 1.0);
        p.iter_mut().for_each(|v| *v += rng.random_range(-0.1..0.1));
        let x = Mat::from_fn(n, 34, |_, _| rng.random_range(-1.0..1.0));
        (mlp, p, x)
    }

    fn serial_values(mlp: &Mlp, p: &[f64], x: MatRef<'_, f64>) -> Vec<f64> {
        let mut tape = Tape::default();
        mlp.forward(p, x, &mut tape)
            .col(0)
            .iter()
            .copied()
            .collect()
    }

    /// In f64 the pooled values are the serial pass's bit for bit, on one thread and on
    /// several: faer's products give a row the same sums whatever rows surround it (for
    /// the paper's value network and these row counts; this test would notice otherwise).
    #[test]
    fn f64_values_on_the_pool_are_the_serial_ones() {
        let (mlp, p, x) = value_fixture(2003);
        let serial = serial_values(&mlp, &p, x.as_ref());
        let mut out = vec![0.0; 2003];
        Passes::default().values(
            &Pool::single(),
            &mlp,
            &p,
            x.as_ref(),
            Precision::F64,
            &mut out,
        );
        assert_eq!(out, serial, "one thread: the serial pass bit for bit");
        for t in [2, 3, 7, 16] {
            let pool = Pool::new(t).unwrap();
            let mut passes = Passes::default();
            let mut a = vec![0.0; 2003];
            passes.values(&pool, &mlp, &p, x.as_ref(), Precision::F64, &mut a);
            let mut b = vec![0.0; 2003];
            passes.values(&pool, &mlp, &p, x.as_ref(), Precision::F64, &mut b);
            assert_eq!(a, b, "{t} threads: deterministic");
            assert_eq!(a, serial, "{t} threads");
        }
    }

    /// In f32 the values agree with the f64 ones to 1e-5 (relative to the values' scale)
    /// on any thread count.
    #[test]
    fn f32_values_follow_the_f64_ones() {
        let (mlp, p, x) = value_fixture(2003);
        let serial = serial_values(&mlp, &p, x.as_ref());
        let scale = serial.iter().map(|v| v.abs()).fold(0.0, f64::max);
        assert!(scale > 0.1);
        for t in [1, 2, 5] {
            let pool = Pool::new(t).unwrap();
            let mut out = vec![0.0; 2003];
            Passes::default().values(&pool, &mlp, &p, x.as_ref(), Precision::F32, &mut out);
            let err = out
                .iter()
                .zip(&serial)
                .map(|(u, v)| (u - v).abs())
                .fold(0.0, f64::max);
            assert!(err < 1e-5 * scale, "{t} threads: {err} vs scale {scale}");
            assert_ne!(out, serial, "{t} threads: f32 changed nothing");
        }
    }

    /// The pooled log-probabilities are the serial ones, bit for bit.
    #[test]
    fn log_probs_on_the_pool_are_the_serial_ones() {
        let f = fixture(11, 301);
        let (net, ls) = f.policy.split(&f.params);
        let mut tape = Tape::default();
        let mean = f.policy.mlp().forward(net, f.obs.as_ref(), &mut tape);
        let mut serial = vec![0.0; 301];
        log_probs(mean, ls, f.actions.as_ref(), &mut serial);
        for t in [1, 2, 4, 9] {
            let pool = Pool::new(t).unwrap();
            let mut out = vec![0.0; 301];
            let (o, a) = (f.obs.as_ref(), f.actions.as_ref());
            Passes::default().log_probs(&pool, &f.policy, &f.params, o, a, &mut out);
            assert_eq!(out, serial, "{t} threads");
        }
    }

    /// Once the blocks have the batch's shape, the passes allocate nothing (one thread:
    /// the counter sees the caller's thread only).
    #[test]
    fn passes_allocate_nothing_once_shaped() {
        use crate::algo::test_support::allocations_in;
        let (mlp, p, x) = value_fixture(64);
        let f = fixture(11, 64);
        let pool = Pool::single();
        let mut passes = Passes::default();
        let mut out = vec![0.0; 64];
        let run = |passes: &mut Passes, out: &mut [f64]| {
            for precision in [Precision::F64, Precision::F32] {
                passes.values(&pool, &mlp, &p, x.as_ref(), precision, out);
            }
            let (o, a) = (f.obs.as_ref(), f.actions.as_ref());
            passes.log_probs(&pool, &f.policy, &f.params, o, a, out);
        };
        run(&mut passes, &mut out);
        let (count, ()) = allocations_in(|| {
            for _ in 0..5 {
                run(&mut passes, &mut out);
            }
        });
        assert_eq!(count, 0);
    }
}
