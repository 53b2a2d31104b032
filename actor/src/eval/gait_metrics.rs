//! Gait metrics: numbers for the gait qualities the paper describes in words (Sec. V: diagonal
//! pairing, left-right symmetry, rhythm near 1.5 Hz, smoothness, lateral drift), computed from
//! one recorded episode sampled at the control rate.
//!
//! Conventions: legs are ordered FR, FL, RR, RL (indices 0..4); joint vectors hold, per leg in
//! that order, hip, thigh and calf angles (12 values per step). `dt` is the control period
//! (0.05 s at 20 Hz). Every function is pure and independent of the simulator.
//!
//! Undefined values (too few samples) are `NaN`; `mean_over_episodes` skips them.

use serde::{Deserialize, Serialize};

/// Leg indices in the order used throughout the project.
pub(crate) const FR: usize = 0;
/// Front left.
pub(crate) const FL: usize = 1;
/// Rear right.
pub(crate) const RR: usize = 2;
/// Rear left.
pub(crate) const RL: usize = 3;

const RIGHT_LEGS: [usize; 2] = [FR, RR];
const LEFT_LEGS: [usize; 2] = [FL, RL];

/// The gait metrics of one episode (or their mean over episodes).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GaitMetrics {
    /// See the function `gait_frequency_hz` of this module.
    pub gait_frequency_hz: f64,
    /// See the function `diagonal_pairing` of this module.
    pub diagonal_pairing: f64,
    /// See the function `symmetry_index` of this module.
    pub symmetry_index: f64,
    /// See the function `mean_abs_jerk` of this module.
    pub mean_abs_jerk: f64,
    /// See the function `lateral_drift_m` of this module.
    pub lateral_drift_m: f64,
    /// See the function `duty_factor` of this module.
    pub duty_factor: f64,
    /// See the function `foot_clearance_m` of this module.
    pub foot_clearance_m: f64,
}

impl GaitMetrics {
    /// All metrics of one episode. The slices are per control step; they need not have the
    /// same length (each metric uses only its own input, the clearance contacts and foot
    /// heights together).
    pub(crate) fn of_episode(
        contacts: &[[bool; 4]],
        joint_pos: &[[f64; 12]],
        base_xy: &[[f64; 2]],
        foot_z: &[[f64; 4]],
        dt: f64,
    ) -> Self {
        GaitMetrics {
            gait_frequency_hz: gait_frequency_hz(joint_pos, dt),
            diagonal_pairing: diagonal_pairing(contacts),
            symmetry_index: symmetry_index(contacts, joint_pos),
            mean_abs_jerk: mean_abs_jerk(joint_pos, dt),
            lateral_drift_m: lateral_drift_m(base_xy),
            duty_factor: duty_factor(contacts),
            foot_clearance_m: foot_clearance_m(contacts, foot_z),
        }
    }
}

/// Mean of each metric over episodes, skipping `NaN` values (a metric that is `NaN` in every
/// episode stays `NaN`). `None` for an empty slice.
pub(crate) fn mean_over_episodes(episodes: &[GaitMetrics]) -> Option<GaitMetrics> {
    if episodes.is_empty() {
        return None;
    }
    let mean = |f: fn(&GaitMetrics) -> f64| {
        let (sum, n) = episodes
            .iter()
            .map(f)
            .filter(|v| v.is_finite())
            .fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
        if n == 0 { f64::NAN } else { sum / n as f64 }
    };
    Some(GaitMetrics {
        gait_frequency_hz: mean(|m| m.gait_frequency_hz),
        diagonal_pairing: mean(|m| m.diagonal_pairing),
        symmetry_index: mean(|m| m.symmetry_index),
        mean_abs_jerk: mean(|m| m.mean_abs_jerk),
        lateral_drift_m: mean(|m| m.lateral_drift_m),
        duty_factor: mean(|m| m.duty_factor),
        foot_clearance_m: mean(|m| m.foot_clearance_m),
    })
}

/// Gait frequency: the frequency of the highest peak, above DC, of the summed power spectra of
/// the four mean-removed, Hann-windowed thigh angles, located on a DFT grid refined 32-fold
/// around the coarse peak with parabolic interpolation.
///
/// `0.0` when the thigh angles do not move, `NaN` for fewer than 8 samples.
pub(crate) fn gait_frequency_hz(joint_pos: &[[f64; 12]], dt: f64) -> f64 {
    let signals: Vec<Vec<f64>> = (0..4)
        .map(|leg| joint_pos.iter().map(|q| q[3 * leg + 1]).collect())
        .collect();
    dominant_frequency_hz(&signals, dt)
}

/// The dominant non-DC frequency (Hz) of several equally long signals sampled every `dt`: the
/// peak of the sum of their power spectra (each signal mean-removed and Hann-windowed).
/// `0.0` when no signal varies, `NaN` for fewer than 8 samples.
pub(crate) fn dominant_frequency_hz(signals: &[Vec<f64>], dt: f64) -> f64 {
    let n = signals.iter().map(Vec::len).min().unwrap_or(0);
    if n < 8 || dt.is_nan() || dt <= 0.0 {
        return f64::NAN;
    }
    let window: Vec<f64> = (0..n)
        .map(|t| 0.5 - 0.5 * (2.0 * std::f64::consts::PI * t as f64 / (n - 1) as f64).cos())
        .collect();
    let prepared: Vec<Vec<f64>> = signals
        .iter()
        .map(|s| {
            let s = &s[..n];
            let mean = common::stats::mean(s);
            s.iter().zip(&window).map(|(x, w)| (x - mean) * w).collect()
        })
        .collect();
    let energy: f64 = prepared.iter().flatten().map(|x| x * x).sum();
    if energy < 1e-18 {
        return 0.0;
    }
    // Power at a frequency in cycles per sample (a point of the zero-padded DFT); the phasor
    // e^{-i w t} is advanced by one complex multiplication per sample.
    let power = |nu: f64| -> f64 {
        let (step_im, step_re) = (-2.0 * std::f64::consts::PI * nu).sin_cos();
        prepared
            .iter()
            .map(|x| {
                let (mut re, mut im) = (0.0, 0.0);
                let (mut c, mut s) = (1.0, 0.0);
                for v in x {
                    re += v * c;
                    im += v * s;
                    (c, s) = (c * step_re - s * step_im, c * step_im + s * step_re);
                }
                re * re + im * im
            })
            .sum()
    };
    // Coarse search over the DFT bins 1..=n/2 (bin 0 is DC; the Hann window's main lobe is two
    // bins wide, so bin 1 still carries DC leakage only if the mean was not removed).
    let (mut best_k, mut best_p) = (1usize, f64::NEG_INFINITY);
    for k in 1..=n / 2 {
        let p = power(k as f64 / n as f64);
        if p > best_p {
            best_k = k;
            best_p = p;
        }
    }
    // Fine search: 32 points per bin over the neighbouring bins, then a parabola through the
    // best fine point and its two neighbours.
    const REFINE: usize = 32;
    let step = 1.0 / (n * REFINE) as f64;
    let lo = (best_k as f64 - 1.0) / n as f64;
    let grid: Vec<f64> = (0..=2 * REFINE)
        .map(|i| lo + i as f64 * step)
        .filter(|&nu| nu > 0.0 && nu <= 0.5)
        .collect();
    let powers: Vec<f64> = grid.iter().map(|&nu| power(nu)).collect();
    let (i, _) = powers
        .iter()
        .enumerate()
        .fold((0, f64::NEG_INFINITY), |(bi, bp), (i, &p)| {
            if p > bp { (i, p) } else { (bi, bp) }
        });
    let mut nu = grid[i];
    if i > 0 && i + 1 < grid.len() {
        let (a, b, c) = (powers[i - 1], powers[i], powers[i + 1]);
        let denom = a - 2.0 * b + c;
        if denom < 0.0 {
            nu += 0.5 * (a - c) / denom * step;
        }
    }
    nu / dt
}

/// Sample correlation of two contact signals divided by the largest correlation of that sign
/// that two binary signals with their duty factors can reach (phi / phi_max, Cole's
/// coefficient). In [-1, 1]; `None` when either signal is constant.
fn normalized_phi(contacts: &[[bool; 4]], i: usize, j: usize) -> Option<f64> {
    let n = contacts.len() as f64;
    let p = contacts.iter().filter(|c| c[i]).count() as f64 / n;
    let q = contacts.iter().filter(|c| c[j]).count() as f64 / n;
    let both = contacts.iter().filter(|c| c[i] && c[j]).count() as f64 / n;
    let var = p * (1.0 - p) * q * (1.0 - q);
    if var <= 0.0 {
        return None;
    }
    let cov = both - p * q;
    // Fréchet bounds on P(both): max(0, p+q-1) <= both <= min(p, q).
    let bound = if cov >= 0.0 {
        p.min(q) - p * q
    } else {
        p * q - (p + q - 1.0).max(0.0)
    };
    if bound <= 0.0 {
        return Some(0.0);
    }
    Some(cov / bound)
}

/// Diagonal pairing in [0, 1]: half the mean normalized contact correlation (phi / phi_max) of
/// the diagonal pairs FR–RL and FL–RR minus half the mean over the four non-diagonal pairs
/// (FR–FL, RR–RL, FR–RR, FL–RL), clipped at 0.
///
/// A trot scores 1 at any duty factor; a pace, a bound or a pronk scores 0; independent random
/// contacts score about 0. A pair in which a foot never changes contact counts as 0. `NaN` for
/// an empty episode.
pub(crate) fn diagonal_pairing(contacts: &[[bool; 4]]) -> f64 {
    let raw = diagonal_pairing_unclipped(contacts);
    if raw.is_nan() { raw } else { raw.max(0.0) }
}

/// [`diagonal_pairing`] before clipping: in [-1, 1], -0.5 for a pace or a bound.
fn diagonal_pairing_unclipped(contacts: &[[bool; 4]]) -> f64 {
    if contacts.is_empty() {
        return f64::NAN;
    }
    let phi = |i, j| normalized_phi(contacts, i, j).unwrap_or(0.0);
    let diagonal = 0.5 * (phi(FR, RL) + phi(FL, RR));
    let others = 0.25 * (phi(FR, FL) + phi(RR, RL) + phi(FR, RR) + phi(FL, RL));
    0.5 * diagonal - 0.5 * others
}

/// Fraction of steps in which `leg` is in contact.
fn leg_duty(contacts: &[[bool; 4]], leg: usize) -> f64 {
    contacts.iter().filter(|c| c[leg]).count() as f64 / contacts.len() as f64
}

/// Duty factor: the fraction of control steps in which a foot touches the floor, averaged over
/// the four legs. `NaN` for an empty episode.
pub(crate) fn duty_factor(contacts: &[[bool; 4]]) -> f64 {
    if contacts.is_empty() {
        return f64::NAN;
    }
    (0..4).map(|leg| leg_duty(contacts, leg)).sum::<f64>() / 4.0
}

/// Foot clearance (m): for every complete swing phase of a leg (a run of control steps
/// without floor contact with a contact step before and after it), the highest foot-centre
/// height in it minus that leg's mean foot-centre height over its contact steps; the mean
/// over all such swings of the four legs. Sampled at the control rate (20 Hz), so the true
/// peak may be missed by up to one step. `NaN` without a complete swing.
pub(crate) fn foot_clearance_m(contacts: &[[bool; 4]], foot_z: &[[f64; 4]]) -> f64 {
    let n = contacts.len().min(foot_z.len());
    let (mut sum, mut swings) = (0.0, 0usize);
    for leg in 0..4 {
        let stance: Vec<f64> = (0..n)
            .filter(|&t| contacts[t][leg])
            .map(|t| foot_z[t][leg])
            .collect();
        if stance.is_empty() {
            continue;
        }
        let ground = stance.iter().sum::<f64>() / stance.len() as f64;
        let mut peak: Option<f64> = None;
        let mut seen_contact = false;
        for t in 0..n {
            if contacts[t][leg] {
                if let Some(p) = peak.take()
                    && seen_contact
                {
                    sum += p - ground;
                    swings += 1;
                }
                seen_contact = true;
            } else if seen_contact {
                let z = foot_z[t][leg];
                peak = Some(peak.map_or(z, |p: f64| p.max(z)));
            }
        }
    }
    if swings == 0 {
        f64::NAN
    } else {
        sum / swings as f64
    }
}

/// Robinson symmetry index |L - R| / ((L + R) / 2) of two non-negative values; 0 when both are 0.
fn robinson(left: f64, right: f64) -> f64 {
    let mid = 0.5 * (left + right);
    if mid <= 1e-12 {
        0.0
    } else {
        (left - right).abs() / mid
    }
}

/// Standard deviation of one joint angle over the episode.
fn joint_std(joint_pos: &[[f64; 12]], index: usize) -> f64 {
    let angles: Vec<f64> = joint_pos.iter().map(|q| q[index]).collect();
    common::stats::mean_std(&angles).1
}

/// Symmetry index (0 = left and right legs alike; at most 2): the mean of four Robinson
/// symmetry indices |L - R| / ((L + R) / 2), one each for the hip, thigh and calf amplitude
/// (standard deviation of the angle) and for the duty factor, where L and R average the two
/// left (FL, RL) and the two right (FR, RR) legs.
///
/// `NaN` when either input is empty.
pub(crate) fn symmetry_index(contacts: &[[bool; 4]], joint_pos: &[[f64; 12]]) -> f64 {
    if contacts.is_empty() || joint_pos.is_empty() {
        return f64::NAN;
    }
    let side = |legs: [usize; 2], feature: &dyn Fn(usize) -> f64| {
        0.5 * (feature(legs[0]) + feature(legs[1]))
    };
    let mut total = 0.0;
    for joint in 0..3 {
        let amplitude = |leg: usize| joint_std(joint_pos, 3 * leg + joint);
        total += robinson(side(LEFT_LEGS, &amplitude), side(RIGHT_LEGS, &amplitude));
    }
    let duty = |leg: usize| leg_duty(contacts, leg);
    total += robinson(side(LEFT_LEGS, &duty), side(RIGHT_LEGS, &duty));
    total / 4.0
}

/// Mean absolute jerk (rad/s³): the third finite difference of each joint angle,
/// (q[t+3] - 3 q[t+2] + 3 q[t+1] - q[t]) / dt³, averaged in absolute value over all steps and
/// the 12 joints. `NaN` for fewer than 4 samples.
pub(crate) fn mean_abs_jerk(joint_pos: &[[f64; 12]], dt: f64) -> f64 {
    if joint_pos.len() < 4 {
        return f64::NAN;
    }
    let mut sum = 0.0;
    for w in joint_pos.windows(4) {
        sum += (0..12)
            .map(|j| (w[3][j] - 3.0 * w[2][j] + 3.0 * w[1][j] - w[0][j]).abs())
            .sum::<f64>();
    }
    sum / ((joint_pos.len() - 3) * 12) as f64 / dt.powi(3)
}

/// Lateral drift (m): |y_end - y_start|, the sideways displacement of the trunk over the
/// episode in the world frame, whose +x axis is the commanded forward direction. `NaN` for an
/// empty episode.
pub(crate) fn lateral_drift_m(base_xy: &[[f64; 2]]) -> f64 {
    match (base_xy.first(), base_xy.last()) {
        (Some(a), Some(b)) => (b[1] - a[1]).abs(),
        _ => f64::NAN,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    const DT: f64 = 0.05;

    /// Contacts of a gait with a period of `period` steps: leg `l` is down during the `down`
    /// steps that start at `offset[l] * period` within each period.
    fn gait(steps: usize, period: usize, down: usize, offsets: [f64; 4]) -> Vec<[bool; 4]> {
        (0..steps)
            .map(|t| {
                std::array::from_fn(|l| {
                    let shift = (offsets[l] * period as f64).round() as usize;
                    (t + period - shift) % period < down
                })
            })
            .collect()
    }

    // Offsets in FR, FL, RR, RL order.
    const TROT: [f64; 4] = [0.0, 0.5, 0.5, 0.0];
    const PACE: [f64; 4] = [0.0, 0.5, 0.0, 0.5];
    const BOUND: [f64; 4] = [0.0, 0.0, 0.5, 0.5];

    #[test]
    fn foot_clearance_is_the_mean_swing_peak_above_stance_height() {
        // one leg: stance at 0.02 m, swings peaking 0.08 and 0.06 m; a swing cut by the
        // episode's start or end does not count
        let pattern = [
            (false, 0.5),
            (true, 0.02),
            (false, 0.05),
            (false, 0.08),
            (true, 0.02),
            (false, 0.06),
            (true, 0.02),
            (false, 0.3),
        ];
        let contacts: Vec<[bool; 4]> = pattern
            .iter()
            .map(|&(c, _)| [c, true, true, true])
            .collect();
        let z: Vec<[f64; 4]> = pattern
            .iter()
            .map(|&(_, h)| [h, 0.02, 0.02, 0.02])
            .collect();
        assert!((foot_clearance_m(&contacts, &z) - 0.05).abs() < 1e-12);
        // never lifted: no swing
        assert!(foot_clearance_m(&[[true; 4]; 5], &[[0.02; 4]; 5]).is_nan());
        assert!(foot_clearance_m(&[], &[]).is_nan());
    }

    #[test]
    fn perfect_trot_pairs_to_one_at_any_duty() {
        for down in [10, 12, 14, 8] {
            let c = gait(400, 20, down, TROT);
            let p = diagonal_pairing(&c);
            assert!((p - 1.0).abs() < 1e-9, "down {down}/20: pairing {p}");
        }
    }

    #[test]
    fn pace_and_bound_pair_low() {
        for offsets in [PACE, BOUND] {
            let c = gait(400, 20, 10, offsets);
            assert!((diagonal_pairing_unclipped(&c) + 0.5).abs() < 1e-9);
            assert_eq!(diagonal_pairing(&c), 0.0);
        }
        // A pronk (all legs together) has no alternation.
        let c = gait(400, 20, 10, [0.0; 4]);
        assert!(diagonal_pairing(&c).abs() < 1e-9);
    }

    #[test]
    fn random_contacts_pair_near_zero() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let c: Vec<[bool; 4]> = (0..1000)
            .map(|_| [rng.random(), rng.random(), rng.random(), rng.random()])
            .collect();
        let p = diagonal_pairing_unclipped(&c);
        assert!(p.abs() < 0.08, "random pairing {p}");
    }

    #[test]
    fn trot_with_a_lagging_diagonal_pairs_below_one() {
        // RL lags FR by a quarter cycle. At duty 0.5 a quarter-cycle lag gives correlation 0 and
        // a half-cycle lag -1: diagonals (0 + 1) / 2, others (-1 + 0 - 1 + 0) / 4, score
        // 0.5 * 0.5 + 0.5 * 0.5.
        let c = gait(400, 20, 10, [0.0, 0.5, 0.5, 0.25]);
        let p = diagonal_pairing(&c);
        assert!((p - 0.5).abs() < 1e-9, "pairing {p}");
    }

    #[test]
    fn constant_contacts_do_not_pair() {
        let c = vec![[true; 4]; 100];
        assert_eq!(diagonal_pairing(&c), 0.0);
        assert!(diagonal_pairing(&[]).is_nan());
    }

    fn sinusoid_joints(steps: usize, freq: f64, amp: [f64; 4]) -> Vec<[f64; 12]> {
        (0..steps)
            .map(|t| {
                let mut q = [0.0; 12];
                let phase = 2.0 * std::f64::consts::PI * freq * t as f64 * DT;
                for leg in 0..4 {
                    let shift = TROT[leg] * 2.0 * std::f64::consts::PI;
                    q[3 * leg] = 0.1 + 0.5 * amp[leg] * (phase + shift).sin();
                    q[3 * leg + 1] = 0.8 + amp[leg] * (phase + shift - 0.7).sin();
                    q[3 * leg + 2] = -1.5 + 1.5 * amp[leg] * (phase + shift - 1.0).sin();
                }
                q
            })
            .collect()
    }

    #[test]
    fn frequency_of_a_1_5_hz_sinusoid() {
        // 10 s at 20 Hz: the plain DFT grid is 0.1 Hz, the refined one 1/320 Hz.
        let q = sinusoid_joints(200, 1.5, [0.4; 4]);
        let f = gait_frequency_hz(&q, DT);
        assert!((f - 1.5).abs() < 0.05, "frequency {f}");
        assert!((f - 1.5).abs() < 0.01, "frequency {f}");
    }

    #[test]
    fn frequency_between_dft_bins_and_with_noise() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut q = sinusoid_joints(137, 1.37, [0.4; 4]);
        for step in q.iter_mut() {
            for v in step.iter_mut() {
                *v += 0.05 * (rng.random::<f64>() - 0.5);
            }
        }
        let f = gait_frequency_hz(&q, DT);
        assert!((f - 1.37).abs() < 0.02, "frequency {f}");
    }

    #[test]
    fn frequency_ignores_dc_and_flat_signals() {
        let flat = vec![[0.3; 12]; 100];
        assert_eq!(gait_frequency_hz(&flat, DT), 0.0);
        // A large offset plus a small 2 Hz wave: the offset must not win.
        let q: Vec<[f64; 12]> = sinusoid_joints(120, 2.0, [0.01; 4])
            .into_iter()
            .map(|mut s| {
                s.iter_mut().for_each(|v| *v += 5.0);
                s
            })
            .collect();
        let f = gait_frequency_hz(&q, DT);
        assert!((f - 2.0).abs() < 0.02, "frequency {f}");
        assert!(gait_frequency_hz(&flat[..5], DT).is_nan());
    }

    #[test]
    fn jerk_of_a_ramp_is_zero_and_of_a_cubic_is_six_c() {
        let ramp: Vec<[f64; 12]> = (0..50)
            .map(|t| std::array::from_fn(|j| 0.3 * j as f64 + 1.7 * t as f64 * DT))
            .collect();
        assert!(mean_abs_jerk(&ramp, DT).abs() < 1e-6);
        // q = c t^3 (plus lower-order terms): third derivative 6c, exact for finite differences.
        let c = 0.8;
        let cubic: Vec<[f64; 12]> = (0..50)
            .map(|t| {
                let s = t as f64 * DT;
                std::array::from_fn(|j| {
                    let sign = if j % 2 == 0 { 1.0 } else { -1.0 };
                    sign * c * s.powi(3) + 0.5 * s * s - s
                })
            })
            .collect();
        let jerk = mean_abs_jerk(&cubic, DT);
        assert!((jerk - 6.0 * c).abs() < 1e-6, "jerk {jerk}");
        assert!(mean_abs_jerk(&cubic[..3], DT).is_nan());
    }

    #[test]
    fn symmetric_legs_have_zero_index_and_asymmetric_known_index() {
        let c = gait(200, 20, 10, TROT);
        let q = sinusoid_joints(200, 1.0, [0.4; 4]);
        assert!(symmetry_index(&c, &q).abs() < 1e-9);
        // Left legs (FL, RL) swing 0.4, right legs (FR, RR) 0.2: each amplitude index is
        // |0.4 - 0.2| / 0.3 = 2/3; duty factors are equal. Mean over 4 features: 3 * (2/3) / 4.
        let q = sinusoid_joints(200, 1.0, [0.2, 0.4, 0.2, 0.4]);
        let s = symmetry_index(&c, &q);
        assert!((s - 0.5).abs() < 1e-9, "symmetry {s}");
        // Right feet down 75 % and left 25 % of the time: duty index |0.25-0.75|/0.5 = 1.
        let c: Vec<[bool; 4]> = (0..200)
            .map(|t| {
                let r = t % 4 != 0;
                let l = t % 4 == 0;
                [r, l, r, l]
            })
            .collect();
        let q = sinusoid_joints(200, 1.0, [0.4; 4]);
        let s = symmetry_index(&c, &q);
        assert!((s - 0.25).abs() < 1e-9, "symmetry {s}");
    }

    #[test]
    fn duty_factor_is_the_contact_fraction() {
        let c = gait(400, 20, 12, TROT);
        assert!((duty_factor(&c) - 0.6).abs() < 1e-9);
        // Legs down 100 %, 50 %, 25 %, 0 %: mean 0.4375.
        let c: Vec<[bool; 4]> = (0..8)
            .map(|t| [true, t % 2 == 0, t % 4 == 0, false])
            .collect();
        assert!((duty_factor(&c) - 0.4375).abs() < 1e-12);
    }

    #[test]
    fn drift_is_the_sideways_displacement() {
        let xy: Vec<[f64; 2]> = (0..100)
            .map(|t| {
                [
                    0.03 * t as f64,
                    0.2 - 0.004 * t as f64 + 0.01 * (t as f64).sin(),
                ]
            })
            .collect();
        let expected = (xy[99][1] - xy[0][1]).abs();
        assert!((lateral_drift_m(&xy) - expected).abs() < 1e-12);
        assert!((lateral_drift_m(&[[0.0, 1.0], [5.0, -0.5]]) - 1.5).abs() < 1e-12);
        assert!(lateral_drift_m(&[]).is_nan());
    }

    #[test]
    fn episode_metrics_and_their_mean() {
        let c = gait(200, 20, 10, TROT);
        let q = sinusoid_joints(200, 1.5, [0.4; 4]);
        let xy: Vec<[f64; 2]> = (0..200)
            .map(|t| [0.035 * t as f64, 0.001 * t as f64])
            .collect();
        let z: Vec<[f64; 4]> = c
            .iter()
            .map(|k| k.map(|on| if on { 0.02 } else { 0.07 }))
            .collect();
        let m = GaitMetrics::of_episode(&c, &q, &xy, &z, DT);
        assert!(
            (m.foot_clearance_m - 0.05).abs() < 1e-12,
            "{}",
            m.foot_clearance_m
        );
        assert!((m.gait_frequency_hz - 1.5).abs() < 0.01);
        assert!((m.diagonal_pairing - 1.0).abs() < 1e-9);
        assert!(m.symmetry_index.abs() < 1e-9);
        assert!((m.lateral_drift_m - 0.199).abs() < 1e-9);
        assert!((m.duty_factor - 0.5).abs() < 1e-12);

        let mut other = m;
        other.lateral_drift_m = 0.401;
        other.mean_abs_jerk = f64::NAN;
        let mean = mean_over_episodes(&[m, other]).unwrap();
        assert!((mean.lateral_drift_m - 0.3).abs() < 1e-12);
        assert_eq!(mean.mean_abs_jerk, m.mean_abs_jerk);
        assert!(mean_over_episodes(&[]).is_none());

        let json = serde_json::to_value(m).unwrap();
        for key in [
            "gait_frequency_hz",
            "diagonal_pairing",
            "symmetry_index",
            "mean_abs_jerk",
            "lateral_drift_m",
            "duty_factor",
            "foot_clearance_m",
        ] {
            assert!(json.get(key).is_some(), "missing {key}");
        }
    }
}
