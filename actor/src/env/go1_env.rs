//! The Go1 trotting environment: reset, the 20 Hz control step (10 physics steps of
//! 5 ms with the PD law at every one), reward (eq. 15), fall termination, truncation
//! at the episode length, and divergence handling; with `[perturb]`, the per-episode
//! randomization, the training pushes and the observation noise.

use super::action::joint_targets;
use super::command::CommandState;
use super::model::{EnvError, Go1Indices, load_go1};
use super::mujoco_log::{LOG_EVERY, logged};
use super::obs_noise::add_obs_noise;
use super::observation::write_observation;
use super::pd::pd_torques;
use super::randomization::{EpisodeDraw, NominalTrunk, apply_to_model};
use super::reward::{gait_reward, reward, tracking_reward};
use super::terrain::Heightfield;
use super::training_pushes::TrainingPushes;
use common::command::Command;
use common::config::{Config, HISTORY_STEP};
use common::prior::TrotPrior;
use mujoco_rs::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub use common::go1::HOME_HEIGHT;
use common::go1::HOME_LEG;
use common::go1::obs::JOINT_POS;

/// What one control step produced.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepOutcome {
    pub reward: f64,
    /// Forward (world x) velocity of the base over the step, m/s.
    pub forward_velocity: f64,
    /// The episode ended by a fall (a trunk geom touched the floor) or by divergence.
    pub terminated: bool,
    /// The episode reached its length limit (not a fall: GAE bootstraps here).
    pub truncated: bool,
    /// The simulation produced non-finite or exploding values; `terminated` is set too.
    pub diverged: bool,
    /// Planar velocity of the base over the step in the heading frame (x forward, y left),
    /// m/s, and its yaw rate, rad/s (what `[command]` is tracked against).
    pub planar_velocity: [f64; 2],
    pub yaw_rate: f64,
}

impl StepOutcome {
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// One simulated Go1 with the trot prior.
pub struct Go1Env {
    cfg: Config,
    prior: TrotPrior,
    pub(super) idx: Go1Indices,
    data: MjData<Box<MjModel>>,
    is_trunk_geom: Vec<bool>,
    home: [f64; 12],
    rng: ChaCha8Rng,
    step_count: usize,
    obs: Vec<f64>,
    /// `policy.history`: the previous steps' observed joint angles and the joint targets
    /// sent after them, newest first (24 values a step; copied into the state).
    history: Vec<f64>,
    prior_targets: [f64; 12],
    targets: [f64; 12],
    tau: [f64; 12],
    contacts: [bool; 4],
    pub(super) push: [f64; 3],
    /// With `Some`, time spent inside mj_step is accumulated (for `actor bench`).
    physics_timer: Option<std::time::Duration>,
    physics_steps: usize,
    /// Episodes ended by a diverged simulation since the environment was built.
    divergences: u64,
    /// `[perturb]`: the generator of its draws (independent of the reset noise's), this
    /// episode's draw, the trunk as loaded, the training pushes, and the targets of the
    /// previous control step (for the latency; `None` at an episode's first step).
    perturb_rng: ChaCha8Rng,
    draw: EpisodeDraw,
    trunk: NominalTrunk,
    training_pushes: Option<TrainingPushes>,
    prev_targets: Option<[f64; 12]>,
    /// `[perturb.terrain]`: the floor's heightfield, this episode's roughness (m) and the
    /// curriculum's upper bound of the roughness range (m) for the next resets.
    terrain: Option<Heightfield>,
    terrain_roughness: f64,
    terrain_max_m: f64,
    /// `[command]`: the command, its redraws and the prior's phase shift (`None` without).
    command: Option<CommandState>,
}

/// An angle wrapped into (−π, π].
fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let w = a.rem_euclid(TAU);
    if w > PI { w - TAU } else { w }
}

/// Salt of the `[perturb]` generator, against the plain seed of the reset noise.
const PERTURB_SALT: u64 = 0x3c6e_f372_fe94_f82b;

impl Go1Env {
    /// Build the environment from a config; `seed` drives the reset noise.
    pub fn new(cfg: &Config, seed: u64) -> Result<Self, EnvError> {
        let scene = cfg.scene_path();
        let (model, idx) = load_go1(&scene, &cfg.sim)?;
        if model.ffi().nq != 19 || model.ffi().nv != 18 || model.ffi().nu != 12 {
            return Err(EnvError::Shape { path: scene });
        }
        let terrain = match &cfg.perturb.terrain {
            None => None,
            Some(t) => {
                let bad = |message: String| EnvError::Terrain {
                    path: scene.clone(),
                    message,
                };
                let hf = Heightfield::of_floor(&model, idx.floor_geom).ok_or_else(|| {
                    bad("perturb.terrain needs a heightfield geom named `floor`".into())
                })?;
                if t.roughness_m[1] > hf.z_top() {
                    return Err(bad(format!(
                        "perturb.terrain.roughness_m reaches {} m, above the heightfield's top of {} m",
                        t.roughness_m[1],
                        hf.z_top()
                    )));
                }
                Some(hf)
            }
        };
        let is_trunk_geom = model
            .geom_bodyid()
            .iter()
            .map(|&b| b == idx.trunk_body)
            .collect();
        let trunk = NominalTrunk::of(&model, &idx);
        let data = MjData::new(Box::new(model));
        let mut home = [0.0; 12];
        for leg in 0..4 {
            home[3 * leg..3 * leg + 3].copy_from_slice(&HOME_LEG);
        }
        let mut env = Self {
            prior: TrotPrior::new(&cfg.prior),
            cfg: cfg.clone(),
            idx,
            data,
            is_trunk_geom,
            home,
            rng: ChaCha8Rng::seed_from_u64(seed),
            step_count: 0,
            obs: vec![0.0; cfg.obs_dim()],
            history: vec![0.0; cfg.history_obs_range().len()],
            prior_targets: [0.0; 12],
            targets: [0.0; 12],
            tau: [0.0; 12],
            contacts: [false; 4],
            push: [0.0; 3],
            physics_timer: None,
            physics_steps: 0,
            divergences: 0,
            perturb_rng: ChaCha8Rng::seed_from_u64(seed ^ PERTURB_SALT),
            draw: EpisodeDraw::nominal(&cfg.sim),
            trunk,
            training_pushes: cfg.perturb.pushes.as_ref().map(TrainingPushes::new),
            prev_targets: None,
            terrain,
            terrain_roughness: 0.0,
            terrain_max_m: cfg.perturb.terrain.as_ref().map_or(0.0, |t| t.max_m(0)),
            command: cfg
                .command
                .as_ref()
                .map(|c| CommandState::new(c.clone(), seed)),
        };
        env.reset();
        Ok(env)
    }

    pub(crate) fn config(&self) -> &Config {
        &self.cfg
    }

    /// Reset to the home pose with uniform noise of ±reset_noise on the joint angles
    /// and joint velocities (and, with `[perturb]`, a new draw of the episode's physics and
    /// training pushes). Returns the first observation.
    pub fn reset(&mut self) -> &[f64] {
        if self.cfg.perturb.randomizes() {
            self.draw = EpisodeDraw::draw(&self.cfg.perturb, &self.cfg.sim, &mut self.perturb_rng);
            // SAFETY: only values change (friction, a body's mass and inertia); no size, index
            // or address of the model does.
            let model = unsafe { self.data.model_mut() };
            apply_to_model(&self.draw, model, &self.idx, &self.trunk);
        }
        if let (Some(hf), Some(t)) = (self.terrain, self.cfg.perturb.terrain.as_ref()) {
            let [lo, hi] = t.range_for(self.terrain_max_m);
            self.terrain_roughness = self.perturb_rng.random_range(lo..=hi);
            // SAFETY: only the heightfield's values change, within its [0, 1] range.
            let model = unsafe { self.data.model_mut() };
            hf.fill(model, self.terrain_roughness, &mut self.perturb_rng);
        }
        if let Some(tp) = self.training_pushes.as_mut() {
            let dt = self.cfg.control_dt();
            tp.reset(&mut self.perturb_rng, self.cfg.sim.episode_steps, dt);
        }
        self.prev_targets = None;
        if let Some(cs) = self.command.as_mut() {
            cs.reset(self.cfg.control_dt());
        }
        self.data.reset();
        let noise = self.cfg.sim.reset_noise;
        let jitter = |rng: &mut ChaCha8Rng| {
            if noise > 0.0 {
                rng.random_range(-noise..=noise)
            } else {
                0.0
            }
        };
        let mut qpos = [0.0; 19];
        qpos[2] = HOME_HEIGHT;
        qpos[3] = 1.0;
        let mut qvel = [0.0; 18];
        for i in 0..12 {
            qpos[7 + i] = self.home[i] + jitter(&mut self.rng);
            qvel[6 + i] = jitter(&mut self.rng);
        }
        self.data.qpos_mut().copy_from_slice(&qpos);
        self.data.qvel_mut().copy_from_slice(&qvel);
        self.data.forward();
        self.step_count = 0;
        self.push = [0.0; 3];
        self.update_contacts();
        self.write_obs();
        if !self.history.is_empty() {
            // the history starts as if the robot had held its first pose
            let obs = &mut self.obs;
            for step in self.history.chunks_exact_mut(HISTORY_STEP) {
                step[..12].copy_from_slice(&obs[JOINT_POS]);
                step[12..].copy_from_slice(&obs[JOINT_POS]);
            }
            obs[self.cfg.history_obs_range()].copy_from_slice(&self.history);
        }
        &self.obs
    }

    /// The current observation (raw, unnormalized).
    pub fn obs(&self) -> &[f64] {
        &self.obs
    }

    /// Control steps taken in this episode.
    pub(crate) fn step_count(&self) -> usize {
        self.step_count
    }

    /// Episode time in seconds at the start of the next control step.
    pub(crate) fn time(&self) -> f64 {
        self.step_count as f64 * self.cfg.control_dt()
    }

    /// Phase φ(t) of the prior at the start of the next control step (with `[command]` and
    /// a frequency gain, shifted by the integral of the extra frequency).
    pub fn phase(&self) -> f64 {
        match &self.command {
            None => self.prior.phase(self.time()),
            Some(cs) => self.prior.phase_shifted(self.time(), cs.phase_shift),
        }
    }

    /// The command being followed (`None` without `[command]`).
    pub fn command(&self) -> Option<Command> {
        self.command.as_ref().map(|cs| cs.command)
    }

    /// Hold `cmd` from now on instead of drawing commands (for evaluation and rendering;
    /// `None` goes back to drawing at the next reset). No-op without `[command]`.
    pub fn set_fixed_command(&mut self, cmd: Option<Command>) {
        if let Some(cs) = self.command.as_mut() {
            cs.fixed = cmd;
            if let Some(c) = cmd {
                cs.command = c;
            }
            let n = self.obs.len();
            self.obs[n - 3..].copy_from_slice(&cs.command.as_array());
        }
    }

    /// Prior targets and executed joint targets of the last step.
    pub fn last_targets(&self) -> (&[f64; 12], &[f64; 12]) {
        (&self.prior_targets, &self.targets)
    }

    /// Foot–floor contact after the last step, legs FR, FL, RR, RL.
    pub(crate) fn foot_contacts(&self) -> [bool; 4] {
        self.contacts
    }

    /// Trunk orientation quaternion (w, x, y, z) in the world, whatever the state holds.
    pub(crate) fn base_quaternion(&self) -> [f64; 4] {
        let q = self.data.qpos();
        [q[3], q[4], q[5], q[6]]
    }

    /// Trunk position in the world.
    pub fn base_position(&self) -> [f64; 3] {
        let q = self.data.qpos();
        [q[0], q[1], q[2]]
    }

    /// World positions of the four foot geoms' centres (FR, FL, RR, RL), as of the last
    /// physics step's forward pass.
    pub(crate) fn foot_positions(&self) -> [[f64; 3]; 4] {
        let xpos = self.data.geom_xpos();
        self.idx.foot_geoms.map(|g| xpos[g as usize])
    }

    /// Joint angles (12).
    pub fn joint_positions(&self) -> &[f64] {
        &self.data.qpos()[7..19]
    }

    /// The simulator state, for rendering (MuJoCo's scene update takes it mutably).
    pub(crate) fn mj_data_mut(&mut self) -> &mut MjData<Box<MjModel>> {
        &mut self.data
    }

    /// A constant external force on the trunk (world frame, N) until changed or reset.
    pub(crate) fn set_push(&mut self, force: [f64; 3]) {
        self.push = force;
    }

    /// This episode's physics parameters (nominal without `[perturb]`).
    /// `[perturb.terrain]`: this episode's roughness (m); 0 without terrain.
    pub fn terrain_roughness_m(&self) -> f64 {
        self.terrain_roughness
    }

    /// The terrain's heights (m) at every grid point, row by row, and at the grid point
    /// nearest to world (x, y); `None` without terrain.
    #[cfg(test)]
    pub(crate) fn terrain_heights(&self, x: f64, y: f64) -> Option<(Vec<f64>, Option<f64>)> {
        let hf = self.terrain?;
        let model = self.data.model();
        let at = hf.nearest(x, y).map(|(r, c)| hf.height(model, r, c));
        Some((hf.heights(model), at))
    }

    /// This episode's draw of the per-episode randomization.
    pub fn episode_draw(&self) -> &EpisodeDraw {
        &self.draw
    }

    /// The curriculum's largest training push (N) from the next push on; no-op without
    /// `[perturb.pushes]`.
    pub fn set_push_max_newtons(&mut self, newtons: f64) {
        if let Some(tp) = self.training_pushes.as_mut() {
            tp.max_newtons = newtons;
        }
    }

    /// The terrain curriculum's upper bound of the roughness range (m) from the next reset
    /// on; no-op without `[perturb.terrain]` or without its `ramp_iterations` (then every
    /// episode draws from the whole `roughness_m`, whatever the learner sends).
    pub fn set_terrain_max_m(&mut self, max_m: f64) {
        if let Some(t) = &self.cfg.perturb.terrain
            && t.ramp_iterations > 0
        {
            self.terrain_max_m = max_m;
        }
    }

    /// The command curriculum's progress in [0, 1] for the next draws (`[command]` with
    /// `ramp_iterations`; a no-op otherwise).
    pub fn set_command_ramp(&mut self, progress: f64) {
        if let Some(cs) = self.command.as_mut() {
            cs.set_ramp(progress);
        }
    }

    /// The terrain curriculum's upper bound of the roughness range (m) the next reset
    /// draws under (`roughness_m[1]` without a ramp; 0 without terrain).
    pub fn terrain_max_m(&self) -> f64 {
        self.terrain_max_m
    }

    /// Training pushes started since the last call.
    pub fn take_pushes_started(&mut self) -> u64 {
        self.training_pushes
            .as_mut()
            .map_or(0, |tp| std::mem::take(&mut tp.started))
    }

    /// Overwrite the simulator state (for tests: e.g. drop the trunk onto the floor or
    /// inject NaN).
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) {
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
    }

    /// One control step with policy output `delta` (12 values; see eq. 14 and
    /// `joint_targets`). After a step with `done()`, call [`Go1Env::reset`].
    pub fn step(&mut self, delta: &[f64]) -> StepOutcome {
        let t = self.time();
        let phi = match self.command.as_mut() {
            None => {
                self.prior.targets(t, &mut self.prior_targets);
                self.prior.phase(t)
            }
            Some(cs) => {
                let phi = self.prior.phase_shifted(t, cs.phase_shift);
                self.prior
                    .commanded_targets(phi, &cs.command, &mut self.prior_targets);
                phi
            }
        };
        joint_targets(
            self.cfg.policy.mode,
            self.cfg.policy.alpha,
            &self.prior_targets,
            &self.home,
            delta,
            &mut self.targets,
        );
        let x_before = self.data.qpos()[0];
        let (xy_before, yaw_before) = self.planar_pose();
        let t_before = self.data.ffi().time;
        if let Some(tp) = self.training_pushes.as_mut()
            && let Some(force) = tp.before_step(self.step_count, &self.data.qpos()[3..7])
        {
            self.push = force;
        }
        let trunk = self.idx.trunk_body as usize;
        self.data.xfrc_applied_mut()[trunk] =
            [self.push[0], self.push[1], self.push[2], 0.0, 0.0, 0.0];
        let warnings_before = self.instability_warnings();
        let mut fell = false;
        let d = self.draw;
        let (kp, kd) = (self.cfg.sim.kp * d.kp_factor, self.cfg.sim.kd * d.kd_factor);
        for sub in 0..self.cfg.sim.frame_skip {
            {
                let qpos = self.data.qpos();
                let qvel = self.data.qvel();
                // action latency: the first substeps still track the previous targets
                let targets = match &self.prev_targets {
                    Some(prev) if sub < d.latency_substeps => prev,
                    _ => &self.targets,
                };
                pd_torques(
                    kp,
                    kd,
                    d.motor_strength,
                    targets,
                    &qpos[7..19],
                    &qvel[6..18],
                    &mut self.tau,
                );
            }
            self.data.ctrl_mut().copy_from_slice(&self.tau);
            match self.physics_timer.as_mut() {
                None => self.data.step(),
                Some(total) => {
                    let t0 = std::time::Instant::now();
                    self.data.step();
                    *total += t0.elapsed();
                }
            }
            self.physics_steps += 1;
            if self.trunk_touches_floor() {
                fell = true;
                break;
            }
        }
        // MuJoCo resets the data itself on a bad qpos/qvel/qacc and counts a warning;
        // either that or an exploding state ends the episode.
        let diverged = self.diverged() || self.instability_warnings() != warnings_before;
        let elapsed = self.data.ffi().time - t_before;
        let forward_velocity = if diverged || elapsed <= 0.0 {
            0.0
        } else {
            (self.data.qpos()[0] - x_before) / elapsed
        };
        if diverged {
            self.divergences += 1;
            if logged(self.divergences) {
                tracing::warn!(
                    "simulation diverged at episode step {} (non-finite or exploding state); ending the episode ({} so far; said for the first 3, then every {LOG_EVERY}th)",
                    self.step_count,
                    self.divergences
                );
            }
            // Leave a finite state behind so that reading the observation stays safe
            // (reset keeps MuJoCo's warning counters at zero, which is fine: we compare).
            self.data.reset();
        }
        let (planar_velocity, yaw_rate) = if diverged || elapsed <= 0.0 {
            ([0.0; 2], 0.0)
        } else {
            let (xy, yaw) = self.planar_pose();
            let (dx, dy) = (xy[0] - xy_before[0], xy[1] - xy_before[1]);
            // the displacement in the heading frame of the step's mean yaw
            let dyaw = wrap_angle(yaw - yaw_before);
            let (s, c) = (yaw_before + 0.5 * dyaw).sin_cos();
            (
                [(c * dx + s * dy) / elapsed, (-s * dx + c * dy) / elapsed],
                dyaw / elapsed,
            )
        };
        let terminated = fell || diverged;
        self.prev_targets = Some(self.targets);
        self.step_count += 1;
        if let Some(cs) = self.command.as_mut() {
            let dt = self.cfg.control_dt();
            cs.phase_shift += self.prior.extra_phase(&cs.command, dt);
            // a redraw due now is seen in this step's observation and followed from the next
            cs.after_step(self.step_count, dt);
        }
        let truncated = !terminated && self.step_count >= self.cfg.sim.episode_steps;
        self.update_contacts();
        if !self.history.is_empty() {
            // the observation this step acted on and the targets it sent, newest first
            self.history.rotate_right(HISTORY_STEP);
            self.history[..12].copy_from_slice(&self.obs[JOINT_POS]);
            self.history[12..HISTORY_STEP].copy_from_slice(&self.targets);
        }
        self.write_obs();
        let mut reward = match (&self.cfg.reward.tracking, &self.command) {
            (Some(tr), Some(cs)) => tracking_reward(
                tr,
                self.cfg.reward.alive_bonus,
                &cs.command,
                planar_velocity,
                yaw_rate,
                !terminated,
            ),
            _ => reward(&self.cfg.reward, forward_velocity, !terminated),
        };
        if let Some(g) = &self.cfg.reward.gait {
            // eq. C7: the feet against the schedule of the phase the step's targets came from
            reward += gait_reward(g, self.prior.stance(phi), self.contacts);
        }
        StepOutcome {
            reward,
            forward_velocity,
            terminated,
            truncated,
            diverged,
            planar_velocity,
            yaw_rate,
        }
    }

    /// The trunk's world (x, y) and yaw.
    fn planar_pose(&self) -> ([f64; 2], f64) {
        let q = self.data.qpos();
        let (w, x, y, z) = (q[3], q[4], q[5], q[6]);
        let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
        ([q[0], q[1]], yaw)
    }

    fn trunk_touches_floor(&self) -> bool {
        let floor = self.idx.floor_geom;
        self.data.contact().iter().any(|c| {
            let (a, b) = (c.geom[0], c.geom[1]);
            (a == floor && self.is_trunk_geom[b as usize])
                || (b == floor && self.is_trunk_geom[a as usize])
        })
    }

    fn update_contacts(&mut self) {
        let floor = self.idx.floor_geom;
        let mut contacts = [false; 4];
        for c in self.data.contact() {
            let (a, b) = (c.geom[0], c.geom[1]);
            let other = if a == floor {
                b
            } else if b == floor {
                a
            } else {
                continue;
            };
            for (leg, &foot) in self.idx.foot_geoms.iter().enumerate() {
                if other == foot && c.dist <= 0.0 {
                    contacts[leg] = true;
                }
            }
        }
        self.contacts = contacts;
    }

    /// MuJoCo's counters of bad position, velocity and acceleration warnings.
    fn instability_warnings(&self) -> i64 {
        use mujoco_rs::mujoco_c::mjtWarning;
        let w = &self.data.ffi().warning;
        [
            mjtWarning::mjWARN_BADQPOS,
            mjtWarning::mjWARN_BADQVEL,
            mjtWarning::mjWARN_BADQACC,
        ]
        .iter()
        .map(|&k| w[k as usize].number as i64)
        .sum()
    }

    fn diverged(&self) -> bool {
        const LIMIT: f64 = 1e3;
        let q = self.data.qpos();
        let v = self.data.qvel();
        q.iter().any(|x| !x.is_finite() || x.abs() > LIMIT)
            || v.iter().any(|x| !x.is_finite() || x.abs() > LIMIT)
    }

    fn write_obs(&mut self) {
        let phase = self.cfg.policy.phase_in_state.then(|| self.phase());
        write_observation(
            self.data.qpos(),
            self.data.qvel(),
            self.cfg.policy.orientation,
            phase,
            &mut self.obs,
        );
        if let Some(n) = &self.cfg.perturb.obs_noise {
            add_obs_noise(n, &mut self.perturb_rng, &mut self.obs);
        }
        let h = self.cfg.history_obs_range();
        self.obs[h].copy_from_slice(&self.history);
        if let Some(cs) = &self.command {
            let n = self.obs.len();
            self.obs[n - 3..].copy_from_slice(&cs.command.as_array());
        }
    }

    /// Start accumulating the time spent inside mj_step (benchmark only).
    pub(crate) fn enable_physics_timer(&mut self) {
        self.physics_timer = Some(std::time::Duration::ZERO);
    }

    /// Physics steps taken since construction.
    pub(crate) fn physics_steps(&self) -> usize {
        self.physics_steps
    }

    /// Time spent inside mj_step since the timer was enabled.
    pub(crate) fn physics_time(&self) -> std::time::Duration {
        self.physics_timer.unwrap_or_default()
    }
}
