//! Value function fit (Algorithm 1, line 6): minibatch Adam on the mean squared error
//! (1/n) Σ (V_φ(s_i) − R_i)² against the GAE returns R_i = Â_i + V_old(s_i).

use crate::algo::adam::{Adam, Adam32};
use crate::algo::passes::Passes;
use crate::algo::trpo::shards::{Pool, row_blocks};
use common::config::ValueConfig;
use common::mlp::{Mlp, Real, Tape};
use faer::{Mat, MatRef};
use rand::Rng;
use rand::seq::SliceRandom;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ValueFitStats {
    /// MSE over the whole batch before and after the fit.
    pub loss_before: f64,
    pub loss_after: f64,
    pub minibatch_steps: usize,
}

impl ValueFitStats {
    /// Stands in for the stats of a fit that has not finished (NaN losses, no steps).
    pub fn pending() -> Self {
        Self {
            loss_before: f64::NAN,
            loss_after: f64::NAN,
            minibatch_steps: 0,
        }
    }
}

/// Mean squared error of the scalar network `mlp` on (x, targets).
#[cfg(test)]
pub(crate) fn value_loss(
    mlp: &Mlp,
    params: &[f64],
    x: MatRef<'_, f64>,
    targets: &[f64],
    tape: &mut Tape,
) -> f64 {
    let v = mlp.forward(params, x, tape);
    let n = targets.len();
    assert_eq!(v.nrows(), n);
    let col = v.col(0);
    (0..n).map(|i| (col[i] - targets[i]).powi(2)).sum::<f64>() / n as f64
}

/// [`value_loss`] with the forward pass on the row blocks of `pool`, in `precision` (the
/// squared errors summed in f64, in row order). In f64 it is [`value_loss`] bit for bit
/// on any thread count; it is the fit's closing diagnostic, a whole-batch pass that took
/// a third of the fixed-steps fit at B = 12800 on one thread.
fn value_loss_on_pool(
    mlp: &Mlp,
    params: &[f64],
    x: MatRef<'_, f64>,
    targets: &[f64],
    precision: Precision,
    pool: &Pool,
) -> f64 {
    let n = targets.len();
    let mut v = vec![0.0; n];
    Passes::default().values(pool, mlp, params, x, precision, &mut v);
    v.iter()
        .zip(targets)
        .map(|(v, t)| (v - t).powi(2))
        .sum::<f64>()
        / n as f64
}

/// MSE and its gradient (∂/∂V_i = 2 (V_i − R_i) / n, backpropagated) into `grad`.
#[cfg(test)]
pub(crate) fn value_loss_and_grad(
    mlp: &Mlp,
    params: &[f64],
    x: MatRef<'_, f64>,
    targets: &[f64],
    tape: &mut Tape,
    grad: &mut [f64],
) -> f64 {
    let mut d = Mat::new();
    loss_and_grad_into(mlp, params, x, targets, tape, &mut d, grad)
}

/// [`value_loss_and_grad`] with the output cotangent in a caller-owned buffer `d`
/// (reshaped only when the row count changes), in f64 or f32.
fn loss_and_grad_into<T: Real>(
    mlp: &Mlp,
    params: &[T],
    x: MatRef<'_, T>,
    targets: &[T],
    tape: &mut Tape<T>,
    d: &mut Mat<T>,
    grad: &mut [T],
) -> T {
    let n = targets.len();
    loss_and_grad_part(mlp, params, x, targets, n, tape, d, grad)
}

/// The part of rows (x, targets) in the MSE of a minibatch of `of` rows and in its
/// gradient: Σ_rows (V_i − R_i)² / `of` and its gradient into `grad`; the parts of row
/// blocks add up to [`loss_and_grad_into`] of the whole minibatch.
#[allow(clippy::too_many_arguments)]
fn loss_and_grad_part<T: Real>(
    mlp: &Mlp,
    params: &[T],
    x: MatRef<'_, T>,
    targets: &[T],
    of: usize,
    tape: &mut Tape<T>,
    d: &mut Mat<T>,
    grad: &mut [T],
) -> T {
    assert_eq!(mlp.output_dim(), 1);
    let n = targets.len();
    let v = mlp.forward(params, x, tape);
    let col = v.col(0);
    if d.nrows() != n || d.ncols() != 1 {
        *d = Mat::zeros(n, 1);
    }
    let dcol = d.col_as_slice_mut(0);
    let (two, nf) = (T::from_f64(2.0), T::from_f64(of as f64));
    let mut loss = T::ZERO;
    for i in 0..n {
        let e = col[i] - targets[i];
        loss += e * e;
        dcol[i] = two * e / nf;
    }
    mlp.backward(params, tape, d.as_ref(), grad);
    loss / nf
}

/// Gathered minibatch rows, targets, output cotangent and tape, reused across steps.
struct MinibatchBuffers<T> {
    x: Mat<T>,
    t: Vec<T>,
    d: Mat<T>,
    tape: Tape<T>,
}

impl<T: Real> MinibatchBuffers<T> {
    /// Copies the rows `rows` of (obs, targets) into `x` and `t` (reshaped only when the row
    /// count changes).
    fn gather(&mut self, obs: MatRef<'_, T>, targets: &[T], rows: &[usize]) {
        let d = obs.ncols();
        if self.x.nrows() != rows.len() || self.x.ncols() != d {
            self.x = Mat::zeros(rows.len(), d);
        }
        for j in 0..d {
            let src = obs.col(j);
            let dst = self.x.col_as_slice_mut(j);
            for (r, &i) in rows.iter().enumerate() {
                dst[r] = src[i];
            }
        }
        self.t.clear();
        self.t.extend(rows.iter().map(|&i| targets[i]));
    }

    fn new() -> Self {
        Self {
            x: Mat::new(),
            t: Vec::new(),
            d: Mat::new(),
            tape: Tape::default(),
        }
    }
}

/// Adam in the precision of the fit.
trait Step<T> {
    fn step(&mut self, params: &mut [T], grad: &[T]);
}

impl Step<f64> for Adam {
    fn step(&mut self, params: &mut [f64], grad: &[f64]) {
        Adam::step(self, params, grad)
    }
}

impl Step<f32> for Adam32 {
    fn step(&mut self, params: &mut [f32], grad: &[f32]) {
        Adam32::step(self, params, grad)
    }
}

/// The minibatch loop of [`fit_value_from`] in the float type `T`; returns the steps taken.
#[allow(clippy::too_many_arguments)]
fn minibatch_loop<T: Real, R: Rng + ?Sized>(
    mlp: &Mlp,
    params: &mut [T],
    adam: &mut impl Step<T>,
    obs: MatRef<'_, T>,
    targets: &[T],
    epochs: usize,
    minibatch: usize,
    rng: &mut R,
) -> usize {
    let n = obs.nrows();
    let mut idx: Vec<usize> = (0..n).collect();
    let mut grad = vec![T::ZERO; mlp.num_params()];
    let mut steps = 0;
    // Two sets of buffers, one for the full minibatches and one for the shorter last one,
    // so that no step reallocates (a tape reshapes whenever its row count changes).
    let mut bufs = [MinibatchBuffers::new(), MinibatchBuffers::new()];
    for _ in 0..epochs {
        idx.shuffle(rng);
        for chunk in idx.chunks(minibatch) {
            let b = &mut bufs[usize::from(chunk.len() != minibatch)];
            b.gather(obs, targets, chunk);
            loss_and_grad_into(
                mlp,
                params,
                b.x.as_ref(),
                &b.t,
                &mut b.tape,
                &mut b.d,
                &mut grad,
            );
            adam.step(params, &grad);
            steps += 1;
        }
    }
    steps
}

/// One row block of a minibatch in the fixed-steps schedule: its gathered rows, targets,
/// cotangent, tape and partial gradient.
struct Block<T> {
    bufs: MinibatchBuffers<T>,
    grad: Vec<T>,
}

/// The fixed-steps schedule ([`Schedule::steps`]) in the float type `T`: `steps` Adam steps,
/// each on `m` rows taken in order from a fresh shuffle of the batch (reshuffled from `rng`
/// when fewer than `m` rows are left of it). Each step's gradient is the sum, in block
/// order, of the parts of the pool's row blocks of the minibatch, so the result is
/// deterministic for a seed and a thread count. Nothing is allocated inside the loop.
#[allow(clippy::too_many_arguments)]
fn fixed_steps_loop<T: Real, R: Rng + ?Sized>(
    mlp: &Mlp,
    params: &mut [T],
    adam: &mut impl Step<T>,
    obs: MatRef<'_, T>,
    targets: &[T],
    steps: usize,
    m: usize,
    pool: &Pool,
    rng: &mut R,
) -> usize {
    let n = obs.nrows();
    let d = obs.ncols();
    let np = mlp.num_params();
    let m = m.clamp(1, n);
    let ranges = row_blocks(m, pool.threads());
    let mut blocks: Vec<Block<T>> = ranges
        .iter()
        .map(|r| {
            let mut bufs = MinibatchBuffers::new();
            bufs.x = Mat::zeros(r.len(), d);
            bufs.t = vec![T::ZERO; r.len()];
            Block {
                bufs,
                grad: vec![T::ZERO; np],
            }
        })
        .collect();
    let mut idx: Vec<usize> = (0..n).collect();
    let mut pos = n;
    let mut grad = vec![T::ZERO; np];
    for _ in 0..steps {
        if pos + m > n {
            idx.shuffle(rng);
            pos = 0;
        }
        let rows = &idx[pos..pos + m];
        pos += m;
        for (b, r) in blocks.iter_mut().zip(&ranges) {
            b.bufs.gather(obs, targets, &rows[r.clone()]);
        }
        let p: &[T] = params;
        pool.run_parts(&mut blocks, |b| {
            let MinibatchBuffers { x, t, d, tape } = &mut b.bufs;
            loss_and_grad_part(mlp, p, x.as_ref(), t, m, tape, d, &mut b.grad);
        });
        grad.copy_from_slice(&blocks[0].grad);
        for b in &blocks[1..] {
            grad.iter_mut().zip(&b.grad).for_each(|(g, &x)| *g += x);
        }
        adam.step(params, &grad);
    }
    steps
}

/// `epochs` passes over a fresh shuffle (from `rng`) in minibatches of `minibatch` rows
/// (the last one may be smaller), one Adam step each.
#[allow(clippy::too_many_arguments)]
pub(crate) fn fit_value<R: Rng + ?Sized>(
    mlp: &Mlp,
    params: &mut [f64],
    adam: &mut Adam,
    obs: MatRef<'_, f64>,
    targets: &[f64],
    sched: Schedule,
    rng: &mut R,
) -> ValueFitStats {
    let mut tape = Tape::default();
    let v = mlp.forward(params, obs, &mut tape);
    let before: Vec<f64> = v.col(0).iter().copied().collect();
    fit_value_from(mlp, params, adam, obs, targets, &before, sched, rng)
}

/// The float type of the minibatch steps (`learner.value_fit_precision`): f64, or f32 for
/// parameters, moments and products (about twice the speed); the fitted parameters are
/// stored in f64 again (exactly); the loss after the fit comes from an f32 pass on the pool
/// (the squared errors summed in f64).
pub(crate) use common::config::Precision;

/// How the fit steps, in `precision`: without `steps`, `epochs` passes of minibatches of
/// `minibatch` rows; with `steps`, that many Adam steps on minibatches of
/// [`Schedule::minibatch_rows`] rows, whose gradients are summed over the row blocks of
/// `pool`.
#[derive(Debug, Clone)]
pub struct Schedule {
    pub epochs: usize,
    pub minibatch: usize,
    pub precision: Precision,
    pub steps: Option<usize>,
    pub minibatch_fraction: f64,
    pub pool: Pool,
}

impl Schedule {
    /// The paper configs' schedule: `epochs` × minibatches of `minibatch` rows, one thread.
    #[cfg(test)]
    pub fn epochs(epochs: usize, minibatch: usize, precision: Precision) -> Self {
        Self {
            epochs,
            minibatch,
            precision,
            steps: None,
            minibatch_fraction: 0.0,
            pool: Pool::single(),
        }
    }

    /// The schedule `cfg` gives, with the minibatch gradients of the fixed-steps schedule
    /// spread over `pool`.
    pub fn from_config(cfg: &ValueConfig, precision: Precision, pool: Pool) -> Self {
        Self {
            epochs: cfg.epochs,
            minibatch: cfg.minibatch,
            precision,
            steps: cfg.steps,
            minibatch_fraction: cfg.minibatch_fraction,
            pool,
        }
    }

    /// Rows of a minibatch of the fixed-steps schedule for a batch of `n`:
    /// max(`minibatch`, ⌈`minibatch_fraction` · n⌉), at most n.
    pub fn minibatch_rows(&self, n: usize) -> usize {
        let grown = (self.minibatch_fraction * n as f64).ceil() as usize;
        self.minibatch.max(grown).min(n).max(1)
    }
}

/// [`fit_value`] when V_φ(obs) at the current `params` is already known (`values_before`,
/// e.g. from GAE): saves the forward pass for `loss_before`, same result bit for bit.
#[allow(clippy::too_many_arguments)]
pub(crate) fn fit_value_from<R: Rng + ?Sized>(
    mlp: &Mlp,
    params: &mut [f64],
    adam: &mut Adam,
    obs: MatRef<'_, f64>,
    targets: &[f64],
    values_before: &[f64],
    sched: Schedule,
    rng: &mut R,
) -> ValueFitStats {
    let n = obs.nrows();
    assert_eq!(targets.len(), n);
    assert_eq!(values_before.len(), n);
    assert!(sched.minibatch > 0);
    let loss_before = values_before
        .iter()
        .zip(targets)
        .map(|(v, t)| (v - t).powi(2))
        .sum::<f64>()
        / n as f64;
    let (epochs, minibatch) = (sched.epochs, sched.minibatch);
    let m = sched.minibatch_rows(n);
    let pool = &sched.pool;
    let steps = match (sched.precision, sched.steps) {
        (Precision::F64, None) => {
            minibatch_loop(mlp, params, adam, obs, targets, epochs, minibatch, rng)
        }
        (Precision::F64, Some(s)) => {
            fixed_steps_loop(mlp, params, adam, obs, targets, s, m, pool, rng)
        }
        (Precision::F32, _) => {
            let mut p: Vec<f32> = params.iter().map(|&x| x as f32).collect();
            let x = Mat::<f32>::from_fn(n, obs.ncols(), |i, j| obs[(i, j)] as f32);
            let t: Vec<f32> = targets.iter().map(|&x| x as f32).collect();
            let mut a = adam.to_f32();
            let (xr, a32) = (x.as_ref(), &mut a);
            let steps = match sched.steps {
                None => minibatch_loop(mlp, &mut p, a32, xr, &t, epochs, minibatch, rng),
                Some(s) => fixed_steps_loop(mlp, &mut p, a32, xr, &t, s, m, pool, rng),
            };
            params.iter_mut().zip(&p).for_each(|(d, &s)| *d = s as f64);
            adam.set_from_f32(&a);
            steps
        }
    };
    let loss_after = value_loss_on_pool(mlp, params, obs, targets, sched.precision, pool);
    ValueFitStats {
        loss_before,
        loss_after,
        minibatch_steps: steps,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn gradient_matches_central_finite_differences() {
        let mlp = Mlp::new(3, &[7, 5], 1);
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let mut p = mlp.init(&mut rng, 1.0);
        for v in p.iter_mut() {
            *v += rng.random_range(-0.2..0.2);
        }
        let x = Mat::from_fn(10, 3, |_, _| rng.random_range(-1.0..1.0));
        let t: Vec<f64> = (0..10).map(|_| rng.random_range(-2.0..2.0)).collect();
        let mut tape = Tape::default();
        let mut g = vec![0.0; p.len()];
        value_loss_and_grad(&mlp, &p, x.as_ref(), &t, &mut tape, &mut g);
        let eps = 1e-6;
        for k in 0..p.len() {
            let o = p[k];
            p[k] = o + eps;
            let lp = value_loss(&mlp, &p, x.as_ref(), &t, &mut tape);
            p[k] = o - eps;
            let lm = value_loss(&mlp, &p, x.as_ref(), &t, &mut tape);
            p[k] = o;
            let fd = (lp - lm) / (2.0 * eps);
            assert!(
                (fd - g[k]).abs() < 1e-6 * (1.0 + fd.abs()),
                "param {k}: {fd} vs {}",
                g[k]
            );
        }
    }

    #[test]
    fn the_closing_loss_on_the_pool_is_the_serial_one() {
        let mlp = Mlp::new(5, &[16, 16], 1);
        let mut rng = ChaCha8Rng::seed_from_u64(24);
        let p = mlp.init(&mut rng, 1.0);
        let x = Mat::from_fn(301, 5, |_, _| rng.random_range(-1.0..1.0));
        let t: Vec<f64> = (0..301).map(|_| rng.random_range(-2.0..2.0)).collect();
        let serial = value_loss(&mlp, &p, x.as_ref(), &t, &mut Tape::default());
        for threads in [1, 2, 3, 5] {
            let pool = Pool::new(threads).unwrap();
            let on = |prec| value_loss_on_pool(&mlp, &p, x.as_ref(), &t, prec, &pool);
            assert_eq!(
                on(Precision::F64).to_bits(),
                serial.to_bits(),
                "{threads} threads"
            );
            let f32_loss = on(Precision::F32);
            assert!(
                (f32_loss - serial).abs() < 1e-5 * serial,
                "{threads} threads: {f32_loss} vs {serial}"
            );
        }
    }

    #[test]
    fn fit_reduces_the_loss_on_a_smooth_target_deterministically() {
        let mlp = Mlp::new(2, &[32, 32], 1);
        let mut rng = ChaCha8Rng::seed_from_u64(22);
        let p0 = mlp.init(&mut rng, 1.0);
        let x = Mat::from_fn(256, 2, |_, _| rng.random_range(-1.0..1.0));
        let t: Vec<f64> = (0..256)
            .map(|i| 3.0 + x[(i, 0)] - 2.0 * x[(i, 1)] * x[(i, 1)])
            .collect();
        let run = || {
            let mut p = p0.clone();
            let mut adam = Adam::new(p.len(), 3e-3);
            let mut r = ChaCha8Rng::seed_from_u64(5);
            let sched = Schedule::epochs(30, 32, Precision::F64);
            let st = fit_value(&mlp, &mut p, &mut adam, x.as_ref(), &t, sched, &mut r);
            (p, st)
        };
        let (pa, sa) = run();
        let (pb, sb) = run();
        assert_eq!(pa, pb);
        assert_eq!(sa, sb);
        assert_eq!(sa.minibatch_steps, 30 * 8);
        assert!(sa.loss_after < 0.05 * sa.loss_before, "{sa:?}");
    }

    /// The f32 fit takes the same minibatch steps (same shuffles) and lands where the f64 fit
    /// does, up to f32 rounding; its parameters and moments come back exactly representable.
    #[test]
    fn f32_fit_follows_the_f64_fit() {
        let mlp = Mlp::new(2, &[32, 32], 1);
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        let p0 = mlp.init(&mut rng, 1.0);
        let x = Mat::from_fn(256, 2, |_, _| rng.random_range(-1.0..1.0));
        let t: Vec<f64> = (0..256)
            .map(|i| 3.0 + x[(i, 0)] - 2.0 * x[(i, 1)] * x[(i, 1)])
            .collect();
        let run = |precision| {
            let mut p = p0.clone();
            let mut adam = Adam::new(p.len(), 3e-3);
            let mut r = ChaCha8Rng::seed_from_u64(6);
            let sched = Schedule::epochs(30, 32, precision);
            let st = fit_value(&mlp, &mut p, &mut adam, x.as_ref(), &t, sched, &mut r);
            (p, adam, st, r)
        };
        let (p64, a64, s64, r64) = run(Precision::F64);
        let (p32, a32, s32, r32) = run(Precision::F32);
        assert_eq!(s64.minibatch_steps, s32.minibatch_steps);
        assert_eq!(s64.loss_before, s32.loss_before);
        assert_eq!(r64, r32, "the same shuffles");
        assert_eq!(a64.t, a32.t);
        assert!(s32.loss_after < 0.05 * s32.loss_before, "{s32:?}");
        assert!(
            (s32.loss_after - s64.loss_after).abs() < 0.1 * s64.loss_after + 1e-3,
            "{s32:?} vs {s64:?}"
        );
        assert!(p32.iter().all(|&v| v == (v as f32) as f64));
        let dist = p32
            .iter()
            .zip(&p64)
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>()
            .sqrt();
        let norm = p64.iter().map(|v| v * v).sum::<f64>().sqrt();
        assert!(dist < 1e-3 * norm, "parameters {dist} apart (norm {norm})");
    }

    fn fixed_steps_fit(
        threads: usize,
        precision: Precision,
    ) -> (Vec<f64>, ValueFitStats, ChaCha8Rng) {
        let mlp = Mlp::new(2, &[32, 32], 1);
        let mut rng = ChaCha8Rng::seed_from_u64(24);
        let p0 = mlp.init(&mut rng, 1.0);
        let x = Mat::from_fn(300, 2, |_, _| rng.random_range(-1.0..1.0));
        let t: Vec<f64> = (0..300)
            .map(|i| 3.0 + x[(i, 0)] - 2.0 * x[(i, 1)] * x[(i, 1)])
            .collect();
        let mut p = p0.clone();
        let mut adam = Adam::new(p.len(), 3e-3);
        let mut r = ChaCha8Rng::seed_from_u64(7);
        let mut sched = Schedule::epochs(1, 16, precision);
        sched.steps = Some(200);
        sched.minibatch_fraction = 0.1;
        sched.pool = Pool::new(threads).unwrap();
        let st = fit_value(&mlp, &mut p, &mut adam, x.as_ref(), &t, sched, &mut r);
        (p, st, r)
    }

    /// The fixed-steps schedule takes exactly its steps, on minibatches that grow with the
    /// batch, fits the target, and sums the blocks' gradients so that the same thread count
    /// gives the same bits and another thread count the same fit up to rounding.
    #[test]
    fn fixed_steps_fit_is_deterministic_per_thread_count_and_fits() {
        let (p1, s1, r1) = fixed_steps_fit(1, Precision::F64);
        let (p1b, s1b, _) = fixed_steps_fit(1, Precision::F64);
        let (p3, s3, r3) = fixed_steps_fit(3, Precision::F64);
        let (p3b, _, _) = fixed_steps_fit(3, Precision::F64);
        assert_eq!((&p1, &s1), (&p1b, &s1b));
        assert_eq!(p3, p3b);
        assert_eq!(s1.minibatch_steps, 200);
        assert_eq!(r1, r3, "the same shuffles for any thread count");
        assert!(s1.loss_after < 0.05 * s1.loss_before, "{s1:?}");
        let gap = p1
            .iter()
            .zip(&p3)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(gap < 1e-9, "1 and 3 threads {gap} apart");
        assert!((s1.loss_after - s3.loss_after).abs() < 1e-9);
        let (_, s32, _) = fixed_steps_fit(2, Precision::F32);
        assert_eq!(s32.minibatch_steps, 200);
        assert!((s32.loss_after - s1.loss_after).abs() < 0.1 * s1.loss_after + 1e-3);
    }

    #[test]
    fn minibatch_grows_with_the_batch_above_its_floor() {
        let mut s = Schedule::epochs(1, 64, Precision::F64);
        s.steps = Some(375);
        s.minibatch_fraction = 0.02;
        assert_eq!(s.minibatch_rows(800), 64);
        assert_eq!(s.minibatch_rows(6400), 128);
        assert_eq!(s.minibatch_rows(12800), 256);
        assert_eq!(s.minibatch_rows(40), 40, "never more than the batch");
    }

    /// The fixed-steps loop allocates nothing per step: 120 steps allocate as often as 30,
    /// in f64 and in f32.
    #[test]
    fn fixed_steps_loop_allocates_nothing_per_step() {
        use crate::algo::test_support::allocations_in;
        let mlp = Mlp::new(34, &[128, 128], 1);
        let mut rng = ChaCha8Rng::seed_from_u64(25);
        let p0 = mlp.init(&mut rng, 1.0);
        let x = Mat::from_fn(800, 34, |_, _| rng.random_range(-1.0..1.0));
        let t: Vec<f64> = (0..800).map(|i| x[(i, 0)]).collect();
        let x32 = Mat::<f32>::from_fn(800, 34, |i, j| x[(i, j)] as f32);
        let t32: Vec<f32> = t.iter().map(|&v| v as f32).collect();
        let pool = Pool::single();
        let count64 = |steps: usize| {
            let mut p = p0.clone();
            let mut adam = Adam::new(p.len(), 1e-3);
            let mut r = ChaCha8Rng::seed_from_u64(8);
            allocations_in(|| {
                fixed_steps_loop(
                    &mlp,
                    &mut p,
                    &mut adam,
                    x.as_ref(),
                    &t,
                    steps,
                    64,
                    &pool,
                    &mut r,
                )
            })
            .0
        };
        let count32 = |steps: usize| {
            let mut p: Vec<f32> = p0.iter().map(|&v| v as f32).collect();
            let mut adam = Adam::new(p.len(), 1e-3).to_f32();
            let mut r = ChaCha8Rng::seed_from_u64(8);
            allocations_in(|| {
                fixed_steps_loop(
                    &mlp,
                    &mut p,
                    &mut adam,
                    x32.as_ref(),
                    &t32,
                    steps,
                    64,
                    &pool,
                    &mut r,
                )
            })
            .0
        };
        // (the first steps may warm up buffers of the matrix products once)
        let c64: Vec<usize> = [3, 13, 30, 60, 120].iter().map(|&n| count64(n)).collect();
        let c32: Vec<usize> = [3, 13, 30, 60, 120].iter().map(|&n| count32(n)).collect();
        assert_eq!(
            c64[2], c64[4],
            "f64: allocations grow with the steps: {c64:?}"
        );
        assert_eq!(
            c32[2], c32[4],
            "f32: allocations grow with the steps: {c32:?}"
        );
        assert!(
            c64[4] <= c64[0] + 2 && c32[4] <= c32[0] + 2,
            "{c64:?} {c32:?}"
        );
    }
}
