//! The controller of an evaluated episode: the trained policy's action (its mean, or
//! sampled) or Δa = 0 without one, the episode's scheduled pushes, and a per-step
//! [`Trace`] for the gait metrics and plots.

use crate::env::Go1Env;
use crate::env::observation::QUAT;
use crate::eval::episodes::Controller;
use crate::eval::pushes::{Push, PushChange, PushRunner, heading_yaw, push_force};
use crate::eval::robustness::{EpisodeSamples, roll_pitch, stance_geometry};
use common::config::{Config, Orientation};
use common::mlp::Workspace;
use common::normalizer::normalize;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use common::policy_snapshot::TrainedPolicy;

/// Salt that makes the action-noise generator independent of the reset-noise generator,
/// which the environment seeds with the plain episode seed.
const NOISE_SALT: u64 = 0x6a09_e667_f3bc_c908;

/// Per-step record of an episode, sampled after each control step.
#[derive(Debug, Clone, Default)]
pub(crate) struct Trace {
    pub(crate) contacts: Vec<[bool; 4]>,
    pub(crate) joint_pos: Vec<[f64; 12]>,
    pub(crate) base_xy: Vec<[f64; 2]>,
    pub(crate) prior_targets: Vec<[f64; 12]>,
    pub(crate) executed_targets: Vec<[f64; 12]>,
    /// Trunk roll and pitch, rad.
    pub(crate) roll_pitch: Vec<[f64; 2]>,
    /// Trunk height, m.
    pub(crate) height: Vec<f64>,
    /// Front width, rear width and length of the stance, m (see `stance_geometry`).
    pub(crate) stance: Vec<[f64; 3]>,
    /// The policy's raw output Δa before the step (with a policy only).
    pub(crate) delta: Vec<[f64; 12]>,
    /// Height of each foot geom's centre (FR, FL, RR, RL), m.
    pub(crate) foot_z: Vec<[f64; 4]>,
}

impl Trace {
    /// The samples the robustness metrics read.
    pub(crate) fn samples(&self) -> EpisodeSamples<'_> {
        EpisodeSamples {
            roll_pitch: &self.roll_pitch,
            height: &self.height,
            stance: &self.stance,
            delta: &self.delta,
        }
    }
}

/// The evaluated controller: the trained policy (or Δa = 0 without one), recording a
/// [`Trace`] through [`Controller::observe`].
pub(crate) struct EvalController<'a> {
    policy: Option<&'a TrainedPolicy>,
    cfg: &'a Config,
    stochastic: bool,
    rng: ChaCha8Rng,
    ws: Option<Workspace>,
    norm_obs: Vec<f64>,
    pub(crate) trace: Trace,
    /// Pushes of this episode; `pushes_started` of them have begun.
    pushes: PushRunner,
    pub(crate) pushes_started: usize,
}

impl<'a> EvalController<'a> {
    /// The controller of the episode whose environment seed is `episode_seed`.
    pub(crate) fn new(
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
            pushes: PushRunner::default(),
            pushes_started: 0,
        }
    }

    /// Apply these pushes (sorted by start) during the episode.
    pub(crate) fn with_pushes(mut self, pushes: Vec<Push>) -> Self {
        self.pushes = PushRunner::new(pushes);
        self
    }

    /// The pushes that have begun, in order.
    pub(crate) fn started_pushes(&self) -> &[Push] {
        self.pushes.started()
    }
}

/// The trunk's heading, from the observed quaternion (observation noise included, as
/// always), or from the simulator's when the state has its heading taken out.
fn trunk_heading(env: &Go1Env, obs: &[f64]) -> f64 {
    match env.config().policy.orientation {
        Orientation::Quaternion => heading_yaw(obs),
        // heading_yaw reads the quaternion at the state's start
        Orientation::HeadingFree => heading_yaw(&env.base_quaternion()),
    }
}

impl Controller for EvalController<'_> {
    /// Starts and ends the scheduled pushes; each points along the trunk's heading at
    /// its start (forward/backward/left/right).
    fn before_step(&mut self, env: &mut Go1Env, obs: &[f64]) {
        match self.pushes.before_step(env.step_count()) {
            None => {}
            Some(PushChange::Stop) => env.set_push([0.0; 3]),
            Some(PushChange::Start(k)) => {
                let p = self.pushes.push(k);
                env.set_push(push_force(p.heading_relative, trunk_heading(env, obs)));
                self.pushes_started += 1;
            }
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
        let mut d = [0.0; 12];
        d.copy_from_slice(&delta[..12]);
        self.trace.delta.push(d);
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
        let obs = env.obs();
        t.roll_pitch.push(roll_pitch(&obs[QUAT]));
        t.height.push(b[2]);
        let feet = env.foot_positions();
        t.stance
            .push(stance_geometry(&feet, trunk_heading(env, obs)));
        t.foot_z.push(feet.map(|f| f[2]));
    }
}
