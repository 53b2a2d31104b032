//! `[command]`: velocity commands (ours; issue 23, beyond the paper). Off unless the section is
//! present, so a config without it trains exactly as before.
//!
//! A command c = (v_x, v_y, ω_z) is the planar velocity (m/s) in the heading frame (x forward,
//! y left) and the yaw rate (rad/s, counter-clockwise positive) the robot is asked to follow.
//! It is drawn uniformly from the configured ranges at every reset, and redrawn inside an
//! episode at random times: the waiting times between redraws are exponential with mean
//! `resample_mean_s` (a Poisson process; 0 keeps one command per episode). The draws come from
//! a generator seeded from the environment's seed, independent of the reset noise's.
//!
//! With the section on, the command is appended to the state vector (3 values after the 34
//! of Sec. IV-B and the optional phase), so the networks' input grows by 3.

use rand::Rng;
use serde::{Deserialize, Serialize};

/// A velocity command: heading-frame planar velocity (m/s) and yaw rate (rad/s).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Command {
    pub vx: f64,
    pub vy: f64,
    pub wz: f64,
}

impl Command {
    pub const fn new(vx: f64, vy: f64, wz: f64) -> Self {
        Self { vx, vy, wz }
    }

    /// As the 3 values appended to the state: v_x, v_y, ω_z.
    pub fn as_array(&self) -> [f64; 3] {
        [self.vx, self.vy, self.wz]
    }

    /// Parse "vx,vy,wz" (three numbers separated by commas).
    pub fn parse(text: &str) -> Result<Self, String> {
        let parts: Vec<&str> = text.split(',').map(str::trim).collect();
        if parts.len() != 3 {
            return Err(format!("a command is three numbers vx,vy,wz, got {text:?}"));
        }
        let mut v = [0.0; 3];
        for (slot, p) in v.iter_mut().zip(&parts) {
            *slot = p
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| format!("{p:?} in command {text:?} is not a finite number"))?;
        }
        Ok(Self::new(v[0], v[1], v[2]))
    }
}

/// The `[command]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CommandConfig {
    /// Range [lo, hi] of the forward command v_x (m/s).
    pub vx: [f64; 2],
    /// Range of the lateral command v_y (m/s, left positive).
    pub vy: [f64; 2],
    /// Range of the yaw-rate command ω_z (rad/s, counter-clockwise positive).
    pub wz: [f64; 2],
    /// Mean time between redraws inside an episode (s); 0: one command per episode.
    pub resample_mean_s: f64,
    /// A command curriculum: the ranges grow linearly from the `start_*` ranges at
    /// iteration 0 to `vx`, `vy`, `wz` at this iteration (0: the full ranges from the start).
    pub ramp_iterations: u64,
    /// The v_x range at iteration 0 of the ramp (default: the point of `vx` nearest 0).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub start_vx: Option<[f64; 2]>,
    /// The v_y range at iteration 0 of the ramp (default: the point of `vy` nearest 0).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub start_vy: Option<[f64; 2]>,
    /// The ω_z range at iteration 0 of the ramp (default: the point of `wz` nearest 0).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub start_wz: Option<[f64; 2]>,
}

impl Default for CommandConfig {
    fn default() -> Self {
        Self {
            vx: [-0.5, 1.0],
            vy: [-0.3, 0.3],
            wz: [-1.0, 1.0],
            resample_mean_s: 5.0,
            ramp_iterations: 0,
            start_vx: None,
            start_vy: None,
            start_wz: None,
        }
    }
}

impl CommandConfig {
    /// A command drawn uniformly from the ranges (a degenerate range gives its value).
    pub fn sample<R: Rng>(&self, rng: &mut R) -> Command {
        self.sample_at(1.0, rng)
    }

    /// The curriculum's progress at `iteration` (updates done before it): 0 at the start of
    /// the ramp, 1 at its end and without a ramp.
    pub fn ramp_progress(&self, iteration: u64) -> f64 {
        crate::perturb::linear_ramp(0.0, 1.0, iteration, self.ramp_iterations)
    }

    /// The ranges (v_x, v_y, ω_z) at curriculum progress `p` ∈ [0, 1] (clamped): each bound
    /// moves linearly from the start range's to the full range's. Without a ramp, the full
    /// ranges whatever `p`.
    pub fn ranges_at(&self, p: f64) -> [[f64; 2]; 3] {
        let full = [self.vx, self.vy, self.wz];
        if self.ramp_iterations == 0 {
            return full;
        }
        let p = p.clamp(0.0, 1.0);
        let start = self.start_ranges();
        std::array::from_fn(|i| {
            std::array::from_fn(|j| start[i][j] + (full[i][j] - start[i][j]) * p)
        })
    }

    /// The ranges at iteration 0 of the ramp: `start_*`, or the point of each full range
    /// nearest 0.
    pub fn start_ranges(&self) -> [[f64; 2]; 3] {
        let point = |[lo, hi]: [f64; 2]| {
            let z = 0.0f64.clamp(lo, hi);
            [z, z]
        };
        [
            self.start_vx.unwrap_or_else(|| point(self.vx)),
            self.start_vy.unwrap_or_else(|| point(self.vy)),
            self.start_wz.unwrap_or_else(|| point(self.wz)),
        ]
    }

    /// A command drawn uniformly from [`CommandConfig::ranges_at`] `p`; `p` = 1 (or no
    /// ramp) is [`CommandConfig::sample`].
    pub fn sample_at<R: Rng>(&self, p: f64, rng: &mut R) -> Command {
        let u = |rng: &mut R, [lo, hi]: [f64; 2]| {
            if hi > lo {
                rng.random_range(lo..hi)
            } else {
                lo
            }
        };
        let [vx, vy, wz] = self.ranges_at(p);
        Command::new(u(rng, vx), u(rng, vy), u(rng, wz))
    }

    /// Control steps until the next redraw, exponential with mean `resample_mean_s` (at least
    /// 1); `None` when commands are never redrawn inside an episode.
    pub fn next_resample_in<R: Rng>(&self, rng: &mut R, control_dt: f64) -> Option<usize> {
        if self.resample_mean_s <= 0.0 {
            return None;
        }
        let u: f64 = rng.random_range(f64::EPSILON..1.0);
        let seconds = -self.resample_mean_s * u.ln();
        Some(((seconds / control_dt).round() as usize).max(1))
    }

    /// The rules of the section: `(key, message)` of the first broken one.
    pub fn check(&self) -> Result<(), (String, String)> {
        for (key, [lo, hi]) in [("vx", self.vx), ("vy", self.vy), ("wz", self.wz)] {
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return Err((
                    format!("command.{key}"),
                    format!("must be a finite range [lo, hi] with lo <= hi, got [{lo}, {hi}]"),
                ));
            }
            if lo.abs() > 5.0 || hi.abs() > 5.0 {
                return Err((
                    format!("command.{key}"),
                    format!("must lie within ±5, got [{lo}, {hi}]"),
                ));
            }
        }
        let full = [self.vx, self.vy, self.wz];
        for (i, (key, start)) in [
            ("start_vx", self.start_vx),
            ("start_vy", self.start_vy),
            ("start_wz", self.start_wz),
        ]
        .into_iter()
        .enumerate()
        {
            let Some([lo, hi]) = start else { continue };
            let [flo, fhi] = full[i];
            if !(lo.is_finite() && hi.is_finite() && lo <= hi && flo <= lo && hi <= fhi) {
                return Err((
                    format!("command.{key}"),
                    format!(
                        "must be a finite range [lo, hi] with lo <= hi inside the full range \
                         [{flo}, {fhi}], got [{lo}, {hi}]"
                    ),
                ));
            }
            if self.ramp_iterations == 0 {
                return Err((
                    format!("command.{key}"),
                    "is the curriculum's first range: needs command.ramp_iterations > 0".into(),
                ));
            }
        }
        if !(self.resample_mean_s.is_finite() && self.resample_mean_s >= 0.0) {
            return Err((
                "command.resample_mean_s".into(),
                format!(
                    "must be a non-negative number of seconds, got {}",
                    self.resample_mean_s
                ),
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn the_curriculum_grows_the_ranges_from_the_start_ones_to_the_full_ones() {
        let c = CommandConfig {
            ramp_iterations: 100,
            start_vx: Some([0.4, 0.6]),
            ..CommandConfig::default()
        };
        assert_eq!(c.ramp_progress(0), 0.0);
        assert_eq!(c.ramp_progress(25), 0.25);
        assert_eq!(c.ramp_progress(100), 1.0);
        assert_eq!(c.ramp_progress(1000), 1.0);
        // vy and wz start at the point nearest 0 of their ranges
        assert_eq!(c.ranges_at(0.0), [[0.4, 0.6], [0.0, 0.0], [0.0, 0.0]]);
        let half = c.ranges_at(0.5);
        for (got, want) in half
            .iter()
            .flatten()
            .zip([-0.05, 0.8, -0.15, 0.15, -0.5, 0.5])
        {
            assert!((got - want).abs() < 1e-12, "{half:?}");
        }
        assert_eq!(c.ranges_at(1.0), [c.vx, c.vy, c.wz]);
        assert_eq!(c.ranges_at(7.0), [c.vx, c.vy, c.wz]);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..500 {
            let a = c.sample_at(0.0, &mut rng);
            assert!(
                (0.4..0.6).contains(&a.vx) && a.vy == 0.0 && a.wz == 0.0,
                "{a:?}"
            );
        }
        // without a ramp the progress is 1 and the draws are sample's, whatever is sent
        let plain = CommandConfig::default();
        assert_eq!(plain.ramp_progress(0), 1.0);
        let (mut r1, mut r2) = (ChaCha8Rng::seed_from_u64(9), ChaCha8Rng::seed_from_u64(9));
        for _ in 0..100 {
            assert_eq!(plain.sample(&mut r1), plain.sample_at(0.0, &mut r2));
        }
        // a range without a 0 starts at its end nearest 0
        let forward = CommandConfig {
            vx: [0.3, 1.0],
            ramp_iterations: 10,
            ..CommandConfig::default()
        };
        assert_eq!(forward.start_ranges()[0], [0.3, 0.3]);
    }

    #[test]
    fn a_start_range_outside_the_full_range_or_without_a_ramp_is_refused() {
        let outside = CommandConfig {
            ramp_iterations: 10,
            start_vx: Some([-1.0, 0.5]),
            ..CommandConfig::default()
        };
        let (key, msg) = outside.check().unwrap_err();
        assert_eq!(key, "command.start_vx");
        assert!(msg.contains("inside the full range"), "{msg}");
        let no_ramp = CommandConfig {
            start_wz: Some([0.0, 0.0]),
            ..CommandConfig::default()
        };
        let (key, msg) = no_ramp.check().unwrap_err();
        assert_eq!(key, "command.start_wz");
        assert!(msg.contains("ramp_iterations"), "{msg}");
        let fine = CommandConfig {
            ramp_iterations: 10,
            start_vx: Some([0.2, 0.8]),
            ..CommandConfig::default()
        };
        assert!(fine.check().is_ok());
    }

    #[test]
    fn samples_stay_in_their_ranges_and_cover_them() {
        let c = CommandConfig::default();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for _ in 0..5000 {
            let a = c.sample(&mut rng).as_array();
            for i in 0..3 {
                lo[i] = lo[i].min(a[i]);
                hi[i] = hi[i].max(a[i]);
            }
        }
        let ranges = [c.vx, c.vy, c.wz];
        for i in 0..3 {
            assert!(lo[i] >= ranges[i][0] && hi[i] <= ranges[i][1], "{i}");
            let width = ranges[i][1] - ranges[i][0];
            assert!(lo[i] - ranges[i][0] < 0.01 * width, "{i}");
            assert!(ranges[i][1] - hi[i] < 0.01 * width, "{i}");
        }
        // a degenerate range is its value
        let fixed = CommandConfig {
            vx: [0.7, 0.7],
            vy: [0.0, 0.0],
            wz: [0.0, 0.0],
            ..c
        };
        assert_eq!(fixed.sample(&mut rng), Command::new(0.7, 0.0, 0.0));
    }

    #[test]
    fn resampling_intervals_are_exponential_with_the_mean() {
        let c = CommandConfig {
            resample_mean_s: 2.0,
            ..CommandConfig::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let n = 20000;
        let total: usize = (0..n)
            .map(|_| c.next_resample_in(&mut rng, 0.05).unwrap())
            .sum();
        let mean_s = total as f64 * 0.05 / n as f64;
        // standard error of the mean of an exponential: 2 / sqrt(20000) = 0.014
        assert!((mean_s - 2.0).abs() < 0.06, "{mean_s}");
        let never = CommandConfig {
            resample_mean_s: 0.0,
            ..c
        };
        assert_eq!(never.next_resample_in(&mut rng, 0.05), None);
    }

    #[test]
    fn parse_and_check() {
        assert_eq!(
            Command::parse("0.5, -0.1,1").unwrap(),
            Command::new(0.5, -0.1, 1.0)
        );
        assert!(Command::parse("0.5,0.1").is_err());
        assert!(Command::parse("a,b,c").is_err());
        assert!(Command::parse("nan,0,0").is_err());
        let bad = CommandConfig {
            vy: [0.3, -0.3],
            ..CommandConfig::default()
        };
        assert_eq!(bad.check().unwrap_err().0, "command.vy");
        let bad = CommandConfig {
            resample_mean_s: -1.0,
            ..CommandConfig::default()
        };
        assert_eq!(bad.check().unwrap_err().0, "command.resample_mean_s");
        CommandConfig::default().check().unwrap();
    }
}
