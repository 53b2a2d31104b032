//! Observation noise (`[perturb.obs_noise]`, ours): uniform noise of a half-width per group
//! of the state vector, added to every observation the environment hands out.

use super::observation::{ANG_VEL, JOINT_POS, JOINT_VEL, LIN_VEL, QUAT};
use common::perturb::ObsNoise;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Add the noise of `n` to `obs` (the phase entries, if any, are left alone).
pub(crate) fn add_obs_noise(n: &ObsNoise, rng: &mut ChaCha8Rng, obs: &mut [f64]) {
    for (range, h) in [
        (QUAT, n.quat),
        (LIN_VEL, n.lin_vel),
        (ANG_VEL, n.ang_vel),
        (JOINT_POS, n.joint_pos),
        (JOINT_VEL, n.joint_vel),
    ] {
        if h > 0.0 {
            for v in &mut obs[range] {
                *v += rng.random_range(-h..=h);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn noise_stays_within_each_groups_half_width() {
        let n = ObsNoise {
            joint_pos: 0.01,
            joint_vel: 0.5,
            ..Default::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut max = [0.0f64; 2];
        for _ in 0..500 {
            let mut obs = vec![1.0; 36];
            add_obs_noise(&n, &mut rng, &mut obs);
            for i in QUAT.chain(LIN_VEL).chain(ANG_VEL).chain(34..36) {
                assert_eq!(obs[i], 1.0, "entry {i} has no noise");
            }
            for i in JOINT_POS {
                max[0] = max[0].max((obs[i] - 1.0).abs());
            }
            for i in JOINT_VEL {
                max[1] = max[1].max((obs[i] - 1.0).abs());
            }
        }
        assert!(max[0] <= 0.01 && max[0] > 0.009, "{max:?}");
        assert!(max[1] <= 0.5 && max[1] > 0.45, "{max:?}");
    }
}
