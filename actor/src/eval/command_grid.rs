//! `actor eval --command-grid` (ours; issue 23): a commanded policy (or the commanded prior
//! alone) held at each command of a grid, and its tracking error per command.
//!
//! The grid is every combination of v_x ∈ {−0.5, 0, 0.5, 1.0} m/s, v_y ∈ {−0.3, 0, 0.3} m/s and
//! ω_z ∈ {−1, 0, 1} rad/s (36 commands). Each command is held for whole episodes (no redraws).
//! Per step the errors are |v_cmd,xy − v_xy| (the norm of the heading-frame planar velocity
//! error over the control step) and |ω_cmd − ω_z|; an episode's errors are their means over
//! the steps after the first [`SETTLE_SECONDS`] (the start from standing), and a command's the
//! mean over its episodes. Episode k of command i uses seed `seed + k` (the same starts for
//! every command).
//!
//! The per-step errors hold the trunk's sway within a stride as well as the tracking error
//! proper (a trot rocks the trunk's yaw at the stride frequency even when it walks straight).
//! Beside them the report gives the same errors of the velocities averaged over consecutive
//! windows of [`WINDOW_SECONDS`] (about a stride), Σ_w |Σ_{t∈w} e_t| / N over the same N steps:
//! by the triangle inequality never more than the per-step error, and what a joystick user
//! sees. The targets are judged on the per-step errors.

use crate::env::Go1Env;
use crate::eval::controller::EvalController;
use crate::eval::episodes::{Controller, spread};
use common::command::Command;
use common::config::Config;
use common::policy_snapshot::TrainedPolicy;
use serde::Serialize;

/// The grid's values of v_x, v_y and ω_z.
pub const GRID_VX: [f64; 4] = [-0.5, 0.0, 0.5, 1.0];
pub const GRID_VY: [f64; 3] = [-0.3, 0.0, 0.3];
pub const GRID_WZ: [f64; 3] = [-1.0, 0.0, 1.0];

/// Seconds at the start of an episode left out of the errors.
pub const SETTLE_SECONDS: f64 = 1.0;

/// The window of the windowed errors: 20 control steps at 20 Hz, a stride of the 1 Hz trot.
pub const WINDOW_SECONDS: f64 = 1.0;

/// The issue's targets: mean planar-velocity and yaw-rate errors, with no falls.
pub const TARGET_V_ERROR: f64 = 0.1;
pub const TARGET_WZ_ERROR: f64 = 0.15;

/// Every command of the grid, v_x slowest-varying.
pub fn grid() -> Vec<Command> {
    let mut out = Vec::new();
    for vx in GRID_VX {
        for vy in GRID_VY {
            for wz in GRID_WZ {
                out.push(Command::new(vx, vy, wz));
            }
        }
    }
    out
}

/// One command's row.
#[derive(Debug, Clone, Serialize)]
pub struct CommandRow {
    pub vx: f64,
    pub vy: f64,
    pub wz: f64,
    pub episodes: usize,
    pub falls: usize,
    /// Mean |v_cmd,xy − v_xy| (m/s).
    pub v_error: f64,
    /// Mean |ω_cmd − ω_z| (rad/s).
    pub wz_error: f64,
    /// The same errors of the velocities averaged over windows of [`WINDOW_SECONDS`].
    pub v_error_window: f64,
    pub wz_error_window: f64,
    /// Mean measured heading-frame velocity and yaw rate.
    pub mean_vx: f64,
    pub mean_vy: f64,
    pub mean_wz: f64,
    pub mean_episode_steps: f64,
}

/// The whole grid.
#[derive(Debug, Clone, Serialize)]
pub struct GridReport {
    pub controller: &'static str,
    pub seed: u64,
    pub episodes_per_command: usize,
    pub episode_seconds: f64,
    pub settle_seconds: f64,
    pub rows: Vec<CommandRow>,
    /// Means of the rows' errors, and all falls.
    pub mean_v_error: f64,
    pub mean_wz_error: f64,
    /// Means of the rows' windowed errors, and the window (s).
    pub mean_v_error_window: f64,
    pub mean_wz_error_window: f64,
    pub window_seconds: f64,
    pub falls: usize,
    pub episodes: usize,
    /// Both mean errors within the issue's targets (0.1 m/s, 0.15 rad/s) and no falls.
    pub meets_targets: bool,
    pub checkpoint_env_steps: Option<u64>,
}

struct EpisodeErrors {
    fell: bool,
    steps: usize,
    v_error: f64,
    wz_error: f64,
    v_error_window: f64,
    wz_error_window: f64,
    v: [f64; 3],
}

/// Σ_w |Σ_{t∈w} e_t| of a sequence of errors e_t cut into windows of `window` steps (the last
/// one may be shorter): N times the windowed mean error of the N steps.
#[derive(Default)]
struct WindowedError {
    window: usize,
    in_window: usize,
    sum: [f64; 3],
    total_v: f64,
    total_wz: f64,
}

impl WindowedError {
    fn new(window: usize) -> Self {
        Self {
            window: window.max(1),
            ..Self::default()
        }
    }

    /// One step's errors: planar (x, y) and yaw rate.
    fn push(&mut self, ex: f64, ey: f64, ew: f64) {
        self.sum[0] += ex;
        self.sum[1] += ey;
        self.sum[2] += ew;
        self.in_window += 1;
        if self.in_window == self.window {
            self.close();
        }
    }

    fn close(&mut self) {
        self.total_v += self.sum[0].hypot(self.sum[1]);
        self.total_wz += self.sum[2].abs();
        self.sum = [0.0; 3];
        self.in_window = 0;
    }

    /// The totals with the last, partial window closed.
    fn totals(mut self) -> (f64, f64) {
        if self.in_window > 0 {
            self.close();
        }
        (self.total_v, self.total_wz)
    }
}

fn run_commanded_episode(
    cfg: &Config,
    policy: Option<&TrainedPolicy>,
    cmd: Command,
    seed: u64,
    stochastic: bool,
) -> anyhow::Result<EpisodeErrors> {
    let mut env = Go1Env::new(cfg, seed)?;
    env.set_fixed_command(Some(cmd));
    let mut ctrl = EvalController::new(cfg, policy, stochastic, seed);
    let mut delta = vec![0.0; cfg.act_dim()];
    let mut obs = env.reset().to_vec();
    let settle = (SETTLE_SECONDS / cfg.control_dt()).round() as usize;
    let (mut steps, mut n) = (0usize, 0usize);
    let (mut ev, mut ew) = (0.0, 0.0);
    let mut windowed = WindowedError::new((WINDOW_SECONDS / cfg.control_dt()).round() as usize);
    let mut v = [0.0; 3];
    let fell = loop {
        ctrl.before_step(&mut env, &obs);
        ctrl.act(&obs, &mut delta);
        let out = env.step(&delta);
        steps += 1;
        obs.copy_from_slice(env.obs());
        if steps > settle && !out.terminated {
            let [vx, vy] = out.planar_velocity;
            ev += (cmd.vx - vx).hypot(cmd.vy - vy);
            ew += (cmd.wz - out.yaw_rate).abs();
            windowed.push(cmd.vx - vx, cmd.vy - vy, cmd.wz - out.yaw_rate);
            v[0] += vx;
            v[1] += vy;
            v[2] += out.yaw_rate;
            n += 1;
        }
        if out.done() {
            break out.terminated;
        }
    };
    let m = n.max(1) as f64;
    let (wv, ww) = windowed.totals();
    Ok(EpisodeErrors {
        fell,
        steps,
        // a fall before the settling time leaves no steps: count it as standing still
        v_error: if n == 0 { cmd.vx.hypot(cmd.vy) } else { ev / m },
        wz_error: if n == 0 { cmd.wz.abs() } else { ew / m },
        v_error_window: if n == 0 { cmd.vx.hypot(cmd.vy) } else { wv / m },
        wz_error_window: if n == 0 { cmd.wz.abs() } else { ww / m },
        v: v.map(|x| x / m),
    })
}

/// Evaluate over the grid: `episodes` episodes per command, each `episode_steps` long
/// (the config's `sim.episode_steps` is replaced by it).
pub fn evaluate_grid(
    cfg: &Config,
    policy: Option<&TrainedPolicy>,
    episodes: usize,
    episode_steps: usize,
    seed: u64,
    threads: usize,
) -> anyhow::Result<GridReport> {
    if cfg.command.is_none() {
        return Err(anyhow::anyhow!(
            "--command-grid needs a commanded config (a [command] section), e.g. \
             configs/residual_trpo_commanded.toml"
        ));
    }
    if episodes == 0 || episode_steps == 0 {
        return Err(anyhow::anyhow!(
            "--command-grid needs at least one episode of at least one step"
        ));
    }
    let mut cfg = cfg.clone();
    cfg.sim.episode_steps = episode_steps;
    let commands = grid();
    let results = spread(commands.len() * episodes, threads, |k| {
        let (i, e) = (k / episodes, k % episodes);
        run_commanded_episode(
            &cfg,
            policy,
            commands[i],
            seed.wrapping_add(e as u64),
            false,
        )
    })?;
    let rows: Vec<CommandRow> = commands
        .iter()
        .zip(results.chunks(episodes))
        .map(|(c, eps)| {
            let m = eps.len() as f64;
            let mean = |f: &dyn Fn(&EpisodeErrors) -> f64| eps.iter().map(f).sum::<f64>() / m;
            CommandRow {
                vx: c.vx,
                vy: c.vy,
                wz: c.wz,
                episodes: eps.len(),
                falls: eps.iter().filter(|e| e.fell).count(),
                v_error: mean(&|e| e.v_error),
                wz_error: mean(&|e| e.wz_error),
                v_error_window: mean(&|e| e.v_error_window),
                wz_error_window: mean(&|e| e.wz_error_window),
                mean_vx: mean(&|e| e.v[0]),
                mean_vy: mean(&|e| e.v[1]),
                mean_wz: mean(&|e| e.v[2]),
                mean_episode_steps: mean(&|e| e.steps as f64),
            }
        })
        .collect();
    let r = rows.len() as f64;
    let mean_v_error = rows.iter().map(|x| x.v_error).sum::<f64>() / r;
    let mean_wz_error = rows.iter().map(|x| x.wz_error).sum::<f64>() / r;
    let mean_v_error_window = rows.iter().map(|x| x.v_error_window).sum::<f64>() / r;
    let mean_wz_error_window = rows.iter().map(|x| x.wz_error_window).sum::<f64>() / r;
    let falls = rows.iter().map(|x| x.falls).sum();
    Ok(GridReport {
        controller: if policy.is_some() {
            "trained"
        } else {
            "prior_only"
        },
        seed,
        episodes_per_command: episodes,
        episode_seconds: episode_steps as f64 * cfg.control_dt(),
        settle_seconds: SETTLE_SECONDS,
        meets_targets: mean_v_error <= TARGET_V_ERROR
            && mean_wz_error <= TARGET_WZ_ERROR
            && falls == 0,
        rows,
        mean_v_error,
        mean_wz_error,
        mean_v_error_window,
        mean_wz_error_window,
        window_seconds: WINDOW_SECONDS,
        falls,
        episodes: commands.len() * episodes,
        checkpoint_env_steps: policy.map(|p| p.env_steps),
    })
}

/// The report as a markdown table, a row per command and a last row of means.
pub fn table(r: &GridReport) -> String {
    let mut s = String::from(
        "| vx | vy | wz | falls | \\|v err\\| (m/s) | \\|wz err\\| (rad/s) | v err, 1 s | wz err, 1 s | vx meas | vy meas | wz meas |\n\
         |---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for x in &r.rows {
        s += &format!(
            "| {:.1} | {:.1} | {:.1} | {}/{} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} |\n",
            x.vx,
            x.vy,
            x.wz,
            x.falls,
            x.episodes,
            x.v_error,
            x.wz_error,
            x.v_error_window,
            x.wz_error_window,
            x.mean_vx,
            x.mean_vy,
            x.mean_wz
        );
    }
    s += &format!(
        "| **mean** | | | {}/{} | **{:.3}** | **{:.3}** | {:.3} | {:.3} | | | |\n",
        r.falls,
        r.episodes,
        r.mean_v_error,
        r.mean_wz_error,
        r.mean_v_error_window,
        r.mean_wz_error_window
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_is_the_issues() {
        let g = grid();
        assert_eq!(g.len(), 36);
        assert_eq!(g[0], Command::new(-0.5, -0.3, -1.0));
        assert_eq!(g[35], Command::new(1.0, 0.3, 1.0));
        assert!(g.contains(&Command::new(0.0, 0.0, 0.0)));
    }

    #[test]
    fn windowed_errors_are_those_of_the_window_means() {
        // a sway of +-0.3 about a steady error of 0.1 (x) and 0.05 (yaw): per step
        // |e| averages 0.3 (x: 0.4 and 0.2 alternately), per window of 2 the sway cancels
        let mut w = WindowedError::new(2);
        let (mut per_step_v, mut per_step_w) = (0.0, 0.0);
        for t in 0..10 {
            let sway = if t % 2 == 0 { 0.3 } else { -0.3 };
            let (ex, ew) = (0.1 + sway, 0.05 - sway);
            per_step_v += f64::abs(ex);
            per_step_w += f64::abs(ew);
            w.push(ex, 0.0, ew);
        }
        let (v, wz) = w.totals();
        assert!((v / 10.0 - 0.1).abs() < 1e-12, "{v}");
        assert!((wz / 10.0 - 0.05).abs() < 1e-12, "{wz}");
        assert!((per_step_v / 10.0 - 0.3).abs() < 1e-12);
        assert!((per_step_w / 10.0 - 0.3).abs() < 1e-12);
        // a partial last window counts with its steps: 3 steps of (0.3, 0.4) in windows of 2
        let mut w = WindowedError::new(2);
        for _ in 0..3 {
            w.push(0.3, 0.4, -1.0);
        }
        let (v, wz) = w.totals();
        assert!(
            (v - 1.5).abs() < 1e-12 && (wz - 3.0).abs() < 1e-12,
            "{v} {wz}"
        );
    }

    #[test]
    fn grid_needs_commands_and_measures_the_prior() {
        let path = common::config::workspace_root().join("configs/residual_trpo.toml");
        let paper = Config::load(&path).unwrap();
        assert!(evaluate_grid(&paper, None, 1, 10, 0, 2).is_err());
        let path = common::config::workspace_root().join("configs/residual_trpo_commanded.toml");
        let mut c = Config::load(&path).unwrap();
        c.policy.mode = common::config::ActionMode::PriorOnly;
        // 2 s episodes: 1 s settling, then 20 measured steps
        let r = evaluate_grid(&c, None, 1, 40, 0, 2).unwrap();
        assert_eq!(r.rows.len(), 36);
        assert_eq!(r.episodes, 36);
        for row in &r.rows {
            assert!(row.v_error.is_finite() && row.v_error >= 0.0);
            assert!(row.wz_error.is_finite() && row.wz_error >= 0.0);
            // when the episode did not fall, the errors are those of the measured means'
            // triangle inequality: mean |e| >= |mean e|
            if row.falls == 0 {
                let e = (row.vx - row.mean_vx).hypot(row.vy - row.mean_vy);
                assert!(row.v_error + 1e-9 >= e, "{row:?}");
                assert!(
                    row.wz_error + 1e-9 >= (row.wz - row.mean_wz).abs(),
                    "{row:?}"
                );
            }
            // the windowed errors lie between the two
            assert!(row.v_error_window <= row.v_error + 1e-9, "{row:?}");
            assert!(row.wz_error_window <= row.wz_error + 1e-9, "{row:?}");
        }
        let t = table(&r);
        assert_eq!(t.lines().count(), 2 + 36 + 1);
        assert!(!r.meets_targets || r.falls == 0);
    }
}
