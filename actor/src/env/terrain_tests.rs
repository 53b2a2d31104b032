//! `[perturb.terrain]` through the whole environment: the heights follow the roughness and
//! the seed, the robot stands on the heightfield as on the flat floor, and rough ground is
//! really stepped on.

use super::Go1Env;
use super::terrain::FLAT_PAD_M;
use common::config::{Config, workspace_root};
use common::perturb::TerrainConfig;

fn rough(r: [f64; 2]) -> Config {
    let mut c = Config::load(&workspace_root().join("configs/residual_trpo.toml")).unwrap();
    c.perturb.terrain = Some(TerrainConfig {
        roughness_m: r,
        ..TerrainConfig::fixed(0.0)
    });
    c
}

#[test]
fn heights_follow_the_roughness_and_the_seed() {
    let mut env = Go1Env::new(&rough([0.04, 0.04]), 7).unwrap();
    let (h, at_start) = env.terrain_heights(0.0, 0.0).unwrap();
    assert_eq!(at_start, Some(0.0), "the start pad is flat");
    assert!(h.iter().all(|&z| (0.0..=0.04 + 1e-6).contains(&z)));
    let mean = h.iter().sum::<f64>() / h.len() as f64;
    let max = h.iter().cloned().fold(0.0, f64::max);
    // uniform on [0, 0.04] over ~140k points, a few hundred of them in the pad
    assert!((mean - 0.02).abs() < 5e-4, "mean height {mean}");
    assert!(max > 0.0399, "max height {max}");
    let (_, far) = env.terrain_heights(FLAT_PAD_M + 2.0, 0.0).unwrap();
    assert!(far.unwrap() >= 0.0);
    // the same seed draws the same field, another seed or the next episode another one
    let again = Go1Env::new(&rough([0.04, 0.04]), 7).unwrap();
    assert_eq!(again.terrain_heights(0.0, 0.0).unwrap().0, h);
    let other = Go1Env::new(&rough([0.04, 0.04]), 8).unwrap();
    assert_ne!(other.terrain_heights(0.0, 0.0).unwrap().0, h);
    env.reset();
    assert_ne!(env.terrain_heights(0.0, 0.0).unwrap().0, h);
}

#[test]
fn the_roughness_is_drawn_per_episode_within_its_range() {
    let mut env = Go1Env::new(&rough([0.01, 0.03]), 3).unwrap();
    let mut seen = Vec::new();
    for _ in 0..20 {
        let r = env.terrain_roughness_m();
        let (h, _) = env.terrain_heights(0.0, 0.0).unwrap();
        let max = h.iter().cloned().fold(0.0, f64::max);
        assert!((0.01..=0.03).contains(&r), "roughness {r}");
        assert!(max <= r + 1e-6 && max > 0.99 * r, "max {max} against r {r}");
        seen.push(r);
        env.reset();
    }
    let spread =
        seen.iter().cloned().fold(0.0, f64::max) - seen.iter().cloned().fold(1.0, f64::min);
    assert!(spread > 0.01, "roughness barely varies: {seen:?}");
}

/// The trunk height and foot contact heights over `steps` steps of the prior alone.
fn prior_walk(cfg: &Config, steps: usize) -> (Vec<f64>, Vec<f64>, bool) {
    let mut env = Go1Env::new(cfg, 11).unwrap();
    let (mut trunk, mut contact_z, mut fell) = (Vec::new(), Vec::new(), false);
    for _ in 0..steps {
        let out = env.step(&[0.0; 12]);
        trunk.push(env.base_position()[2]);
        let feet = env.foot_positions();
        for (leg, c) in env.foot_contacts().into_iter().enumerate() {
            if c {
                contact_z.push(feet[leg][2]);
            }
        }
        if out.terminated {
            fell = true;
            break;
        }
    }
    (trunk, contact_z, fell)
}

#[test]
fn a_flat_heightfield_carries_the_robot_as_the_floor_does() {
    let flat = Config::load(&workspace_root().join("configs/residual_trpo.toml")).unwrap();
    let (plane, plane_feet, fell_plane) = prior_walk(&flat, 200);
    let (field, field_feet, fell_field) = prior_walk(&rough([0.0, 0.0]), 200);
    assert!(!fell_plane && !fell_field);
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    assert!(
        (mean(&plane) - mean(&field)).abs() < 0.01,
        "trunk height {} on the plane, {} on the flat field",
        mean(&plane),
        mean(&field)
    );
    // feet in contact rest at their radius (0.023 m) above z = 0 on both
    for z in plane_feet.iter().chain(&field_feet) {
        assert!((0.0..0.035).contains(z), "foot in contact at z = {z}");
    }
}

#[test]
fn rough_ground_is_stepped_on() {
    let (_, feet, _) = prior_walk(&rough([0.04, 0.04]), 200);
    let high = feet.iter().filter(|&&z| z > 0.023 + 0.015).count();
    // the prior steps in place at first on the flat pad; later contacts land on bumps
    assert!(!feet.is_empty());
    assert!(
        high > 0,
        "no foot contact 1.5 cm above the plane (flat ground: below 1.2 cm): {:?}",
        &feet[..feet.len().min(20)]
    );
}

#[test]
fn terrain_on_a_flat_scene_is_refused_with_the_scene_named() {
    let mut c = rough([0.02, 0.02]);
    c.perturb.terrain.as_mut().unwrap().model = "assets/go1/scene.xml".into();
    let e = Go1Env::new(&c, 1).err().unwrap().to_string();
    assert!(e.contains("scene.xml") && e.contains("heightfield"), "{e}");
}

/// `[perturb.terrain]` `ramp_iterations`: the upper bound the learner sends caps each
/// episode's roughness; without a ramp the bound is ignored and the draw is as before.
#[test]
fn the_terrain_curriculum_caps_the_roughness_and_no_ramp_draws_as_before() {
    let ramped = |ramp_iterations: u64| {
        let mut c = rough([0.0, 0.04]);
        c.perturb.terrain.as_mut().unwrap().ramp_iterations = ramp_iterations;
        c
    };
    let mut plain = Go1Env::new(&rough([0.0, 0.04]), 5).unwrap();
    let mut no_ramp = Go1Env::new(&ramped(0), 5).unwrap();
    let mut ramp = Go1Env::new(&ramped(1000), 5).unwrap();
    // iteration 0 of the ramp (start_m defaults to roughness_m[0] = 0): flat ground
    assert_eq!(ramp.terrain_max_m(), 0.0);
    assert_eq!(ramp.terrain_roughness_m(), 0.0);
    let (h, _) = ramp.terrain_heights(3.0, 0.0).unwrap();
    assert!(h.iter().all(|&z| z == 0.0));
    // no ramp: the whole range, whatever the learner sends, drawn exactly as before
    no_ramp.set_terrain_max_m(0.0);
    assert_eq!(no_ramp.terrain_max_m(), 0.04);
    for _ in 0..5 {
        assert_eq!(no_ramp.terrain_roughness_m(), plain.terrain_roughness_m());
        assert_eq!(
            no_ramp.terrain_heights(0.0, 0.0).unwrap().0,
            plain.terrain_heights(0.0, 0.0).unwrap().0
        );
        no_ramp.reset();
        plain.reset();
    }
    // midway (2 cm): every episode within [0, 2 cm], and not all flat
    ramp.set_terrain_max_m(0.02);
    let mut seen = Vec::new();
    for _ in 0..10 {
        ramp.reset();
        let r = ramp.terrain_roughness_m();
        assert!((0.0..=0.02).contains(&r), "roughness {r}");
        seen.push(r);
    }
    assert!(seen.iter().any(|&r| r > 0.005), "{seen:?}");
    // after the ramp the draws use the same generator as no ramp: the same fields, in step
    let mut plain = Go1Env::new(&rough([0.0, 0.04]), 9).unwrap();
    let mut ramp = Go1Env::new(&ramped(1000), 9).unwrap();
    ramp.set_terrain_max_m(0.04);
    for _ in 0..3 {
        plain.reset();
        ramp.reset();
        assert_eq!(ramp.terrain_roughness_m(), plain.terrain_roughness_m());
        assert_eq!(
            ramp.terrain_heights(0.0, 0.0).unwrap().0,
            plain.terrain_heights(0.0, 0.0).unwrap().0
        );
    }
}
