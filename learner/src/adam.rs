//! Adam (Kingma & Ba) with bias correction; state serializable for checkpoints.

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
    pub fn check(&self, num_params: usize) -> Result<(), String> {
        if self.m.len() != num_params || self.v.len() != num_params {
            return Err(format!(
                "Adam moments have lengths {} and {}, the value net has {num_params} parameters",
                self.m.len(),
                self.v.len()
            ));
        }
        if self.m.iter().any(|x| !x.is_finite())
            || self.v.iter().any(|x| !x.is_finite() || *x < 0.0)
        {
            return Err("Adam moments are not all finite (or a second moment is negative)".into());
        }
        let unit = |b: f64| (0.0..1.0).contains(&b);
        let usable = self.lr.is_finite()
            && self.lr > 0.0
            && unit(self.beta1)
            && unit(self.beta2)
            && self.eps.is_finite()
            && self.eps > 0.0;
        if !usable {
            return Err(format!(
                "Adam hyperparameters out of range (lr {}, beta1 {}, beta2 {}, eps {})",
                self.lr, self.beta1, self.beta2, self.eps
            ));
        }
        Ok(())
    }

    /// θ ← θ − lr · m̂ / (sqrt(v̂) + ε), minimizing.
    pub fn step(&mut self, params: &mut [f64], grad: &[f64]) {
        assert_eq!(params.len(), self.m.len());
        assert_eq!(grad.len(), self.m.len());
        self.t += 1;
        let c1 = 1.0 - self.beta1.powf(self.t as f64);
        let c2 = 1.0 - self.beta2.powf(self.t as f64);
        let k = Coefficients {
            step: self.lr / c1,
            inv_c2: 1.0 / c2,
            b1: self.beta1,
            b2: self.beta2,
            eps: self.eps,
        };
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx") {
            // SAFETY: the CPU supports AVX (checked just above).
            unsafe { update_avx(&k, params, grad, &mut self.m, &mut self.v) };
            return;
        }
        update(&k, params, grad, &mut self.m, &mut self.v);
    }
}

struct Coefficients {
    step: f64,
    inv_c2: f64,
    b1: f64,
    b2: f64,
    eps: f64,
}

/// The element-wise Adam update. Only correctly rounded IEEE operations (no fused
/// multiply-add), so the AVX build of it gives the same bits as the baseline one.
#[inline(always)]
fn update(k: &Coefficients, params: &mut [f64], grad: &[f64], m: &mut [f64], v: &mut [f64]) {
    for (((p, &g), m), v) in params.iter_mut().zip(grad).zip(m).zip(v) {
        *m = k.b1 * *m + (1.0 - k.b1) * g;
        *v = k.b2 * *v + (1.0 - k.b2) * g * g;
        *p -= k.step * *m / ((*v * k.inv_c2).sqrt() + k.eps);
    }
}

/// [`update`] compiled for 4-wide f64 vectors (its square roots and divisions dominate
/// the value fit's cost outside the matrix products).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
fn update_avx(k: &Coefficients, params: &mut [f64], grad: &[f64], m: &mut [f64], v: &mut [f64]) {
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
