//! Value function fit (Algorithm 1, line 6): minibatch Adam on the mean squared error
//! (1/n) Σ (V_φ(s_i) − R_i)² against the GAE returns R_i = Â_i + V_old(s_i).

use crate::algo::adam::{Adam, Adam32};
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
    assert_eq!(mlp.output_dim(), 1);
    let n = targets.len();
    let v = mlp.forward(params, x, tape);
    let col = v.col(0);
    if d.nrows() != n || d.ncols() != 1 {
        *d = Mat::zeros(n, 1);
    }
    let dcol = d.col_as_slice_mut(0);
    let (two, nf) = (T::from_f64(2.0), T::from_f64(n as f64));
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
    let d = obs.ncols();
    // Two sets of buffers, one for the full minibatches and one for the shorter last one,
    // so that no step reallocates (a tape reshapes whenever its row count changes).
    let mut bufs = [MinibatchBuffers::new(), MinibatchBuffers::new()];
    for _ in 0..epochs {
        idx.shuffle(rng);
        for chunk in idx.chunks(minibatch) {
            let b = &mut bufs[usize::from(chunk.len() != minibatch)];
            if b.x.nrows() != chunk.len() || b.x.ncols() != d {
                b.x = Mat::zeros(chunk.len(), d);
            }
            for j in 0..d {
                let src = obs.col(j);
                let dst = b.x.col_as_slice_mut(j);
                for (r, &i) in chunk.iter().enumerate() {
                    dst[r] = src[i];
                }
            }
            b.t.clear();
            b.t.extend(chunk.iter().map(|&i| targets[i]));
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
/// stored in f64 again (exactly) and the losses computed in f64.
pub(crate) use common::config::Precision;

/// How the fit steps: `epochs` passes of minibatches of `minibatch` rows, in `precision`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Schedule {
    pub epochs: usize,
    pub minibatch: usize,
    pub precision: Precision,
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
    let steps = match sched.precision {
        Precision::F64 => minibatch_loop(mlp, params, adam, obs, targets, epochs, minibatch, rng),
        Precision::F32 => {
            let mut p: Vec<f32> = params.iter().map(|&x| x as f32).collect();
            let x = Mat::<f32>::from_fn(n, obs.ncols(), |i, j| obs[(i, j)] as f32);
            let t: Vec<f32> = targets.iter().map(|&x| x as f32).collect();
            let mut a = adam.to_f32();
            let steps = minibatch_loop(mlp, &mut p, &mut a, x.as_ref(), &t, epochs, minibatch, rng);
            params.iter_mut().zip(&p).for_each(|(d, &s)| *d = s as f64);
            adam.set_from_f32(&a);
            steps
        }
    };
    let mut tape = Tape::default();
    let loss_after = value_loss(mlp, params, obs, targets, &mut tape);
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
            let sched = Schedule {
                epochs: 30,
                minibatch: 32,
                precision: Precision::F64,
            };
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
            let sched = Schedule {
                epochs: 30,
                minibatch: 32,
                precision,
            };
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
}
