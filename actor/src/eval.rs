//! Evaluation behind `actor eval`: a trained policy (its mean action, or sampled with
//! `stochastic`) or the prior alone, run for N episodes spread over threads, reduced to the
//! paper's Table I statistics, the gait metrics of [`crate::gait_metrics`] and, with pushes,
//! the push survival rate.
//!
//! Episode k uses the environment seed `seed + k`, and its action noise and push schedule are
//! drawn from generators seeded from that same number, so a report depends on the seed only,
//! not on the number of threads.
//!
//! Pushes (our definition; the paper only says "gentle pushes"): in each episode, the first push
//! starts at a uniform random time in [`PUSH_INTERVAL_S`] and each next one that long again after
//! the previous start; a push holds a horizontal force of the given magnitude on the trunk for
//! [`PUSH_DURATION_S`], pointing forward, backward, left or right of the trunk's heading at the
//! push's start (one of the four, uniformly). An episode survives if it does not fall.

use crate::env::Go1Env;
use crate::episodes::{self, Controller, EpisodeSummary, TableStats, run_episode, table_stats};
use crate::gait_metrics::{GaitMetrics, mean_over_episodes};
use crate::observation::QUAT;
use common::config::{ActionMode, Config};
use common::mlp::Workspace;
use common::normalizer::normalize;
use common::plot::gait::{gait_diagram, joint_trajectories};
use nalgebra::{Rotation2, Vector2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Range of the time between push starts (and of the first push's start), s.
pub const PUSH_INTERVAL_S: (f64, f64) = (2.0, 4.0);
/// How long a push lasts, s.
pub const PUSH_DURATION_S: f64 = 0.2;
/// Seconds of the first episode drawn by `--plots`.
pub const PLOT_SECONDS: f64 = 5.0;

/// Salts that make the noise and push generators independent of the reset-noise generator,
/// which the environment seeds with the plain episode seed.
const NOISE_SALT: u64 = 0x6a09_e667_f3bc_c908;
const PUSH_SALT: u64 = 0xbb67_ae85_84ca_a73b;

pub use common::policy_snapshot::{TrainedPolicy, load_policy};

/// What to evaluate and how.
#[derive(Debug, Clone)]
pub struct EvalOptions {
    pub episodes: usize,
    /// Seed of episode 0 (episode k uses seed + k).
    pub seed: u64,
    /// Sample Δa from the policy instead of taking its mean.
    pub stochastic: bool,
    /// Push force in N; `None`: no pushes.
    pub push_newtons: Option<f64>,
    pub threads: usize,
    /// Write gait_diagram.png and joint_trajectories.png of episode 0 here.
    pub plots: Option<PathBuf>,
}

/// One push: the force (world frame, N) is applied from control step `start` up to, not
/// including, step `end`. `heading_relative` is the direction in the trunk's heading frame
/// (x forward, y left); the world force is fixed when the push starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Push {
    pub start: usize,
    pub end: usize,
    pub heading_relative: [f64; 2],
}

/// The push schedule of one episode of `episode_steps` control steps of `dt` seconds.
pub fn push_schedule(episode_seed: u64, episode_steps: usize, dt: f64, force: f64) -> Vec<Push> {
    let mut rng = ChaCha8Rng::seed_from_u64(episode_seed ^ PUSH_SALT);
    let duration = ((PUSH_DURATION_S / dt).round() as usize).max(1);
    let directions = [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]];
    let mut pushes = Vec::new();
    let mut t = 0.0;
    loop {
        t += rng.random_range(PUSH_INTERVAL_S.0..PUSH_INTERVAL_S.1);
        let start = (t / dt).round() as usize;
        if start >= episode_steps {
            break;
        }
        let d = directions[rng.random_range(0..directions.len())];
        pushes.push(Push {
            start,
            end: (start + duration).min(episode_steps),
            heading_relative: [force * d[0], force * d[1]],
        });
    }
    pushes
}

/// Heading (yaw, rad) of the trunk from the quaternion (w, x, y, z) of the observation:
/// the z-y-x Euler yaw, atan2(R₁₀, R₀₀), the direction of its x axis projected on the
/// floor. Written out, with nalgebra's `UnitQuaternion::euler_angles` as the test oracle,
/// because nalgebra forms R₀₀ as w² + x² − y² − z² where this has 1 − 2(y² + z²): the
/// last-bit difference would move every push of an evaluation.
pub fn heading_yaw(obs: &[f64]) -> f64 {
    let q = &obs[QUAT];
    let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

/// The world-frame force of a push `heading_relative` (x forward, y left of the trunk's
/// heading `yaw`), horizontal.
pub fn push_force(heading_relative: [f64; 2], yaw: f64) -> [f64; 3] {
    let f = Rotation2::new(yaw) * Vector2::from(heading_relative);
    [f.x, f.y, 0.0]
}

/// Per-step record of an episode, sampled after each control step.
#[derive(Debug, Clone, Default)]
pub struct Trace {
    pub contacts: Vec<[bool; 4]>,
    pub joint_pos: Vec<[f64; 12]>,
    pub base_xy: Vec<[f64; 2]>,
    pub prior_targets: Vec<[f64; 12]>,
    pub executed_targets: Vec<[f64; 12]>,
}

/// The evaluated controller: the trained policy (or Δa = 0 without one), recording a
/// [`Trace`] through [`Controller::observe`].
pub struct EvalController<'a> {
    policy: Option<&'a TrainedPolicy>,
    cfg: &'a Config,
    stochastic: bool,
    rng: ChaCha8Rng,
    ws: Option<Workspace>,
    norm_obs: Vec<f64>,
    pub trace: Trace,
    /// Pushes of this episode, sorted by start; `pushes_started` of them have begun.
    pushes: Vec<Push>,
    pub pushes_started: usize,
    active: Option<Push>,
}

impl<'a> EvalController<'a> {
    /// The controller of the episode whose environment seed is `episode_seed`.
    pub fn new(
        cfg: &'a Config,
        policy: Option<&'a TrainedPolicy>,
        stochastic: bool,
        episode_seed: u64,
    ) -> Self {
        Self {
            policy,
            cfg,
            stochastic,
            rng: ChaCha8Rng::seed_from_u64(episode_seed ^ NOISE_SALT),
            ws: policy.map(|p| p.policy.workspace()),
            norm_obs: vec![0.0; cfg.obs_dim()],
            trace: Trace::default(),
            pushes: Vec::new(),
            pushes_started: 0,
            active: None,
        }
    }

    /// Apply these pushes (sorted by start) during the episode.
    pub fn with_pushes(mut self, pushes: Vec<Push>) -> Self {
        self.pushes = pushes;
        self
    }
}

impl Controller for EvalController<'_> {
    /// Starts and ends the scheduled pushes; each points along the trunk's heading at
    /// its start (forward/backward/left/right).
    fn before_step(&mut self, env: &mut Go1Env, obs: &[f64]) {
        let step = env.step_count();
        if self.active.is_some_and(|p| step >= p.end) {
            env.set_push([0.0; 3]);
            self.active = None;
        }
        let next = self.pushes_started;
        if self.active.is_none() && next < self.pushes.len() && step >= self.pushes[next].start {
            let p = self.pushes[next];
            env.set_push(push_force(p.heading_relative, heading_yaw(obs)));
            self.active = Some(p);
            self.pushes_started += 1;
        }
    }

    fn act(&mut self, obs: &[f64], delta: &mut [f64]) {
        let (Some(p), Some(ws)) = (self.policy, self.ws.as_mut()) else {
            delta.fill(0.0);
            return;
        };
        normalize(
            &self.cfg.obs_norm,
            obs,
            &p.obs_mean,
            &p.obs_std,
            &mut self.norm_obs,
        );
        p.policy.act(
            &p.params,
            &self.norm_obs,
            ws,
            &mut self.rng,
            self.stochastic,
            delta,
        );
    }

    fn observe(&mut self, env: &Go1Env) {
        let t = &mut self.trace;
        t.contacts.push(env.foot_contacts());
        let mut q = [0.0; 12];
        q.copy_from_slice(env.joint_positions());
        t.joint_pos.push(q);
        let b = env.base_position();
        t.base_xy.push([b[0], b[1]]);
        let (prior, executed) = env.last_targets();
        t.prior_targets.push(*prior);
        t.executed_targets.push(*executed);
    }
}

/// Result of one evaluated episode.
struct EpisodeResult {
    summary: EpisodeSummary,
    gait: GaitMetrics,
    pushes: usize,
    /// Kept for episode 0 only (the plots).
    trace: Option<Trace>,
}

/// `actor eval --both`: the same episodes (seeds) with the mean action and with sampled
/// actions, since the paper does not say which its Table I used.
#[derive(Debug, Clone, Serialize)]
pub struct BothReport {
    pub mean_action: EvalReport,
    pub stochastic: EvalReport,
}

/// [`evaluate`] twice, mean action then sampled (plots, if asked for, of the mean action).
pub fn evaluate_both(
    cfg: &Config,
    policy: &TrainedPolicy,
    opts: &EvalOptions,
) -> Result<BothReport, String> {
    let mean_action = evaluate(
        cfg,
        Some(policy),
        &EvalOptions {
            stochastic: false,
            ..opts.clone()
        },
    )?;
    let stochastic = evaluate(
        cfg,
        Some(policy),
        &EvalOptions {
            stochastic: true,
            plots: None,
            ..opts.clone()
        },
    )?;
    Ok(BothReport {
        mean_action,
        stochastic,
    })
}

/// The report `actor eval` prints as JSON.
#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    /// `trained` or `prior_only`.
    pub controller: &'static str,
    pub seed: u64,
    pub stochastic: bool,
    #[serde(flatten)]
    pub table: TableStats,
    /// Gait metrics, each the mean over episodes (see `gait_metrics`).
    #[serde(flatten)]
    pub gait: GaitMetrics,
    /// Episodes that ended by divergence (counted as falls too).
    pub diverged: usize,
    pub mean_episode_steps: f64,
    pub push_newtons: Option<f64>,
    /// Fraction of episodes that did not fall, with pushes.
    pub push_survival_rate: Option<f64>,
    pub mean_pushes_per_episode: Option<f64>,
    /// Training iterations and env steps of the checkpoint (none for the prior alone).
    pub checkpoint_iteration: Option<u64>,
    pub checkpoint_env_steps: Option<u64>,
    pub env_steps_per_sec: f64,
}

/// Evaluate `policy` (or, with `None`, Δa = 0 in the config's mode) under `cfg`.
pub fn evaluate(
    cfg: &Config,
    policy: Option<&TrainedPolicy>,
    opts: &EvalOptions,
) -> Result<EvalReport, String> {
    if opts.episodes == 0 {
        return Err("--episodes must be at least 1".into());
    }
    if let Some(f) = opts.push_newtons
        && !(f.is_finite() && f >= 0.0)
    {
        return Err(format!("--push-newtons must be finite and >= 0, got {f}"));
    }
    let dt = cfg.control_dt();
    let t0 = std::time::Instant::now();
    let results = episodes::spread(opts.episodes, opts.threads, |k| {
        let episode_seed = opts.seed.wrapping_add(k as u64);
        let mut env = Go1Env::new(cfg, episode_seed)?;
        let pushes = opts.push_newtons.map_or_else(Vec::new, |f| {
            push_schedule(episode_seed, cfg.sim.episode_steps, dt, f)
        });
        let mut ctrl =
            EvalController::new(cfg, policy, opts.stochastic, episode_seed).with_pushes(pushes);
        let summary = run_episode(&mut env, &mut ctrl);
        let pushes = ctrl.pushes_started;
        let t = ctrl.trace;
        let gait = GaitMetrics::of_episode(&t.contacts, &t.joint_pos, &t.base_xy, dt);
        Ok(EpisodeResult {
            summary,
            gait,
            pushes,
            trace: (k == 0).then_some(t),
        })
    })?;
    let secs = t0.elapsed().as_secs_f64();
    let summaries: Vec<EpisodeSummary> = results.iter().map(|r| r.summary).collect();
    let gaits: Vec<GaitMetrics> = results.iter().map(|r| r.gait).collect();
    let steps: usize = summaries.iter().map(|s| s.steps).sum();
    let table = table_stats(&summaries);
    let n = results.len() as f64;
    if let Some(dir) = &opts.plots
        && let Some(trace) = results[0].trace.as_ref()
    {
        write_plots(dir, trace, dt)?;
    }
    Ok(EvalReport {
        controller: if policy.is_some() {
            "trained"
        } else {
            "prior_only"
        },
        seed: opts.seed,
        stochastic: opts.stochastic,
        push_survival_rate: opts.push_newtons.map(|_| 1.0 - table.fall_rate),
        mean_pushes_per_episode: opts
            .push_newtons
            .map(|_| results.iter().map(|r| r.pushes).sum::<usize>() as f64 / n),
        push_newtons: opts.push_newtons,
        table,
        gait: mean_over_episodes(&gaits).expect("at least one episode"),
        diverged: summaries.iter().filter(|s| s.diverged).count(),
        mean_episode_steps: steps as f64 / n,
        checkpoint_iteration: policy.map(|p| p.iteration),
        checkpoint_env_steps: policy.map(|p| p.env_steps),
        env_steps_per_sec: steps as f64 / secs,
    })
}

/// gait_diagram.png (first [`PLOT_SECONDS`]) and joint_trajectories.png (FR leg: prior,
/// executed target and measured angle, same span) of one episode.
pub fn write_plots(dir: &Path, trace: &Trace, dt: f64) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    gait_diagram(
        &dir.join("gait_diagram.png"),
        &trace.contacts,
        dt,
        PLOT_SECONDS,
    )
    .map_err(|e| e.to_string())?;
    let n = ((PLOT_SECONDS / dt).round() as usize).min(trace.joint_pos.len());
    let leg =
        |v: &[[f64; 12]]| -> Vec<[f64; 3]> { v[..n].iter().map(|q| [q[0], q[1], q[2]]).collect() };
    joint_trajectories(
        &dir.join("joint_trajectories.png"),
        dt,
        &leg(&trace.prior_targets),
        &leg(&trace.executed_targets),
        Some(&leg(&trace.joint_pos)),
    )
    .map_err(|e| e.to_string())
}

/// Config and policy of an `actor eval` invocation: from the checkpoint, or the prior alone
/// (mode [`ActionMode::PriorOnly`]) under the checkpoint's or the given config.
pub fn resolve(
    checkpoint: Option<&Path>,
    config: Option<&Path>,
    prior_only: bool,
) -> Result<(Config, Option<TrainedPolicy>), String> {
    match (checkpoint, config, prior_only) {
        (Some(ck), None, false) => {
            let (cfg, p) = load_policy(ck)?;
            Ok((cfg, Some(p)))
        }
        (Some(ck), None, true) => {
            let (mut cfg, _) = load_policy(ck)?;
            cfg.policy.mode = ActionMode::PriorOnly;
            Ok((cfg, None))
        }
        (None, Some(path), true) => {
            let mut cfg = Config::load(path).map_err(|e| e.to_string())?;
            cfg.policy.mode = ActionMode::PriorOnly;
            Ok((cfg, None))
        }
        (None, Some(_), false) => {
            Err("--config is only for --prior-only; a checkpoint carries its own config".into())
        }
        (Some(_), Some(_), _) => {
            Err("give --checkpoint or --config, not both (a checkpoint carries its config)".into())
        }
        (None, None, _) => Err("give --checkpoint FILE, or --prior-only --config FILE".into()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
        let a = push_schedule(7, 1000, dt, 25.0);
        assert_eq!(a, push_schedule(7, 1000, dt, 25.0));
        assert_ne!(a, push_schedule(8, 1000, dt, 25.0));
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
        }
        assert_eq!(dirs.len(), 4, "all four directions occur: {dirs:?}");
    }
}
