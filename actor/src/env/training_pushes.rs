//! Pushes during training (`[perturb.pushes]`, ours): the evaluation's schedule
//! ([`push_schedule`], random directions) drawn at every reset, each push sized when it
//! starts as its drawn fraction (uniform in [`min_fraction`, 1]) of the curriculum's current
//! largest push, which the learner sends with the weights.

use super::pushes::{
    PushChange, PushDirection, PushRunner, heading_yaw, push_force, push_schedule,
};
use common::perturb::PushCurriculum;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// The training pushes of one environment.
#[derive(Debug, Clone)]
pub(crate) struct TrainingPushes {
    min_fraction: f64,
    runner: PushRunner,
    /// Per push of the episode's schedule: its share of the largest push.
    fractions: Vec<f64>,
    /// The curriculum's largest push now, N.
    pub(crate) max_newtons: f64,
    /// Pushes started since the count was last taken.
    pub(crate) started: u64,
}

impl TrainingPushes {
    pub(crate) fn new(c: &PushCurriculum) -> Self {
        Self {
            min_fraction: c.min_fraction,
            runner: PushRunner::default(),
            fractions: Vec::new(),
            max_newtons: c.max_newtons(0),
            started: 0,
        }
    }

    /// Draw the schedule of a new episode of `episode_steps` steps of `dt` s.
    pub(crate) fn reset(&mut self, rng: &mut ChaCha8Rng, episode_steps: usize, dt: f64) {
        let schedule = push_schedule(rng.random(), episode_steps, dt, 1.0, PushDirection::Random);
        self.fractions = schedule
            .iter()
            .map(|_| rng.random_range(self.min_fraction..=1.0))
            .collect();
        self.runner = PushRunner::new(schedule);
    }

    /// The force on the trunk to change to before control step `step`, if it changes;
    /// `quat` is the trunk's true orientation (w, x, y, z).
    pub(crate) fn before_step(&mut self, step: usize, quat: &[f64]) -> Option<[f64; 3]> {
        match self.runner.before_step(step)? {
            PushChange::Stop => Some([0.0; 3]),
            PushChange::Start(k) => {
                self.started += 1;
                let p = self.runner.push(k);
                let size = self.fractions[k] * self.max_newtons;
                let h = [p.heading_relative[0] * size, p.heading_relative[1] * size];
                Some(push_force(h, heading_yaw(quat)))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn pushes_are_horizontal_and_sized_within_the_curriculum() {
        let c = PushCurriculum {
            start_newtons: 40.0,
            end_newtons: 40.0,
            ramp_iterations: 0,
            min_fraction: 0.5,
        };
        let mut t = TrainingPushes::new(&c);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        t.reset(&mut rng, 1000, 0.05);
        let level = [1.0, 0.0, 0.0, 0.0];
        let mut sizes = Vec::new();
        for step in 0..1000 {
            if let Some(f) = t.before_step(step, &level) {
                assert_eq!(f[2], 0.0);
                let n = f[0].hypot(f[1]);
                if n > 0.0 {
                    sizes.push(n);
                }
            }
        }
        assert!(
            sizes.len() >= 12 && sizes.len() as u64 == t.started,
            "{sizes:?}"
        );
        assert!(
            sizes
                .iter()
                .all(|&s| (20.0 - 1e-9..=40.0 + 1e-9).contains(&s)),
            "{sizes:?}"
        );
        // the same seed gives the same episode; the curriculum scales it
        let mut u = TrainingPushes::new(&c);
        u.max_newtons = 20.0;
        u.reset(&mut ChaCha8Rng::seed_from_u64(2), 1000, 0.05);
        let mut again = Vec::new();
        for step in 0..1000 {
            if let Some(f) = u.before_step(step, &level) {
                let n = f[0].hypot(f[1]);
                if n > 0.0 {
                    again.push(n);
                }
            }
        }
        assert_eq!(again.len(), sizes.len());
        for (a, b) in again.iter().zip(&sizes) {
            assert!((2.0 * a - b).abs() < 1e-9);
        }
    }
}
