//! The reward, eq. 15: r = w·exp(−(v − v*)²/σ²) + b·alive; and (ours, issue 23) the
//! command-tracking reward of `[reward.tracking]`, eq. C6 of docs/commands.md.

use common::command::Command;
use common::config::{GaitReward, RewardConfig, TrackingReward};

/// Eq. 15 with the config's weights: `v` is the forward (world x) velocity of the base
/// over the control step, `alive` is false on the step that ends in a fall.
pub(crate) fn reward(cfg: &RewardConfig, v: f64, alive: bool) -> f64 {
    let dv = v - cfg.target_velocity;
    let tracking =
        cfg.velocity_weight * (-(dv * dv) / (cfg.velocity_sigma * cfg.velocity_sigma)).exp();
    tracking + if alive { cfg.alive_bonus } else { 0.0 }
}

/// Eq. C6: r = b·alive + w_v exp(−|v_cmd,xy − v_xy|²/σ_v²) + w_ω exp(−(ω_cmd − ω_z)²/σ_ω²),
/// with `v_xy` the heading-frame planar velocity and `wz` the yaw rate over the step.
pub(crate) fn tracking_reward(
    cfg: &TrackingReward,
    alive_bonus: f64,
    cmd: &Command,
    v_xy: [f64; 2],
    wz: f64,
    alive: bool,
) -> f64 {
    let (ex, ey) = (cmd.vx - v_xy[0], cmd.vy - v_xy[1]);
    let ew = cmd.wz - wz;
    let lin = cfg.velocity_weight
        * (-(ex * ex + ey * ey) / (cfg.velocity_sigma * cfg.velocity_sigma)).exp();
    let ang = cfg.yaw_rate_weight * (-(ew * ew) / (cfg.yaw_rate_sigma * cfg.yaw_rate_sigma)).exp();
    lin + ang + if alive { alive_bonus } else { 0.0 }
}

/// Eq. C7: w_g times the fraction of the 4 feet whose floor contact matches the prior's
/// stance schedule (`common::prior::TrotPrior::stance`).
pub(crate) fn gait_reward(cfg: &GaitReward, stance: [bool; 4], contacts: [bool; 4]) -> f64 {
    let matching = stance.iter().zip(&contacts).filter(|(s, c)| s == c).count();
    cfg.weight * matching as f64 / 4.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gait_reward_counts_the_feet_on_schedule() {
        let g = GaitReward { weight: 0.8 };
        let stance = [true, false, false, true];
        assert_eq!(gait_reward(&g, stance, stance), 0.8);
        assert_eq!(gait_reward(&g, stance, [false, true, true, false]), 0.0);
        assert!((gait_reward(&g, stance, [true, true, false, true]) - 0.6).abs() < 1e-15);
        assert!((gait_reward(&g, stance, [true; 4]) - 0.4).abs() < 1e-15);
    }

    #[test]
    fn tracking_reward_against_a_hand_computation() {
        let c = TrackingReward {
            velocity_weight: 2.0,
            velocity_sigma: 0.5,
            yaw_rate_weight: 1.0,
            yaw_rate_sigma: 0.25,
        };
        let cmd = Command::new(0.6, -0.2, 0.5);
        // on the command: w_v + w_ω + b
        assert!((tracking_reward(&c, 0.5, &cmd, [0.6, -0.2], 0.5, true) - 3.5).abs() < 1e-12);
        // errors (0.3, 0.4) in v (|e|² = 0.25) and 0.25 in ω:
        // 2 exp(-0.25/0.25) + 1 exp(-0.0625/0.0625) + 0.5 = 3 / e + 0.5
        let r = tracking_reward(&c, 0.5, &cmd, [0.3, 0.2], 0.25, true);
        assert!((r - (3.0 * (-1.0f64).exp() + 0.5)).abs() < 1e-12, "{r}");
        // a fall loses the alive bonus only
        let r = tracking_reward(&c, 0.5, &cmd, [0.3, 0.2], 0.25, false);
        assert!((r - 3.0 * (-1.0f64).exp()).abs() < 1e-12, "{r}");
        // the lateral error counts as much as the forward one
        let a = tracking_reward(&c, 0.0, &cmd, [0.6 + 0.1, -0.2], 0.5, true);
        let b = tracking_reward(&c, 0.0, &cmd, [0.6, -0.2 - 0.1], 0.5, true);
        assert!((a - b).abs() < 1e-12);
    }

    #[test]
    fn reward_at_known_velocities() {
        let c = RewardConfig::default();
        // at the target velocity: 2.0 + 0.5
        assert!((reward(&c, 0.70, true) - 2.5).abs() < 1e-12);
        // standing still: 2 exp(-0.49/0.09) + 0.5
        let r0 = 2.0 * (-0.49f64 / 0.09).exp() + 0.5;
        assert!((reward(&c, 0.0, true) - r0).abs() < 1e-12);
        // one sigma away: 2 e^-1 + 0.5
        assert!((reward(&c, 1.0, true) - (2.0 * (-1.0f64).exp() + 0.5)).abs() < 1e-12);
        // a fall loses the alive bonus
        assert!((reward(&c, 0.70, false) - 2.0).abs() < 1e-12);
        // symmetric around the target
        assert!((reward(&c, 0.4, true) - reward(&c, 1.0, true)).abs() < 1e-12);
    }
}
