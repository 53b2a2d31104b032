//! Conjugate gradient for F x = g with a matrix-free F (Sec. II-D, step 2).
//!
//! Starts from x = 0; stops after `iterations`, when the residual is below `tol`, or when a
//! search direction has pᵀ F p ≤ 0 (F not positive definite along p: the iterate so far is
//! returned, which is still a descent-consistent direction).

/// Outcome of a CG solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct CgStats {
    pub iterations: usize,
    /// ‖g − F x‖² at exit (tracked by the recursion).
    pub residual_sq: f64,
    /// Stopped because pᵀ F p ≤ 0.
    pub non_positive_curvature: bool,
}

use common::stats::dot;

/// Solve F x = b; `apply(v, out)` writes F v into `out`. `x` is overwritten.
pub(crate) fn conjugate_gradient(
    mut apply: impl FnMut(&[f64], &mut [f64]),
    b: &[f64],
    x: &mut [f64],
    iterations: usize,
    tol: f64,
) -> CgStats {
    let n = b.len();
    assert_eq!(x.len(), n);
    x.iter_mut().for_each(|v| *v = 0.0);
    let mut r = b.to_vec();
    let mut p = b.to_vec();
    let mut fp = vec![0.0; n];
    let mut rr = dot(&r, &r);
    let mut stats = CgStats {
        iterations: 0,
        residual_sq: rr,
        non_positive_curvature: false,
    };
    for it in 0..iterations {
        if rr <= tol * tol {
            break;
        }
        apply(&p, &mut fp);
        let pfp = dot(&p, &fp);
        if pfp <= 0.0 || !pfp.is_finite() {
            stats.non_positive_curvature = true;
            break;
        }
        let alpha = rr / pfp;
        for i in 0..n {
            x[i] += alpha * p[i];
            r[i] -= alpha * fp[i];
        }
        let rr_new = dot(&r, &r);
        let beta = rr_new / rr;
        for i in 0..n {
            p[i] = r[i] + beta * p[i];
        }
        rr = rr_new;
        stats.iterations = it + 1;
        stats.residual_sq = rr;
    }
    stats
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn matvec(a: &[Vec<f64>], v: &[f64], out: &mut [f64]) {
        for (o, row) in out.iter_mut().zip(a) {
            *o = dot(row, v);
        }
    }

    #[test]
    fn solves_random_spd_system() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let n = 20;
        let b_mat: Vec<Vec<f64>> = (0..n)
            .map(|_| (0..n).map(|_| rng.random_range(-1.0..1.0)).collect())
            .collect();
        // A = BᵀB + 0.5 I is SPD
        let a: Vec<Vec<f64>> = (0..n)
            .map(|i| {
                (0..n)
                    .map(|j| {
                        (0..n).map(|k| b_mat[k][i] * b_mat[k][j]).sum::<f64>()
                            + if i == j { 0.5 } else { 0.0 }
                    })
                    .collect()
            })
            .collect();
        let x_true: Vec<f64> = (0..n).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut rhs = vec![0.0; n];
        matvec(&a, &x_true, &mut rhs);
        let mut x = vec![1.0; n];
        let st = conjugate_gradient(|v, o| matvec(&a, v, o), &rhs, &mut x, 200, 1e-12);
        assert!(!st.non_positive_curvature);
        let mut ax = vec![0.0; n];
        matvec(&a, &x, &mut ax);
        let res: f64 = ax
            .iter()
            .zip(&rhs)
            .map(|(p, q)| (p - q).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(res < 1e-9, "residual {res}");
        for i in 0..n {
            assert!((x[i] - x_true[i]).abs() < 1e-7);
        }
        // in exact arithmetic CG needs at most n iterations
        assert!(st.iterations <= n + 5, "{}", st.iterations);
    }

    #[test]
    fn guards_non_positive_curvature() {
        // F = −I: the first direction has pᵀFp < 0, x stays at the starting zero.
        let b = [1.0, 2.0];
        let mut x = [5.0, 5.0];
        let st = conjugate_gradient(
            |v, o| {
                o[0] = -v[0];
                o[1] = -v[1];
            },
            &b,
            &mut x,
            10,
            0.0,
        );
        assert!(st.non_positive_curvature);
        assert_eq!(x, [0.0, 0.0]);
        assert_eq!(st.iterations, 0);
    }
}
