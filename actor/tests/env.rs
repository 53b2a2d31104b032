//! Environment tests on the real MuJoCo model: observation layout, fall detection,
//! truncation, divergence handling, residual bound, determinism.

use actor::env::observation::{JOINT_POS, JOINT_VEL, LIN_VEL, PHASE, QUAT};
use actor::env::{Go1Env, HOME_HEIGHT};
use common::config::{ActionMode, Config};

fn cfg() -> Config {
    Config::load(&common::config::workspace_root().join("configs/residual_trpo.toml")).unwrap()
}

#[test]
fn observation_layout_and_unit_quaternion() {
    let c = cfg();
    let mut env = Go1Env::new(&c, 1).unwrap();
    let obs = env.reset().to_vec();
    assert_eq!(obs.len(), 34);
    let qn: f64 = obs[QUAT].iter().map(|x| x * x).sum();
    assert!((qn - 1.0).abs() < 1e-9);
    // joint positions near the home pose (noise ±0.02)
    let home = [0.0, 0.9, -1.8];
    for (i, q) in obs[JOINT_POS].iter().enumerate() {
        assert!((q - home[i % 3]).abs() <= 0.0201, "joint {i}: {q}");
    }
    for v in &obs[JOINT_VEL] {
        assert!(v.abs() <= 0.0201);
    }
    for _ in 0..20 {
        env.step(&[0.0; 12]);
        let o = env.obs();
        let qn: f64 = o[QUAT].iter().map(|x| x * x).sum();
        assert!((qn - 1.0).abs() < 1e-6);
        // the joint positions in the state are the simulator's
        assert_eq!(&o[JOINT_POS], env.joint_positions());
    }
    // the phase option appends sin and cos of the prior phase
    let mut c2 = c.clone();
    c2.policy.phase_in_state = true;
    let mut env = Go1Env::new(&c2, 1).unwrap();
    env.reset();
    for _ in 0..5 {
        env.step(&[0.0; 12]);
    }
    let o = env.obs();
    assert_eq!(o.len(), 36);
    let phi = env.phase();
    assert!((o[PHASE.start] - phi.sin()).abs() < 1e-12);
    assert!((o[PHASE.start + 1] - phi.cos()).abs() < 1e-12);
}

#[test]
fn body_frame_velocity_is_rotated() {
    let c = cfg();
    let mut env = Go1Env::new(&c, 1).unwrap();
    env.reset();
    // trunk yawed by 90°, moving along world +y at 1 m/s: body x velocity is +1
    let h = std::f64::consts::FRAC_PI_4;
    let mut qpos = [0.0; 19];
    qpos[2] = 0.5;
    qpos[3] = h.cos();
    qpos[6] = h.sin();
    qpos[7..19].copy_from_slice(&[0.0, 0.9, -1.8].repeat(4));
    let mut qvel = [0.0; 18];
    qvel[1] = 1.0;
    env.set_state(&qpos, &qvel);
    // the observation refreshes at the next step; one control step in the air keeps vy
    env.step(&[0.0; 12]);
    let v = &env.obs()[LIN_VEL];
    assert!((v[0] - 1.0).abs() < 0.05, "{v:?}");
    assert!(v[1].abs() < 0.05, "{v:?}");
}

#[test]
fn fall_is_detected_when_the_trunk_is_dropped_on_the_floor() {
    let c = cfg();
    let mut env = Go1Env::new(&c, 2).unwrap();
    env.reset();
    // upside down, trunk centre 5 cm above the floor (its cylinders reach 5.8 cm)
    let mut qpos = [0.0; 19];
    qpos[2] = 0.05;
    qpos[4] = 1.0; // 180° about x
    qpos[7..19].copy_from_slice(&[0.0, 0.9, -1.8].repeat(4));
    env.set_state(&qpos, &[0.0; 18]);
    let out = env.step(&[0.0; 12]);
    assert!(out.terminated && !out.truncated && !out.diverged, "{out:?}");
    // a fall loses the alive bonus
    assert!(out.reward < c.reward.velocity_weight + 1e-9);
}

#[test]
fn standing_does_not_count_as_a_fall() {
    let c = cfg();
    let mut env = Go1Env::new(&c, 3).unwrap();
    env.reset();
    for _ in 0..40 {
        let out = env.step(&[0.0; 12]);
        assert!(!out.terminated);
    }
    assert!(env.base_position()[2] > 0.15 && env.base_position()[2] < HOME_HEIGHT + 0.02);
}

#[test]
fn truncation_at_exactly_the_episode_length() {
    let mut c = cfg();
    c.policy.mode = ActionMode::PriorOnly;
    let mut env = Go1Env::new(&c, 4).unwrap();
    env.reset();
    let mut steps = 0;
    loop {
        let out = env.step(&[0.0; 12]);
        steps += 1;
        assert!(!out.terminated, "the prior fell at step {steps}");
        if out.truncated {
            break;
        }
        assert!(steps < 1000);
    }
    assert_eq!(steps, 1000);
}

#[test]
fn nan_state_ends_the_episode_without_a_panic() {
    let c = cfg();
    let mut env = Go1Env::new(&c, 5).unwrap();
    env.reset();
    let mut qpos = [0.0; 19];
    qpos[2] = 0.27;
    qpos[3] = 1.0;
    qpos[7..19].copy_from_slice(&[0.0, 0.9, -1.8].repeat(4));
    let mut qvel = [0.0; 18];
    qvel[8] = f64::NAN;
    env.set_state(&qpos, &qvel);
    let out = env.step(&[0.0; 12]);
    assert!(out.diverged && out.terminated, "{out:?}");
    assert!(out.reward.is_finite());
    assert!(env.obs().iter().all(|x| x.is_finite()));
    // and the environment is usable after a reset
    env.reset();
    assert!(!env.step(&[0.0; 12]).terminated);
    // a NaN action never reaches the simulator
    let out = env.step(&[f64::NAN; 12]);
    assert!(!out.diverged);
}

#[test]
fn executed_targets_respect_the_residual_bound() {
    let c = cfg();
    let mut env = Go1Env::new(&c, 6).unwrap();
    env.reset();
    for k in 0..10 {
        let big = if k % 2 == 0 { 3.0 } else { -3.0 };
        env.step(&[big; 12]);
        let (prior, exec) = env.last_targets();
        for i in 0..12 {
            assert!((exec[i] - prior[i]).abs() <= c.policy.alpha + 1e-12);
        }
    }
}

#[test]
fn same_seed_same_trajectory() {
    let c = cfg();
    let run = |seed| {
        let mut env = Go1Env::new(&c, seed).unwrap();
        env.reset();
        let mut r = 0.0;
        for _ in 0..50 {
            r += env.step(&[0.05; 12]).reward;
        }
        (r, env.obs().to_vec())
    };
    assert_eq!(run(7), run(7));
    assert_ne!(run(7).1, run(8).1);
}
