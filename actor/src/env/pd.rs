//! The PD law that turns joint position targets into motor torques (Sec. IV-B):
//! τ = Kp (q* − q) − Kd q̇, clipped to the Go1 torque limits, at every physics step; with a
//! motor strength s ≠ 1 (`[perturb]`), s τ clipped to s times the limits.

pub(crate) use common::go1::TORQUE_LIMITS;

/// Write the 12 clipped PD torques into `tau`.
pub(crate) fn pd_torques(
    kp: f64,
    kd: f64,
    strength: f64,
    target: &[f64; 12],
    q: &[f64],
    qd: &[f64],
    tau: &mut [f64],
) {
    for i in 0..12 {
        let lim = TORQUE_LIMITS[i % 3];
        let t = kp * (target[i] - q[i]) - kd * qd[i];
        tau[i] = if strength == 1.0 {
            t.clamp(-lim, lim)
        } else {
            (strength * t).clamp(-strength * lim, strength * lim)
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn torques_follow_the_law_and_clip_at_the_limits() {
        let mut target = [0.0; 12];
        let q = [0.0; 12];
        let mut qd = [0.0; 12];
        let mut tau = [0.0; 12];
        target[0] = 0.1; // 20 * 0.1 = 2 N·m, inside the limit
        qd[1] = 4.0; // -0.5 * 4 = -2 N·m
        target[2] = 10.0; // 200 N·m wanted, knee clips at 35.55
        target[3] = -10.0; // abduction clips at -23.7
        target[4] = 5.0; // hip clips at 23.7
        pd_torques(20.0, 0.5, 1.0, &target, &q, &qd, &mut tau);
        assert!((tau[0] - 2.0).abs() < 1e-12);
        assert!((tau[1] + 2.0).abs() < 1e-12);
        assert_eq!(tau[2], 35.55);
        assert_eq!(tau[3], -23.7);
        assert_eq!(tau[4], 23.7);
        assert!(tau.iter().all(|t| t.abs() <= 35.55));
        // a weaker motor: the torque and its limit scale
        let mut weak = [0.0; 12];
        pd_torques(20.0, 0.5, 0.5, &target, &q, &qd, &mut weak);
        assert!((weak[0] - 1.0).abs() < 1e-12);
        assert_eq!(weak[2], 0.5 * 35.55);
    }
}
