//! The state vector (Sec. IV-B), 34 values in this order:
//! base orientation quaternion (4, w x y z), base linear velocity (3) and angular
//! velocity (3) in the body frame, joint positions (12), joint velocities (12);
//! legs FR, FL, RR, RL and joints hip, thigh, calf. With the phase option, sin φ and
//! cos φ of the prior phase follow (2 more).

pub const QUAT: std::ops::Range<usize> = 0..4;
pub const LIN_VEL: std::ops::Range<usize> = 4..7;
pub const ANG_VEL: std::ops::Range<usize> = 7..10;
pub const JOINT_POS: std::ops::Range<usize> = 10..22;
pub const JOINT_VEL: std::ops::Range<usize> = 22..34;
pub const PHASE: std::ops::Range<usize> = 34..36;

/// Rotate a world-frame vector into the body frame of unit quaternion q (w, x, y, z):
/// v_body = R(q)ᵀ v_world.
pub fn world_to_body(q: &[f64], v: &[f64]) -> [f64; 3] {
    let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
    // rows of R are the body axes in world coordinates; Rᵀ v dots v with the columns
    let r = [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
        ],
        [
            2.0 * (x * y + w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - w * x),
        ],
        [
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ];
    [
        r[0][0] * v[0] + r[1][0] * v[1] + r[2][0] * v[2],
        r[0][1] * v[0] + r[1][1] * v[1] + r[2][1] * v[2],
        r[0][2] * v[0] + r[1][2] * v[1] + r[2][2] * v[2],
    ]
}

/// Fill `obs` from MuJoCo's qpos (19) and qvel (18) of the free-floating Go1. MuJoCo's
/// free joint keeps the linear velocity in the world frame and the angular velocity in
/// the body frame.
pub fn write_observation(qpos: &[f64], qvel: &[f64], phase: Option<f64>, obs: &mut [f64]) {
    let quat = &qpos[3..7];
    obs[QUAT].copy_from_slice(quat);
    obs[LIN_VEL].copy_from_slice(&world_to_body(quat, &qvel[0..3]));
    obs[ANG_VEL].copy_from_slice(&qvel[3..6]);
    obs[JOINT_POS].copy_from_slice(&qpos[7..19]);
    obs[JOINT_VEL].copy_from_slice(&qvel[6..18]);
    if let Some(phi) = phase {
        obs[PHASE.start] = phi.sin();
        obs[PHASE.start + 1] = phi.cos();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_rotation_maps_world_x_to_body() {
        // 90° yaw: body x points along world y
        let h = std::f64::consts::FRAC_PI_4;
        let q = [h.cos(), 0.0, 0.0, h.sin()];
        let v = world_to_body(&q, &[0.0, 1.0, 0.0]);
        assert!((v[0] - 1.0).abs() < 1e-12 && v[1].abs() < 1e-12 && v[2].abs() < 1e-12);
    }
}
