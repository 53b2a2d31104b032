//! `[perturb]`: perturbations during training (ours; issue 21, not in the paper). Every
//! entry is off unless set, so a config without the section trains exactly as before.
//!
//! - `pushes`: pushes on the trunk with the evaluation's schedule (every 2–4 s, held 0.2 s,
//!   forward, backward, left or right of the heading), each of a size drawn uniformly in
//!   [`min_fraction` · F, F], where F, the curriculum's largest push, grows linearly from
//!   `start_newtons` to `end_newtons` over the first `ramp_iterations` iterations;
//! - per-episode domain randomization, each a uniform draw from a `[lo, hi]` range at every
//!   reset: ground and foot friction, a payload on the trunk (kg), motor strength (a factor
//!   on the PD torque and its limits), factors on Kp and Kd, and the action latency in physics
//!   substeps (the first L substeps of a control step still track the previous targets);
//! - `obs_noise`: uniform noise of the given half-width on each observation group;
//! - `terrain`: rough ground, a heightfield scene whose heights the environment draws anew at
//!   every reset: a roughness r uniform in `roughness_m`, then every grid point's height
//!   uniform in [0, r] (a flat pad around the start point); with `ramp_iterations`, a
//!   curriculum in the style of the pushes': the range's upper bound grows linearly from
//!   `start_m` (default `roughness_m[0]`) to `roughness_m[1]` over the first
//!   `ramp_iterations` iterations, and r is uniform in [`roughness_m[0]`, that bound].
//!
//! The draws come from a generator seeded from the environment's seed (itself from the run
//! seed and the actor), independent of the reset noise's.

use serde::{Deserialize, Serialize};

/// Pushes during training with a curriculum on their size.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PushCurriculum {
    /// Largest push (N) at iteration 0.
    pub start_newtons: f64,
    /// Largest push (N) from `ramp_iterations` on.
    pub end_newtons: f64,
    /// Iterations over which the largest push grows linearly (0: `end_newtons` at once).
    pub ramp_iterations: u64,
    /// Each push's size is uniform in [`min_fraction` · largest, largest].
    #[serde(default)]
    pub min_fraction: f64,
}

impl PushCurriculum {
    /// The largest push (N) while collecting the batch of iteration `iteration` (0-based:
    /// the number of updates done before it).
    pub fn max_newtons(&self, iteration: u64) -> f64 {
        linear_ramp(
            self.start_newtons,
            self.end_newtons,
            iteration,
            self.ramp_iterations,
        )
    }
}

/// `start` at iteration 0, growing linearly to `end` at `ramp_iterations` and `end` from
/// then on (at once with no ramp): the curricula of the pushes and of the terrain.
pub(crate) fn linear_ramp(start: f64, end: f64, iteration: u64, ramp_iterations: u64) -> f64 {
    if iteration >= ramp_iterations {
        return end;
    }
    start + (end - start) * (iteration as f64 / ramp_iterations as f64)
}

/// Half-widths of the uniform observation noise, per group of the state vector.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObsNoise {
    pub quat: f64,
    /// Body-frame linear velocity, m/s.
    pub lin_vel: f64,
    /// Body-frame angular velocity, rad/s.
    pub ang_vel: f64,
    /// Joint angles, rad.
    pub joint_pos: f64,
    /// Joint velocities, rad/s.
    pub joint_vel: f64,
}

/// Rough terrain: the scene with the heightfield, the range of its roughness and its
/// curriculum.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TerrainConfig {
    /// Each episode's roughness r (m) is uniform in this range (its upper bound ramped with
    /// `ramp_iterations`); each grid point's height is uniform in [0, r].
    pub roughness_m: [f64; 2],
    /// The scene whose `floor` geom is the heightfield `terrain` (absolute, or relative to
    /// the workspace root, as `sim.model`).
    #[serde(default = "TerrainConfig::default_model")]
    pub model: String,
    /// Iterations over which the range's upper bound grows linearly from `start_m` to
    /// `roughness_m[1]` (0, the default: `roughness_m[1]` at once, no curriculum).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub ramp_iterations: u64,
    /// The upper bound at iteration 0 with a ramp (m; default `roughness_m[0]`, flat ground
    /// when that is 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_m: Option<f64>,
}

fn is_zero(v: &u64) -> bool {
    *v == 0
}

impl TerrainConfig {
    /// The rough scene shipped beside the flat one.
    pub const DEFAULT_MODEL: &'static str = "assets/go1/scene_rough.xml";

    fn default_model() -> String {
        Self::DEFAULT_MODEL.to_string()
    }

    /// Terrain of roughness `r` (m) in every episode, on the shipped rough scene.
    pub fn fixed(r: f64) -> Self {
        Self {
            roughness_m: [r, r],
            model: Self::default_model(),
            ramp_iterations: 0,
            start_m: None,
        }
    }

    /// The upper bound of the roughness range (m) while collecting the batch of iteration
    /// `iteration` (0-based, as [`PushCurriculum::max_newtons`]): `roughness_m[1]` without a
    /// ramp or from `ramp_iterations` on.
    pub fn max_m(&self, iteration: u64) -> f64 {
        let [lo, hi] = self.roughness_m;
        linear_ramp(
            self.start_m.unwrap_or(lo),
            hi,
            iteration,
            self.ramp_iterations,
        )
    }

    /// The roughness range [`roughness_m[0]`, `max_m`] (m) an episode's roughness is drawn
    /// from, for an upper bound `max_m` sent by the learner (clamped into `roughness_m`).
    pub fn range_for(&self, max_m: f64) -> [f64; 2] {
        let [lo, hi] = self.roughness_m;
        [lo, max_m.clamp(lo, hi)]
    }
}

/// The `[perturb]` section; see the module documentation.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PerturbConfig {
    pub pushes: Option<PushCurriculum>,
    /// Friction coefficient of the floor and the feet (replaces `sim.friction`).
    pub friction: Option<[f64; 2]>,
    /// Mass added to the trunk, kg (its inertia scaled with its mass).
    pub payload_kg: Option<[f64; 2]>,
    /// Factor on the PD torques and on the torque limits.
    pub motor_strength: Option<[f64; 2]>,
    pub kp_factor: Option<[f64; 2]>,
    pub kd_factor: Option<[f64; 2]>,
    /// Action latency in physics substeps (`sim.timestep` each), at most `sim.frame_skip`.
    pub latency_substeps: Option<[usize; 2]>,
    pub obs_noise: Option<ObsNoise>,
    pub terrain: Option<TerrainConfig>,
}

impl PerturbConfig {
    /// Any per-episode randomization set (pushes and observation noise aside).
    pub fn randomizes(&self) -> bool {
        self.friction.is_some()
            || self.payload_kg.is_some()
            || self.motor_strength.is_some()
            || self.kp_factor.is_some()
            || self.kd_factor.is_some()
            || self.latency_substeps.is_some()
    }

    /// Nothing set: the paper's unperturbed environment.
    pub fn is_off(&self) -> bool {
        *self == Self::default()
    }

    /// Why an entry is out of range, as (key, message); `frame_skip` bounds the latency.
    pub fn check(&self, frame_skip: usize) -> Result<(), (String, String)> {
        let bad = |k: &str, m: String| Err((format!("perturb.{k}"), m));
        let range = |k: &str, r: Option<[f64; 2]>, lo: f64, hi: f64| {
            let Some([a, b]) = r else { return Ok(()) };
            if !(a.is_finite() && b.is_finite() && lo <= a && a <= b && b <= hi) {
                return bad(k, format!("needs {lo} <= lo <= hi <= {hi}, got [{a}, {b}]"));
            }
            Ok(())
        };
        range("friction", self.friction, 0.05, 5.0)?;
        range("payload_kg", self.payload_kg, -5.0, 20.0)?;
        range("motor_strength", self.motor_strength, 0.1, 2.0)?;
        range("kp_factor", self.kp_factor, 0.1, 3.0)?;
        range("kd_factor", self.kd_factor, 0.0, 5.0)?;
        if let Some([a, b]) = self.latency_substeps
            && !(a <= b && b <= frame_skip)
        {
            return bad(
                "latency_substeps",
                format!("needs lo <= hi <= sim.frame_skip ({frame_skip}), got [{a}, {b}]"),
            );
        }
        if let Some(n) = &self.obs_noise {
            for (k, v) in [
                ("quat", n.quat),
                ("lin_vel", n.lin_vel),
                ("ang_vel", n.ang_vel),
                ("joint_pos", n.joint_pos),
                ("joint_vel", n.joint_vel),
            ] {
                if !(v.is_finite() && (0.0..=10.0).contains(&v)) {
                    return bad(
                        &format!("obs_noise.{k}"),
                        format!("must lie in [0, 10], got {v}"),
                    );
                }
            }
        }
        if let Some(t) = &self.terrain {
            range("terrain.roughness_m", Some(t.roughness_m), 0.0, 0.1)?;
            let [lo, hi] = t.roughness_m;
            if let Some(s) = t.start_m {
                if t.ramp_iterations == 0 {
                    return bad(
                        "terrain.start_m",
                        "only applies with terrain.ramp_iterations > 0".into(),
                    );
                }
                if !(s.is_finite() && lo <= s && s <= hi) {
                    return bad(
                        "terrain.start_m",
                        format!(
                            "needs roughness_m[0] <= start_m <= roughness_m[1] ([{lo}, {hi}]), got {s}"
                        ),
                    );
                }
            }
            if t.ramp_iterations > 1_000_000 {
                return bad(
                    "terrain.ramp_iterations",
                    format!("must lie in [0, 1000000], got {}", t.ramp_iterations),
                );
            }
        }
        if let Some(p) = &self.pushes {
            for (k, v) in [
                ("pushes.start_newtons", p.start_newtons),
                ("pushes.end_newtons", p.end_newtons),
            ] {
                if !(v.is_finite() && (0.0..=500.0).contains(&v)) {
                    return bad(k, format!("must lie in [0, 500] N, got {v}"));
                }
            }
            if !(0.0..=1.0).contains(&p.min_fraction) {
                return bad(
                    "pushes.min_fraction",
                    format!("must lie in [0, 1], got {}", p.min_fraction),
                );
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_curriculum_grows_linearly_then_holds() {
        let c = PushCurriculum {
            start_newtons: 10.0,
            end_newtons: 60.0,
            ramp_iterations: 100,
            min_fraction: 0.0,
        };
        assert_eq!(c.max_newtons(0), 10.0);
        assert_eq!(c.max_newtons(50), 35.0);
        assert_eq!(c.max_newtons(100), 60.0);
        assert_eq!(c.max_newtons(5000), 60.0);
        let at_once = PushCurriculum {
            ramp_iterations: 0,
            ..c
        };
        assert_eq!(at_once.max_newtons(0), 60.0);
    }

    #[test]
    fn the_terrain_curriculum_grows_linearly_then_holds() {
        let t = TerrainConfig {
            roughness_m: [0.0, 0.04],
            ramp_iterations: 1000,
            ..TerrainConfig::fixed(0.0)
        };
        assert_eq!(t.max_m(0), 0.0);
        assert!((t.max_m(500) - 0.02).abs() < 1e-15);
        assert!((t.max_m(250) - 0.01).abs() < 1e-15);
        assert_eq!(t.max_m(1000), 0.04);
        assert_eq!(t.max_m(100_000), 0.04);
        assert_eq!(t.range_for(t.max_m(500)), [0.0, t.max_m(500)]);
        // a start of its own, above roughness_m[0]
        let from_1cm = TerrainConfig {
            roughness_m: [0.005, 0.04],
            start_m: Some(0.01),
            ..t.clone()
        };
        assert_eq!(from_1cm.max_m(0), 0.01);
        assert!((from_1cm.max_m(500) - 0.025).abs() < 1e-15);
        assert_eq!(from_1cm.max_m(1000), 0.04);
        // without the start, from roughness_m[0]
        let from_lo = TerrainConfig {
            start_m: None,
            ..from_1cm.clone()
        };
        assert_eq!(from_lo.max_m(0), 0.005);
        // no ramp: the whole range at every iteration, as before the key existed
        let at_once = TerrainConfig {
            ramp_iterations: 0,
            ..t
        };
        for i in [0, 1, 500, 10_000] {
            assert_eq!(at_once.max_m(i), 0.04);
            assert_eq!(at_once.range_for(at_once.max_m(i)), at_once.roughness_m);
        }
        // a bound from elsewhere is clamped into the range
        assert_eq!(at_once.range_for(0.5), [0.0, 0.04]);
        assert_eq!(from_1cm.range_for(-1.0), [0.005, 0.005]);
    }

    #[test]
    fn the_terrain_curriculum_is_checked() {
        let with = |ramp_iterations: u64, start_m: Option<f64>| PerturbConfig {
            terrain: Some(TerrainConfig {
                roughness_m: [0.0, 0.04],
                ramp_iterations,
                start_m,
                ..TerrainConfig::fixed(0.0)
            }),
            ..Default::default()
        };
        assert!(with(0, None).check(10).is_ok());
        assert!(with(1000, None).check(10).is_ok());
        assert!(with(1000, Some(0.01)).check(10).is_ok());
        for (ramp, start, key) in [
            (1000, Some(0.05), "perturb.terrain.start_m"),
            (1000, Some(-0.01), "perturb.terrain.start_m"),
            (1000, Some(f64::NAN), "perturb.terrain.start_m"),
            (0, Some(0.01), "perturb.terrain.start_m"),
            (2_000_000, None, "perturb.terrain.ramp_iterations"),
        ] {
            let (k, m) = with(ramp, start).check(10).unwrap_err();
            assert_eq!(k, key, "{ramp} {start:?}: {m}");
        }
    }

    #[test]
    fn ranges_are_checked() {
        let ok = PerturbConfig {
            friction: Some([0.4, 1.25]),
            latency_substeps: Some([0, 8]),
            ..Default::default()
        };
        assert!(ok.check(10).is_ok());
        assert!(!ok.is_off() && ok.randomizes());
        let (k, _) = PerturbConfig {
            friction: Some([1.2, 0.4]),
            ..Default::default()
        }
        .check(10)
        .unwrap_err();
        assert_eq!(k, "perturb.friction");
        let (k, m) = PerturbConfig {
            latency_substeps: Some([0, 11]),
            ..Default::default()
        }
        .check(10)
        .unwrap_err();
        assert!(
            k == "perturb.latency_substeps" && m.contains("frame_skip"),
            "{m}"
        );
        let (k, _) = PerturbConfig {
            obs_noise: Some(ObsNoise {
                joint_vel: -1.0,
                ..Default::default()
            }),
            ..Default::default()
        }
        .check(10)
        .unwrap_err();
        assert_eq!(k, "perturb.obs_noise.joint_vel");
        let (k, _) = PerturbConfig {
            terrain: Some(TerrainConfig::fixed(0.2)),
            ..Default::default()
        }
        .check(10)
        .unwrap_err();
        assert_eq!(k, "perturb.terrain.roughness_m");
        assert!(PerturbConfig::default().is_off());
    }
}
