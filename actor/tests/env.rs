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

/// `[command]`: the state grows by the command (last), a fixed command holds, the commands
/// redraw inside an episode, and the reset noise and the physics are those of the paper
/// config (the command's generator is separate; zero gains leave the prior as it is).
#[test]
fn commands_are_appended_to_the_state_and_leave_the_paper_physics_alone() {
    use common::command::{Command, CommandConfig};
    let paper = cfg();
    let mut c = paper.clone();
    c.command = Some(CommandConfig {
        resample_mean_s: 0.5,
        ..CommandConfig::default()
    });
    let (mut a, mut b) = (Go1Env::new(&paper, 3).unwrap(), Go1Env::new(&c, 3).unwrap());
    assert_eq!(b.obs().len(), 37);
    assert_eq!(&a.obs()[..34], &b.obs()[..34]);
    let first = b.command().unwrap();
    assert_eq!(&b.obs()[34..], &first.as_array());
    let mut seen = vec![first];
    for _ in 0..100 {
        let (oa, ob) = (a.step(&[0.0; 12]), b.step(&[0.0; 12]));
        assert_eq!(oa.forward_velocity, ob.forward_velocity);
        assert_eq!(
            oa.reward, ob.reward,
            "eq. 15 stays without [reward.tracking]"
        );
        assert_eq!(&a.obs()[..34], &b.obs()[..34]);
        let cmd = b.command().unwrap();
        assert_eq!(&b.obs()[34..], &cmd.as_array());
        if *seen.last().unwrap() != cmd {
            seen.push(cmd);
        }
        if oa.done() {
            break;
        }
    }
    // 5 s at a mean interval of 0.5 s: about 10 redraws
    assert!(seen.len() >= 4, "{} commands", seen.len());
    let cfg_ = c.command.as_ref().unwrap();
    for s in &seen {
        assert!(s.vx >= cfg_.vx[0] && s.vx <= cfg_.vx[1]);
    }
    // a fixed command holds through resets
    let fixed = Command::new(0.3, -0.1, 0.4);
    b.set_fixed_command(Some(fixed));
    assert_eq!(&b.obs()[34..], &fixed.as_array());
    b.reset();
    for _ in 0..50 {
        b.step(&[0.0; 12]);
        assert_eq!(b.command(), Some(fixed));
    }
    // with the tracking reward, standing still under a zero command at the start earns
    // nearly everything: b + w_v + w_ω (the prior moves the trunk a little)
    let mut t = c.clone();
    t.reward.tracking = Some(common::config::TrackingReward::default());
    let mut e = Go1Env::new(&t, 3).unwrap();
    e.set_fixed_command(Some(Command::new(0.0, 0.0, 0.0)));
    e.reset();
    let out = e.step(&[0.0; 12]);
    assert!(
        out.reward > 0.5 + 2.0 * 0.5 && out.reward <= 3.5 + 1e-12,
        "{}",
        out.reward
    );
    let v = out.planar_velocity;
    let expect = 0.5
        + 2.0 * (-(v[0] * v[0] + v[1] * v[1]) / 0.09).exp()
        + (-(out.yaw_rate * out.yaw_rate) / 0.25).exp();
    assert!((out.reward - expect).abs() < 1e-12);
}

/// `policy.history = 2`: each step's observed joint angles and the targets it sent join
/// the next states, newest first, starting from the first pose; the dynamics and the rest
/// of the state are those of the same env without it.
#[test]
fn the_history_holds_the_previous_angles_and_targets_newest_first() {
    let c = cfg();
    let mut h = c.clone();
    h.policy.history = 2;
    let range = h.history_obs_range();
    assert_eq!(range, 34..82);
    let (mut plain, mut env) = (Go1Env::new(&c, 4).unwrap(), Go1Env::new(&h, 4).unwrap());
    let first = env.reset().to_vec();
    assert_eq!(plain.reset(), &first[..34]);
    for k in 0..2 {
        let at = 34 + 24 * k;
        assert_eq!(&first[at..at + 12], &first[JOINT_POS]);
        assert_eq!(&first[at + 12..at + 24], &first[JOINT_POS]);
    }
    let mut before = first.clone();
    for step in 0..15 {
        let delta: Vec<f64> = (0..12).map(|j| 0.3 * ((step + j) as f64).sin()).collect();
        plain.step(&delta);
        env.step(&delta);
        let o = env.obs().to_vec();
        assert_eq!(&o[..34], plain.obs(), "step {step}");
        let (_, targets) = env.last_targets();
        assert_eq!(&o[34..46], &before[JOINT_POS], "step {step}");
        assert_eq!(&o[46..58], &targets[..], "step {step}");
        assert_eq!(&o[58..82], &before[34..58], "step {step}: the older entry");
        before = o;
    }
}
