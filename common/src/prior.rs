//! The sinusoidal trotting gait prior, eqs. 7–13.
//!
//! Legs are ordered FR, FL, RR, RL and joints hip (abduction), thigh, calf, so joint
//! index `3 * leg + joint` matches the action and state layout.

use crate::config::PriorConfig;
use std::f64::consts::{PI, TAU};

/// Leg names in the project's order (index 0..4).
pub const LEGS: [&str; 4] = ["FR", "FL", "RR", "RL"];

/// Joint names within a leg, in index order.
pub const JOINTS: [&str; 3] = ["hip", "thigh", "calf"];

/// Phase offset of each leg relative to the global phase φ(t), eqs. 7–10:
/// FR and RL at φ, FL and RR at φ + π.
pub const LEG_PHASE_OFFSET: [f64; 4] = [0.0, PI, PI, 0.0];

/// The trot prior with its parameters.
#[derive(Debug, Clone)]
pub struct TrotPrior {
    cfg: PriorConfig,
}

impl TrotPrior {
    pub fn new(cfg: &PriorConfig) -> Self {
        Self { cfg: cfg.clone() }
    }

    /// Global phase φ(t) = 2π f t mod 2π.
    pub fn phase(&self, t: f64) -> f64 {
        (TAU * self.cfg.frequency * t).rem_euclid(TAU)
    }

    /// Phase of leg `leg` at time t, eqs. 7–10.
    pub fn leg_phase(&self, leg: usize, t: f64) -> f64 {
        self.phase(t) + LEG_PHASE_OFFSET[leg]
    }

    /// The 12 joint targets a_prior(t), eqs. 11–13.
    pub fn targets(&self, t: f64, out: &mut [f64; 12]) {
        let c = &self.cfg;
        for leg in 0..4 {
            let phi = self.leg_phase(leg, t);
            // eq. 11 (with an optional per-leg sign for mirrored abduction)
            out[3 * leg] = c.neutral[0] + c.abduction_sign[leg] * c.a_hip * phi.sin();
            // eq. 12
            out[3 * leg + 1] = c.neutral[1] + c.a_thigh * (phi + c.psi_thigh).sin();
            // eq. 13
            out[3 * leg + 2] = c.neutral[2] + c.a_calf * (phi + c.psi_calf).sin();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn prior() -> TrotPrior {
        TrotPrior::new(&PriorConfig::default())
    }

    #[test]
    fn diagonal_pairs_in_phase_and_pairs_half_a_cycle_apart() {
        let p = prior();
        let (mut a, mut b) = ([0.0; 12], [0.0; 12]);
        for k in 0..200 {
            let t = k as f64 * 0.0137;
            p.targets(t, &mut a);
            // FR == RL and FL == RR at every instant
            for j in 0..3 {
                assert!((a[j] - a[9 + j]).abs() < 1e-12);
                assert!((a[3 + j] - a[6 + j]).abs() < 1e-12);
            }
            // FL at t equals FR half a period later (f = 1 Hz: 0.5 s)
            p.targets(t + 0.5, &mut b);
            for j in 0..3 {
                assert!((a[3 + j] - b[j]).abs() < 1e-9, "t={t} j={j}");
            }
        }
    }

    #[test]
    fn amplitudes_and_neutral_positions() {
        let p = prior();
        let mut q = [0.0; 12];
        let mut lo = [f64::INFINITY; 12];
        let mut hi = [f64::NEG_INFINITY; 12];
        for k in 0..1000 {
            p.targets(k as f64 * 0.001, &mut q);
            for i in 0..12 {
                lo[i] = lo[i].min(q[i]);
                hi[i] = hi[i].max(q[i]);
            }
        }
        let amp = [0.1, 0.4, 0.6];
        let neutral = [0.0, 0.9, -1.8];
        for i in 0..12 {
            let j = i % 3;
            assert!(((hi[i] - lo[i]) / 2.0 - amp[j]).abs() < 1e-4, "joint {i}");
            assert!(
                ((hi[i] + lo[i]) / 2.0 - neutral[j]).abs() < 1e-4,
                "joint {i}"
            );
        }
    }

    #[test]
    fn joint_phase_offsets_follow_eqs_12_13() {
        let p = prior();
        let mut q = [0.0; 12];
        // at t = 0 FR has φ = 0: hip at neutral, thigh at 0.9 + 0.4 sin(-π/4)
        p.targets(0.0, &mut q);
        assert!(q[0].abs() < 1e-12);
        assert!((q[1] - (0.9 + 0.4 * (-PI / 4.0).sin())).abs() < 1e-12);
        assert!((q[2] - (-1.8 + 0.6 * (-PI / 3.0).sin())).abs() < 1e-12);
        // a quarter period later the hip peaks
        p.targets(0.25, &mut q);
        assert!((q[0] - 0.1).abs() < 1e-12);
    }

    #[test]
    fn abduction_sign_mirrors_one_leg() {
        let cfg = PriorConfig {
            abduction_sign: [-1.0, 1.0, -1.0, 1.0],
            ..PriorConfig::default()
        };
        let p = TrotPrior::new(&cfg);
        let mut q = [0.0; 12];
        p.targets(0.25, &mut q);
        assert!((q[0] + 0.1).abs() < 1e-12);
        assert!((q[9] - 0.1).abs() < 1e-12);
    }
}
