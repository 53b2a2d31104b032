//! Adam (Kingma & Ba) with bias correction; state serializable for checkpoints.

use common::mlp::Real;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Adam {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    /// Steps taken so far.
    pub t: u64,
    m: Vec<f64>,
    v: Vec<f64>,
}

/// Why an Adam state read from a file was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AdamStateError {
    #[error("Adam moments have lengths {m} and {v}, the value net has {num_params} parameters")]
    Lengths {
        m: usize,
        v: usize,
        num_params: usize,
    },
    #[error("Adam moments are not all finite (or a second moment is negative)")]
    NonFinite,
    #[error("Adam hyperparameters out of range (lr {lr}, beta1 {beta1}, beta2 {beta2}, eps {eps})")]
    Hyperparameters {
        lr: f64,
        beta1: f64,
        beta2: f64,
        eps: f64,
    },
}

impl Adam {
    /// The usual β₁ = 0.9, β₂ = 0.999, ε = 1e-8.
    pub fn new(num_params: usize, lr: f64) -> Self {
        Self {
            lr,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            t: 0,
            m: vec![0.0; num_params],
            v: vec![0.0; num_params],
        }
    }

    /// Checks a state read from a file against a network of `num_params` parameters:
    /// both moment vectors of that length, finite, v ≥ 0, and usable hyperparameters.
    pub fn check(&self, num_params: usize) -> Result<(), AdamStateError> {
        if self.m.len() != num_params || self.v.len() != num_params {
            return Err(AdamStateError::Lengths {
                m: self.m.len(),
                v: self.v.len(),
                num_params,
            });
        }
        if self.m.iter().any(|x| !x.is_finite())
            || self.v.iter().any(|x| !x.is_finite() || *x < 0.0)
        {
            return Err(AdamStateError::NonFinite);
        }
        let unit = |b: f64| (0.0..1.0).contains(&b);
        let usable = self.lr.is_finite()
            && self.lr > 0.0
            && unit(self.beta1)
            && unit(self.beta2)
            && self.eps.is_finite()
            && self.eps > 0.0;
        if !usable {
            return Err(AdamStateError::Hyperparameters {
                lr: self.lr,
                beta1: self.beta1,
                beta2: self.beta2,
                eps: self.eps,
            });
        }
        Ok(())
    }

    /// θ ← θ − lr · m̂ / (sqrt(v̂) + ε), minimizing.
    pub fn step(&mut self, params: &mut [f64], grad: &[f64]) {
        self.t += 1;
        let k = Coefficients::at(self.lr, self.beta1, self.beta2, self.eps, self.t);
        update_dispatch(&k, params, grad, &mut self.m, &mut self.v);
    }

    /// The same optimizer with its moments in f32, for a value fit in f32.
    pub fn to_f32(&self) -> Adam32 {
        Adam32 {
            lr: self.lr,
            beta1: self.beta1,
            beta2: self.beta2,
            eps: self.eps,
            t: self.t,
            m: self.m.iter().map(|&x| x as f32).collect(),
            v: self.v.iter().map(|&x| x as f32).collect(),
        }
    }

    /// Takes the state of `a` (f32 moments are exact in f64).
    pub fn set_from_f32(&mut self, a: &Adam32) {
        self.t = a.t;
        self.m = a.m.iter().map(|&x| x as f64).collect();
        self.v = a.v.iter().map(|&x| x as f64).collect();
    }
}

/// [`Adam`] with f32 moments; see [`Adam::to_f32`].
#[derive(Debug, Clone, PartialEq)]
pub struct Adam32 {
    lr: f64,
    beta1: f64,
    beta2: f64,
    eps: f64,
    t: u64,
    m: Vec<f32>,
    v: Vec<f32>,
}

impl Adam32 {
    /// [`Adam::step`] in f32 (the coefficients computed in f64, then rounded).
    pub fn step(&mut self, params: &mut [f32], grad: &[f32]) {
        self.t += 1;
        let k = Coefficients::at(self.lr, self.beta1, self.beta2, self.eps, self.t);
        update_dispatch(&k, params, grad, &mut self.m, &mut self.v);
    }
}

fn update_dispatch<T: Real>(
    k: &Coefficients<f64>,
    params: &mut [T],
    grad: &[T],
    m: &mut [T],
    v: &mut [T],
) {
    assert_eq!(params.len(), m.len());
    assert_eq!(grad.len(), m.len());
    let k = Coefficients {
        step: T::from_f64(k.step),
        inv_c2: T::from_f64(k.inv_c2),
        b1: T::from_f64(k.b1),
        b2: T::from_f64(k.b2),
        eps: T::from_f64(k.eps),
    };
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        // SAFETY: the CPU supports AVX (checked just above).
        unsafe { update_avx(&k, params, grad, m, v) };
        return;
    }
    update(&k, params, grad, m, v);
}

struct Coefficients<T> {
    step: T,
    inv_c2: T,
    b1: T,
    b2: T,
    eps: T,
}

impl Coefficients<f64> {
    /// Step t's coefficients, bias corrections folded in.
    fn at(lr: f64, beta1: f64, beta2: f64, eps: f64, t: u64) -> Self {
        let c1 = 1.0 - beta1.powf(t as f64);
        let c2 = 1.0 - beta2.powf(t as f64);
        Self {
            step: lr / c1,
            inv_c2: 1.0 / c2,
            b1: beta1,
            b2: beta2,
            eps,
        }
    }
}

/// The element-wise Adam update. Only correctly rounded IEEE operations (no fused
/// multiply-add), so the AVX build of it gives the same bits as the baseline one.
#[inline(always)]
fn update<T: Real>(k: &Coefficients<T>, params: &mut [T], grad: &[T], m: &mut [T], v: &mut [T]) {
    for (((p, &g), m), v) in params.iter_mut().zip(grad).zip(m).zip(v) {
        *m = k.b1 * *m + (T::ONE - k.b1) * g;
        *v = k.b2 * *v + (T::ONE - k.b2) * g * g;
        *p -= k.step * *m / ((*v * k.inv_c2).sqrt() + k.eps);
    }
}

/// [`update`] compiled for 4-wide f64 vectors (its square roots and divisions dominate
/// the value fit's cost outside the matrix products).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
fn update_avx<T: Real>(
    k: &Coefficients<T>,
    params: &mut [T],
    grad: &[T],
    m: &mut [T],
    v: &mut [T],
) {
    update(k, params, grad, m, v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_step_is_lr_times_sign() {
        // after bias correction m̂ = g, v̂ = g², so the first step is lr · g/|g| (up to ε).
        let mut adam = Adam::new(3, 0.1);
        let mut p = [1.0, 1.0, 1.0];
        adam.step(&mut p, &[2.0, -0.5, 1e-3]);
        assert!((p[0] - 0.9).abs() < 1e-6);
        assert!((p[1] - 1.1).abs() < 1e-6);
        assert!((p[2] - 0.9).abs() < 1e-4);
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn avx_build_gives_the_same_bits() {
        if !std::arch::is_x86_feature_detected!("avx") {
            return;
        }
        let k = Coefficients {
            step: 1e-3 / 0.1,
            inv_c2: 1.0 / 0.001,
            b1: 0.9,
            b2: 0.999,
            eps: 1e-8,
        };
        let n = 1003; // not a multiple of the vector width
        let f = |i: usize, s: f64| (((i + 1) as f64 * s).sin() * 1e3).fract();
        let grad: Vec<f64> = (0..n).map(|i| f(i, 1.3)).collect();
        let mut a = [
            (0..n).map(|i| f(i, 0.7)).collect::<Vec<_>>(),
            (0..n).map(|i| 0.1 * f(i, 2.1)).collect(),
            (0..n).map(|i| f(i, 3.3).abs()).collect(),
        ];
        let mut b = a.clone();
        let p0 = a[0].clone();
        let [p, m, v] = &mut a;
        update(&k, p, &grad, m, v);
        let [p, m, v] = &mut b;
        // SAFETY: AVX support checked above.
        unsafe { update_avx(&k, p, &grad, m, v) };
        assert_eq!(a, b);
        assert!(
            a[0].iter().zip(&p0).all(|(x, y)| x != y),
            "every entry moves"
        );
    }

    #[test]
    fn minimizes_a_quadratic_and_round_trips() {
        let mut adam = Adam::new(2, 0.05);
        let mut p = [3.0, -2.0];
        for _ in 0..2000 {
            let g = [2.0 * (p[0] - 1.0), 20.0 * (p[1] + 0.5)];
            adam.step(&mut p, &g);
        }
        assert!(
            (p[0] - 1.0).abs() < 1e-3 && (p[1] + 0.5).abs() < 1e-3,
            "{p:?}"
        );
        // checkpoints use bincode, which round-trips f64 bit for bit
        let cfg = bincode::config::standard();
        let bytes = bincode::serde::encode_to_vec(&adam, cfg).unwrap();
        let (back, _): (Adam, usize) = bincode::serde::decode_from_slice(&bytes, cfg).unwrap();
        assert_eq!(back, adam);
    }
}
