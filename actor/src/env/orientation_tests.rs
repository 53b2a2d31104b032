//! `policy.orientation = "heading_free"` (eq. C8) through the whole environment: the state's
//! quaternion is the simulator's with the heading taken out, and nothing else in the state
//! or in the simulation changes.

use super::Go1Env;
use super::observation::{QUAT, heading_free};
use super::pushes::heading_yaw;
use common::config::{Config, Orientation, workspace_root};

fn config(orientation: Orientation) -> Config {
    let path = workspace_root().join("configs/residual_trpo_commanded.toml");
    let mut c = Config::load(&path).unwrap();
    c.policy.orientation = orientation;
    c
}

#[test]
fn the_heading_free_state_drops_the_heading_and_nothing_else() {
    let mut plain = Go1Env::new(&config(Orientation::Quaternion), 9).unwrap();
    let mut free = Go1Env::new(&config(Orientation::HeadingFree), 9).unwrap();
    plain.reset();
    free.reset();
    // face the trunk 2 rad to the left, as a turning policy would
    let data = free.mj_data_mut();
    let (mut qpos, qvel) = (data.qpos().to_vec(), data.qvel().to_vec());
    let (s, c) = (1.0f64).sin_cos();
    let q: [f64; 4] = qpos[3..7].try_into().unwrap();
    // (c, 0, 0, s) ⊗ q
    qpos[3..7].copy_from_slice(&[
        c * q[0] - s * q[3],
        c * q[1] - s * q[2],
        c * q[2] + s * q[1],
        c * q[3] + s * q[0],
    ]);
    plain.set_state(&qpos, &qvel);
    free.set_state(&qpos, &qvel);
    for step in 0..60 {
        plain.step(&[0.0; 12]);
        free.step(&[0.0; 12]);
        let (a, b) = (plain.obs(), free.obs());
        // the same simulation, and the same state but for the quaternion
        assert_eq!(plain.base_position(), free.base_position(), "step {step}");
        assert_eq!(a[QUAT.end..], b[QUAT.end..], "step {step}");
        assert_eq!(a[QUAT], free.base_quaternion());
        assert_eq!(b[QUAT], heading_free(&free.base_quaternion()));
        assert!(
            heading_yaw(a) > 0.5,
            "step {step}: heading {}",
            heading_yaw(a)
        );
        assert!(
            heading_yaw(b).abs() < 1e-9,
            "step {step}: heading {}",
            heading_yaw(b)
        );
        assert!(b[QUAT.start] > 0.9, "step {step}: {:?}", &b[QUAT]);
    }
}
