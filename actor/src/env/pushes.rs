//! Pushes on the trunk, for evaluation and (`[perturb.pushes]`) training (our definition;
//! the paper only says "gentle pushes"): in each episode, the first push starts at a uniform random time in [`PUSH_INTERVAL_S`] and each
//! next one that long again after the previous start; a push holds a horizontal force of the
//! given magnitude on the trunk for [`PUSH_DURATION_S`], pointing forward, backward, left or
//! right of the trunk's heading at the push's start (one of the four, uniformly, or the one
//! [`PushDirection`] forces). An episode survives if it does not fall.

use super::observation::QUAT;
use nalgebra::{Rotation2, Vector2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Range of the time between push starts (and of the first push's start), s.
pub(crate) const PUSH_INTERVAL_S: (f64, f64) = (2.0, 4.0);
/// How long a push lasts, s.
pub(crate) const PUSH_DURATION_S: f64 = 0.2;

/// Salt that makes the push generator independent of the reset-noise generator, which the
/// environment seeds with the plain episode seed.
const PUSH_SALT: u64 = 0xbb67_ae85_84ca_a73b;

/// Which way the pushes of an evaluation point, relative to the trunk's heading at each
/// push's start: one of the four for every push, or `Random` (each push draws one of the four
/// uniformly).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum PushDirection {
    Forward,
    Backward,
    Left,
    Right,
    #[default]
    Random,
}

impl PushDirection {
    /// The four directions a push can take, in the order the random draw indexes them.
    pub const FOUR: [PushDirection; 4] = [
        PushDirection::Forward,
        PushDirection::Backward,
        PushDirection::Left,
        PushDirection::Right,
    ];

    /// Unit vector in the heading frame (x forward, y left); `None` for `Random`.
    pub fn unit(self) -> Option<[f64; 2]> {
        match self {
            PushDirection::Forward => Some([1.0, 0.0]),
            PushDirection::Backward => Some([-1.0, 0.0]),
            PushDirection::Left => Some([0.0, 1.0]),
            PushDirection::Right => Some([0.0, -1.0]),
            PushDirection::Random => None,
        }
    }

    /// The name used in reports (`forward`, ...).
    pub fn name(self) -> &'static str {
        match self {
            PushDirection::Forward => "forward",
            PushDirection::Backward => "backward",
            PushDirection::Left => "left",
            PushDirection::Right => "right",
            PushDirection::Random => "random",
        }
    }
}

/// One push: the force (world frame, N) is applied from control step `start` up to, not
/// including, step `end`. `heading_relative` is the direction in the trunk's heading frame
/// (x forward, y left); the world force is fixed when the push starts. `direction` is the
/// one of the four that `heading_relative` points along.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Push {
    pub(crate) start: usize,
    pub(crate) end: usize,
    pub(crate) heading_relative: [f64; 2],
    pub(crate) direction: PushDirection,
}

/// The push schedule of one episode of `episode_steps` control steps of `dt` seconds.
/// A forced `direction` keeps the random draws (so the push times are those of the random
/// schedule of the same seed) and replaces only the direction of every push.
pub(crate) fn push_schedule(
    episode_seed: u64,
    episode_steps: usize,
    dt: f64,
    force: f64,
    direction: PushDirection,
) -> Vec<Push> {
    let mut rng = ChaCha8Rng::seed_from_u64(episode_seed ^ PUSH_SALT);
    let duration = ((PUSH_DURATION_S / dt).round() as usize).max(1);
    let mut pushes = Vec::new();
    let mut t = 0.0;
    loop {
        t += rng.random_range(PUSH_INTERVAL_S.0..PUSH_INTERVAL_S.1);
        let start = (t / dt).round() as usize;
        if start >= episode_steps {
            break;
        }
        let drawn = PushDirection::FOUR[rng.random_range(0..PushDirection::FOUR.len())];
        let dir = if direction == PushDirection::Random {
            drawn
        } else {
            direction
        };
        let d = dir.unit().expect("one of the four");
        pushes.push(Push {
            start,
            end: (start + duration).min(episode_steps),
            heading_relative: [force * d[0], force * d[1]],
            direction: dir,
        });
    }
    pushes
}

/// What [`PushRunner::before_step`] asks of the environment at a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum PushChange {
    /// The active push ended: no force from this step on.
    Stop,
    /// Push `k` of the schedule starts at this step (replacing any that just ended).
    Start(usize),
}

/// Walks a push schedule step by step: which push starts and which ends. Shared by the
/// evaluation's controller and the training environment.
#[derive(Debug, Clone, Default)]
pub(crate) struct PushRunner {
    pushes: Vec<Push>,
    /// Pushes that have begun.
    started: usize,
    active: Option<Push>,
}

impl PushRunner {
    /// Run these pushes (sorted by start).
    pub(crate) fn new(pushes: Vec<Push>) -> Self {
        Self {
            pushes,
            started: 0,
            active: None,
        }
    }

    /// The change at control step `step` (called once before each step, in order).
    pub(crate) fn before_step(&mut self, step: usize) -> Option<PushChange> {
        let mut change = None;
        if self.active.is_some_and(|p| step >= p.end) {
            self.active = None;
            change = Some(PushChange::Stop);
        }
        let next = self.started;
        if self.active.is_none() && next < self.pushes.len() && step >= self.pushes[next].start {
            self.active = Some(self.pushes[next]);
            self.started += 1;
            change = Some(PushChange::Start(next));
        }
        change
    }

    /// Push `k` of the schedule.
    pub(crate) fn push(&self, k: usize) -> Push {
        self.pushes[k]
    }

    /// The pushes that have begun, in order.
    pub(crate) fn started(&self) -> &[Push] {
        &self.pushes[..self.started]
    }
}

/// Heading (yaw, rad) of the trunk from the quaternion (w, x, y, z) of the observation:
/// the z-y-x Euler yaw, atan2(R₁₀, R₀₀), the direction of its x axis projected on the
/// floor. Written out, with nalgebra's `UnitQuaternion::euler_angles` as the test oracle,
/// because nalgebra forms R₀₀ as w² + x² − y² − z² where this has 1 − 2(y² + z²): the
/// last-bit difference would move every push of an evaluation.
pub(crate) fn heading_yaw(obs: &[f64]) -> f64 {
    let q = &obs[QUAT];
    let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

/// The world-frame force of a push `heading_relative` (x forward, y left of the trunk's
/// heading `yaw`), horizontal.
pub(crate) fn push_force(heading_relative: [f64; 2], yaw: f64) -> [f64; 3] {
    let f = Rotation2::new(yaw) * Vector2::from(heading_relative);
    [f.x, f.y, 0.0]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_runner_starts_and_stops_each_push_once() {
        let p = |start, end| Push {
            start,
            end,
            heading_relative: [1.0, 0.0],
            direction: PushDirection::Forward,
        };
        // the second push starts the step the first ends
        let mut r = PushRunner::new(vec![p(2, 4), p(4, 5), p(8, 9)]);
        let got: Vec<_> = (0..10).map(|s| r.before_step(s)).collect();
        use PushChange::{Start, Stop};
        assert_eq!(
            got,
            [
                None,
                None,
                Some(Start(0)),
                None,
                Some(Start(1)),
                Some(Stop),
                None,
                None,
                Some(Start(2)),
                Some(Stop)
            ]
        );
        assert_eq!(r.started().len(), 3);
        assert_eq!(r.push(1).start, 4);
    }

    #[test]
    fn heading_yaw_of_a_rotation_about_z() {
        for yaw in [-3.0, -1.2, 0.0, 0.4, 2.5] {
            let h: f64 = 0.5 * yaw;
            let mut obs = vec![0.0; 34];
            obs[QUAT].copy_from_slice(&[h.cos(), 0.0, 0.0, h.sin()]);
            assert!((heading_yaw(&obs) - yaw).abs() < 1e-12, "yaw {yaw}");
        }
        // a pitch of the trunk does not change its heading
        let (p, y): (f64, f64) = (0.15, 0.9);
        let (cp, sp, cy, sy) = (
            (0.5 * p).cos(),
            (0.5 * p).sin(),
            (0.5 * y).cos(),
            (0.5 * y).sin(),
        );
        // q = q_yaw * q_pitch
        let mut obs = vec![0.0; 34];
        obs[QUAT].copy_from_slice(&[cy * cp, -sy * sp, cy * sp, sy * cp]);
        assert!((heading_yaw(&obs) - y).abs() < 1e-12);
    }

    /// Roll and pitch of the trunk leave the heading alone; with both, the heading is the
    /// yaw of nalgebra's z-y-x Euler angles.
    #[test]
    fn heading_yaw_under_roll_and_pitch() {
        use nalgebra::UnitQuaternion;
        let euler = |roll: f64, pitch: f64, yaw: f64| {
            let q = UnitQuaternion::from_euler_angles(roll, pitch, yaw);
            let mut obs = vec![0.0; 34];
            obs[QUAT].copy_from_slice(&[q.w, q.i, q.j, q.k]);
            obs
        };
        for (roll, pitch, yaw) in [
            (0.3, 0.0, 0.0),
            (-0.4, 0.0, 1.1),
            (0.0, 0.35, -2.0),
            (0.2, -0.3, 2.9),
            (-0.25, 0.1, -0.7),
        ] {
            let obs = euler(roll, pitch, yaw);
            let h = heading_yaw(&obs);
            assert!(
                (h - yaw).abs() < 1e-12,
                "roll {roll} pitch {pitch}: {h} against {yaw}"
            );
            let q = UnitQuaternion::from_euler_angles(roll, pitch, yaw);
            assert!((h - q.euler_angles().2).abs() < 1e-12);
        }
    }

    #[test]
    fn pushes_point_along_the_heading() {
        let close = |a: [f64; 3], b: [f64; 3]| a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-12);
        let half_pi = std::f64::consts::FRAC_PI_2;
        assert!(close(push_force([20.0, 0.0], 0.0), [20.0, 0.0, 0.0]));
        assert!(close(push_force([20.0, 0.0], half_pi), [0.0, 20.0, 0.0]));
        assert!(
            close(push_force([0.0, 20.0], half_pi), [-20.0, 0.0, 0.0]),
            "left of +y is -x"
        );
        assert!(close(
            push_force([-20.0, 0.0], 0.3),
            [-20.0 * 0.3f64.cos(), -20.0 * 0.3f64.sin(), 0.0]
        ));
    }

    #[test]
    fn push_schedule_spacing_duration_force_and_seed() {
        let dt = 0.05;
        let random = PushDirection::Random;
        let a = push_schedule(7, 1000, dt, 25.0, random);
        assert_eq!(a, push_schedule(7, 1000, dt, 25.0, random));
        assert_ne!(a, push_schedule(8, 1000, dt, 25.0, random));
        // 50 s with 2-4 s between pushes: 12 to 25 pushes
        assert!((12..=25).contains(&a.len()), "{} pushes", a.len());
        let (lo, hi) = (
            (PUSH_INTERVAL_S.0 / dt).round() as usize,
            (PUSH_INTERVAL_S.1 / dt).round() as usize,
        );
        assert!((lo..=hi).contains(&a[0].start), "first at {}", a[0].start);
        let mut dirs = std::collections::HashSet::new();
        for (i, p) in a.iter().enumerate() {
            assert!(p.end <= 1000);
            if p.end < 1000 {
                assert_eq!(p.end - p.start, 4, "0.2 s at 20 Hz");
            }
            if i > 0 {
                let gap = p.start - a[i - 1].start;
                assert!((lo - 1..=hi + 1).contains(&gap), "gap {gap}");
            }
            let [f, l] = p.heading_relative;
            assert!((f.hypot(l) - 25.0).abs() < 1e-12);
            assert!(f == 0.0 || l == 0.0, "longitudinal or lateral only");
            dirs.insert(((f / 25.0) as i32, (l / 25.0) as i32));
            let u = p.direction.unit().unwrap();
            assert_eq!([25.0 * u[0], 25.0 * u[1]], p.heading_relative);
        }
        assert_eq!(dirs.len(), 4, "all four directions occur: {dirs:?}");
    }

    /// The random schedule of a seed (seed 7, 1000 steps of 0.05 s, 25 N: starts and
    /// heading-relative forces), pinned when the direction option was added; the evaluation
    /// reports of the binaries before and after that agreed bit for bit.
    const SEED_7_SCHEDULE: [(usize, [f64; 2]); 16] = [
        (71, [0.0, -25.0]),
        (132, [0.0, 25.0]),
        (180, [25.0, 0.0]),
        (222, [0.0, -25.0]),
        (265, [-25.0, 0.0]),
        (333, [25.0, 0.0]),
        (394, [25.0, 0.0]),
        (456, [0.0, 25.0]),
        (507, [-25.0, 0.0]),
        (571, [0.0, -25.0]),
        (646, [0.0, 25.0]),
        (724, [0.0, 25.0]),
        (794, [0.0, -25.0]),
        (874, [25.0, 0.0]),
        (914, [-25.0, 0.0]),
        (991, [0.0, -25.0]),
    ];

    #[test]
    fn random_schedule_of_a_seed_is_unchanged() {
        let a = push_schedule(7, 1000, 0.05, 25.0, PushDirection::Random);
        let got: Vec<(usize, [f64; 2])> = a.iter().map(|p| (p.start, p.heading_relative)).collect();
        assert_eq!(got, SEED_7_SCHEDULE.to_vec());
    }

    #[test]
    fn a_forced_direction_keeps_the_times_and_pushes_only_that_way() {
        let dt = 0.05;
        for seed in [0, 7, 123] {
            let random = push_schedule(seed, 1000, dt, 20.0, PushDirection::Random);
            for dir in PushDirection::FOUR {
                let forced = push_schedule(seed, 1000, dt, 20.0, dir);
                assert_eq!(forced.len(), random.len());
                let u = dir.unit().unwrap();
                for (f, r) in forced.iter().zip(&random) {
                    assert_eq!((f.start, f.end), (r.start, r.end));
                    assert_eq!(f.direction, dir);
                    assert_eq!(f.heading_relative, [20.0 * u[0], 20.0 * u[1]]);
                }
            }
        }
        // heading-relative: a forced left push at heading +x points to +y in the world
        let left = push_schedule(0, 1000, dt, 20.0, PushDirection::Left)[0];
        let f = push_force(left.heading_relative, 0.0);
        assert!(f[0].abs() < 1e-12 && (f[1] - 20.0).abs() < 1e-12);
    }
}
