//! Value function fit (Algorithm 1, line 6): minibatch Adam on the mean squared error
//! (1/n) Σ (V_φ(s_i) − R_i)² against the GAE returns R_i = Â_i + V_old(s_i).

use crate::adam::Adam;
use common::mlp::{Mlp, Tape};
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
pub fn value_loss(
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
pub fn value_loss_and_grad(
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
/// (reshaped only when the row count changes).
fn loss_and_grad_into(
    mlp: &Mlp,
    params: &[f64],
    x: MatRef<'_, f64>,
    targets: &[f64],
    tape: &mut Tape,
    d: &mut Mat<f64>,
    grad: &mut [f64],
) -> f64 {
    assert_eq!(mlp.output_dim(), 1);
    let n = targets.len();
    let v = mlp.forward(params, x, tape);
    let col = v.col(0);
    if d.nrows() != n || d.ncols() != 1 {
        *d = Mat::zeros(n, 1);
    }
    let dcol = d.col_as_slice_mut(0);
    let mut loss = 0.0;
    for i in 0..n {
        let e = col[i] - targets[i];
        loss += e * e;
        dcol[i] = 2.0 * e / n as f64;
    }
    mlp.backward(params, tape, d.as_ref(), grad);
    loss / n as f64
}

/// Gathered minibatch rows, targets, output cotangent and tape, reused across steps.
struct MinibatchBuffers {
    x: Mat<f64>,
    t: Vec<f64>,
    d: Mat<f64>,
    tape: Tape,
}

impl MinibatchBuffers {
    fn new() -> Self {
        Self {
            x: Mat::new(),
            t: Vec::new(),
            d: Mat::new(),
            tape: Tape::default(),
        }
    }
}

/// `epochs` passes over a fresh shuffle (from `rng`) in minibatches of `minibatch` rows
/// (the last one may be smaller), one Adam step each.
#[allow(clippy::too_many_arguments)]
pub fn fit_value<R: Rng + ?Sized>(
    mlp: &Mlp,
    params: &mut [f64],
    adam: &mut Adam,
    obs: MatRef<'_, f64>,
    targets: &[f64],
    epochs: usize,
    minibatch: usize,
    rng: &mut R,
) -> ValueFitStats {
    let mut tape = Tape::default();
    let v = mlp.forward(params, obs, &mut tape);
    let before: Vec<f64> = v.col(0).iter().copied().collect();
    fit_value_from(
        mlp, params, adam, obs, targets, &before, epochs, minibatch, rng,
    )
}

/// [`fit_value`] when V_φ(obs) at the current `params` is already known (`values_before`,
/// e.g. from GAE): saves the forward pass for `loss_before`, same result bit for bit.
#[allow(clippy::too_many_arguments)]
pub fn fit_value_from<R: Rng + ?Sized>(
    mlp: &Mlp,
    params: &mut [f64],
    adam: &mut Adam,
    obs: MatRef<'_, f64>,
    targets: &[f64],
    values_before: &[f64],
    epochs: usize,
    minibatch: usize,
    rng: &mut R,
) -> ValueFitStats {
    let n = obs.nrows();
    assert_eq!(targets.len(), n);
    assert_eq!(values_before.len(), n);
    assert!(minibatch > 0);
    let mut tape = Tape::default();
    let loss_before = values_before
        .iter()
        .zip(targets)
        .map(|(v, t)| (v - t).powi(2))
        .sum::<f64>()
        / n as f64;
    let mut idx: Vec<usize> = (0..n).collect();
    let mut grad = vec![0.0; mlp.num_params()];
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
            let st = fit_value(&mlp, &mut p, &mut adam, x.as_ref(), &t, 30, 32, &mut r);
            (p, st)
        };
        let (pa, sa) = run();
        let (pb, sb) = run();
        assert_eq!(pa, pb);
        assert_eq!(sa, sb);
        assert_eq!(sa.minibatch_steps, 30 * 8);
        assert!(sa.loss_after < 0.05 * sa.loss_before, "{sa:?}");
    }
}
