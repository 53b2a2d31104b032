//! From policy output Δa to joint targets: residual (eq. 14), vanilla (home + Δa or an
//! absolute target squashed by tanh), or prior only.

use common::config::ActionMode;

pub(crate) use common::go1::JOINT_RANGES;

/// Compute the 12 joint targets.
/// - Residual: a = a_prior + clip(Δa, −α, α) (eq. 14),
/// - Vanilla: a = q_home + Δa,
/// - VanillaTanh: a = mid + half · tanh(Δa), mid and half the joint range's centre and
///   half-width,
/// - PriorOnly: a = a_prior,
///
/// and in every mode the result is clipped to the joint ranges.
pub(crate) fn joint_targets(
    mode: ActionMode,
    alpha: f64,
    prior: &[f64; 12],
    home: &[f64; 12],
    delta: &[f64],
    out: &mut [f64; 12],
) {
    for i in 0..12 {
        let (lo, hi) = JOINT_RANGES[i % 3];
        let a = match mode {
            ActionMode::Residual => prior[i] + delta[i].clamp(-alpha, alpha),
            ActionMode::Vanilla => home[i] + delta[i],
            ActionMode::VanillaTanh => 0.5 * (lo + hi) + 0.5 * (hi - lo) * delta[i].tanh(),
            ActionMode::PriorOnly => prior[i],
        };
        // NaN from a broken policy must not reach the simulator: fall back to the base.
        out[i] = if a.is_finite() {
            a.clamp(lo, hi)
        } else {
            prior[i].clamp(lo, hi)
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vanilla_tanh_squashes_an_absolute_target_into_each_joint_range() {
        let prior = [0.0, 0.9, -1.8].repeat(4).try_into().unwrap();
        let mut delta = [0.0; 12];
        delta[3] = 50.0; // FL hip: the top of its range
        delta[4] = -50.0; // FL thigh: the bottom
        delta[5] = 0.5;
        let mut out = [0.0; 12];
        joint_targets(
            ActionMode::VanillaTanh,
            0.2,
            &prior,
            &prior,
            &delta,
            &mut out,
        );
        for (i, &o) in out.iter().enumerate() {
            let (lo, hi) = JOINT_RANGES[i % 3];
            let expect = match i {
                3 => hi,
                4 => lo,
                5 => 0.5 * (lo + hi) + 0.5 * (hi - lo) * 0.5f64.tanh(),
                _ => 0.5 * (lo + hi), // Δa = 0: the centre of the range, not the home pose
            };
            assert!((o - expect).abs() < 1e-12, "joint {i}: {o} vs {expect}");
        }
    }

    #[test]
    fn residual_is_clipped_at_alpha() {
        let prior = [0.0, 0.9, -1.8].repeat(4).try_into().unwrap();
        let home = prior;
        let mut delta = [0.0; 12];
        delta[0] = 1.0;
        delta[1] = -1.0;
        delta[2] = 0.05;
        let mut out = [0.0; 12];
        joint_targets(ActionMode::Residual, 0.2, &prior, &home, &delta, &mut out);
        assert!((out[0] - 0.2).abs() < 1e-12);
        assert!((out[1] - 0.7).abs() < 1e-12);
        assert!((out[2] - (-1.75)).abs() < 1e-12);
        for i in 3..12 {
            assert_eq!(out[i], prior[i]);
        }
        // prior-only ignores delta
        joint_targets(ActionMode::PriorOnly, 0.2, &prior, &home, &delta, &mut out);
        assert_eq!(out, prior);
    }

    #[test]
    fn vanilla_is_clipped_to_joint_ranges() {
        let home: [f64; 12] = [0.0, 0.9, -1.8].repeat(4).try_into().unwrap();
        let mut delta = [0.0; 12];
        delta[0] = 5.0;
        delta[2] = 5.0;
        delta[5] = -5.0;
        delta[4] = f64::NAN;
        let mut out = [0.0; 12];
        joint_targets(ActionMode::Vanilla, 0.2, &home, &home, &delta, &mut out);
        assert_eq!(out[0], 0.863);
        assert_eq!(out[2], -0.888);
        assert_eq!(out[5], -2.818);
        assert_eq!(out[4], 0.9);
    }
}
