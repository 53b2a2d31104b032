//! The mean KL of eq. 3 between two diagonal Gaussian policies over a batch, in closed
//! form, and its two halves as the thread pool computes them: the per-dimension sums of
//! squared mean gaps (a sum over samples, split over shards) and the KL from those sums.

use faer::MatRef;

/// Mean over the batch of KL(N(μ_old, σ_old²) ‖ N(μ_new, σ_new²)), diagonal Gaussians.
#[cfg(test)]
pub(crate) fn mean_kl(
    mean_old: MatRef<'_, f64>,
    log_std_old: &[f64],
    mean_new: MatRef<'_, f64>,
    log_std_new: &[f64],
) -> f64 {
    let mut sq = vec![0.0; log_std_old.len()];
    squared_mean_gaps(mean_old, mean_new, &mut sq);
    mean_kl_from_gaps(mean_old.nrows(), &sq, log_std_old, log_std_new)
}

/// Σ_i (μ_old,ij − μ_new,ij)² for every action dimension j, into `sq`.
pub(crate) fn squared_mean_gaps(
    mean_old: MatRef<'_, f64>,
    mean_new: MatRef<'_, f64>,
    sq: &mut [f64],
) {
    let n = mean_old.nrows();
    for (j, s) in sq.iter_mut().enumerate() {
        let (mo, mn) = (mean_old.col(j), mean_new.col(j));
        let mut acc = 0.0;
        for i in 0..n {
            let d = mo[i] - mn[i];
            acc += d * d;
        }
        *s = acc;
    }
}

/// The mean KL over `n` samples from their summed squared mean gaps (closed form of the
/// Gaussian KL, eq. 3's constraint).
pub(crate) fn mean_kl_from_gaps(
    n: usize,
    sq: &[f64],
    log_std_old: &[f64],
    log_std_new: &[f64],
) -> f64 {
    let mut s = 0.0;
    for j in 0..log_std_old.len() {
        let (vo, vn) = ((2.0 * log_std_old[j]).exp(), (2.0 * log_std_new[j]).exp());
        s += n as f64 * (log_std_new[j] - log_std_old[j] + vo / (2.0 * vn) - 0.5)
            + sq[j] / (2.0 * vn);
    }
    s / n as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::gaussian::kl;
    use faer::Mat;

    #[test]
    fn mean_kl_matches_per_sample_closed_form() {
        let mo = Mat::from_fn(3, 2, |i, j| 0.1 * i as f64 - 0.3 * j as f64);
        let mn = Mat::from_fn(3, 2, |i, j| 0.2 * (i * j) as f64);
        let (lo, ln) = ([0.1, -0.4], [0.3, -0.2]);
        let mut expect = 0.0;
        for i in 0..3 {
            expect += kl(
                &[mo[(i, 0)], mo[(i, 1)]],
                &lo,
                &[mn[(i, 0)], mn[(i, 1)]],
                &ln,
            ) / 3.0;
        }
        assert!((mean_kl(mo.as_ref(), &lo, mn.as_ref(), &ln) - expect).abs() < 1e-14);
        assert_eq!(mean_kl(mo.as_ref(), &lo, mo.as_ref(), &lo), 0.0);
    }
}
