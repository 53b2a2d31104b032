//! The state vector (Sec. IV-B), 34 values in this order:
//! base orientation quaternion (4, w x y z), base linear velocity (3) and angular
//! velocity (3) in the body frame, joint positions (12), joint velocities (12);
//! legs FR, FL, RR, RL and joints hip, thigh, calf. With the phase option, sin φ and
//! cos φ of the prior phase follow (2 more). With `policy.orientation = "heading_free"`
//! the quaternion is the trunk's with its heading taken out ([`heading_free`]).

use common::config::Orientation;
pub use common::go1::obs::{ANG_VEL, JOINT_POS, JOINT_VEL, LIN_VEL, PHASE, QUAT};

/// Rotate a world-frame vector into the body frame of unit quaternion q (w, x, y, z):
/// v_body = R(q)ᵀ v_world. Written out rather than through nalgebra's `UnitQuaternion`
/// (the tests check it against that) because it is part of every observation: nalgebra
/// forms the diagonal of R as w² + x² − y² − z² where this has 1 − 2(y² + z²), a last-bit
/// difference that would change every training run of a seed.
pub(crate) fn world_to_body(q: &[f64], v: &[f64]) -> [f64; 3] {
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

/// The trunk orientation without its heading (eq. C8 of docs/commands.md): q_ψ⁻¹ ⊗ q for
/// unit q = (w, x, y, z), where q_ψ = (cos ψ/2, 0, 0, sin ψ/2) turns by the z-y-x Euler yaw
/// ψ = atan2(2(wz + xy), 1 − 2(y² + z²)); negated if need be so that w ≥ 0 (q and −q are
/// one rotation, and ψ's jump at ±π flips q_ψ's sign). The result is the rotation
/// R_y(pitch) R_x(roll): the same for every heading.
pub(crate) fn heading_free(q: &[f64]) -> [f64; 4] {
    let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
    let psi = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    let (s, c) = (0.5 * psi).sin_cos();
    // the Hamilton product (c, 0, 0, −s) ⊗ (w, x, y, z)
    let r = [c * w + s * z, c * x + s * y, c * y - s * x, c * z - s * w];
    if r[0] < 0.0 { r.map(|v| -v) } else { r }
}

/// Fill `obs` from MuJoCo's qpos (19) and qvel (18) of the free-floating Go1. MuJoCo's
/// free joint keeps the linear velocity in the world frame and the angular velocity in
/// the body frame.
pub(crate) fn write_observation(
    qpos: &[f64],
    qvel: &[f64],
    orientation: Orientation,
    phase: Option<f64>,
    obs: &mut [f64],
) {
    let quat = &qpos[3..7];
    match orientation {
        Orientation::Quaternion => obs[QUAT].copy_from_slice(quat),
        Orientation::HeadingFree => obs[QUAT].copy_from_slice(&heading_free(quat)),
    }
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
    use nalgebra::{UnitQuaternion, Vector3};

    #[test]
    fn yaw_rotation_maps_world_x_to_body() {
        // 90° yaw: body x points along world y
        let h = std::f64::consts::FRAC_PI_4;
        let q = [h.cos(), 0.0, 0.0, h.sin()];
        let v = world_to_body(&q, &[0.0, 1.0, 0.0]);
        assert!((v[0] - 1.0).abs() < 1e-12 && v[1].abs() < 1e-12 && v[2].abs() < 1e-12);
    }

    fn close(a: [f64; 3], b: [f64; 3]) -> bool {
        a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-12)
    }

    fn wxyz(q: UnitQuaternion<f64>) -> [f64; 4] {
        [q.w, q.i, q.j, q.k]
    }

    #[test]
    fn roll_and_pitch_rotations_map_world_axes_to_body() {
        let h = std::f64::consts::FRAC_PI_4;
        // 90° roll (about x): body y points along world z, so world z is body +y
        let roll = [h.cos(), h.sin(), 0.0, 0.0];
        assert!(close(
            world_to_body(&roll, &[0.0, 0.0, 1.0]),
            [0.0, 1.0, 0.0]
        ));
        assert!(close(
            world_to_body(&roll, &[1.0, 0.0, 0.0]),
            [1.0, 0.0, 0.0]
        ));
        // 90° pitch (about y): body x points along world −z, so world z is body −x
        let pitch = [h.cos(), 0.0, h.sin(), 0.0];
        assert!(close(
            world_to_body(&pitch, &[0.0, 0.0, 1.0]),
            [-1.0, 0.0, 0.0]
        ));
        assert!(close(
            world_to_body(&pitch, &[0.0, 1.0, 0.0]),
            [0.0, 1.0, 0.0]
        ));
    }

    /// Against nalgebra's quaternion rotation, for rolls, pitches, yaws and mixtures.
    #[test]
    fn agrees_with_nalgebra_for_any_orientation() {
        let v = Vector3::new(0.7, -1.3, 0.25);
        for (roll, pitch, yaw) in [
            (0.5, 0.0, 0.0),
            (0.0, -0.6, 0.0),
            (0.0, 0.0, 2.2),
            (0.3, -0.2, 1.0),
            (-1.1, 0.8, -2.7),
            (3.0, 1.4, 0.1),
        ] {
            let q = UnitQuaternion::from_euler_angles(roll, pitch, yaw);
            let expected = q.inverse_transform_vector(&v);
            let got = world_to_body(&wxyz(q), v.as_slice());
            assert!(
                close(got, [expected.x, expected.y, expected.z]),
                "roll {roll} pitch {pitch} yaw {yaw}: {got:?} against {expected:?}"
            );
        }
    }

    /// The heading-free orientation is R_y(pitch) R_x(roll) whatever the heading, against
    /// nalgebra's Euler angles, including headings either side of ±π and −q for q.
    #[test]
    fn heading_free_keeps_roll_and_pitch_and_drops_the_heading() {
        for (roll, pitch) in [(0.0, 0.0), (0.3, -0.2), (-0.6, 0.5), (0.05, 1.2)] {
            let want = wxyz(UnitQuaternion::from_euler_angles(roll, pitch, 0.0));
            for yaw in [0.0, 1.0, -2.5, 3.1, -3.1, std::f64::consts::PI] {
                let q = wxyz(UnitQuaternion::from_euler_angles(roll, pitch, yaw));
                for q in [q, q.map(|v| -v)] {
                    let got = heading_free(&q);
                    let err = got
                        .iter()
                        .zip(&want)
                        .map(|(a, b)| (a - b).abs())
                        .fold(0.0, f64::max);
                    assert!(
                        err < 1e-12,
                        "roll {roll} pitch {pitch} yaw {yaw}: {got:?} against {want:?}"
                    );
                }
            }
        }
    }

    /// Only the quaternion changes with the option; a pure heading leaves the identity.
    #[test]
    fn the_orientation_option_writes_only_the_quaternion() {
        let h = 0.5f64 * 2.0;
        let mut qpos = [0.0; 19];
        qpos[2] = 0.3;
        qpos[3..7].copy_from_slice(&[h.cos(), 0.0, 0.0, h.sin()]);
        let qvel: [f64; 18] = std::array::from_fn(|i| 0.1 * i as f64);
        let mut a = [0.0; 34];
        let mut b = [0.0; 34];
        write_observation(&qpos, &qvel, Orientation::Quaternion, None, &mut a);
        write_observation(&qpos, &qvel, Orientation::HeadingFree, None, &mut b);
        assert_eq!(a[4..], b[4..]);
        assert_eq!(a[QUAT], qpos[3..7]);
        let id = [1.0, 0.0, 0.0, 0.0];
        assert!(
            b[QUAT].iter().zip(&id).all(|(x, y)| (x - y).abs() < 1e-15),
            "{:?}",
            &b[QUAT]
        );
    }
}
