//! `[perturb]` through the whole environment: off (or at nominal values) changes nothing
//! bit for bit, the same seed repeats, and each perturbation acts.

use super::Go1Env;
use common::config::{Config, workspace_root};
use common::perturb::{ObsNoise, PerturbConfig, PushCurriculum};

fn cfg() -> Config {
    Config::load(&workspace_root().join("configs/residual_trpo.toml")).unwrap()
}

/// Observations and rewards of `steps` steps of a fixed open-loop Δa, over episode ends.
fn rollout(cfg: &Config, seed: u64, steps: usize) -> Vec<u64> {
    let mut env = Go1Env::new(cfg, seed).unwrap();
    let mut bits = Vec::new();
    for t in 0..steps {
        let delta: Vec<f64> = (0..12)
            .map(|j| 0.15 * ((t + 3 * j) as f64 * 0.7).sin())
            .collect();
        let out = env.step(&delta);
        bits.extend(env.obs().iter().map(|v| v.to_bits()));
        bits.push(out.reward.to_bits());
        if out.done() {
            env.reset();
        }
    }
    bits
}

fn with(p: PerturbConfig) -> Config {
    let mut c = cfg();
    c.perturb = p;
    c.sim.episode_steps = 120;
    c
}

#[test]
fn nominal_ranges_are_bit_identical_to_no_perturbation() {
    let off = with(PerturbConfig::default());
    let nominal = with(PerturbConfig {
        friction: Some([0.9, 0.9]),
        payload_kg: Some([0.0, 0.0]),
        motor_strength: Some([1.0, 1.0]),
        kp_factor: Some([1.0, 1.0]),
        kd_factor: Some([1.0, 1.0]),
        latency_substeps: Some([0, 0]),
        obs_noise: Some(ObsNoise::default()),
        pushes: Some(PushCurriculum {
            start_newtons: 0.0,
            end_newtons: 0.0,
            ramp_iterations: 0,
            min_fraction: 0.0,
        }),
        terrain: None,
    });
    assert_eq!(rollout(&off, 5, 300), rollout(&nominal, 5, 300));
}

#[test]
fn randomization_repeats_with_the_seed_and_differs_across_seeds() {
    let c = with(PerturbConfig {
        friction: Some([0.4, 1.25]),
        payload_kg: Some([0.0, 4.0]),
        motor_strength: Some([0.8, 1.2]),
        kp_factor: Some([0.8, 1.2]),
        kd_factor: Some([0.5, 1.5]),
        latency_substeps: Some([0, 8]),
        obs_noise: Some(ObsNoise {
            joint_vel: 0.5,
            ..Default::default()
        }),
        pushes: Some(PushCurriculum {
            start_newtons: 30.0,
            end_newtons: 30.0,
            ramp_iterations: 0,
            min_fraction: 0.5,
        }),
        terrain: None,
    });
    let a = rollout(&c, 5, 300);
    assert_eq!(a, rollout(&c, 5, 300));
    assert_ne!(a, rollout(&c, 6, 300));
    assert_ne!(a, rollout(&with(PerturbConfig::default()), 5, 300));
    // a new draw at every reset, within the ranges, and the model carries it
    let mut env = Go1Env::new(&c, 5).unwrap();
    let mut draws = Vec::new();
    for _ in 0..20 {
        env.reset();
        let d = *env.episode_draw();
        assert!((0.4..=1.25).contains(&d.friction) && (0.0..=4.0).contains(&d.payload_kg));
        assert!(d.latency_substeps <= 8);
        let floor = env.idx.floor_geom as usize;
        let m = env.mj_data_mut().model();
        assert_eq!(m.geom_friction()[floor][0], d.friction);
        draws.push(d);
    }
    assert!(draws.windows(2).all(|w| w[0] != w[1]));
}

#[test]
fn each_perturbation_changes_the_trajectory() {
    let base = rollout(&with(PerturbConfig::default()), 5, 60);
    let cases = [
        PerturbConfig {
            friction: Some([0.4, 0.4]),
            ..Default::default()
        },
        PerturbConfig {
            payload_kg: Some([3.0, 3.0]),
            ..Default::default()
        },
        PerturbConfig {
            motor_strength: Some([0.8, 0.8]),
            ..Default::default()
        },
        PerturbConfig {
            kp_factor: Some([1.2, 1.2]),
            ..Default::default()
        },
        PerturbConfig {
            kd_factor: Some([2.0, 2.0]),
            ..Default::default()
        },
        PerturbConfig {
            latency_substeps: Some([8, 8]),
            ..Default::default()
        },
        PerturbConfig {
            obs_noise: Some(ObsNoise {
                joint_pos: 0.01,
                ..Default::default()
            }),
            ..Default::default()
        },
    ];
    for p in cases {
        assert_ne!(rollout(&with(p.clone()), 5, 60), base, "{p:?}");
    }
}

#[test]
fn training_pushes_follow_the_curriculum_and_are_counted() {
    let c = with(PerturbConfig {
        pushes: Some(PushCurriculum {
            start_newtons: 0.0,
            end_newtons: 60.0,
            ramp_iterations: 100,
            min_fraction: 1.0,
        }),
        ..Default::default()
    });
    let mut env = Go1Env::new(&c, 1).unwrap();
    // 120 steps of 0.05 s: pushes start 2-4 s apart, so 1 to 3 per episode
    let (mut started, mut pushed_steps, mut vy_max) = (0, 0, 0.0f64);
    env.set_push_max_newtons(60.0);
    for _ in 0..600 {
        let out = env.step(&[0.0; 12]);
        if env.push != [0.0; 3] {
            pushed_steps += 1;
            assert!((env.push[0].hypot(env.push[1]) - 60.0).abs() < 1e-9 && env.push[2] == 0.0);
        }
        vy_max = vy_max.max(env.obs()[5].abs().max(env.obs()[4].abs()));
        started += env.take_pushes_started();
        if out.done() {
            env.reset();
        }
    }
    assert!((5..=15).contains(&started), "{started} pushes");
    assert!(
        pushed_steps >= 4 * started as usize - 4,
        "{pushed_steps} steps pushed"
    );
    assert!(vy_max > 0.2, "pushes move the trunk: {vy_max}");
    assert_eq!(env.take_pushes_started(), 0, "the count is taken");
    // no curriculum force, no push
    env.set_push_max_newtons(0.0);
    env.reset();
    for _ in 0..100 {
        env.step(&[0.0; 12]);
        assert!(env.push.iter().all(|f| *f == 0.0));
    }
}
