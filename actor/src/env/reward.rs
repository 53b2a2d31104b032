//! The reward, eq. 15: r = w·exp(−(v − v*)²/σ²) + b·alive.

use common::config::RewardConfig;

/// Eq. 15 with the config's weights: `v` is the forward (world x) velocity of the base
/// over the control step, `alive` is false on the step that ends in a fall.
pub(crate) fn reward(cfg: &RewardConfig, v: f64, alive: bool) -> f64 {
    let dv = v - cfg.target_velocity;
    let tracking =
        cfg.velocity_weight * (-(dv * dv) / (cfg.velocity_sigma * cfg.velocity_sigma)).exp();
    tracking + if alive { cfg.alive_bonus } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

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
