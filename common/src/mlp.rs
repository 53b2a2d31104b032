//! Multilayer perceptron: ReLU hidden layers, linear output, all parameters in one flat vector.
//!
//! # Parameter layout
//!
//! For layer `l` with `fan_in = sizes[l]` inputs and `fan_out = sizes[l + 1]` outputs the
//! flat vector holds, layer after layer, first the weight matrix `W_l` as a **column-major
//! `fan_in × fan_out` matrix** (entry `W_l[i, j]` at `offset_l + i + j * fan_in`, so column
//! `j` is the contiguous weight vector of output unit `j`), then the bias `b_l`
//! (`fan_out` entries). A batch `X` (rows = samples) maps to `X W_l + 1 b_lᵀ`, followed by
//! ReLU on every layer except the last.
//!
//! Batched passes ([`Mlp::forward`], [`Mlp::backward`], [`Mlp::jvp`]) run on faer matrices
//! with one matrix product per layer and direction; [`Mlp::forward_single`] is the
//! allocation-free single-state pass used by the actors.

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatMut, MatRef, Par};
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::ops::Range;

/// The float types the batched passes run in: f64 everywhere, f32 for the value fit when
/// `value.precision = "f32"`.
pub trait Real:
    faer::traits::RealField
    + Copy
    + PartialOrd
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Div<Output = Self>
    + std::ops::AddAssign
    + std::ops::SubAssign
    + std::iter::Sum
    + Send
    + Sync
    + 'static
{
    const ZERO: Self;
    const ONE: Self;
    fn relu(self) -> Self;
    fn sqrt(self) -> Self;
    fn from_f64(x: f64) -> Self;
    fn to_f64(self) -> f64;
}

impl Real for f64 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    fn relu(self) -> Self {
        self.max(0.0)
    }
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    fn from_f64(x: f64) -> Self {
        x
    }
    fn to_f64(self) -> f64 {
        self
    }
}

impl Real for f32 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    fn relu(self) -> Self {
        self.max(0.0)
    }
    fn sqrt(self) -> Self {
        f32::sqrt(self)
    }
    fn from_f64(x: f64) -> Self {
        x as f32
    }
    fn to_f64(self) -> f64 {
        self as f64
    }
}

/// Architecture of an MLP (layer sizes only; parameters live in a separate `&[f64]`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Mlp {
    sizes: Vec<usize>,
}

/// Preallocated buffers for [`Mlp::forward_single`].
#[derive(Debug, Clone)]
pub struct Workspace {
    a: Vec<f64>,
    b: Vec<f64>,
}

/// Activations of a batched forward pass plus scratch for the backward and
/// forward-mode passes. Reused between calls; reallocates only when the batch size changes.
#[derive(Debug, Clone)]
pub struct Tape<T = f64> {
    /// `acts[0]` is the input, `acts[l + 1]` the output of layer `l` (post-ReLU if hidden).
    acts: Vec<Mat<T>>,
    /// Backward scratch: cotangents of the hidden activations.
    delta: Vec<Mat<T>>,
    /// Forward-mode scratch: tangents of `acts[1..]`.
    tan: Vec<Mat<T>>,
}

impl<T> Default for Tape<T> {
    fn default() -> Self {
        Self {
            acts: Vec::new(),
            delta: Vec::new(),
            tan: Vec::new(),
        }
    }
}

fn ensure_shape<T: Real>(m: &mut Mat<T>, rows: usize, cols: usize) {
    if m.nrows() != rows || m.ncols() != cols {
        *m = Mat::zeros(rows, cols);
    }
}

fn add_bias<T: Real>(m: &mut Mat<T>, bias: &[T], relu: bool) {
    for (j, &bj) in bias.iter().enumerate() {
        let col = m.col_as_slice_mut(j);
        if relu {
            col.iter_mut().for_each(|v| *v = (*v + bj).relu());
        } else {
            col.iter_mut().for_each(|v| *v += bj);
        }
    }
}

/// Zero the entries of `m` where the ReLU output `act` is not positive (ReLU′(0) = 0).
/// Branch-free so that it vectorizes (a data-dependent branch here cost as much as the
/// matrix products at the paper's sizes).
fn relu_mask<T: Real>(m: &mut Mat<T>, act: &Mat<T>) {
    for j in 0..m.ncols() {
        let a = act.col_as_slice(j);
        m.col_as_slice_mut(j)
            .iter_mut()
            .zip(a)
            .for_each(|(d, &y)| *d = if y > T::ZERO { *d } else { T::ZERO });
    }
}

/// Σ x with 8 independent partial sums (vectorizable; a fixed order, so deterministic).
fn sum<T: Real>(x: &[T]) -> T {
    let mut acc = [T::ZERO; 8];
    let chunks = x.chunks_exact(8);
    let rest: T = chunks.remainder().iter().copied().sum();
    for c in chunks {
        for (a, &v) in acc.iter_mut().zip(c) {
            *a += v;
        }
    }
    acc.iter().copied().sum::<T>() + rest
}

/// `cols` orthonormal columns of length `rows` (column-major), from a standard Gaussian
/// matrix by modified Gram–Schmidt, applied twice for accuracy.
fn orthonormal_columns<R: Rng + ?Sized>(rng: &mut R, rows: usize, cols: usize) -> Vec<f64> {
    assert!(rows >= cols);
    let mut q: Vec<f64> = (0..rows * cols)
        .map(|_| rng.sample::<f64, _>(rand_distr::StandardNormal))
        .collect();
    for j in 0..cols {
        for _ in 0..2 {
            for k in 0..j {
                let (done, cur) = q.split_at_mut(j * rows);
                let qk = &done[k * rows..(k + 1) * rows];
                let qj = &mut cur[..rows];
                let d: f64 = qk.iter().zip(qj.iter()).map(|(a, b)| a * b).sum();
                qj.iter_mut().zip(qk).for_each(|(b, a)| *b -= d * a);
            }
        }
        let qj = &mut q[j * rows..(j + 1) * rows];
        let norm = qj.iter().map(|v| v * v).sum::<f64>().sqrt();
        qj.iter_mut().for_each(|v| *v /= norm);
    }
    q
}

impl Mlp {
    /// `input → hidden[0] → … → output`. `hidden` may be empty (a linear map).
    pub fn new(input: usize, hidden: &[usize], output: usize) -> Self {
        assert!(input > 0 && output > 0 && hidden.iter().all(|&h| h > 0));
        let mut sizes = Vec::with_capacity(hidden.len() + 2);
        sizes.push(input);
        sizes.extend_from_slice(hidden);
        sizes.push(output);
        Self { sizes }
    }

    /// Layer widths including input and output.
    pub fn sizes(&self) -> &[usize] {
        &self.sizes
    }

    pub fn input_dim(&self) -> usize {
        self.sizes[0]
    }

    pub fn output_dim(&self) -> usize {
        *self.sizes.last().expect("sizes is never empty")
    }

    /// Number of affine layers.
    pub fn num_layers(&self) -> usize {
        self.sizes.len() - 1
    }

    /// Length of the flat parameter vector.
    pub fn num_params(&self) -> usize {
        self.sizes.windows(2).map(|w| w[0] * w[1] + w[1]).sum()
    }

    /// Index ranges of `W_l` and `b_l` in the flat vector (see the module docs).
    pub fn layer_ranges(&self, l: usize) -> (Range<usize>, Range<usize>) {
        let off: usize = self.sizes[..l + 1]
            .windows(2)
            .map(|w| w[0] * w[1] + w[1])
            .sum();
        let (fi, fo) = (self.sizes[l], self.sizes[l + 1]);
        (off..off + fi * fo, off + fi * fo..off + fi * fo + fo)
    }

    fn weights<'a, T: Real>(&self, params: &'a [T], l: usize) -> MatRef<'a, T> {
        let (w, _) = self.layer_ranges(l);
        MatRef::from_column_major_slice(&params[w], self.sizes[l], self.sizes[l + 1])
    }

    /// Deterministic initialization from `rng`: weights uniform in ±sqrt(6 / fan_in) for
    /// hidden layers (He-uniform, suited to ReLU), ±sqrt(3 / fan_in) · `output_scale` for
    /// the output layer (unit-variance linear output scaled down, e.g. 0.01 for a policy
    /// mean that starts near zero); biases zero.
    pub fn init<R: Rng + ?Sized>(&self, rng: &mut R, output_scale: f64) -> Vec<f64> {
        let mut p = vec![0.0; self.num_params()];
        for l in 0..self.num_layers() {
            let (w, _) = self.layer_ranges(l);
            let fan_in = self.sizes[l] as f64;
            let bound = if l + 1 == self.num_layers() {
                (3.0 / fan_in).sqrt() * output_scale
            } else {
                (6.0 / fan_in).sqrt()
            };
            for v in &mut p[w] {
                *v = rng.random_range(-1.0..=1.0) * bound;
            }
        }
        p
    }

    /// Orthogonal initialization from `rng`: each weight matrix is the orthonormal factor of
    /// a Gaussian matrix (orthonormal columns when fan_in ≥ fan_out, rows otherwise; Gram–
    /// Schmidt, i.e. QR with a positive diagonal), times √2 on hidden layers and
    /// `output_gain` on the output layer; biases zero.
    pub fn init_orthogonal<R: Rng + ?Sized>(&self, rng: &mut R, output_gain: f64) -> Vec<f64> {
        let mut p = vec![0.0; self.num_params()];
        for l in 0..self.num_layers() {
            let (w, _) = self.layer_ranges(l);
            let (fi, fo) = (self.sizes[l], self.sizes[l + 1]);
            let gain = if l + 1 == self.num_layers() {
                output_gain
            } else {
                std::f64::consts::SQRT_2
            };
            let (rows, cols) = (fi.max(fo), fi.min(fo));
            let q = orthonormal_columns(rng, rows, cols);
            // W[i, j] at i + j * fi (column-major fan_in × fan_out)
            for i in 0..fi {
                for j in 0..fo {
                    let v = if fi >= fo {
                        q[i + j * rows]
                    } else {
                        q[j + i * rows]
                    };
                    p[w.start + i + j * fi] = gain * v;
                }
            }
        }
        p
    }

    /// Buffers for [`Mlp::forward_single`].
    pub fn workspace(&self) -> Workspace {
        let w = *self.sizes.iter().max().expect("sizes is never empty");
        Workspace {
            a: vec![0.0; w],
            b: vec![0.0; w],
        }
    }

    /// One state through the network, no allocation. `out.len()` must be the output size.
    pub fn forward_single(
        &self,
        params: &[f64],
        input: &[f64],
        ws: &mut Workspace,
        out: &mut [f64],
    ) {
        debug_assert_eq!(params.len(), self.num_params());
        assert_eq!(input.len(), self.input_dim());
        assert_eq!(out.len(), self.output_dim());
        let n_layers = self.num_layers();
        let Workspace { a, b } = ws;
        let mut cur: &mut Vec<f64> = a;
        let mut next: &mut Vec<f64> = b;
        cur[..input.len()].copy_from_slice(input);
        for l in 0..n_layers {
            let (fi, fo) = (self.sizes[l], self.sizes[l + 1]);
            let (wr, br) = self.layer_ranges(l);
            let w = &params[wr];
            let bias = &params[br];
            let x = &cur[..fi];
            let last = l + 1 == n_layers;
            let dst: &mut [f64] = if last { out } else { &mut next[..fo] };
            for j in 0..fo {
                let col = &w[j * fi..(j + 1) * fi];
                let s = bias[j] + col.iter().zip(x).map(|(a, b)| a * b).sum::<f64>();
                dst[j] = if last { s } else { s.max(0.0) };
            }
            if !last {
                std::mem::swap(&mut cur, &mut next);
            }
        }
    }

    /// `n` states (`input`: n × input_dim, row-major) through the network into `out`
    /// (n × output_dim, row-major), each output exactly what [`Mlp::forward_single`] gives
    /// for its row (the same sums in the same order), but with each weight column read once
    /// for all n rows: the policy pass of an actor stepping several environments. Grows
    /// `ws` to n rows when needed.
    pub fn forward_rows(
        &self,
        params: &[f64],
        input: &[f64],
        n: usize,
        ws: &mut Workspace,
        out: &mut [f64],
    ) {
        debug_assert_eq!(params.len(), self.num_params());
        assert_eq!(input.len(), n * self.input_dim());
        assert_eq!(out.len(), n * self.output_dim());
        let w_max = *self.sizes.iter().max().expect("sizes is never empty");
        if ws.a.len() < n * w_max {
            ws.a.resize(n * w_max, 0.0);
            ws.b.resize(n * w_max, 0.0);
        }
        let n_layers = self.num_layers();
        let Workspace { a, b } = ws;
        let mut cur: &mut Vec<f64> = a;
        let mut next: &mut Vec<f64> = b;
        cur[..input.len()].copy_from_slice(input);
        for l in 0..n_layers {
            let (fi, fo) = (self.sizes[l], self.sizes[l + 1]);
            let (wr, br) = self.layer_ranges(l);
            let w = &params[wr];
            let bias = &params[br];
            let last = l + 1 == n_layers;
            let dst: &mut [f64] = if last { out } else { &mut next[..n * fo] };
            for j in 0..fo {
                let col = &w[j * fi..(j + 1) * fi];
                for i in 0..n {
                    let x = &cur[i * fi..(i + 1) * fi];
                    let s = bias[j] + col.iter().zip(x).map(|(a, b)| a * b).sum::<f64>();
                    dst[i * fo + j] = if last { s } else { s.max(0.0) };
                }
            }
            if !last {
                std::mem::swap(&mut cur, &mut next);
            }
        }
    }

    /// Batched forward pass over `x` (rows = samples), recording activations in `tape`.
    /// Returns the output (N × output_dim).
    pub fn forward<'t, T: Real>(
        &self,
        params: &[T],
        x: MatRef<'_, T>,
        tape: &'t mut Tape<T>,
    ) -> MatRef<'t, T> {
        assert_eq!(params.len(), self.num_params());
        assert_eq!(x.ncols(), self.input_dim());
        let n = x.nrows();
        let nl = self.num_layers();
        tape.acts.resize_with(nl + 1, Mat::new);
        ensure_shape(&mut tape.acts[0], n, self.input_dim());
        tape.acts[0].copy_from(x);
        for l in 0..nl {
            let fo = self.sizes[l + 1];
            let (head, tail) = tape.acts.split_at_mut(l + 1);
            let out = &mut tail[0];
            ensure_shape(out, n, fo);
            matmul(
                out.as_mut(),
                Accum::Replace,
                head[l].as_ref(),
                self.weights(params, l),
                T::ONE,
                Par::Seq,
            );
            let (_, br) = self.layer_ranges(l);
            add_bias(out, &params[br], l + 1 < nl);
        }
        tape.acts[nl].as_ref()
    }

    /// Output of the last [`Mlp::forward`] recorded in `tape`.
    pub fn output<'t, T: Real>(&self, tape: &'t Tape<T>) -> MatRef<'t, T> {
        tape.acts[self.num_layers()].as_ref()
    }

    /// Reverse mode (vector-Jacobian product): given the cotangent `d_out` (N × output_dim)
    /// of the output of the last [`Mlp::forward`] on `tape` (same `params`), writes
    /// `grad = Σ_samples (∂out/∂params)ᵀ d_out` (overwritten, length `num_params`).
    pub fn backward<T: Real>(
        &self,
        params: &[T],
        tape: &mut Tape<T>,
        d_out: MatRef<'_, T>,
        grad: &mut [T],
    ) {
        let nl = self.num_layers();
        assert_eq!(grad.len(), self.num_params());
        assert_eq!(
            tape.acts.len(),
            nl + 1,
            "backward needs a forward pass first"
        );
        let n = tape.acts[0].nrows();
        assert_eq!((d_out.nrows(), d_out.ncols()), (n, self.output_dim()));
        tape.delta.resize_with(nl.saturating_sub(1), Mat::new);
        for l in 0..nl.saturating_sub(1) {
            ensure_shape(&mut tape.delta[l], n, self.sizes[l + 1]);
        }
        for l in (0..nl).rev() {
            let (fi, fo) = (self.sizes[l], self.sizes[l + 1]);
            let (wr, br) = self.layer_ranges(l);
            // dz: cotangent of layer l's pre-activation output.
            let (lower, upper) = tape.delta.split_at_mut(l);
            let dz: MatRef<'_, T> = if l + 1 == nl {
                d_out
            } else {
                upper[0].as_ref()
            };
            // ∂/∂W_l = acts[l]ᵀ dz, ∂/∂b_l = Σ_rows dz.
            matmul(
                MatMut::from_column_major_slice_mut(&mut grad[wr], fi, fo),
                Accum::Replace,
                tape.acts[l].as_ref().transpose(),
                dz,
                T::ONE,
                Par::Seq,
            );
            for (j, g) in grad[br].iter_mut().enumerate() {
                let col = dz.col(j);
                *g = match col.try_as_col_major() {
                    Some(c) => sum(c.as_slice()),
                    None => col.iter().copied().sum(),
                };
            }
            if l > 0 {
                let dprev = &mut lower[l - 1];
                matmul(
                    dprev.as_mut(),
                    Accum::Replace,
                    dz,
                    self.weights(params, l).transpose(),
                    T::ONE,
                    Par::Seq,
                );
                relu_mask(dprev, &tape.acts[l]);
            }
        }
    }

    /// Forward mode (Jacobian-vector product): the directional derivative of the output of
    /// the last [`Mlp::forward`] on `tape` along the parameter tangent `tangent`.
    /// Returns N × output_dim.
    pub fn jvp<'t, T: Real>(
        &self,
        params: &[T],
        tape: &'t mut Tape<T>,
        tangent: &[T],
    ) -> MatRef<'t, T> {
        let nl = self.num_layers();
        assert_eq!(tangent.len(), self.num_params());
        assert_eq!(tape.acts.len(), nl + 1, "jvp needs a forward pass first");
        let n = tape.acts[0].nrows();
        tape.tan.resize_with(nl, Mat::new);
        for l in 0..nl {
            let (fi, fo) = (self.sizes[l], self.sizes[l + 1]);
            let (wr, br) = self.layer_ranges(l);
            let (prev, cur) = tape.tan.split_at_mut(l);
            let t = &mut cur[0];
            ensure_shape(t, n, fo);
            // ṫ_l = ṫ_{l−1} W_l + acts[l] Ẇ_l + 1 ḃ_lᵀ, then the ReLU mask.
            let dw = MatRef::from_column_major_slice(&tangent[wr], fi, fo);
            matmul(
                t.as_mut(),
                Accum::Replace,
                tape.acts[l].as_ref(),
                dw,
                T::ONE,
                Par::Seq,
            );
            if l > 0 {
                matmul(
                    t.as_mut(),
                    Accum::Add,
                    prev[l - 1].as_ref(),
                    self.weights(params, l),
                    T::ONE,
                    Par::Seq,
                );
            }
            add_bias(t, &tangent[br], false);
            if l + 1 < nl {
                relu_mask(t, &tape.acts[l + 1]);
            }
        }
        tape.tan[nl - 1].as_ref()
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn forward_rows_is_forward_single_row_by_row_bit_for_bit() {
        use rand::SeedableRng;
        let m = Mlp::new(5, &[7, 6], 3);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let p = m.init(&mut rng, 1.0);
        let x: Vec<f64> = (0..4 * 5).map(|_| rng.random_range(-2.0..2.0)).collect();
        let mut ws = m.workspace();
        let mut rows = vec![0.0; 4 * 3];
        m.forward_rows(&p, &x, 4, &mut ws, &mut rows);
        let mut one = [0.0; 3];
        for i in 0..4 {
            m.forward_single(&p, &x[i * 5..(i + 1) * 5], &mut ws, &mut one);
            assert_eq!(one, rows[i * 3..(i + 1) * 3], "row {i}");
        }
    }

    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn setup() -> (Mlp, Vec<f64>, Mat<f64>) {
        let mlp = Mlp::new(3, &[5, 4], 2);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut p = mlp.init(&mut rng, 1.0);
        // non-zero biases so that they are exercised
        for l in 0..mlp.num_layers() {
            let (_, br) = mlp.layer_ranges(l);
            for v in &mut p[br] {
                *v = rng.random_range(-0.3..0.3);
            }
        }
        let x = Mat::from_fn(7, 3, |_, _| rng.random_range(-1.0..1.0));
        (mlp, p, x)
    }

    #[test]
    fn layout_and_count() {
        let mlp = Mlp::new(34, &[128, 128], 12);
        assert_eq!(
            mlp.num_params(),
            34 * 128 + 128 + 128 * 128 + 128 + 128 * 12 + 12
        );
        let (w2, b2) = mlp.layer_ranges(2);
        assert_eq!(b2.end, mlp.num_params());
        assert_eq!(w2.start, 34 * 128 + 128 + 128 * 128 + 128);
    }

    #[test]
    fn single_matches_batched_and_hand_computation() {
        let (mlp, p, x) = setup();
        let mut tape = Tape::default();
        let y = mlp.forward(&p, x.as_ref(), &mut tape).to_owned();
        let mut ws = mlp.workspace();
        let mut out = [0.0; 2];
        for i in 0..x.nrows() {
            let row: Vec<f64> = (0..3).map(|j| x[(i, j)]).collect();
            mlp.forward_single(&p, &row, &mut ws, &mut out);
            // by hand from the documented layout
            let mut h = row.clone();
            for l in 0..mlp.num_layers() {
                let (fi, fo) = (mlp.sizes[l], mlp.sizes[l + 1]);
                let (wr, br) = mlp.layer_ranges(l);
                let mut z = vec![0.0; fo];
                for j in 0..fo {
                    z[j] = p[br.start + j];
                    for k in 0..fi {
                        z[j] += h[k] * p[wr.start + k + j * fi];
                    }
                    if l + 1 < mlp.num_layers() {
                        z[j] = z[j].max(0.0);
                    }
                }
                h = z;
            }
            for j in 0..2 {
                assert!((out[j] - y[(i, j)]).abs() < 1e-12);
                assert!((out[j] - h[j]).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn backward_matches_finite_differences() {
        let (mlp, mut p, x) = setup();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let u = Mat::from_fn(7, 2, |_, _| rng.random_range(-1.0..1.0));
        let mut tape = Tape::default();
        mlp.forward(&p, x.as_ref(), &mut tape);
        let mut g = vec![0.0; mlp.num_params()];
        mlp.backward(&p, &mut tape, u.as_ref(), &mut g);
        let f = |p: &[f64], tape: &mut Tape| -> f64 {
            let y = mlp.forward(p, x.as_ref(), tape);
            let mut s = 0.0;
            for i in 0..7 {
                for j in 0..2 {
                    s += y[(i, j)] * u[(i, j)];
                }
            }
            s
        };
        let eps = 1e-6;
        for k in 0..p.len() {
            let orig = p[k];
            p[k] = orig + eps;
            let fp = f(&p, &mut tape);
            p[k] = orig - eps;
            let fm = f(&p, &mut tape);
            p[k] = orig;
            let fd = (fp - fm) / (2.0 * eps);
            assert!(
                (fd - g[k]).abs() < 1e-6 * (1.0 + fd.abs()),
                "param {k}: fd {fd} vs {}",
                g[k]
            );
        }
    }

    #[test]
    fn jvp_matches_finite_differences_and_is_adjoint_of_backward() {
        let (mlp, p, x) = setup();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let v: Vec<f64> = (0..p.len()).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut tape = Tape::default();
        let eps = 1e-6;
        let pp: Vec<f64> = p.iter().zip(&v).map(|(a, b)| a + eps * b).collect();
        let pm: Vec<f64> = p.iter().zip(&v).map(|(a, b)| a - eps * b).collect();
        let yp = mlp.forward(&pp, x.as_ref(), &mut tape).to_owned();
        let ym = mlp.forward(&pm, x.as_ref(), &mut tape).to_owned();
        mlp.forward(&p, x.as_ref(), &mut tape);
        let jv = mlp.jvp(&p, &mut tape, &v).to_owned();
        for i in 0..7 {
            for j in 0..2 {
                let fd = (yp[(i, j)] - ym[(i, j)]) / (2.0 * eps);
                assert!((fd - jv[(i, j)]).abs() < 1e-6, "{fd} vs {}", jv[(i, j)]);
            }
        }
        let u = Mat::from_fn(7, 2, |_, _| rng.random_range(-1.0..1.0));
        let mut g = vec![0.0; p.len()];
        mlp.backward(&p, &mut tape, u.as_ref(), &mut g);
        let lhs: f64 = (0..7)
            .flat_map(|i| (0..2).map(move |j| (i, j)))
            .map(|(i, j)| u[(i, j)] * jv[(i, j)])
            .sum();
        let rhs: f64 = g.iter().zip(&v).map(|(a, b)| a * b).sum();
        assert!(
            (lhs - rhs).abs() < 1e-10 * (1.0 + lhs.abs()),
            "{lhs} vs {rhs}"
        );
    }

    #[test]
    fn orthogonal_init_gives_scaled_orthonormal_weight_matrices() {
        // 5 → 8 (fan_in < fan_out: orthonormal rows), 8 → 8, 8 → 3 (orthonormal columns)
        let mlp = Mlp::new(5, &[8, 8], 3);
        let p = mlp.init_orthogonal(&mut ChaCha8Rng::seed_from_u64(3), 0.01);
        assert_eq!(
            p,
            mlp.init_orthogonal(&mut ChaCha8Rng::seed_from_u64(3), 0.01)
        );
        for l in 0..3 {
            let (wr, br) = mlp.layer_ranges(l);
            assert!(p[br].iter().all(|&b| b == 0.0));
            let (fi, fo) = (mlp.sizes()[l], mlp.sizes()[l + 1]);
            let gain = if l == 2 {
                0.01
            } else {
                std::f64::consts::SQRT_2
            };
            let w = |i: usize, j: usize| p[wr.start + i + j * fi] / gain;
            // Gram matrix of the shorter side is the identity
            let (n, m) = (fi.min(fo), fi.max(fo));
            for a in 0..n {
                for b in 0..n {
                    let g: f64 = (0..m)
                        .map(|k| {
                            if fi >= fo {
                                w(k, a) * w(k, b)
                            } else {
                                w(a, k) * w(b, k)
                            }
                        })
                        .sum();
                    let expect = if a == b { 1.0 } else { 0.0 };
                    assert!((g - expect).abs() < 1e-12, "layer {l} ({a},{b}): {g}");
                }
            }
        }
    }

    #[test]
    fn init_is_deterministic_and_scaled() {
        let mlp = Mlp::new(34, &[128, 128], 12);
        let a = mlp.init(&mut ChaCha8Rng::seed_from_u64(7), 0.01);
        let b = mlp.init(&mut ChaCha8Rng::seed_from_u64(7), 0.01);
        let c = mlp.init(&mut ChaCha8Rng::seed_from_u64(8), 0.01);
        assert_eq!(a, b);
        assert_ne!(a, c);
        let (w_out, _) = mlp.layer_ranges(2);
        let bound = (3.0f64 / 128.0).sqrt() * 0.01;
        assert!(a[w_out.clone()].iter().all(|v| v.abs() <= bound));
        assert!(a[w_out].iter().any(|v| v.abs() > 0.5 * bound));
        let (w0, _) = mlp.layer_ranges(0);
        assert!(a[w0].iter().any(|v| v.abs() > 0.2));
    }

    #[test]
    fn linear_network_without_hidden_layers() {
        let mlp = Mlp::new(2, &[], 1);
        let p = vec![2.0, -3.0, 0.5];
        let mut ws = mlp.workspace();
        let mut out = [0.0];
        mlp.forward_single(&p, &[1.0, 1.0], &mut ws, &mut out);
        assert!((out[0] - (2.0 - 3.0 + 0.5)).abs() < 1e-15);
    }
}
