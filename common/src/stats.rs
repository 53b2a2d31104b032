//! The few statistics every part of the project takes: the mean, the population variance
//! and standard deviation (two passes), and the dot product. One definition each, so the
//! numbers of every caller are summed in the same order.

/// Arithmetic mean; NaN for no values.
pub fn mean(xs: &[f64]) -> f64 {
    xs.iter().sum::<f64>() / xs.len() as f64
}

/// Mean and population variance (divided by n, not n − 1), in two passes.
pub fn mean_var(xs: &[f64]) -> (f64, f64) {
    let m = mean(xs);
    let var = xs.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / xs.len() as f64;
    (m, var)
}

/// Mean and population standard deviation.
pub fn mean_std(xs: &[f64]) -> (f64, f64) {
    let (m, var) = mean_var(xs);
    (m, var.sqrt())
}

/// Σ aᵢ bᵢ over the common length.
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_values() {
        let xs = [2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0];
        assert_eq!(mean(&xs), 5.0);
        assert_eq!(mean_var(&xs), (5.0, 4.0));
        assert_eq!(mean_std(&xs), (5.0, 2.0));
        assert!(mean(&[]).is_nan());
        let (m, s) = mean_std(&[]);
        assert!(m.is_nan() && s.is_nan());
        assert_eq!(dot(&[1.0, 2.0, 3.0], &[4.0, -5.0, 6.0]), 12.0);
    }

    /// `powi(2)` and `x * x` round alike, so callers that squared either way keep their bits.
    #[test]
    fn squares_written_either_way_agree_bit_for_bit() {
        for x in [0.1, -3.7, 1e-160, 12345.678, std::f64::consts::PI] {
            assert_eq!((x * x).to_bits(), x.powi(2).to_bits());
        }
    }
}
