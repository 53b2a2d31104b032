//! Why an evaluated policy falls under pushes, as numbers: which push preceded each fall and
//! how long after its start the trunk hit the floor, how the trunk moved after each push, and
//! the policy's operating point (trunk height, roll and pitch, stance geometry, how often the
//! residual sits at its ±α bound).
//!
//! Every function is pure over the per-step samples of an episode (index i: after control
//! step i), so the computations are tested on small synthetic cases. Angles are the z-y-x
//! Euler roll and pitch of the trunk; the stance is measured from the foot geoms' centres in
//! the trunk's heading frame (x forward, y left).

use crate::eval::gait_metrics::{FL, FR, RL, RR};
use crate::eval::pushes::{Push, PushDirection};
use serde::Serialize;

/// The window after a push's start over which its effect is measured (peak roll and pitch,
/// saturation), s.
pub(crate) const AFTER_PUSH_WINDOW_S: f64 = 1.0;

/// Edges of the histogram of fall times after the start of the preceding push, s (the last
/// bin is open). The first bin is the push itself (0.2 s).
const FALL_TIME_EDGES_S: [f64; 6] = [0.0, 0.2, 0.5, 1.0, 2.0, 4.0];

/// Roll and pitch (rad) of unit quaternion (w, x, y, z): the z-y-x Euler angles.
pub(crate) fn roll_pitch(q: &[f64]) -> [f64; 2] {
    let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    [roll, pitch]
}

/// Stance geometry of the four feet (world positions, legs FR, FL, RR, RL) seen from the
/// trunk's heading `yaw`: [front width (FL − FR, lateral), rear width (RL − RR, lateral),
/// length (mean front x − mean rear x)], m.
pub(crate) fn stance_geometry(feet: &[[f64; 3]; 4], yaw: f64) -> [f64; 3] {
    let (s, c) = yaw.sin_cos();
    // into the heading frame: rotate by −yaw
    let h = |p: [f64; 3]| [c * p[0] + s * p[1], -s * p[0] + c * p[1]];
    let (fr, fl, rr, rl) = (h(feet[FR]), h(feet[FL]), h(feet[RR]), h(feet[RL]));
    [
        fl[1] - fr[1],
        rl[1] - rr[1],
        0.5 * (fr[0] + fl[0]) - 0.5 * (rr[0] + rl[0]),
    ]
}

/// A number per joint group (hip = abduction, thigh, calf; each over the four legs) and over
/// all 12 joints.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct JointGroups {
    pub hip: f64,
    pub thigh: f64,
    pub calf: f64,
    pub all: f64,
}

/// Counts of policy outputs at the residual bound, |Δa| ≥ α (the clip of eq. 14 is active),
/// and sums of |Δa| / α (clipped at 1), per joint group: [hip, thigh, calf].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct SaturationCounts {
    pub(crate) at_bound: [usize; 3],
    pub(crate) abs_over_alpha: [f64; 3],
    /// Samples per group (steps × 4 legs).
    pub(crate) samples: usize,
}

impl SaturationCounts {
    /// Count the policy outputs `deltas` (raw Δa, one row per step) against the bound `alpha`.
    pub(crate) fn of(deltas: &[[f64; 12]], alpha: f64) -> Self {
        let mut c = Self::default();
        for d in deltas {
            for (j, &x) in d.iter().enumerate() {
                let g = j % 3;
                if x.abs() >= alpha {
                    c.at_bound[g] += 1;
                }
                c.abs_over_alpha[g] += (x.abs() / alpha).min(1.0);
            }
            c.samples += 4;
        }
        c
    }

    pub(crate) fn add(&mut self, o: &Self) {
        for g in 0..3 {
            self.at_bound[g] += o.at_bound[g];
            self.abs_over_alpha[g] += o.abs_over_alpha[g];
        }
        self.samples += o.samples;
    }

    /// Fraction of samples at the bound, per group and over all joints (NaN without samples).
    pub(crate) fn fraction(&self) -> JointGroups {
        let n = self.samples as f64;
        let f = |g: usize| self.at_bound[g] as f64 / n;
        JointGroups {
            hip: f(0),
            thigh: f(1),
            calf: f(2),
            all: self.at_bound.iter().sum::<usize>() as f64 / (3.0 * n),
        }
    }

    /// Mean of |Δa| / α (clipped at 1), per group and over all joints.
    pub(crate) fn mean_abs_over_alpha(&self) -> JointGroups {
        let n = self.samples as f64;
        let f = |g: usize| self.abs_over_alpha[g] / n;
        JointGroups {
            hip: f(0),
            thigh: f(1),
            calf: f(2),
            all: self.abs_over_alpha.iter().sum::<f64>() / (3.0 * n),
        }
    }
}

/// The per-step samples of one episode that the operating point and the attribution need
/// (index i: after control step i).
#[derive(Debug, Clone, Copy)]
pub(crate) struct EpisodeSamples<'a> {
    pub(crate) roll_pitch: &'a [[f64; 2]],
    pub(crate) height: &'a [f64],
    /// [front width, rear width, length], see [`stance_geometry`].
    pub(crate) stance: &'a [[f64; 3]],
    /// The raw policy outputs Δa (empty without a policy).
    pub(crate) delta: &'a [[f64; 12]],
}

/// Sums over the steps of episodes, reduced to an [`OperatingPoint`].
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct OperatingSums {
    steps: usize,
    height: [f64; 2],
    roll: [f64; 2],
    pitch: [f64; 2],
    roll_max: f64,
    pitch_max: f64,
    stance: [f64; 3],
    saturation: Option<SaturationCounts>,
}

impl OperatingSums {
    /// The sums of one episode; `alpha`: the residual bound (residual mode only).
    pub(crate) fn of(s: &EpisodeSamples, alpha: Option<f64>) -> Self {
        let mut o = Self {
            steps: s.height.len(),
            ..Self::default()
        };
        for &h in s.height {
            o.height[0] += h;
            o.height[1] += h * h;
        }
        for &[r, p] in s.roll_pitch {
            o.roll[0] += r;
            o.roll[1] += r * r;
            o.pitch[0] += p;
            o.pitch[1] += p * p;
            o.roll_max = o.roll_max.max(r.abs());
            o.pitch_max = o.pitch_max.max(p.abs());
        }
        for st in s.stance {
            for (sum, x) in o.stance.iter_mut().zip(st) {
                *sum += x;
            }
        }
        o.saturation = alpha.map(|a| SaturationCounts::of(s.delta, a));
        o
    }

    pub(crate) fn add(&mut self, e: &Self) {
        self.steps += e.steps;
        for k in 0..2 {
            self.height[k] += e.height[k];
            self.roll[k] += e.roll[k];
            self.pitch[k] += e.pitch[k];
        }
        self.roll_max = self.roll_max.max(e.roll_max);
        self.pitch_max = self.pitch_max.max(e.pitch_max);
        for (sum, x) in self.stance.iter_mut().zip(&e.stance) {
            *sum += x;
        }
        match (&mut self.saturation, &e.saturation) {
            (Some(a), Some(b)) => a.add(b),
            (None, Some(b)) => self.saturation = Some(*b),
            _ => {}
        }
    }

    pub(crate) fn finish(&self) -> OperatingPoint {
        let n = self.steps as f64;
        let mean = |s: [f64; 2]| s[0] / n;
        let std = |s: [f64; 2]| (s[1] / n - (s[0] / n).powi(2)).max(0.0).sqrt();
        let rms = |s: [f64; 2]| (s[1] / n).sqrt();
        OperatingPoint {
            steps: self.steps,
            trunk_height_mean_m: mean(self.height),
            trunk_height_std_m: std(self.height),
            roll_mean_rad: mean(self.roll),
            roll_rms_rad: rms(self.roll),
            roll_max_abs_rad: self.roll_max,
            pitch_mean_rad: mean(self.pitch),
            pitch_rms_rad: rms(self.pitch),
            pitch_max_abs_rad: self.pitch_max,
            front_stance_width_m: self.stance[0] / n,
            rear_stance_width_m: self.stance[1] / n,
            stance_length_m: self.stance[2] / n,
            residual_saturation: self.saturation.map(|s| s.fraction()),
            residual_mean_abs_over_alpha: self.saturation.map(|s| s.mean_abs_over_alpha()),
        }
    }
}

/// The policy's operating point: every control step of every episode pooled (with pushes,
/// the responses to them included). Mean forward speed: the report's `mean_forward_velocity`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct OperatingPoint {
    pub steps: usize,
    /// Trunk (free joint) height above the floor, m.
    pub trunk_height_mean_m: f64,
    pub trunk_height_std_m: f64,
    /// Trunk roll (z-y-x Euler), rad: mean, root mean square, largest magnitude.
    pub roll_mean_rad: f64,
    pub roll_rms_rad: f64,
    pub roll_max_abs_rad: f64,
    /// Trunk pitch (z-y-x Euler), rad; positive: nose down.
    pub pitch_mean_rad: f64,
    pub pitch_rms_rad: f64,
    pub pitch_max_abs_rad: f64,
    /// Lateral distance FL − FR and RL − RR foot centres, in the heading frame, m.
    pub front_stance_width_m: f64,
    pub rear_stance_width_m: f64,
    /// Mean front foot x minus mean rear foot x, in the heading frame, m.
    pub stance_length_m: f64,
    /// Residual mode only: fraction of (step, joint) samples where the policy output is at
    /// or beyond its bound, |Δa| ≥ α, so that the clip of eq. 14 is active.
    pub residual_saturation: Option<JointGroups>,
    /// Residual mode only: mean of min(|Δa| / α, 1).
    pub residual_mean_abs_over_alpha: Option<JointGroups>,
}

/// The push that preceded a fall.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FallRecord {
    pub episode_seed: u64,
    /// End of the control step in which the trunk touched the floor, s.
    pub fall_time_s: f64,
    /// The last push that started before the fall (`None`: the fall came before any push).
    pub push_direction: Option<PushDirection>,
    pub push_start_s: Option<f64>,
    /// fall_time_s − push_start_s (resolution: one control step).
    pub time_since_push_start_s: Option<f64>,
    /// Pushes the episode had survived before the fatal one.
    pub pushes_survived: usize,
}

/// Per-direction sums over the pushes of episodes.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(crate) struct DirectionSums {
    pushes: usize,
    falls: usize,
    /// Pushes not followed by a fall, and the sums of their peak |roll| and |pitch| in the
    /// window after their start.
    survived: usize,
    peak_roll: f64,
    peak_pitch: f64,
    /// Policy outputs at the bound in the window after every push of this direction.
    saturation: Option<SaturationCounts>,
}

/// What one episode contributes to the [`PushAttribution`].
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct EpisodePushes {
    per_direction: [DirectionSums; 4],
    fall: Option<FallRecord>,
}

fn direction_index(d: PushDirection) -> usize {
    PushDirection::FOUR
        .iter()
        .position(|&x| x == d)
        .expect("a push has one of the four directions")
}

/// Attribute the episode's outcome to its pushes. `started`: the pushes that began (sorted
/// by start), `steps`: control steps run, `fell`: whether it ended by a fall; `alpha`: the
/// residual bound (residual mode only).
pub(crate) fn episode_pushes(
    episode_seed: u64,
    started: &[Push],
    steps: usize,
    fell: bool,
    samples: &EpisodeSamples,
    dt: f64,
    alpha: Option<f64>,
) -> EpisodePushes {
    let window = (AFTER_PUSH_WINDOW_S / dt).round() as usize;
    let mut per_direction = [DirectionSums::default(); 4];
    for (i, p) in started.iter().enumerate() {
        let d = &mut per_direction[direction_index(p.direction)];
        d.pushes += 1;
        let last = i + 1 == started.len();
        let end = (p.start + window).min(samples.roll_pitch.len());
        let span = p.start.min(end)..end;
        if !(last && fell) {
            d.survived += 1;
            let rp = &samples.roll_pitch[span.clone()];
            d.peak_roll += rp.iter().map(|r| r[0].abs()).fold(0.0, f64::max);
            d.peak_pitch += rp.iter().map(|r| r[1].abs()).fold(0.0, f64::max);
        } else {
            d.falls += 1;
        }
        if let Some(a) = alpha {
            let end = span.end.min(samples.delta.len());
            let c = SaturationCounts::of(&samples.delta[span.start.min(end)..end], a);
            d.saturation.get_or_insert_with(Default::default).add(&c);
        }
    }
    let fall = fell.then(|| {
        let fall_time_s = steps as f64 * dt;
        let last = started.last();
        FallRecord {
            episode_seed,
            fall_time_s,
            push_direction: last.map(|p| p.direction),
            push_start_s: last.map(|p| p.start as f64 * dt),
            time_since_push_start_s: last.map(|p| (steps - p.start) as f64 * dt),
            pushes_survived: started.len().saturating_sub(1),
        }
    });
    EpisodePushes {
        per_direction,
        fall,
    }
}

/// Survival per push direction.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DirectionStats {
    pub direction: PushDirection,
    pub pushes: usize,
    /// Falls whose preceding push was of this direction.
    pub falls: usize,
    pub falls_per_push: f64,
    /// Over the pushes not followed by a fall: mean of the peak |roll| and |pitch| in the
    /// [`AFTER_PUSH_WINDOW_S`] after the push's start, rad.
    pub survived_peak_abs_roll_rad: f64,
    pub survived_peak_abs_pitch_rad: f64,
    /// Residual mode only: fraction of (step, joint) samples at the bound in the window
    /// after the push's start, all pushes of this direction.
    pub saturation_after_push: Option<JointGroups>,
}

/// One bin of the fall-time histogram.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FallTimeBin {
    pub from_s: f64,
    /// `None`: open.
    pub to_s: Option<f64>,
    pub falls: usize,
}

/// Which pushes preceded the falls, and when.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PushAttribution {
    /// Seconds after a push's start over which `survived_peak_*` and `saturation_after_push`
    /// are measured.
    pub window_s: f64,
    pub per_direction: Vec<DirectionStats>,
    pub falls: usize,
    pub falls_before_any_push: usize,
    /// Time from the preceding push's start to the fall, s: quantiles over falls (NaN
    /// without falls after a push).
    pub fall_time_after_push_min_s: f64,
    pub fall_time_after_push_median_s: f64,
    pub fall_time_after_push_max_s: f64,
    pub fall_time_after_push_mean_s: f64,
    pub fall_time_after_push_histogram: Vec<FallTimeBin>,
    /// Every fall, in episode order.
    pub fall_records: Vec<FallRecord>,
}

/// Merge the episodes' contributions.
pub(crate) fn push_attribution(episodes: &[EpisodePushes], dt: f64) -> PushAttribution {
    let mut sums = [DirectionSums::default(); 4];
    for e in episodes {
        for (s, d) in sums.iter_mut().zip(&e.per_direction) {
            s.pushes += d.pushes;
            s.falls += d.falls;
            s.survived += d.survived;
            s.peak_roll += d.peak_roll;
            s.peak_pitch += d.peak_pitch;
            if let Some(c) = &d.saturation {
                s.saturation.get_or_insert_with(Default::default).add(c);
            }
        }
    }
    let per_direction = PushDirection::FOUR
        .iter()
        .zip(&sums)
        .map(|(&direction, s)| DirectionStats {
            direction,
            pushes: s.pushes,
            falls: s.falls,
            falls_per_push: s.falls as f64 / s.pushes as f64,
            survived_peak_abs_roll_rad: s.peak_roll / s.survived as f64,
            survived_peak_abs_pitch_rad: s.peak_pitch / s.survived as f64,
            saturation_after_push: s.saturation.map(|c| c.fraction()),
        })
        .collect();
    let fall_records: Vec<FallRecord> = episodes.iter().filter_map(|e| e.fall).collect();
    let mut times: Vec<f64> = fall_records
        .iter()
        .filter_map(|f| f.time_since_push_start_s)
        .collect();
    times.sort_by(f64::total_cmp);
    let quantile = |q: f64| {
        if times.is_empty() {
            f64::NAN
        } else {
            let x = q * (times.len() - 1) as f64;
            let (lo, hi) = (x.floor() as usize, x.ceil() as usize);
            times[lo] + (x - lo as f64) * (times[hi] - times[lo])
        }
    };
    let histogram = FALL_TIME_EDGES_S
        .iter()
        .enumerate()
        .map(|(i, &from_s)| {
            let to_s = FALL_TIME_EDGES_S.get(i + 1).copied();
            // a tolerance of a tenth of a control step keeps 0.2 s (4 steps) in the first bin
            let eps = 0.1 * dt;
            let falls = times
                .iter()
                .filter(|&&t| t > from_s + eps || (i == 0 && t > 0.0))
                .filter(|&&t| to_s.is_none_or(|hi| t <= hi + eps))
                .count();
            FallTimeBin {
                from_s,
                to_s,
                falls,
            }
        })
        .collect();
    PushAttribution {
        window_s: AFTER_PUSH_WINDOW_S,
        per_direction,
        falls: fall_records.len(),
        falls_before_any_push: fall_records
            .iter()
            .filter(|f| f.push_direction.is_none())
            .count(),
        fall_time_after_push_min_s: quantile(0.0),
        fall_time_after_push_median_s: quantile(0.5),
        fall_time_after_push_max_s: quantile(1.0),
        fall_time_after_push_mean_s: if times.is_empty() {
            f64::NAN
        } else {
            times.iter().sum::<f64>() / times.len() as f64
        },
        fall_time_after_push_histogram: histogram,
        fall_records,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roll_and_pitch_are_nalgebras_euler_angles() {
        use nalgebra::UnitQuaternion;
        for (r, p, y) in [(0.3, 0.0, 0.0), (0.0, -0.4, 1.0), (-0.2, 0.25, -2.5)] {
            let q = UnitQuaternion::from_euler_angles(r, p, y);
            let [rr, pp] = roll_pitch(&[q.w, q.i, q.j, q.k]);
            assert!(
                (rr - r).abs() < 1e-12 && (pp - p).abs() < 1e-12,
                "{r} {p} {y}"
            );
        }
    }

    #[test]
    fn stance_geometry_in_the_heading_frame() {
        // a 0.3 m wide (front), 0.2 m wide (rear), 0.4 m long stance facing +x
        let feet = [
            [0.2, -0.15, 0.0],
            [0.2, 0.15, 0.0],
            [-0.2, -0.1, 0.0],
            [-0.2, 0.1, 0.0],
        ];
        let close = |a: [f64; 3], b: [f64; 3]| a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-12);
        assert!(close(stance_geometry(&feet, 0.0), [0.3, 0.2, 0.4]));
        // the same stance turned by 90°: the heading is +y
        let turned = feet.map(|p| [-p[1], p[0], p[2]]);
        let half_pi = std::f64::consts::FRAC_PI_2;
        assert!(close(stance_geometry(&turned, half_pi), [0.3, 0.2, 0.4]));
    }

    #[test]
    fn saturation_counts_outputs_at_the_bound_per_joint_group() {
        let alpha = 0.2;
        let mut a = [0.0; 12];
        a[0] = 0.2; // FR hip at the bound
        a[3] = -0.5; // FL hip beyond it
        a[4] = 0.1; // FL thigh at half of it
        a[11] = -0.2; // RL calf at the bound
        let b = [0.0; 12];
        let c = SaturationCounts::of(&[a, b], alpha);
        assert_eq!(c.samples, 8);
        assert_eq!(c.at_bound, [2, 0, 1]);
        let f = c.fraction();
        assert_eq!((f.hip, f.thigh, f.calf), (2.0 / 8.0, 0.0, 1.0 / 8.0));
        assert!((f.all - 3.0 / 24.0).abs() < 1e-15);
        let m = c.mean_abs_over_alpha();
        assert!(
            (m.hip - 2.0 / 8.0).abs() < 1e-12,
            "beyond the bound counts as 1"
        );
        assert!((m.thigh - 0.5 / 8.0).abs() < 1e-12);
    }

    /// Roll and pitch, height, stance and Δa of `n` calm steps.
    type Columns = (Vec<[f64; 2]>, Vec<f64>, Vec<[f64; 3]>, Vec<[f64; 12]>);

    fn samples_of(n: usize) -> Columns {
        (
            vec![[0.0; 2]; n],
            vec![0.3; n],
            vec![[0.2, 0.2, 0.4]; n],
            vec![[0.0; 12]; n],
        )
    }

    fn push(start: usize, direction: PushDirection) -> Push {
        let u = direction.unit().unwrap();
        Push {
            start,
            end: start + 4,
            heading_relative: [20.0 * u[0], 20.0 * u[1]],
            direction,
        }
    }

    #[test]
    fn a_fall_is_attributed_to_the_last_push_before_it() {
        use PushDirection::*;
        let dt = 0.05;
        let (mut rp, h, st, mut d) = samples_of(70);
        rp[45] = [0.3, -0.1]; // the peak after the left push (start 40)
        d[42][1] = 0.2; // one thigh at the bound in the window after the left push
        d[62][2] = -0.2; // one calf at the bound after the right push
        let s = EpisodeSamples {
            roll_pitch: &rp,
            height: &h,
            stance: &st,
            delta: &d,
        };
        let started = [push(40, Left), push(60, Right)];
        // the trunk hit the floor during step 69: 70 steps, 0.5 s after the right push began
        let e = episode_pushes(5, &started, 70, true, &s, dt, Some(0.2));
        let f = e.fall.unwrap();
        assert_eq!(f.push_direction, Some(Right));
        assert!((f.time_since_push_start_s.unwrap() - 0.5).abs() < 1e-12);
        assert!((f.fall_time_s - 3.5).abs() < 1e-12);
        assert_eq!((f.pushes_survived, f.episode_seed), (1, 5));

        let calm = episode_pushes(6, &[push(40, Left)], 70, false, &s, dt, Some(0.2));
        assert_eq!(calm.fall, None);
        let early = episode_pushes(7, &[], 10, true, &s, dt, Some(0.2));
        assert_eq!(early.fall.unwrap().push_direction, None);

        let a = push_attribution(&[e, calm, early], dt);
        assert_eq!((a.falls, a.falls_before_any_push), (2, 1));
        let by = |dir| a.per_direction[direction_index(dir)];
        assert_eq!((by(Left).pushes, by(Left).falls), (2, 0));
        assert_eq!((by(Right).pushes, by(Right).falls), (1, 1));
        assert_eq!(by(Right).falls_per_push, 1.0);
        assert_eq!(by(Forward).pushes, 0);
        assert!((by(Left).survived_peak_abs_roll_rad - 0.3).abs() < 1e-12);
        assert!((by(Left).survived_peak_abs_pitch_rad - 0.1).abs() < 1e-12);
        assert!(
            by(Right).survived_peak_abs_roll_rad.is_nan(),
            "none survived"
        );
        // the window is 20 steps: 2 left pushes × 20 steps × 4 legs thigh samples, one at the
        // bound in each (both episodes share the samples)
        let sat = by(Left).saturation_after_push.unwrap();
        assert!((sat.thigh - 2.0 / 160.0).abs() < 1e-15);
        assert_eq!(sat.calf, 0.0);
        // the right push's window is cut by the episode's end: 10 steps × 4
        assert!((by(Right).saturation_after_push.unwrap().calf - 1.0 / 40.0).abs() < 1e-15);
        assert!((a.fall_time_after_push_median_s - 0.5).abs() < 1e-12);
        let bins: Vec<usize> = a
            .fall_time_after_push_histogram
            .iter()
            .map(|b| b.falls)
            .collect();
        assert_eq!(bins, [0, 1, 0, 0, 0, 0], "0.5 s falls in (0.2, 0.5]");
        assert_eq!(a.fall_records.len(), 2);
    }

    #[test]
    fn fall_time_quantiles_and_histogram() {
        let dt = 0.05;
        let (rp, h, st, d) = samples_of(400);
        let s = EpisodeSamples {
            roll_pitch: &rp,
            height: &h,
            stance: &st,
            delta: &d,
        };
        // falls 0.2, 0.4, 1.0 and 5.0 s after a forward push's start
        let eps: Vec<EpisodePushes> = [4, 8, 20, 100]
            .iter()
            .enumerate()
            .map(|(k, &after)| {
                let p = push(50, PushDirection::Forward);
                episode_pushes(k as u64, &[p], 50 + after, true, &s, dt, None)
            })
            .collect();
        let a = push_attribution(&eps, dt);
        assert!((a.fall_time_after_push_min_s - 0.2).abs() < 1e-12);
        assert!((a.fall_time_after_push_median_s - 0.7).abs() < 1e-12);
        assert!((a.fall_time_after_push_max_s - 5.0).abs() < 1e-12);
        assert!((a.fall_time_after_push_mean_s - 1.65).abs() < 1e-12);
        let bins: Vec<usize> = a
            .fall_time_after_push_histogram
            .iter()
            .map(|b| b.falls)
            .collect();
        assert_eq!(bins, [1, 1, 1, 0, 0, 1]);
        assert_eq!(a.per_direction[0].saturation_after_push, None);
    }

    #[test]
    fn operating_point_pools_steps_over_episodes() {
        let rp1 = [[0.1, -0.2], [-0.1, 0.0]];
        let rp2 = [[0.3, 0.2]];
        let h1 = [0.3, 0.28];
        let h2 = [0.26];
        let st1 = [[0.2, 0.1, 0.4], [0.2, 0.1, 0.4]];
        let st2 = [[0.5, 0.4, 0.1]];
        let mut d1 = [[0.0; 12]; 2];
        d1[0][0] = 0.3;
        let d2 = [[0.0; 12]];
        let e1 = EpisodeSamples {
            roll_pitch: &rp1,
            height: &h1,
            stance: &st1,
            delta: &d1,
        };
        let e2 = EpisodeSamples {
            roll_pitch: &rp2,
            height: &h2,
            stance: &st2,
            delta: &d2,
        };
        let mut sums = OperatingSums::of(&e1, Some(0.2));
        sums.add(&OperatingSums::of(&e2, Some(0.2)));
        let o = sums.finish();
        assert_eq!(o.steps, 3);
        assert!((o.trunk_height_mean_m - 0.28).abs() < 1e-12);
        assert!((o.roll_mean_rad - 0.1).abs() < 1e-12);
        assert!((o.roll_rms_rad - (0.11f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!((o.roll_max_abs_rad, o.pitch_max_abs_rad), (0.3, 0.2));
        assert!((o.front_stance_width_m - 0.3).abs() < 1e-12);
        assert!((o.stance_length_m - 0.3).abs() < 1e-12);
        let sat = o.residual_saturation.unwrap();
        assert!((sat.hip - 1.0 / 12.0).abs() < 1e-15);
        assert_eq!(sat.thigh, 0.0);
        // no residual: no saturation
        assert_eq!(
            OperatingSums::of(&e1, None).finish().residual_saturation,
            None
        );
    }
}
