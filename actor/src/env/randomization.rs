//! Per-episode domain randomization (`[perturb]`, ours): one [`EpisodeDraw`] at every reset,
//! each entry uniform in its configured range or at its nominal value when unset, and the
//! part of it that lives in the MuJoCo model (friction, trunk mass) written into the model.

use super::model::Go1Indices;
use common::config::SimConfig;
use common::perturb::PerturbConfig;
use mujoco_rs::prelude::*;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// The physical parameters of one episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EpisodeDraw {
    /// Friction coefficient of the floor and the feet.
    pub friction: f64,
    /// Mass added to the trunk, kg.
    pub payload_kg: f64,
    /// Factor on the PD torque and the torque limits.
    pub motor_strength: f64,
    pub kp_factor: f64,
    pub kd_factor: f64,
    /// Physics substeps at the start of a control step that still track the previous
    /// control step's targets.
    pub latency_substeps: usize,
}

impl EpisodeDraw {
    /// The unperturbed episode of `sim`.
    pub(crate) fn nominal(sim: &SimConfig) -> Self {
        Self {
            friction: sim.friction,
            payload_kg: 0.0,
            motor_strength: 1.0,
            kp_factor: 1.0,
            kd_factor: 1.0,
            latency_substeps: 0,
        }
    }

    /// A draw from the ranges of `p` (in field order, one uniform draw per range set).
    pub(crate) fn draw(p: &PerturbConfig, sim: &SimConfig, rng: &mut ChaCha8Rng) -> Self {
        let mut u = |r: Option<[f64; 2]>, nominal: f64| match r {
            Some([lo, hi]) => rng.random_range(lo..=hi),
            None => nominal,
        };
        let n = Self::nominal(sim);
        let friction = u(p.friction, n.friction);
        let payload_kg = u(p.payload_kg, n.payload_kg);
        let motor_strength = u(p.motor_strength, n.motor_strength);
        let kp_factor = u(p.kp_factor, n.kp_factor);
        let kd_factor = u(p.kd_factor, n.kd_factor);
        let latency_substeps = match p.latency_substeps {
            Some([lo, hi]) => rng.random_range(lo..=hi),
            None => 0,
        };
        Self {
            friction,
            payload_kg,
            motor_strength,
            kp_factor,
            kd_factor,
            latency_substeps,
        }
    }
}

/// The trunk's mass and inertia as loaded, which a payload scales.
#[derive(Debug, Clone, Copy)]
pub(crate) struct NominalTrunk {
    mass: f64,
    inertia: [f64; 3],
}

impl NominalTrunk {
    pub(crate) fn of(model: &MjModel, idx: &Go1Indices) -> Self {
        let b = idx.trunk_body as usize;
        Self {
            mass: model.body_mass()[b],
            inertia: model.body_inertia()[b],
        }
    }
}

/// Write the friction and the trunk's mass of `d` into `model`: the payload as trunk mass
/// at the trunk's centre of mass, its inertia scaled by the same factor as its mass.
pub(crate) fn apply_to_model(
    d: &EpisodeDraw,
    model: &mut MjModel,
    idx: &Go1Indices,
    trunk: &NominalTrunk,
) {
    let friction = model.geom_friction_mut();
    friction[idx.floor_geom as usize][0] = d.friction;
    for &f in &idx.foot_geoms {
        friction[f as usize][0] = d.friction;
    }
    let b = idx.trunk_body as usize;
    let mass = trunk.mass + d.payload_kg;
    let scale = mass / trunk.mass;
    model.body_mass_mut()[b] = mass;
    model.body_inertia_mut()[b] = trunk.inertia.map(|i| i * scale);
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn sim() -> SimConfig {
        SimConfig::default()
    }

    #[test]
    fn draws_respect_their_ranges_and_repeat_with_the_seed() {
        let p = PerturbConfig {
            friction: Some([0.4, 1.25]),
            payload_kg: Some([0.0, 4.0]),
            motor_strength: Some([0.8, 1.2]),
            kp_factor: Some([0.9, 1.1]),
            kd_factor: Some([0.5, 1.5]),
            latency_substeps: Some([0, 8]),
            ..Default::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let draws: Vec<EpisodeDraw> = (0..2000)
            .map(|_| EpisodeDraw::draw(&p, &sim(), &mut rng))
            .collect();
        let within = |v: f64, [lo, hi]: [f64; 2]| (lo..=hi).contains(&v);
        let mut latencies = std::collections::BTreeSet::new();
        for d in &draws {
            assert!(within(d.friction, [0.4, 1.25]), "{d:?}");
            assert!(within(d.payload_kg, [0.0, 4.0]), "{d:?}");
            assert!(within(d.motor_strength, [0.8, 1.2]), "{d:?}");
            assert!(within(d.kp_factor, [0.9, 1.1]), "{d:?}");
            assert!(within(d.kd_factor, [0.5, 1.5]), "{d:?}");
            assert!(d.latency_substeps <= 8, "{d:?}");
            latencies.insert(d.latency_substeps);
        }
        // the ranges are covered, not just respected
        assert_eq!(latencies.len(), 9, "{latencies:?}");
        let (lo, hi) = draws.iter().fold((f64::MAX, f64::MIN), |(a, b), d| {
            (a.min(d.friction), b.max(d.friction))
        });
        assert!(lo < 0.45 && hi > 1.2, "{lo} {hi}");
        // same seed, same draws; another seed, others
        let mut again = ChaCha8Rng::seed_from_u64(4);
        assert_eq!(EpisodeDraw::draw(&p, &sim(), &mut again), draws[0]);
        let mut other = ChaCha8Rng::seed_from_u64(5);
        assert_ne!(EpisodeDraw::draw(&p, &sim(), &mut other), draws[0]);
    }

    #[test]
    fn unset_entries_stay_nominal_and_draw_nothing() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let d = EpisodeDraw::draw(&PerturbConfig::default(), &sim(), &mut rng);
        assert_eq!(d, EpisodeDraw::nominal(&sim()));
        let mut fresh = ChaCha8Rng::seed_from_u64(1);
        assert_eq!(
            rng.random::<u64>(),
            fresh.random::<u64>(),
            "no draw was taken"
        );
        // a degenerate range is that value
        let p = PerturbConfig {
            payload_kg: Some([2.0, 2.0]),
            ..Default::default()
        };
        assert_eq!(EpisodeDraw::draw(&p, &sim(), &mut rng).payload_kg, 2.0);
    }
}
