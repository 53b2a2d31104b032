//! Experiment configuration: every parameter of the paper, loaded from TOML.
//!
//! Unknown keys, wrong types and out-of-range values are refused with an error that
//! names the file and the key. Defaults are the paper's values (Sec. IV).

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Values per step of `policy.history`: 12 joint angles and 12 joint targets.
pub const HISTORY_STEP: usize = 24;
/// The longest `policy.history` a config may ask for.
pub const MAX_HISTORY: usize = 8;

/// Most hidden layers a network may have.
pub const MAX_HIDDEN_LAYERS: usize = 8;
/// Largest hidden layer.
pub const MAX_LAYER_SIZE: usize = 4096;

/// Why a config file was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("config {file}: cannot read: {source}")]
    Io {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("config {file}: {message}")]
    Parse { file: PathBuf, message: String },
    #[error("config {file}: key `{key}`: {message}")]
    Invalid {
        file: PathBuf,
        key: String,
        message: String,
    },
}

/// Largest batch that `trpo.steps_per_actor` may give.
pub const MAX_BATCH_STEPS: usize = 1 << 20;

/// Why `trpo.steps_per_actor` gives no batch for a number of actors.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BatchError {
    #[error(
        "trpo.steps_per_actor needs actors started by the learner (--actors ≥ 1); \
         with actors started by hand set trpo.batch_steps"
    )]
    NoChildren,
    #[error(
        "{actors} actors × trpo.steps_per_actor {steps_per_actor} = {batch} steps is too large a \
         batch (max {MAX_BATCH_STEPS})"
    )]
    TooLarge {
        actors: usize,
        steps_per_actor: usize,
        batch: usize,
    },
}

/// How the policy output becomes joint targets (eq. 14 and Sec. III-B).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionMode {
    /// target = prior(t) + clip(Δa, −α, α) (eq. 14).
    Residual,
    /// target = q_home + Δa, clipped to the joint ranges: one reading of vanilla TRPO's
    /// "the policy outputs target joint positions" (`configs/vanilla_home_trpo.toml`).
    Vanilla,
    /// target = mid + half · tanh(Δa): an absolute target squashed into each joint's range
    /// (mid and half its centre and half-width), the reading `configs/vanilla_trpo.toml`
    /// uses (Sec. III-B; both readings in docs/deviations.md).
    VanillaTanh,
    /// target = prior(t), Δa ignored.
    PriorOnly,
}

/// Weight initialization of a network (biases start at 0 either way).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NetInit {
    /// Uniform, He-scaled hidden layers; output layer of unit variance times its gain.
    HeUniform,
    /// Orthogonal matrices: gain √2 on the ReLU hidden layers, the output gain on the last
    /// (0.01 for the policy mean, 1 for the value), as sb3 and rsl_rl initialize.
    Orthogonal,
}

/// Contact model candidates (see docs/deviations.md, contact settings, for the measured
/// trade-off).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ContactModel {
    /// Pyramidal friction cone, impratio 1, foot condim 3.
    Pyramidal,
    /// Elliptic cone, impratio 1, foot condim 3.
    Elliptic,
    /// Elliptic cone, impratio 100, foot condim 6 (the reference robot's setting).
    EllipticHighImpratio,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Path of the MJCF scene, relative to the workspace root or absolute.
    pub model: String,
    /// Physics timestep in seconds (paper: 0.005 s, 200 Hz).
    pub timestep: f64,
    /// Physics steps per control step (paper: 20 Hz control, so 10).
    pub frame_skip: usize,
    /// Control steps before truncation (paper: 1000, 50 s).
    pub episode_steps: usize,
    /// PD gains of the position-to-torque law (paper: Kp = 20, Kd = 0.5).
    pub kp: f64,
    pub kd: f64,
    pub gravity: f64,
    /// Ground friction (paper: 0.9).
    pub friction: f64,
    pub contact: ContactModel,
    /// Solver iterations.
    pub solver_iterations: usize,
    /// Half-width of the uniform noise added to the home pose at reset (rad / m).
    pub reset_noise: f64,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            model: "assets/go1/scene.xml".into(),
            timestep: 0.005,
            frame_skip: 10,
            episode_steps: 1000,
            kp: 20.0,
            kd: 0.5,
            gravity: 9.81,
            friction: 0.9,
            contact: ContactModel::Pyramidal,
            solver_iterations: 20,
            reset_noise: 0.02,
        }
    }
}

/// The trot prior, eqs. 7–13.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PriorConfig {
    /// Gait frequency f in Hz.
    pub frequency: f64,
    pub a_hip: f64,
    pub a_thigh: f64,
    pub a_calf: f64,
    pub psi_thigh: f64,
    pub psi_calf: f64,
    /// Neutral joint positions q⁰ (hip, thigh, calf), the same for every leg.
    pub neutral: [f64; 3],
    /// Sign of the abduction oscillation per leg, order FR, FL, RR, RL. The paper's
    /// literal equations are all +1; mirroring one side is a config choice.
    pub abduction_sign: [f64; 4],
    /// Ours (issue 23): the gait preset whose leg phase offsets replace eqs. 7–10 (`trot`,
    /// the default, is eqs. 7–10; see `crate::gait`).
    #[serde(skip_serializing_if = "is_trot")]
    pub gait: crate::gait::Gait,
    /// Ours: explicit phase offsets (rad) of legs FR, FL, RR, RL, instead of the preset's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub phase_offsets: Option<[f64; 4]>,
    /// Ours: the gains of the velocity-conditioned prior (all 0: the paper's fixed prior);
    /// they act only with `[command]`.
    #[serde(skip_serializing_if = "PriorGains::is_zero")]
    pub gains: PriorGains,
}

fn is_trot(g: &crate::gait::Gait) -> bool {
    *g == crate::gait::Gait::Trot
}

impl PriorConfig {
    /// Phase offsets of legs FR, FL, RR, RL: `phase_offsets` if set, else the gait preset's.
    pub fn leg_phase_offsets(&self) -> [f64; 4] {
        self.phase_offsets
            .unwrap_or_else(|| self.gait.phase_offsets())
    }
}

/// `[prior.gains]`: how the prior follows the command (ours; eqs. C1–C5 of
/// docs/commands.md). Units: per m/s for the v terms, per rad/s for ω_z.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PriorGains {
    /// k_x: thigh amplitude per m/s of v_x (rad·s/m): the stride grows with v_x.
    pub stride: f64,
    /// k_p: hip-pitch (thigh) offset per m/s of v_x.
    pub pitch: f64,
    /// k_y: abduction oscillation per m/s of v_y, in phase with the thigh's swing.
    pub lateral: f64,
    /// k_ω: thigh amplitude asymmetry per rad/s of ω_z (right legs +, left legs −).
    pub turn: f64,
    /// k_f: gait frequency per m/s of |v_x| (Hz·s/m).
    pub frequency: f64,
    /// k_r: the amplitude of the thigh's own swing (eq. 12's A_thigh) per m/s of v_x below
    /// 0 (C2''). The sign of that swing sets the way the open-loop trot drifts (+0.4 rad:
    /// forwards, −0.4 rad: backwards), so k_r > 0 turns it round for backward commands.
    pub reverse: f64,
    /// k_ωs: the amplitude of the thigh's own swing per rad/s of ω_z, right legs +, left
    /// legs − (C2''): one side drifts faster than the other, and the trot turns.
    pub turn_swing: f64,
    /// ψ_s: the phase (rad) of the stride, turn and lateral terms (C2, C4), in place of
    /// ψ_thigh. Unset: ψ_thigh, the thigh's own phase (the terms then scale the thigh's swing,
    /// which is nearly in phase with the calf's and so barely propels); ψ_calf ± π/2 puts
    /// them in quadrature with the foot's lift, so they push while the foot is down.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stride_phase: Option<f64>,
}

impl PriorGains {
    pub fn is_zero(&self) -> bool {
        *self == Self::default()
    }
}

impl Default for PriorConfig {
    fn default() -> Self {
        Self {
            frequency: 1.0,
            a_hip: 0.1,
            a_thigh: 0.4,
            a_calf: 0.6,
            psi_thigh: -std::f64::consts::FRAC_PI_4,
            psi_calf: -std::f64::consts::FRAC_PI_3,
            neutral: crate::go1::HOME_LEG,
            abduction_sign: [1.0; 4],
            gait: crate::gait::Gait::Trot,
            phase_offsets: None,
            gains: PriorGains::default(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PolicyConfig {
    pub mode: ActionMode,
    /// Residual bound α in rad (eq. 14, paper: 0.2).
    pub alpha: f64,
    /// Hidden layer sizes (paper: 128, 128, ReLU).
    pub hidden: Vec<usize>,
    /// Initial log σ of the Gaussian policy.
    pub init_log_std: f64,
    /// Append sin and cos of the prior phase to the state (not in the paper).
    pub phase_in_state: bool,
    /// Weight initialization of the mean network (output gain 0.01).
    pub init: NetInit,
    /// Ours (issue 21): the previous `history` control steps join the state, newest first,
    /// each as the 12 joint angles observed then and the 12 joint targets sent after them
    /// (24 values a step, after the phase and before the command), so that the policy can
    /// tell a delayed, weak or loaded response from the nominal one. 0 (the paper): none.
    #[serde(skip_serializing_if = "is_zero")]
    pub history: usize,
    /// Ours (issue 23): how the trunk's orientation enters the state (its first 4 values).
    /// `quaternion` (the paper): the world-frame quaternion. `heading_free`: the same with
    /// the trunk's heading taken out (eq. C8 of docs/commands.md), so that a policy told to
    /// turn sees the same state whichever way it faces.
    #[serde(skip_serializing_if = "Orientation::is_quaternion")]
    pub orientation: Orientation,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

/// The trunk orientation in the state (`policy.orientation`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Orientation {
    /// The world-frame quaternion w, x, y, z (Sec. IV-B).
    #[default]
    Quaternion,
    /// q_ψ⁻¹ ⊗ q with q_ψ the rotation about the vertical by the trunk's heading ψ (the
    /// z-y-x Euler yaw), sign chosen so that w ≥ 0: it keeps the roll and pitch and drops ψ.
    HeadingFree,
}

impl Orientation {
    fn is_quaternion(&self) -> bool {
        *self == Orientation::Quaternion
    }
}

impl Default for PolicyConfig {
    fn default() -> Self {
        Self {
            mode: ActionMode::Residual,
            alpha: 0.2,
            hidden: vec![128, 128],
            init_log_std: (0.2f64).ln(),
            phase_in_state: false,
            init: NetInit::HeUniform,
            history: 0,
            orientation: Orientation::Quaternion,
        }
    }
}

/// Reward, eq. 15.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardConfig {
    pub velocity_weight: f64,
    pub target_velocity: f64,
    pub velocity_sigma: f64,
    pub alive_bonus: f64,
    /// Ours (issue 23): with `[reward.tracking]` the reward is the command-tracking reward
    /// instead of eq. 15 (needs `[command]`; the alive bonus is `alive_bonus`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tracking: Option<TrackingReward>,
    /// Ours (issue 23): `[reward.gait]` adds a term for feet that keep the prior's stance
    /// schedule (eq. C7 of docs/commands.md); off unless set.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gait: Option<GaitReward>,
}

/// The gait term: w_g · (1/4) Σ_i [contact_i = stance_i(φ_i)], where leg i's stance in the
/// prior is sin(φ_i + ψ_calf) ≥ 0 (the calf's extended half-cycle; eq. C7 of
/// docs/commands.md), added to eq. 15 or to the tracking reward.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GaitReward {
    pub weight: f64,
}

impl Default for GaitReward {
    fn default() -> Self {
        Self { weight: 0.5 }
    }
}

/// The tracking reward: r = b·alive + w_v exp(−|v_cmd,xy − v_xy|²/σ_v²)
/// + w_ω exp(−(ω_cmd − ω_z)²/σ_ω²) (eq. C6 of docs/commands.md).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackingReward {
    pub velocity_weight: f64,
    pub velocity_sigma: f64,
    pub yaw_rate_weight: f64,
    pub yaw_rate_sigma: f64,
}

impl Default for TrackingReward {
    fn default() -> Self {
        Self {
            velocity_weight: 2.0,
            velocity_sigma: 0.3,
            yaw_rate_weight: 1.0,
            yaw_rate_sigma: 0.5,
        }
    }
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            velocity_weight: 2.0,
            target_velocity: 0.70,
            velocity_sigma: 0.3,
            alive_bonus: 0.5,
            tracking: None,
            gait: None,
        }
    }
}

/// TRPO (Sec. II-D, IV-D).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrpoConfig {
    /// KL limit δ (eq. 3).
    pub max_kl: f64,
    /// Discount γ (eq. 1).
    pub gamma: f64,
    /// GAE λ (eq. 6).
    pub lambda: f64,
    pub cg_iterations: usize,
    pub cg_damping: f64,
    pub line_search_steps: usize,
    /// Environment steps per batch (paper: 800). Replaced by actors × `steps_per_actor`
    /// when that is set.
    pub batch_steps: usize,
    /// Ours: environment steps per actor and batch; the batch is then actors ×
    /// `steps_per_actor` (so it grows with the cores) and `batch_steps` is ignored. Unset in
    /// the paper configs.
    pub steps_per_actor: Option<usize>,
    /// Training iterations (paper: 5000).
    pub iterations: usize,
    pub normalize_advantages: bool,
    /// The Fisher-vector products of CG use every k-th state of the batch (k = this
    /// value, 1 = the whole batch); g, the surrogate and the line-search KL always use the
    /// whole batch.
    pub fisher_subsample: usize,
    /// Ours: at most this many states in the Fisher-vector products: every k-th state with
    /// k = max(`fisher_subsample`, ⌈batch / this⌉), so large batches are subsampled and
    /// small ones are not. Unset: `fisher_subsample` alone.
    pub fisher_max_states: Option<usize>,
    /// Ours: the float type of the Fisher-vector products' network passes (the curvature
    /// model of CG): "f64", or "f32" (about twice as fast; v and F v stay f64, and the
    /// gradient, the surrogate and the line search's KL check stay f64 on the whole batch,
    /// so the accepted step still meets the KL limit as computed in f64).
    pub fisher_precision: Precision,
    /// Ours: the float type of the network passes of the surrogate's gradient g (eq. 2):
    /// "f64", or "f32" (the forward and backward passes on the whole batch in f32; the
    /// ratios, weights, log σ gradient and sums stay f64, and so do the line search's
    /// surrogate and KL check, so the accepted step still meets the KL limit in f64).
    pub gradient_precision: Precision,
    /// How the KL of eq. 3 is averaged. `false`: the KL of the 12-dimensional Gaussians (a
    /// sum over action dimensions), averaged over the batch. `true`: also averaged over the
    /// action dimensions, as sb3-contrib's TRPO does (`kl_divergence(...).mean()` over a
    /// batch × action-dimension array): then δ = 0.01 bounds the per-dimension KL, the summed
    /// KL may reach act_dim · δ, and the Fisher and the CG damping are in the same per-
    /// dimension units (see docs/deviations.md).
    pub kl_mean_over_action_dims: bool,
    /// Factor by which the line search shrinks the step after a rejected candidate (the
    /// classic TRPO halving 0.5; sb3-contrib uses 0.8).
    pub line_search_shrink: f64,
}

impl Default for TrpoConfig {
    fn default() -> Self {
        Self {
            max_kl: 0.01,
            gamma: 0.99,
            lambda: 0.95,
            cg_iterations: 10,
            cg_damping: 0.1,
            line_search_steps: 10,
            batch_steps: 800,
            steps_per_actor: None,
            iterations: 5000,
            normalize_advantages: true,
            fisher_subsample: 5,
            fisher_max_states: None,
            fisher_precision: Precision::F64,
            gradient_precision: Precision::F64,
            kl_mean_over_action_dims: false,
            line_search_shrink: 0.5,
        }
    }
}

impl TrpoConfig {
    /// The k of the Fisher-vector products of a batch of `n` states: every k-th state.
    pub fn fisher_stride(&self, n: usize) -> usize {
        match self.fisher_max_states {
            None => self.fisher_subsample,
            Some(max) => self.fisher_subsample.max(n.div_ceil(max.max(1))),
        }
    }

    /// The batch of a run with `actors` actors: actors × `steps_per_actor` when that is
    /// set (at most 2²⁰ steps), else `batch_steps`.
    pub fn batch_for(&self, actors: usize) -> Result<usize, BatchError> {
        match self.steps_per_actor {
            None => Ok(self.batch_steps),
            Some(_) if actors == 0 => Err(BatchError::NoChildren),
            Some(s) => {
                let b = actors.saturating_mul(s);
                if b > MAX_BATCH_STEPS {
                    Err(BatchError::TooLarge {
                        actors,
                        steps_per_actor: s,
                        batch: b,
                    })
                } else {
                    Ok(b)
                }
            }
        }
    }
}

/// Value function V_φ and its Adam fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ValueConfig {
    pub hidden: Vec<usize>,
    pub learning_rate: f64,
    /// Passes over the batch (without `steps`).
    pub epochs: usize,
    /// Rows of a minibatch; with `steps`, the smallest minibatch.
    pub minibatch: usize,
    /// Ours: a fixed number of sequential Adam steps per iteration, whatever the batch;
    /// each on max(`minibatch`, ⌈`minibatch_fraction` · batch⌉) rows (at most the batch),
    /// so the minibatch grows with the batch. Unset: `epochs` × ⌈batch / `minibatch`⌉
    /// steps (the paper configs).
    pub steps: Option<usize>,
    /// With `steps`: the minibatch as a fraction of the batch (0: always `minibatch`).
    pub minibatch_fraction: f64,
    /// Weight initialization of the value network (output gain 1).
    pub init: NetInit,
}

impl Default for ValueConfig {
    fn default() -> Self {
        Self {
            hidden: vec![128, 128],
            learning_rate: 3e-4,
            epochs: 5,
            minibatch: 64,
            steps: None,
            minibatch_fraction: 0.0,
            init: NetInit::HeUniform,
        }
    }
}

/// When the normalizer's statistics take in new observations (see `normalizer`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NormUpdate {
    /// Frozen for a whole batch; the batch's observations are merged after the update.
    PerBatch,
    /// As well, each actor's copy takes in every observation before normalizing it
    /// (Stable-Baselines3's `VecNormalize` timing); the learner replays it chunk by chunk.
    PerStep,
}

/// Running observation normalization.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NormConfig {
    pub enabled: bool,
    /// Normalized observations are clipped to ±clip.
    pub clip: f64,
    /// When the statistics change during collection.
    pub update: NormUpdate,
}

impl Default for NormConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            clip: 5.0,
            update: NormUpdate::PerBatch,
        }
    }
}

/// Orchestration of a training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    pub seed: u64,
    /// Write a checkpoint every this many iterations (and at exit).
    pub checkpoint_every: usize,
}

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            checkpoint_every: 10,
        }
    }
}

/// The float type of a computation (ours, not the paper's).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    #[default]
    F64,
    F32,
}

/// How the learner computes (nothing here changes the algorithm).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LearnerConfig {
    /// Float type of the value fit's minibatch steps (Algorithm 1, line 6): "f64", or
    /// "f32" (parameters, Adam moments and products in f32 for the fit, about twice as
    /// fast; the fitted parameters are kept in f64, exactly; GAE's values follow
    /// `gae_precision`).
    pub value_fit_precision: Precision,
    /// Float type of the value network's forward passes that GAE reads (Algorithm 1,
    /// line 5: V(s_t) and V(s'_t) of the batch): "f64", or "f32" (the passes in f32; the
    /// advantages, returns and everything after them in f64).
    pub gae_precision: Precision,
}

/// Most environments one actor process may step.
pub const MAX_ENVS_PER_ACTOR: usize = 256;

/// The rollout workers (`actor run`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActorConfig {
    /// Environments each actor process steps in lockstep, with one batched policy forward
    /// pass per step over all of them; its share of a batch is split over them, and it
    /// sends one chunk per policy version with one segment per environment. 1: the
    /// single-environment actor.
    pub envs: usize,
}

impl Default for ActorConfig {
    fn default() -> Self {
        Self { envs: 1 }
    }
}

/// A whole experiment.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub sim: SimConfig,
    pub prior: PriorConfig,
    pub policy: PolicyConfig,
    pub reward: RewardConfig,
    pub trpo: TrpoConfig,
    pub value: ValueConfig,
    pub obs_norm: NormConfig,
    pub run: RunConfig,
    pub actor: ActorConfig,
    pub learner: LearnerConfig,
    /// Ours: perturbations during training (pushes, domain randomization, observation
    /// noise); all off unless set (`crate::perturb`).
    pub perturb: crate::perturb::PerturbConfig,
    /// Ours (issue 23): velocity commands, appended to the state; off unless set
    /// (`crate::command`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub command: Option<crate::command::CommandConfig>,
}

impl Config {
    /// Read, parse and validate a TOML file, and check that its model file
    /// ([`Config::check_model`]) exists here.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            file: path.to_path_buf(),
            source,
        })?;
        let cfg = Self::from_toml(&text, path)?;
        cfg.check_model(path)?;
        Ok(cfg)
    }

    /// The model file ([`Config::model_path`]) is a file on this machine; `file` names the
    /// config's source in errors. Not part of [`Config::validate`]: a checkpoint keeps its
    /// config, written on whatever machine trained it, and needs the model only to be run.
    pub fn check_model(&self, file: &Path) -> Result<(), ConfigError> {
        let mut models = vec![("sim.model", &self.sim.model, self.model_path())];
        if let Some(t) = &self.perturb.terrain {
            models.push(("perturb.terrain.model", &t.model, self.scene_path()));
        }
        for (key, given, model) in models {
            if model.is_file() {
                continue;
            }
            let what = if model.exists() {
                "is not a file"
            } else {
                "does not exist"
            };
            return Err(ConfigError::Invalid {
                file: file.to_path_buf(),
                key: key.into(),
                message: format!(
                    "model file {} {what} (\"{given}\"; a relative path is taken from the workspace root)",
                    model.display(),
                ),
            });
        }
        Ok(())
    }

    /// Parse and validate TOML text; `file` names the source in errors.
    pub fn from_toml(text: &str, file: &Path) -> Result<Self, ConfigError> {
        let cfg = Self::parse_toml(text, file)?;
        cfg.validate(file)?;
        Ok(cfg)
    }

    /// Parse TOML text by the rules of a config file (unknown keys and wrong types refused,
    /// missing keys at their defaults) without [`Config::validate`]; `file` names the source
    /// in errors.
    pub fn parse_toml(text: &str, file: &Path) -> Result<Self, ConfigError> {
        toml::from_str(text).map_err(|e| ConfigError::Parse {
            file: file.to_path_buf(),
            message: e.to_string().trim().replace('\n', " "),
        })
    }

    /// Observation size: 34 (Sec. IV-B), plus 2 with the phase option, plus 3 with
    /// `[command]` (v_x, v_y, ω_z last).
    pub fn obs_dim(&self) -> usize {
        34 + if self.policy.phase_in_state { 2 } else { 0 }
            + HISTORY_STEP * self.policy.history
            + if self.command.is_some() { 3 } else { 0 }
    }

    /// Where the history of `policy.history` sits in the state vector (empty without it).
    pub fn history_obs_range(&self) -> std::ops::Range<usize> {
        let start = 34 + if self.policy.phase_in_state { 2 } else { 0 };
        start..start + HISTORY_STEP * self.policy.history
    }

    /// Where the command sits in the state vector, with `[command]`.
    pub fn command_obs_range(&self) -> Option<std::ops::Range<usize>> {
        self.command.as_ref().map(|_| {
            let end = self.obs_dim();
            end - 3..end
        })
    }

    /// Action size: 12 joint targets.
    pub fn act_dim(&self) -> usize {
        12
    }

    /// Control period in seconds (paper: 0.05 s).
    pub fn control_dt(&self) -> f64 {
        self.sim.timestep * self.sim.frame_skip as f64
    }

    /// Resolve the model path: absolute, or relative to the workspace root.
    pub fn model_path(&self) -> PathBuf {
        resolve_path(&self.sim.model)
    }

    /// The scene the environment loads: `perturb.terrain.model` with rough terrain, else
    /// [`Config::model_path`].
    pub fn scene_path(&self) -> PathBuf {
        match &self.perturb.terrain {
            Some(t) => resolve_path(&t.model),
            None => self.model_path(),
        }
    }

    /// The rules every config obeys, whether it comes from a TOML file or from a checkpoint;
    /// `file` names the source in errors.
    pub fn validate(&self, file: &Path) -> Result<(), ConfigError> {
        let bad = |key: &str, message: String| ConfigError::Invalid {
            file: file.to_path_buf(),
            key: key.to_string(),
            message,
        };
        let pos = |key: &str, v: f64| -> Result<(), ConfigError> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(bad(key, format!("must be a positive number, got {v}")))
            }
        };
        let nonneg = |key: &str, v: f64| -> Result<(), ConfigError> {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(bad(key, format!("must be a non-negative number, got {v}")))
            }
        };
        let unit = |key: &str, v: f64| -> Result<(), ConfigError> {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err(bad(key, format!("must lie in [0, 1], got {v}")))
            }
        };
        let count = |key: &str, v: usize| -> Result<(), ConfigError> {
            if v >= 1 {
                Ok(())
            } else {
                Err(bad(key, "must be at least 1".into()))
            }
        };
        let s = &self.sim;
        pos("sim.timestep", s.timestep)?;
        if s.timestep > 0.05 {
            return Err(bad(
                "sim.timestep",
                format!("{} s is too large", s.timestep),
            ));
        }
        count("sim.frame_skip", s.frame_skip)?;
        count("sim.episode_steps", s.episode_steps)?;
        nonneg("sim.kp", s.kp)?;
        nonneg("sim.kd", s.kd)?;
        nonneg("sim.gravity", s.gravity)?;
        pos("sim.friction", s.friction)?;
        count("sim.solver_iterations", s.solver_iterations)?;
        nonneg("sim.reset_noise", s.reset_noise)?;
        if s.reset_noise > 0.2 {
            return Err(bad(
                "sim.reset_noise",
                format!("{} is too large (max 0.2)", s.reset_noise),
            ));
        }
        if self.policy.history > MAX_HISTORY {
            return Err(bad(
                "policy.history",
                format!(
                    "{} steps is too many (at most {MAX_HISTORY}: {} values of state)",
                    self.policy.history,
                    HISTORY_STEP * MAX_HISTORY
                ),
            ));
        }
        let p = &self.prior;
        pos("prior.frequency", p.frequency)?;
        nonneg("prior.a_hip", p.a_hip)?;
        nonneg("prior.a_thigh", p.a_thigh)?;
        nonneg("prior.a_calf", p.a_calf)?;
        for (k, v) in [
            ("prior.psi_thigh", p.psi_thigh),
            ("prior.psi_calf", p.psi_calf),
        ] {
            if !v.is_finite() {
                return Err(bad(k, format!("must be finite, got {v}")));
            }
        }
        for v in p.abduction_sign {
            if v != 1.0 && v != -1.0 {
                return Err(bad(
                    "prior.abduction_sign",
                    format!("entries must be 1 or -1, got {v}"),
                ));
            }
        }
        if p.neutral.iter().any(|v| !v.is_finite()) {
            return Err(bad("prior.neutral", "must be finite".into()));
        }
        if let Some(o) = p.phase_offsets
            && o.iter().any(|v| !v.is_finite())
        {
            return Err(bad("prior.phase_offsets", "must be finite".into()));
        }
        let g = &p.gains;
        for (k, v) in [
            ("prior.gains.stride", g.stride),
            ("prior.gains.pitch", g.pitch),
            ("prior.gains.lateral", g.lateral),
            ("prior.gains.turn", g.turn),
            ("prior.gains.frequency", g.frequency),
            ("prior.gains.reverse", g.reverse),
            ("prior.gains.turn_swing", g.turn_swing),
        ] {
            if !v.is_finite() || v.abs() > 5.0 {
                return Err(bad(k, format!("must lie in [-5, 5], got {v}")));
            }
        }
        if !g.is_zero() && self.command.is_none() {
            return Err(bad(
                "prior.gains",
                "conditions the prior on the command: needs a [command] section".into(),
            ));
        }
        let pol = &self.policy;
        pos("policy.alpha", pol.alpha)?;
        if pol.hidden.is_empty()
            || pol.hidden.len() > MAX_HIDDEN_LAYERS
            || pol.hidden.iter().any(|&h| h == 0 || h > MAX_LAYER_SIZE)
        {
            return Err(bad(
                "policy.hidden",
                format!(
                    "needs 1 to {MAX_HIDDEN_LAYERS} layers, each of size 1 to {MAX_LAYER_SIZE}, got {:?}",
                    pol.hidden
                ),
            ));
        }
        if !pol.init_log_std.is_finite() || pol.init_log_std.abs() > 5.0 {
            return Err(bad(
                "policy.init_log_std",
                format!("must lie in [-5, 5], got {}", pol.init_log_std),
            ));
        }
        let r = &self.reward;
        nonneg("reward.velocity_weight", r.velocity_weight)?;
        if !r.target_velocity.is_finite() {
            return Err(bad("reward.target_velocity", "must be finite".into()));
        }
        pos("reward.velocity_sigma", r.velocity_sigma)?;
        nonneg("reward.alive_bonus", r.alive_bonus)?;
        if let Some(tr) = &r.tracking {
            nonneg("reward.tracking.velocity_weight", tr.velocity_weight)?;
            pos("reward.tracking.velocity_sigma", tr.velocity_sigma)?;
            nonneg("reward.tracking.yaw_rate_weight", tr.yaw_rate_weight)?;
            pos("reward.tracking.yaw_rate_sigma", tr.yaw_rate_sigma)?;
            if self.command.is_none() {
                return Err(bad(
                    "reward.tracking",
                    "tracks the command: needs a [command] section".into(),
                ));
            }
        }
        if let Some(g) = &r.gait {
            nonneg("reward.gait.weight", g.weight)?;
        }
        if let Some(c) = &self.command {
            c.check().map_err(|(key, message)| bad(&key, message))?;
        }
        let t = &self.trpo;
        pos("trpo.max_kl", t.max_kl)?;
        unit("trpo.gamma", t.gamma)?;
        unit("trpo.lambda", t.lambda)?;
        count("trpo.cg_iterations", t.cg_iterations)?;
        nonneg("trpo.cg_damping", t.cg_damping)?;
        count("trpo.line_search_steps", t.line_search_steps)?;
        count("trpo.batch_steps", t.batch_steps)?;
        if t.batch_steps > 1 << 20 {
            return Err(bad(
                "trpo.batch_steps",
                format!("{} is too large (max 1048576)", t.batch_steps),
            ));
        }
        count("trpo.iterations", t.iterations)?;
        count("trpo.fisher_subsample", t.fisher_subsample)?;
        if let Some(m) = t.fisher_max_states {
            count("trpo.fisher_max_states", m)?;
        }
        if !(t.line_search_shrink > 0.0 && t.line_search_shrink < 1.0) {
            return Err(bad(
                "trpo.line_search_shrink",
                format!("must lie in (0, 1), got {}", t.line_search_shrink),
            ));
        }
        let v = &self.value;
        if v.hidden.is_empty()
            || v.hidden.len() > MAX_HIDDEN_LAYERS
            || v.hidden.iter().any(|&h| h == 0 || h > MAX_LAYER_SIZE)
        {
            return Err(bad(
                "value.hidden",
                format!(
                    "needs 1 to {MAX_HIDDEN_LAYERS} layers, each of size 1 to {MAX_LAYER_SIZE}, got {:?}",
                    v.hidden
                ),
            ));
        }
        pos("value.learning_rate", v.learning_rate)?;
        count("value.epochs", v.epochs)?;
        count("value.minibatch", v.minibatch)?;
        if let Some(steps) = v.steps {
            count("value.steps", steps)?;
        }
        unit("value.minibatch_fraction", v.minibatch_fraction)?;
        if let Some(s) = t.steps_per_actor {
            count("trpo.steps_per_actor", s)?;
            if s > 1 << 16 {
                return Err(bad(
                    "trpo.steps_per_actor",
                    format!("{s} is too large (max 65536)"),
                ));
            }
        }
        pos("obs_norm.clip", self.obs_norm.clip)?;
        count("run.checkpoint_every", self.run.checkpoint_every)?;
        if !(1..=MAX_ENVS_PER_ACTOR).contains(&self.actor.envs) {
            return Err(bad(
                "actor.envs",
                format!(
                    "environments per actor process must lie in 1..={MAX_ENVS_PER_ACTOR}, got {}",
                    self.actor.envs
                ),
            ));
        }
        self.perturb
            .check(self.sim.frame_skip)
            .map_err(|(key, message)| bad(&key, message))?;
        Ok(())
    }
}

/// A path of a config: absolute, or relative to the workspace root.
fn resolve_path(p: &str) -> PathBuf {
    let p = PathBuf::from(p);
    if p.is_absolute() {
        p
    } else {
        workspace_root().join(p)
    }
}

/// A [`Config::chunk_digest`]: SHA-1, 20 bytes.
pub type ConfigDigest = [u8; 20];

/// The first 8 bytes of a digest in hex, for messages.
pub fn digest_hex(d: &ConfigDigest) -> String {
    d[..8].iter().map(|b| format!("{b:02x}")).collect()
}

/// The sections of a config that shape what an actor produces: the simulation, the gait
/// prior, the policy, the reward and the observation normalizer. The others (TRPO, the
/// value function, the run, the learner, `actor.envs`) are the learner's or the actor
/// process's own and may differ without changing what a chunk means.
#[derive(Serialize)]
struct ChunkShaping<'a> {
    sim: &'a SimConfig,
    prior: &'a PriorConfig,
    policy: &'a PolicyConfig,
    reward: &'a RewardConfig,
    obs_norm: &'a NormConfig,
    #[serde(skip_serializing_if = "Option::is_none")]
    command: Option<&'a crate::command::CommandConfig>,
}

impl Config {
    /// The digest every chunk carries of the config it was produced under: SHA-1 of the
    /// TOML text of the sections that shape a chunk (see [`ChunkShaping`]), so a chunk of an
    /// actor that ran another config (another reward, another model, ...) is told apart.
    /// Stable across processes and builds: TOML prints each value one way, floats bit for bit.
    pub fn chunk_digest(&self) -> ConfigDigest {
        let shaping = ChunkShaping {
            sim: &self.sim,
            prior: &self.prior,
            policy: &self.policy,
            reward: &self.reward,
            obs_norm: &self.obs_norm,
            command: self.command.as_ref(),
        };
        // these plain structs always serialize; an error would be a bug in the types
        let text = toml::to_string(&shaping).expect("a config serializes to TOML");
        let mut h = sha1_smol::Sha1::new();
        h.update(b"go1trpo chunk digest v1\n");
        h.update(text.as_bytes());
        h.digest().bytes()
    }
}

/// Where the learner of run `run` publishes its config for actors that join by hand
/// (`actor run --run NAME` without `--config`): `$TMPDIR/go1trpo-<uid>/runs/<run>/config.toml`,
/// inside the user's private directory ([`crate::private::user_dir`]).
pub fn run_config_path(run: &str) -> PathBuf {
    crate::private::user_dir_path()
        .join("runs")
        .join(run)
        .join("config.toml")
}

/// The workspace root: where `Cargo.toml` of the workspace lives. Binaries find it
/// from their compile-time manifest directory, so they work from any directory.
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Config, ConfigError> {
        Config::from_toml(text, Path::new("test.toml"))
    }

    #[test]
    fn perturbations_are_off_by_default_and_round_trip() {
        assert!(parse("").unwrap().perturb.is_off());
        let text = "[perturb]\nfriction = [0.5, 1.25]\nlatency_substeps = [0, 8]\n\
                    [perturb.pushes]\nstart_newtons = 10.0\nend_newtons = 60.0\nramp_iterations = 500\n\
                    [perturb.obs_noise]\njoint_vel = 0.5\n";
        let c = parse(text).unwrap();
        assert_eq!(c.perturb.friction, Some([0.5, 1.25]));
        assert_eq!(c.perturb.pushes.as_ref().unwrap().max_newtons(250), 35.0);
        assert_eq!(c.perturb.obs_noise.as_ref().unwrap().joint_vel, 0.5);
        // kept in run directories and checkpoints as TOML text
        let back = Config::from_toml(&toml::to_string(&c).unwrap(), Path::new("x")).unwrap();
        assert_eq!(back, c);
        let e = parse("[perturb]\nlatency_substeps = [0, 20]\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("perturb.latency_substeps") && e.contains("test.toml"),
            "{e}"
        );
        let e = parse("[perturb]\nfrictions = [0.5, 1.0]\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("frictions"), "{e}");
    }

    #[test]
    fn the_terrain_curriculum_parses_checks_and_defaults_to_none() {
        // without the keys: no ramp, the whole range from the first iteration, and the
        // config written back as before (no new keys in run directories or checkpoints)
        let text = "[perturb.terrain]\nroughness_m = [0.0, 0.04]\n";
        let c = parse(text).unwrap();
        let t = c.perturb.terrain.as_ref().unwrap();
        assert_eq!((t.ramp_iterations, t.start_m), (0, None));
        assert_eq!((t.max_m(0), t.max_m(10_000)), (0.04, 0.04));
        let written = toml::to_string(&c.perturb).unwrap();
        assert!(
            !written.contains("ramp_iterations") && !written.contains("start_m"),
            "{written}"
        );
        // with them, parsed, ramped and round-tripped
        let c = parse(&format!("{text}ramp_iterations = 1000\nstart_m = 0.01\n")).unwrap();
        let t = c.perturb.terrain.as_ref().unwrap();
        assert_eq!((t.ramp_iterations, t.start_m), (1000, Some(0.01)));
        assert_eq!(
            (t.max_m(0), t.max_m(500), t.max_m(1000)),
            (0.01, 0.025, 0.04)
        );
        let back = Config::from_toml(&toml::to_string(&c).unwrap(), Path::new("x")).unwrap();
        assert_eq!(back, c);
        // bad values name the key and the file
        for (extra, key) in [
            (
                "ramp_iterations = 1000\nstart_m = 0.08\n",
                "perturb.terrain.start_m",
            ),
            ("start_m = 0.01\n", "perturb.terrain.start_m"),
            ("ramp_iterations = -3\n", "ramp_iterations"),
            (
                "ramp_iterations = 5000000\n",
                "perturb.terrain.ramp_iterations",
            ),
        ] {
            let e = parse(&format!("{text}{extra}")).unwrap_err().to_string();
            assert!(e.contains(key) && e.contains("test.toml"), "{extra}: {e}");
        }
    }

    #[test]
    fn the_terrain_curriculum_config_is_the_light_one_with_the_ramp_only() {
        let dir = workspace_root().join("configs");
        let light = Config::load(&dir.join("residual_trpo_robust_rough_light.toml")).unwrap();
        let curr = Config::load(&dir.join("residual_trpo_robust_rough_curriculum.toml")).unwrap();
        let mut expected = light.clone();
        expected.perturb.terrain.as_mut().unwrap().ramp_iterations = 1000;
        assert_eq!(curr, expected);
        let t = curr.perturb.terrain.as_ref().unwrap();
        assert_eq!((t.max_m(0), t.max_m(1000)), (0.0, 0.04));
        // the light config itself has no ramp
        assert_eq!(light.perturb.terrain.as_ref().unwrap().ramp_iterations, 0);
    }

    #[test]
    fn the_pushes_and_terrain_config_is_the_curriculum_one_without_its_randomization() {
        let dir = workspace_root().join("configs");
        let curr = Config::load(&dir.join("residual_trpo_robust_rough_curriculum.toml")).unwrap();
        let pt = Config::load(&dir.join("residual_trpo_robust_pushes_terrain.toml")).unwrap();
        let mut expected = curr.clone();
        let p = &mut expected.perturb;
        (p.friction, p.payload_kg, p.motor_strength) = (None, None, None);
        (p.kp_factor, p.kd_factor) = (None, None);
        p.pushes.as_mut().unwrap().end_newtons = 60.0;
        assert_eq!(pt, expected);
        // what is left: observation noise, the push and terrain curricula, no latency
        assert!(pt.perturb.obs_noise.is_some() && pt.perturb.latency_substeps == Some([0, 0]));
    }

    #[test]
    fn the_wide_bound_pushes_and_terrain_config_changes_alpha_and_sigma_only() {
        let dir = workspace_root().join("configs");
        let pt = Config::load(&dir.join("residual_trpo_robust_pushes_terrain.toml")).unwrap();
        let wide =
            Config::load(&dir.join("residual_trpo_robust_pushes_terrain_alpha05.toml")).unwrap();
        let mut expected = pt.clone();
        expected.policy.alpha = 0.5;
        expected.policy.init_log_std = 0.5f64.ln();
        assert_eq!(wide, expected);
    }

    #[test]
    fn the_six_centimetre_config_changes_the_roughness_range_only() {
        let dir = workspace_root().join("configs");
        let wide =
            Config::load(&dir.join("residual_trpo_robust_pushes_terrain_alpha05.toml")).unwrap();
        let six =
            Config::load(&dir.join("residual_trpo_robust_pushes_terrain6_alpha05.toml")).unwrap();
        let mut expected = wide.clone();
        expected.perturb.terrain.as_mut().unwrap().roughness_m = [0.0, 0.06];
        assert_eq!(six, expected);
    }

    #[test]
    fn chunk_digest_follows_what_shapes_a_chunk_and_survives_a_round_trip() {
        let base = parse("").unwrap();
        let d = base.chunk_digest();
        // the learner writes the config as TOML and its actors read it back
        let again = parse(&toml::to_string(&base).unwrap()).unwrap();
        assert_eq!(again.chunk_digest(), d);
        // a swapped reward, model or policy is another digest
        for text in [
            "[reward]\nalive_bonus = 500.0\n",
            "[sim]\ngravity = 9.0\n",
            "[sim]\nmodel = \"assets/go1/other_scene.xml\"\n",
            "[policy]\nalpha = 0.3\n",
            "[obs_norm]\nclip = 4.0\n",
        ] {
            assert_ne!(parse(text).unwrap().chunk_digest(), d, "{text}");
        }
        // the learner's and the actor process's own settings are not part of it
        for text in [
            "[run]\nseed = 9\n",
            "[actor]\nenvs = 4\n",
            "[trpo]\nmax_kl = 0.02\n",
        ] {
            assert_eq!(parse(text).unwrap().chunk_digest(), d, "{text}");
        }
        assert_eq!(digest_hex(&d).len(), 16);
    }

    #[test]
    fn the_orientation_is_the_quaternion_unless_set_and_only_then_written() {
        let c = parse("").unwrap();
        assert_eq!(c.policy.orientation, Orientation::Quaternion);
        assert!(!toml::to_string(&c).unwrap().contains("orientation"));
        let h = parse("[policy]\norientation = \"heading_free\"\n").unwrap();
        assert_eq!(h.policy.orientation, Orientation::HeadingFree);
        assert_eq!(h.obs_dim(), 34);
        let back: Config = toml::from_str(&toml::to_string(&h).unwrap()).unwrap();
        assert_eq!(back, h);
        // actors of the other orientation are told apart by their chunks
        assert_ne!(h.chunk_digest(), c.chunk_digest());
        let e = parse("[policy]\norientation = \"yaw\"\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("orientation") || e.contains("heading_free"),
            "{e}"
        );
    }

    #[test]
    fn the_history_sits_between_phase_and_command_and_is_bounded() {
        let c = parse("").unwrap();
        assert_eq!(c.policy.history, 0);
        assert!(!toml::to_string(&c).unwrap().contains("history"));
        assert_eq!(c.history_obs_range(), 34..34);
        let c = parse("[policy]\nhistory = 2\nphase_in_state = true\n[command]\n").unwrap();
        assert_eq!(c.obs_dim(), 34 + 2 + 48 + 3);
        assert_eq!(c.history_obs_range(), 36..84);
        assert_eq!(c.command_obs_range(), Some(84..87));
        let back: Config = toml::from_str(&toml::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
        let e = parse("[policy]\nhistory = 9\n").unwrap_err().to_string();
        assert!(
            e.contains("policy.history") && e.contains("at most 8"),
            "{e}"
        );
    }

    #[test]
    fn commands_gaits_and_tracking_are_off_by_default_and_round_trip() {
        let c = parse("").unwrap();
        assert!(c.command.is_none() && c.reward.tracking.is_none());
        assert_eq!(c.prior.gait, crate::gait::Gait::Trot);
        assert!(c.prior.gains.is_zero());
        // a config without them prints no new key (checkpoints and digests unchanged)
        let text = toml::to_string(&c).unwrap();
        for key in ["command", "tracking", "gait", "gains", "phase_offsets"] {
            assert!(!text.contains(key), "{key} in {text}");
        }
        let text = "[command]\nvx = [0.0, 1.0]\nresample_mean_s = 3.0\n\
                    [prior]\ngait = \"pace\"\n[prior.gains]\nstride = 0.2\nturn = 0.1\n\
                    [reward.tracking]\nyaw_rate_sigma = 0.4\n";
        let c = parse(text).unwrap();
        assert_eq!(c.obs_dim(), 37);
        assert_eq!(c.command_obs_range(), Some(34..37));
        assert_eq!(c.command.as_ref().unwrap().vx, [0.0, 1.0]);
        assert_eq!(c.prior.gait, crate::gait::Gait::Pace);
        assert_eq!(c.prior.gains.stride, 0.2);
        assert_eq!(c.reward.tracking.unwrap().yaw_rate_sigma, 0.4);
        let back = Config::from_toml(&toml::to_string(&c).unwrap(), Path::new("x")).unwrap();
        assert_eq!(back, c);
        assert_ne!(c.chunk_digest(), parse("").unwrap().chunk_digest());
        let with_phase = parse("[policy]\nphase_in_state = true\n[command]\n").unwrap();
        assert_eq!(with_phase.command_obs_range(), Some(36..39));
        // gains and tracking need commands
        for (text, key) in [
            ("[prior.gains]\nstride = 0.2\n", "prior.gains"),
            ("[reward.tracking]\n", "reward.tracking"),
            ("[command]\nwz = [1.0, -1.0]\n", "command.wz"),
        ] {
            let e = parse(text).unwrap_err().to_string();
            assert!(e.contains(key), "{e}");
        }
    }

    #[test]
    fn defaults_are_the_paper() {
        let c = parse("").unwrap();
        assert_eq!(c.trpo.max_kl, 0.01);
        assert_eq!(c.trpo.batch_steps, 800);
        assert_eq!(c.sim.frame_skip, 10);
        assert_eq!(c.policy.alpha, 0.2);
        assert_eq!(c.obs_dim(), 34);
        assert!((c.control_dt() - 0.05).abs() < 1e-12);
    }

    #[test]
    fn unknown_key_is_refused_with_file_and_key() {
        let e = parse("[trpo]\nmax_kll = 0.1\n").unwrap_err().to_string();
        assert!(e.contains("test.toml"), "{e}");
        assert!(e.contains("max_kll"), "{e}");
    }

    #[test]
    fn wrong_type_is_refused() {
        let e = parse("[trpo]\nmax_kl = \"big\"\n").unwrap_err().to_string();
        assert!(e.contains("test.toml") && e.contains("max_kl"), "{e}");
    }

    #[test]
    fn out_of_range_is_refused_with_key() {
        let e = parse("[trpo]\ngamma = 1.5\n").unwrap_err().to_string();
        assert!(e.contains("trpo.gamma") && e.contains("test.toml"), "{e}");
        let e = parse("[policy]\nalpha = -0.1\n").unwrap_err().to_string();
        assert!(e.contains("policy.alpha"), "{e}");
        let e = parse("[prior]\nabduction_sign = [1, 1, 2, 1]\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("prior.abduction_sign"), "{e}");
        let e = parse("[trpo]\nfisher_subsample = 0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("trpo.fisher_subsample"), "{e}");
        for bad in ["0.0", "1.0", "-0.5"] {
            let e = parse(&format!("[trpo]\nline_search_shrink = {bad}\n"))
                .unwrap_err()
                .to_string();
            assert!(e.contains("trpo.line_search_shrink"), "{e}");
        }
        assert_eq!(
            parse("[trpo]\nfisher_subsample = 1\n")
                .unwrap()
                .trpo
                .fisher_subsample,
            1
        );
    }

    #[test]
    fn value_fit_precision_defaults_to_f64_and_takes_f32() {
        use super::Precision;
        assert_eq!(
            parse("").unwrap().learner.value_fit_precision,
            Precision::F64
        );
        let c = parse("[learner]\nvalue_fit_precision = \"f32\"\n").unwrap();
        assert_eq!(c.learner.value_fit_precision, Precision::F32);
        assert_eq!(c.learner.gae_precision, Precision::F64);
        let c = parse("[learner]\ngae_precision = \"f32\"\n").unwrap();
        assert_eq!(c.learner.gae_precision, Precision::F32);
        let e = parse("[learner]\nvalue_fit_precision = \"f16\"\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("test.toml") && e.contains("f16"), "{e}");
    }

    #[test]
    fn envs_per_actor_defaults_to_one_and_is_checked() {
        assert_eq!(parse("").unwrap().actor.envs, 1);
        assert_eq!(parse("[actor]\nenvs = 4\n").unwrap().actor.envs, 4);
        for bad in ["0", "257"] {
            let e = parse(&format!("[actor]\nenvs = {bad}\n"))
                .unwrap_err()
                .to_string();
            assert!(e.contains("actor.envs") && e.contains("test.toml"), "{e}");
            assert!(e.contains(&format!("got {bad}")), "{e}");
        }
        let e = parse("[actor]\nenvs = -1\n").unwrap_err().to_string();
        assert!(e.contains("envs"), "{e}");
    }

    #[test]
    fn a_missing_model_file_is_refused_at_load_with_key_and_path() {
        let dir = std::env::temp_dir().join(format!("go1trpo-cfg-model-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("c.toml");
        std::fs::write(&file, "[sim]\nmodel = \"assets/go1/no_such_scene.xml\"\n").unwrap();
        let e = Config::load(&file).unwrap_err().to_string();
        assert!(
            e.contains("c.toml")
                && e.contains("sim.model")
                && e.contains(
                    &workspace_root()
                        .join("assets/go1/no_such_scene.xml")
                        .display()
                        .to_string()
                )
                && e.contains("does not exist"),
            "{e}"
        );
        // a directory is no model either
        std::fs::write(&file, "[sim]\nmodel = \"assets/go1\"\n").unwrap();
        let e = Config::load(&file).unwrap_err().to_string();
        assert!(
            e.contains("sim.model") && e.contains("is not a file"),
            "{e}"
        );
        // the default resolves from the workspace root
        std::fs::write(&file, "").unwrap();
        Config::load(&file).unwrap();
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn shipped_configs_load() {
        let mut n = 0;
        for entry in std::fs::read_dir(workspace_root().join("configs")).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                Config::load(&path).unwrap_or_else(|e| panic!("{e}"));
                n += 1;
            }
        }
        assert!(n >= 10, "only {n} configs found");
        // the gait library: one config per preset, each on its preset
        for g in crate::gait::Gait::ALL {
            let path = workspace_root().join(format!("configs/gaits/{}.toml", g.name()));
            let c = Config::load(&path).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(c.prior.gait, g, "{}", path.display());
            assert!(c.command.is_none());
        }
        for name in ["residual_trpo_commanded", "vanilla_trpo_commanded"] {
            let path = workspace_root().join(format!("configs/{name}.toml"));
            let c = Config::load(&path).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(c.obs_dim(), 37, "{name}");
            assert!(c.reward.tracking.is_some(), "{name}");
        }
    }

    #[test]
    fn batch_grows_with_the_actors_when_steps_per_actor_is_set() {
        let c = parse("").unwrap();
        assert_eq!(c.trpo.steps_per_actor, None);
        assert_eq!(c.trpo.batch_for(16).unwrap(), 800);
        let c = parse("[trpo]\nsteps_per_actor = 400\nbatch_steps = 123\n").unwrap();
        assert_eq!(c.trpo.batch_for(2).unwrap(), 800);
        assert_eq!(c.trpo.batch_for(64).unwrap(), 25600);
        let e = c.trpo.batch_for(0).unwrap_err();
        assert_eq!(e, BatchError::NoChildren);
        assert!(e.to_string().contains("--actors"), "{e}");
        let e = parse("[trpo]\nsteps_per_actor = 65536\n").unwrap();
        let e = e.trpo.batch_for(17).unwrap_err();
        assert!(
            matches!(e, BatchError::TooLarge { batch: 1114112, .. }),
            "{e}"
        );
        assert!(e.to_string().contains("too large"));
        let e = parse("[trpo]\nsteps_per_actor = 0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("trpo.steps_per_actor"), "{e}");
        // a config with it survives the round trip the run directory and checkpoints use
        let text = toml::to_string(&c).unwrap();
        assert_eq!(Config::from_toml(&text, Path::new("x.toml")).unwrap(), c);
    }

    #[test]
    fn fisher_is_subsampled_only_above_its_state_budget() {
        let mut t = TrpoConfig {
            fisher_subsample: 1,
            ..TrpoConfig::default()
        };
        assert_eq!(t.fisher_stride(12800), 1);
        t.fisher_max_states = Some(3200);
        assert_eq!(t.fisher_stride(800), 1);
        assert_eq!(t.fisher_stride(3200), 1);
        assert_eq!(t.fisher_stride(6400), 2);
        assert_eq!(t.fisher_stride(12801), 5);
        t.fisher_subsample = 3;
        assert_eq!(t.fisher_stride(800), 3);
    }

    #[test]
    fn value_fit_steps_and_fraction_are_checked() {
        let c = parse("[value]\nsteps = 375\nminibatch_fraction = 0.02\n").unwrap();
        assert_eq!(
            (c.value.steps, c.value.minibatch_fraction),
            (Some(375), 0.02)
        );
        let e = parse("[value]\nminibatch_fraction = 1.5\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("value.minibatch_fraction"), "{e}");
        let e = parse("[value]\nsteps = 0\n").unwrap_err().to_string();
        assert!(e.contains("value.steps"), "{e}");
    }
}
