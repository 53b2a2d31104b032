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
}

impl Default for CommandConfig {
    fn default() -> Self {
        Self {
            vx: [-0.5, 1.0],
            vy: [-0.3, 0.3],
            wz: [-1.0, 1.0],
            resample_mean_s: 5.0,
        }
    }
}

impl CommandConfig {
    /// A command drawn uniformly from the ranges (a degenerate range gives its value).
    pub fn sample<R: Rng>(&self, rng: &mut R) -> Command {
        let u = |rng: &mut R, [lo, hi]: [f64; 2]| {
            if hi > lo {
                rng.random_range(lo..hi)
            } else {
                lo
            }
        };
        Command::new(u(rng, self.vx), u(rng, self.vy), u(rng, self.wz))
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
