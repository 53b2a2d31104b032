//! The sinusoidal trotting gait prior, eqs. 7–13, and (ours, issue 23) its generalizations:
//! the leg phase offsets of a gait preset (`crate::gait`) in place of eqs. 7–10, and the
//! velocity-conditioned prior of [`TrotPrior::commanded_targets`] (docs/commands.md).
//!
//! Legs are ordered FR, FL, RR, RL and joints hip (abduction), thigh, calf, so joint
//! index `3 * leg + joint` matches the action and state layout.

use crate::command::Command;
use crate::config::PriorConfig;
use std::f64::consts::{PI, TAU};

/// Leg names in the project's order (index 0..4).
pub const LEGS: [&str; 4] = ["FR", "FL", "RR", "RL"];

/// Joint names within a leg, in index order.
pub const JOINTS: [&str; 3] = ["hip", "thigh", "calf"];

/// Phase offset of each leg relative to the global phase φ(t), eqs. 7–10:
/// FR and RL at φ, FL and RR at φ + π (the `trot` preset of `crate::gait`).
pub const LEG_PHASE_OFFSET: [f64; 4] = [0.0, PI, PI, 0.0];

/// Side of each leg for the turning term: +1 for the right legs (FR, RR), −1 for the left.
pub const LEG_SIDE: [f64; 4] = [1.0, -1.0, 1.0, -1.0];

/// The trot prior with its parameters (with `prior.gait` another gait's phase offsets).
#[derive(Debug, Clone)]
pub struct TrotPrior {
    cfg: PriorConfig,
    offsets: [f64; 4],
}

impl TrotPrior {
    pub fn new(cfg: &PriorConfig) -> Self {
        Self {
            cfg: cfg.clone(),
            offsets: cfg.leg_phase_offsets(),
        }
    }

    /// The gait frequency (Hz) under command `c`: f(c) = f + k_f |v_x| (eq. C1 of
    /// docs/commands.md; f, eq. 7's, when k_f = 0).
    pub fn frequency(&self, c: &Command) -> f64 {
        self.cfg.frequency + self.cfg.gains.frequency * c.vx.abs()
    }

    /// The advance of the phase over `dt` seconds beyond the paper's 2π f dt, under command
    /// `c`: 2π k_f |v_x| dt. The environment sums it into the phase shift of
    /// [`TrotPrior::phase_shifted`], so that φ stays continuous when the command changes.
    pub fn extra_phase(&self, c: &Command, dt: f64) -> f64 {
        TAU * self.cfg.gains.frequency * c.vx.abs() * dt
    }

    /// φ(t) = (2π f t + shift) mod 2π; `shift` = 0 is [`TrotPrior::phase`] exactly.
    pub fn phase_shifted(&self, t: f64, shift: f64) -> f64 {
        (TAU * self.cfg.frequency * t + shift).rem_euclid(TAU)
    }

    /// The velocity-conditioned prior (eqs. C2–C5 of docs/commands.md) at global phase `phi`
    /// under command `c`. For leg i with side s_i (+1 right, −1 left):
    ///
    /// - q_hip,i = q⁰_hip + σ_i A_hip sin φ_i + k_y v_y sin(φ_i + ψ_thigh)   (C4: abduction serves v_y)
    /// - q_thigh,i = q⁰_thigh + k_p v_x + A_thigh,i sin(φ_i + ψ_thigh),
    ///   A_thigh,i = A_thigh + k_x v_x + s_i k_ω ω_z   (C2, C5: stride grows with v_x; right
    ///   legs stride longer to turn left)
    /// - q_calf,i = q⁰_calf + A_calf sin(φ_i + ψ_calf)   (eq. 13)
    ///
    /// With ψ_s set (`stride_phase`) the stride, turn and lateral terms ride on
    /// sin(φ_i + ψ_s) instead (C2′, C4′). The thigh's own swing has the amplitude
    /// A_thigh + k_r min(v_x, 0) + s_i k_ωs ω_z (C2''; A_thigh unless `reverse` or `turn_swing`
    /// is set).
    ///
    /// With every gain of `prior.gains` zero this is eqs. 11–13 at φ, bit for bit.
    pub fn commanded_targets(&self, phi: f64, cmd: &Command, out: &mut [f64; 12]) {
        let c = &self.cfg;
        let g = &c.gains;
        for leg in 0..4 {
            let phi_i = phi + self.offsets[leg];
            let stride = g.stride * cmd.vx + LEG_SIDE[leg] * g.turn * cmd.wz;
            // C2'': the thigh's own swing, turned round for backward commands and wider on
            // the outer side of a turn
            let a_thigh =
                c.a_thigh + g.reverse * cmd.vx.min(0.0) + LEG_SIDE[leg] * g.turn_swing * cmd.wz;
            let swing = (phi_i + c.psi_thigh).sin();
            // the stride, turn and lateral terms' phase: ψ_s, or the thigh's own ψ_thigh
            let (thigh, push) = match g.stride_phase {
                None => ((a_thigh + stride) * swing, swing),
                Some(psi_s) => {
                    let push = (phi_i + psi_s).sin();
                    (a_thigh * swing + stride * push, push)
                }
            };
            let lateral = g.lateral * cmd.vy * push;
            out[3 * leg] = c.neutral[0] + c.abduction_sign[leg] * c.a_hip * phi_i.sin() + lateral;
            out[3 * leg + 1] = c.neutral[1] + g.pitch * cmd.vx + thigh;
            out[3 * leg + 2] = c.neutral[2] + c.a_calf * (phi_i + c.psi_calf).sin();
        }
    }

    /// Which legs the prior has in stance at global phase `phi`: sin(φ_i + ψ_calf) ≥ 0, the
    /// half-cycle in which the calf of eq. 13 is extended (the other half lifts the foot).
    pub fn stance(&self, phi: f64) -> [bool; 4] {
        std::array::from_fn(|leg| (phi + self.offsets[leg] + self.cfg.psi_calf).sin() >= 0.0)
    }

    /// Global phase φ(t) = 2π f t mod 2π.
    pub fn phase(&self, t: f64) -> f64 {
        (TAU * self.cfg.frequency * t).rem_euclid(TAU)
    }

    /// Phase of leg `leg` at time t, eqs. 7–10.
    pub fn leg_phase(&self, leg: usize, t: f64) -> f64 {
        self.phase(t) + self.offsets[leg]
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
    use crate::config::PriorGains;
    use crate::gait::Gait;

    fn gains(stride: f64, pitch: f64, lateral: f64, turn: f64, frequency: f64) -> TrotPrior {
        TrotPrior::new(&PriorConfig {
            gains: PriorGains {
                stride,
                pitch,
                lateral,
                turn,
                frequency,
                ..PriorGains::default()
            },
            ..PriorConfig::default()
        })
    }

    #[test]
    fn with_zero_gains_the_commanded_prior_is_the_paper_prior_exactly() {
        let paper = prior();
        let zero = gains(0.0, 0.0, 0.0, 0.0, 0.0);
        let (mut a, mut b) = ([0.0; 12], [0.0; 12]);
        for k in 0..500 {
            let t = k as f64 * 0.05;
            let cmd = Command::new(0.9 - k as f64 * 0.003, 0.2, -0.7);
            paper.targets(t, &mut a);
            assert_eq!(zero.phase_shifted(t, 0.0), paper.phase(t));
            assert_eq!(zero.extra_phase(&cmd, 0.05), 0.0);
            zero.commanded_targets(zero.phase_shifted(t, 0.0), &cmd, &mut b);
            assert_eq!(a, b, "t = {t}");
            assert_eq!(zero.frequency(&cmd), 1.0);
        }
        // and the trot preset is the paper's offsets
        let trot = TrotPrior::new(&PriorConfig {
            gait: Gait::Trot,
            ..PriorConfig::default()
        });
        for k in 0..100 {
            let t = k as f64 * 0.031;
            paper.targets(t, &mut a);
            trot.targets(t, &mut b);
            assert_eq!(a, b);
        }
    }

    /// Half the peak-to-peak range of joint `j` of leg `leg` over a cycle.
    fn amplitude(p: &TrotPrior, cmd: &Command, leg: usize, j: usize) -> (f64, f64) {
        let mut q = [0.0; 12];
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for k in 0..2000 {
            p.commanded_targets(k as f64 * TAU / 2000.0, cmd, &mut q);
            lo = lo.min(q[3 * leg + j]);
            hi = hi.max(q[3 * leg + j]);
        }
        ((hi - lo) / 2.0, (hi + lo) / 2.0)
    }

    #[test]
    fn stride_grows_with_vx_and_the_hip_pitch_offset_follows_it() {
        let p = gains(0.2, 0.1, 0.0, 0.0, 0.0);
        let (slow, mid_slow) = amplitude(&p, &Command::new(0.0, 0.0, 0.0), 0, 1);
        let (fast, mid_fast) = amplitude(&p, &Command::new(1.0, 0.0, 0.0), 0, 1);
        assert!(
            (slow - 0.4).abs() < 1e-4 && (fast - 0.6).abs() < 1e-4,
            "{slow} {fast}"
        );
        assert!((mid_slow - 0.9).abs() < 1e-4 && (mid_fast - 1.0).abs() < 1e-4);
        // the calf is eq. 13 whatever the command
        let (calf, _) = amplitude(&p, &Command::new(1.0, 0.0, 0.0), 0, 2);
        assert!((calf - 0.6).abs() < 1e-4);
    }

    #[test]
    fn a_stride_phase_moves_the_stride_turn_and_lateral_terms_to_it() {
        let psi_s = -1.8;
        let p = TrotPrior::new(&PriorConfig {
            gains: PriorGains {
                stride: 0.5,
                lateral: -0.4,
                turn: 0.2,
                stride_phase: Some(psi_s),
                ..PriorGains::default()
            },
            ..PriorConfig::default()
        });
        let paper = prior();
        let cmd = Command::new(0.8, 0.2, -0.6);
        let (mut q, mut base) = ([0.0; 12], [0.0; 12]);
        for k in 0..300 {
            let phi = k as f64 * TAU / 300.0;
            p.commanded_targets(phi, &cmd, &mut q);
            paper.commanded_targets(phi, &cmd, &mut base);
            for leg in 0..4 {
                let push = (phi + p.offsets[leg] + psi_s).sin();
                let stride = 0.5 * cmd.vx + LEG_SIDE[leg] * 0.2 * cmd.wz;
                let dq = [-0.4 * cmd.vy * push, stride * push, 0.0];
                for j in 0..3 {
                    let d = q[3 * leg + j] - base[3 * leg + j];
                    assert!(
                        (d - dq[j]).abs() < 1e-12,
                        "leg {leg} joint {j}: {d} vs {}",
                        dq[j]
                    );
                }
            }
        }
        // unset, the terms take the thigh's phase: the prior of the gains alone
        let unset = TrotPrior::new(&PriorConfig {
            gains: PriorGains {
                stride: 0.5,
                ..PriorGains::default()
            },
            ..PriorConfig::default()
        });
        let at_thigh = TrotPrior::new(&PriorConfig {
            gains: PriorGains {
                stride: 0.5,
                stride_phase: Some(PriorConfig::default().psi_thigh),
                ..PriorGains::default()
            },
            ..PriorConfig::default()
        });
        for k in 0..100 {
            let phi = k as f64 * 0.07;
            unset.commanded_targets(phi, &cmd, &mut q);
            at_thigh.commanded_targets(phi, &cmd, &mut base);
            for (a, b) in q.iter().zip(&base) {
                assert!((a - b).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn abduction_serves_vy_with_its_sign() {
        let p = gains(0.0, 0.0, 0.3, 0.0, 0.0);
        let mut q = [0.0; 12];
        let mut base = [0.0; 12];
        let zero = gains(0.0, 0.0, 0.0, 0.0, 0.0);
        // at φ_i + ψ_thigh = π/2 the lateral term is +k_y v_y on every leg
        for leg in 0..4 {
            let phi =
                std::f64::consts::FRAC_PI_2 - PriorConfig::default().psi_thigh - zero.offsets[leg];
            for vy in [-0.3, 0.3] {
                p.commanded_targets(phi, &Command::new(0.0, vy, 0.0), &mut q);
                zero.commanded_targets(phi, &Command::new(0.0, vy, 0.0), &mut base);
                let d = q[3 * leg] - base[3 * leg];
                assert!((d - 0.3 * vy).abs() < 1e-12, "leg {leg} vy {vy}: {d}");
                // thigh and calf untouched
                assert_eq!(q[3 * leg + 1], base[3 * leg + 1]);
                assert_eq!(q[3 * leg + 2], base[3 * leg + 2]);
            }
        }
    }

    #[test]
    fn turning_left_lengthens_the_right_strides() {
        let p = gains(0.0, 0.0, 0.0, 0.1, 0.0);
        let left_turn = Command::new(0.0, 0.0, 1.0);
        for (leg, side) in LEG_SIDE.iter().enumerate() {
            let (a, _) = amplitude(&p, &left_turn, leg, 1);
            let expected = 0.4 + 0.1 * side;
            assert!((a - expected).abs() < 1e-4, "leg {leg}: {a}");
        }
        let (fr, _) = amplitude(&p, &Command::new(0.0, 0.0, -1.0), 0, 1);
        let (fl, _) = amplitude(&p, &Command::new(0.0, 0.0, -1.0), 1, 1);
        assert!(fr < fl, "turning right: the left legs stride longer");
    }

    #[test]
    fn reverse_turns_the_thighs_own_swing_round_for_backward_commands_only() {
        let p = TrotPrior::new(&PriorConfig {
            gains: PriorGains {
                reverse: 1.6,
                turn_swing: 0.3,
                stride_phase: Some(-1.8),
                ..PriorGains::default()
            },
            ..PriorConfig::default()
        });
        let paper = prior();
        let (mut q, mut base) = ([0.0; 12], [0.0; 12]);
        for (vx, wz) in [(-0.5, 0.0), (0.7, 0.0), (0.0, 1.0), (-0.25, -0.5)] {
            let cmd = Command::new(vx, 0.0, wz);
            for k in 0..300 {
                let phi = k as f64 * TAU / 300.0;
                p.commanded_targets(phi, &cmd, &mut q);
                paper.commanded_targets(phi, &cmd, &mut base);
                for leg in 0..4 {
                    // C2'': A_thigh + k_r min(v_x, 0) + s_i k_ws w_z on eq. 12's swing
                    let a = 0.4 + 1.6 * f64::min(vx, 0.0) + LEG_SIDE[leg] * 0.3 * wz;
                    let swing = (phi + p.offsets[leg] + PriorConfig::default().psi_thigh).sin();
                    let d = q[3 * leg + 1] - (base[3 * leg + 1] + (a - 0.4) * swing);
                    assert!(d.abs() < 1e-12, "vx {vx} wz {wz} leg {leg}: {d}");
                    assert_eq!(q[3 * leg], base[3 * leg]);
                    assert_eq!(q[3 * leg + 2], base[3 * leg + 2]);
                }
            }
        }
        // at -0.5 m/s the swing is -0.4: eq. 12's half a cycle on
        let (a, _) = amplitude(&p, &Command::new(-0.5, 0.0, 0.0), 0, 1);
        assert!((a - 0.4).abs() < 1e-4, "{a}");
    }

    #[test]
    fn frequency_grows_with_speed_and_the_phase_stays_continuous() {
        let p = gains(0.0, 0.0, 0.0, 0.0, 0.5);
        assert_eq!(p.frequency(&Command::new(1.0, 0.0, 0.0)), 1.5);
        assert_eq!(p.frequency(&Command::new(-1.0, 0.0, 0.0)), 1.5);
        // integrating the extra phase at 1.5 Hz for 1 s: 1.5 cycles, φ = π
        let c = Command::new(1.0, 0.0, 0.0);
        let mut shift = 0.0;
        for _ in 0..20 {
            shift += p.extra_phase(&c, 0.05);
        }
        assert!((p.phase_shifted(1.0, shift) - PI).abs() < 1e-9);
    }

    #[test]
    fn gait_presets_set_the_leg_phases() {
        for g in Gait::ALL {
            let p = TrotPrior::new(&PriorConfig {
                gait: g,
                ..PriorConfig::default()
            });
            for leg in 0..4 {
                let d = p.leg_phase(leg, 0.3) - p.phase(0.3);
                assert!((d - g.phase_offsets()[leg]).abs() < 1e-12, "{g:?} {leg}");
            }
        }
        // explicit offsets win over the preset
        let p = TrotPrior::new(&PriorConfig {
            gait: Gait::Pace,
            phase_offsets: Some([0.0, 1.0, 2.0, 3.0]),
            ..PriorConfig::default()
        });
        assert!((p.leg_phase(3, 0.0) - 3.0).abs() < 1e-12);
    }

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
