"""A Gymnasium version of go1-trpo's environment, over the `mujoco` Python package.

It does what the Rust actor does (actor/src/env/go1_env.rs and the modules it uses), so that a
Python TRPO (sb3-contrib) can be compared with ours on the same task:

- model (actor/src/env/model.rs): assets/go1/scene.xml with timestep, gravity, friction cone,
  impratio, solver iterations, foot condim and floor/foot friction from the config;
- control step: prior target of eqs. 7-13 at t = step * control_dt, then
  residual a = prior + clip(da, -alpha, alpha) or vanilla a = q_home + da, clipped to the
  joint ranges (actor/src/env/action.rs); then frame_skip physics steps, each with the PD law
  tau = Kp (a - q) - Kd qd clipped to the torque limits (actor/src/env/pd.rs);
- a fall is any trunk geom in contact with the floor, checked after every physics step
  (the step stops there); a non-finite or exploding state, or a MuJoCo instability
  warning, ends the episode as well ("diverged");
- reward eq. 15 with v = world-x displacement of the base over the step divided by the
  simulated time of the step (actor/src/env/reward.rs); the alive bonus is lost on a fall;
- state (actor/src/env/observation.rs): quaternion, body-frame linear velocity, angular
  velocity, 12 joint angles, 12 joint velocities, optionally sin/cos of the prior phase;
- reset: home pose (0, 0.9, -1.8 per leg, trunk at 0.27 m) with uniform noise of
  +-reset_noise on every joint angle and joint velocity; truncation at episode_steps.

The reset noise comes from numpy's generator instead of the Rust actor's ChaCha8, so single
episodes differ between the two; with `sim.reset_noise = 0` they are the same trajectory.

The action is da in radians: Box(-alpha, alpha) in residual mode; in vanilla mode the box is
the joint ranges minus the home pose, so clipping to it equals our clip to the joint ranges.
"""

from __future__ import annotations

import copy
import math
import pathlib
import tomllib

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

# The repository root (this file is scripts/reference/go1_env.py).
ROOT = pathlib.Path(__file__).resolve().parents[2]

# Home pose per leg (hip, thigh, calf) and trunk height, actor/src/env/go1_env.rs.
HOME_LEG = (0.0, 0.9, -1.8)
HOME_HEIGHT = 0.27
# Torque limits per joint of a leg, actor/src/env/pd.rs.
TORQUE_LIMITS = (23.7, 23.7, 35.55)
# Joint ranges per joint of a leg, actor/src/env/action.rs.
JOINT_RANGES = ((-0.863, 0.863), (-0.686, 4.501), (-2.818, -0.888))
# Leg phase offsets FR, FL, RR, RL, eqs. 7-10.
LEG_PHASE_OFFSET = (0.0, math.pi, math.pi, 0.0)
LEGS = ("FR", "FL", "RR", "RL")
# A state coordinate beyond this magnitude counts as diverged, actor/src/env/go1_env.rs.
DIVERGENCE_LIMIT = 1e3

# The defaults of common/src/config.rs (the paper's values), for keys a config leaves out.
DEFAULTS = {
    "sim": {
        "model": "assets/go1/scene.xml",
        "timestep": 0.005,
        "frame_skip": 10,
        "episode_steps": 1000,
        "kp": 20.0,
        "kd": 0.5,
        "gravity": 9.81,
        "friction": 0.9,
        "contact": "pyramidal",
        "solver_iterations": 20,
        "reset_noise": 0.02,
    },
    "prior": {
        "frequency": 1.0,
        "a_hip": 0.1,
        "a_thigh": 0.4,
        "a_calf": 0.6,
        "psi_thigh": -math.pi / 4,
        "psi_calf": -math.pi / 3,
        "neutral": [0.0, 0.9, -1.8],
        "abduction_sign": [1.0, 1.0, 1.0, 1.0],
    },
    "policy": {
        "mode": "residual",
        "alpha": 0.2,
        "hidden": [128, 128],
        "init_log_std": math.log(0.2),
        "phase_in_state": False,
        "init": "he_uniform",  # our learner's; sb3 keeps its orthogonal init
    },
    "reward": {
        "velocity_weight": 2.0,
        "target_velocity": 0.70,
        "velocity_sigma": 0.3,
        "alive_bonus": 0.5,
    },
    "trpo": {
        "max_kl": 0.01,
        "gamma": 0.99,
        "lambda": 0.95,
        "cg_iterations": 10,
        "cg_damping": 0.1,
        "line_search_steps": 10,
        "batch_steps": 800,
        "iterations": 5000,
        "normalize_advantages": True,
        "fisher_subsample": 5,
        # our learner's; sb3-contrib always averages the KL over action dimensions and
        # shrinks by 0.8 (scripts/reference/train_sb3.py)
        "kl_mean_over_action_dims": False,
        "line_search_shrink": 0.5,
    },
    "value": {
        "hidden": [128, 128],
        "learning_rate": 3e-4,
        "epochs": 5,
        "minibatch": 64,
        "init": "he_uniform",  # our learner's
    },
    # update: our learner's timing ("per_batch" or "per_step"); sb3's VecNormalize updates
    # per step unless train_sb3.py --obs-norm-update per-batch
    "obs_norm": {"enabled": True, "clip": 5.0, "update": "per_batch"},
    "run": {"seed": 0, "checkpoint_every": 10},
}

# Contact model name -> (cone, impratio, foot condim), actor/src/env/model.rs.
CONTACT_MODELS = {
    "pyramidal": (mujoco.mjtCone.mjCONE_PYRAMIDAL, 1.0, 3),
    "elliptic": (mujoco.mjtCone.mjCONE_ELLIPTIC, 1.0, 3),
    "elliptic_high_impratio": (mujoco.mjtCone.mjCONE_ELLIPTIC, 100.0, 6),
}


def load_config(path: str | pathlib.Path) -> dict:
    """Read one of our experiment TOMLs, filling in the defaults; unknown keys are refused."""
    path = pathlib.Path(path)
    with open(path, "rb") as f:
        given = tomllib.load(f)
    cfg = copy.deepcopy(DEFAULTS)
    for section, values in given.items():
        if section not in cfg or not isinstance(values, dict):
            raise ValueError(f"config {path}: unknown section `{section}`")
        for key, value in values.items():
            if key not in cfg[section]:
                raise ValueError(f"config {path}: unknown key `{section}.{key}`")
            cfg[section][key] = value
    if cfg["sim"]["contact"] not in CONTACT_MODELS:
        raise ValueError(f"config {path}: key `sim.contact`: unknown model {cfg['sim']['contact']!r}")
    if cfg["policy"]["mode"] not in ("residual", "vanilla", "vanilla_tanh", "prior_only"):
        raise ValueError(f"config {path}: key `policy.mode`: unknown mode {cfg['policy']['mode']!r}")
    return cfg


def model_path(cfg: dict) -> pathlib.Path:
    """The scene: an absolute path, or one relative to the repository root."""
    p = pathlib.Path(cfg["sim"]["model"])
    return p if p.is_absolute() else ROOT / p


def prior_phase(cfg: dict, t: float) -> float:
    """Global phase phi(t) = 2 pi f t mod 2 pi."""
    return (math.tau * cfg["prior"]["frequency"] * t) % math.tau


def prior_targets(cfg: dict, t: float) -> np.ndarray:
    """The 12 joint targets of the trot prior, eqs. 7-13, legs FR, FL, RR, RL."""
    p = cfg["prior"]
    phase = prior_phase(cfg, t)
    out = np.empty(12)
    for leg in range(4):
        phi = phase + LEG_PHASE_OFFSET[leg]
        out[3 * leg] = p["neutral"][0] + p["abduction_sign"][leg] * p["a_hip"] * math.sin(phi)
        out[3 * leg + 1] = p["neutral"][1] + p["a_thigh"] * math.sin(phi + p["psi_thigh"])
        out[3 * leg + 2] = p["neutral"][2] + p["a_calf"] * math.sin(phi + p["psi_calf"])
    return out


def world_to_body(q, v) -> tuple[float, float, float]:
    """R(q)^T v for a unit quaternion q = (w, x, y, z)."""
    w, x, y, z = (float(c) for c in q)
    r00, r01, r02 = 1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)
    r10, r11, r12 = 2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)
    r20, r21, r22 = 2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)
    v0, v1, v2 = (float(c) for c in v)
    return (
        r00 * v0 + r10 * v1 + r20 * v2,
        r01 * v0 + r11 * v1 + r21 * v2,
        r02 * v0 + r12 * v1 + r22 * v2,
    )


def load_model(cfg: dict) -> tuple[mujoco.MjModel, int, int, list[int]]:
    """The compiled scene with the config's simulation settings; floor geom, trunk body and
    foot geoms (FR, FL, RR, RL)."""
    sim = cfg["sim"]
    model = mujoco.MjModel.from_xml_path(str(model_path(cfg)))

    def geom(name: str) -> int:
        i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
        if i < 0:
            raise ValueError(f"model {model_path(cfg)}: no geom named `{name}`")
        return i

    floor = geom("floor")
    feet = [geom(f"{leg}_foot") for leg in LEGS]
    trunk = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "trunk")
    if trunk < 0:
        raise ValueError(f"model {model_path(cfg)}: no body named `trunk`")
    if (model.nq, model.nv, model.nu) != (19, 18, 12):
        raise ValueError(f"model {model_path(cfg)}: expected nq 19, nv 18, nu 12")
    cone, impratio, foot_condim = CONTACT_MODELS[sim["contact"]]
    model.opt.timestep = sim["timestep"]
    model.opt.gravity[:] = (0.0, 0.0, -sim["gravity"])
    model.opt.cone = cone
    model.opt.impratio = impratio
    model.opt.iterations = sim["solver_iterations"]
    for f in feet:
        model.geom_condim[f] = foot_condim
    model.geom_friction[floor, 0] = sim["friction"]
    for f in feet:
        model.geom_friction[f, 0] = sim["friction"]
    return model, floor, trunk, feet


class Go1TrotEnv(gym.Env):
    """Our Go1 trot task as a Gymnasium environment (see the module docstring).

    `info` of every step carries `forward_velocity`, `fell` and `diverged`; the last step of
    an episode also carries `go1_episode` with the episode's return, length, mean forward
    velocity and whether it ended in a fall (the numbers our learner keeps per episode).
    """

    metadata = {"render_modes": []}

    def __init__(self, config: str | pathlib.Path | dict):
        super().__init__()
        self.cfg = load_config(config) if not isinstance(config, dict) else config
        sim, pol = self.cfg["sim"], self.cfg["policy"]
        self.model, self.floor, self.trunk, self.feet = load_model(self.cfg)
        self.data = mujoco.MjData(self.model)
        # floor_trunk[a, b]: geoms a and b are the floor and a trunk geom (either order)
        is_trunk = np.asarray(self.model.geom_bodyid == self.trunk)
        is_floor = np.arange(self.model.ngeom) == self.floor
        self.floor_trunk = np.outer(is_floor, is_trunk) | np.outer(is_trunk, is_floor)
        self.home = np.tile(HOME_LEG, 4)
        self.range_lo = np.tile([r[0] for r in JOINT_RANGES], 4)
        self.range_hi = np.tile([r[1] for r in JOINT_RANGES], 4)
        self.torque_limit = np.tile(TORQUE_LIMITS, 4)
        self.mode = pol["mode"]
        self.alpha = float(pol["alpha"])
        self.control_dt = sim["timestep"] * sim["frame_skip"]
        obs_dim = 34 + (2 if pol["phase_in_state"] else 0)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float64)
        if self.mode == "vanilla":
            low, high = self.range_lo - self.home, self.range_hi - self.home
        elif self.mode == "vanilla_tanh":
            # tanh is flat beyond ±4, so sb3's clip to the box changes nothing there
            low, high = np.full(12, -4.0), np.full(12, 4.0)
        else:
            low, high = np.full(12, -self.alpha), np.full(12, self.alpha)
        self.action_space = spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
        self.steps = 0
        self._episode = (0.0, 0.0)  # return, sum of forward velocities

    # -- Gymnasium API --------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        noise = self.cfg["sim"]["reset_noise"]
        if noise > 0.0:
            u = self.np_random.uniform(-noise, noise, size=(12, 2))
        else:
            u = np.zeros((12, 2))
        qpos = np.zeros(19)
        qpos[2] = HOME_HEIGHT
        qpos[3] = 1.0
        qpos[7:] = self.home + u[:, 0]
        qvel = np.zeros(18)
        qvel[6:] = u[:, 1]
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        mujoco.mj_forward(m, d)
        self.steps = 0
        self._episode = (0.0, 0.0)
        return self._observation(), {}

    def step(self, action):
        m, d, sim = self.model, self.data, self.cfg["sim"]
        targets = self.joint_targets(np.asarray(action, dtype=np.float64))
        x_before, t_before = float(d.qpos[0]), float(d.time)
        warnings_before = self._instability_warnings()
        kp, kd = sim["kp"], sim["kd"]
        lim = self.torque_limit
        fell = False
        for _ in range(sim["frame_skip"]):
            d.ctrl[:] = np.clip(kp * (targets - d.qpos[7:]) - kd * d.qvel[6:], -lim, lim)
            mujoco.mj_step(m, d)
            if self._trunk_touches_floor():
                fell = True
                break
        diverged = self._diverged() or self._instability_warnings() != warnings_before
        elapsed = float(d.time) - t_before
        if diverged or elapsed <= 0.0:
            v = 0.0
        else:
            v = (float(d.qpos[0]) - x_before) / elapsed
        if diverged:
            # leave a finite state behind, as the Rust actor does
            mujoco.mj_resetData(m, d)
        terminated = fell or diverged
        self.steps += 1
        truncated = not terminated and self.steps >= sim["episode_steps"]
        r = self.reward(v, not terminated)
        ret, vel_sum = self._episode
        self._episode = (ret + r, vel_sum + v)
        info = {"forward_velocity": v, "fell": fell, "diverged": diverged}
        if terminated or truncated:
            info["go1_episode"] = {
                "return": self._episode[0],
                "length": self.steps,
                "mean_forward_velocity": self._episode[1] / self.steps,
                "fell": terminated,  # as our learner counts it: a fall or a divergence
                "diverged": diverged,
            }
        return self._observation(), r, terminated, truncated, info

    # -- the pieces, each as in the Rust actor ------------------------------------------------

    def time(self) -> float:
        """Episode time at the start of the next control step."""
        return self.steps * self.control_dt

    def joint_targets(self, delta: np.ndarray) -> np.ndarray:
        """Eq. 14 (residual), q_home + da (vanilla), mid + half tanh(da) (vanilla_tanh) or the
        prior alone, clipped to the joint
        ranges; a non-finite value falls back to the prior."""
        prior = prior_targets(self.cfg, self.time())
        if self.mode == "residual":
            a = prior + np.clip(delta, -self.alpha, self.alpha)
        elif self.mode == "vanilla":
            a = self.home + delta
        elif self.mode == "vanilla_tanh":
            # an absolute target squashed into the joint range (actor/src/env/action.rs)
            a = 0.5 * (self.range_lo + self.range_hi) + 0.5 * (self.range_hi - self.range_lo) * np.tanh(delta)
        else:
            a = prior.copy()
        bad = ~np.isfinite(a)
        a[bad] = prior[bad]
        return np.clip(a, self.range_lo, self.range_hi)

    def reward(self, v: float, alive: bool) -> float:
        """Eq. 15."""
        r = self.cfg["reward"]
        dv = v - r["target_velocity"]
        tracking = r["velocity_weight"] * math.exp(-(dv * dv) / (r["velocity_sigma"] * r["velocity_sigma"]))
        return tracking + (r["alive_bonus"] if alive else 0.0)

    def _observation(self) -> np.ndarray:
        d = self.data
        quat = d.qpos[3:7]
        obs = np.empty(self.observation_space.shape[0])
        obs[0:4] = quat
        obs[4:7] = world_to_body(quat, d.qvel[0:3])
        obs[7:10] = d.qvel[3:6]
        obs[10:22] = d.qpos[7:19]
        obs[22:34] = d.qvel[6:18]
        if obs.shape[0] > 34:
            phi = prior_phase(self.cfg, self.time())
            obs[34], obs[35] = math.sin(phi), math.cos(phi)
        return obs

    def _trunk_touches_floor(self) -> bool:
        """Any contact (within the geoms' margin, as MuJoCo lists them) of a trunk geom with
        the floor."""
        if self.data.ncon == 0:
            return False
        g = self.data.contact.geom
        return bool(self.floor_trunk[g[:, 0], g[:, 1]].any())

    def _instability_warnings(self) -> int:
        w = self.data.warning
        return sum(
            int(w[k].number)
            for k in (
                mujoco.mjtWarning.mjWARN_BADQPOS,
                mujoco.mjtWarning.mjWARN_BADQVEL,
                mujoco.mjtWarning.mjWARN_BADQACC,
            )
        )

    def _diverged(self) -> bool:
        q, v = self.data.qpos, self.data.qvel
        return not (
            np.all(np.isfinite(q))
            and np.all(np.isfinite(v))
            and np.all(np.abs(q) <= DIVERGENCE_LIMIT)
            and np.all(np.abs(v) <= DIVERGENCE_LIMIT)
        )


def run_episode(env: Go1TrotEnv, act, seed: int) -> dict:
    """One episode from `env.reset(seed=seed)` with da = act(obs); its `go1_episode` summary."""
    obs, _ = env.reset(seed=seed)
    while True:
        obs, _, terminated, truncated, info = env.step(act(obs))
        if terminated or truncated:
            return info["go1_episode"]


def table_stats(episodes: list[dict]) -> dict:
    """Table I statistics as `actor prior` and `actor eval` print them (population std)."""
    n = len(episodes)
    ret = np.array([e["return"] for e in episodes])
    vel = np.array([e["mean_forward_velocity"] for e in episodes])
    return {
        "episodes": n,
        "mean_return": float(ret.mean()),
        "std_return": float(ret.std()),
        "mean_forward_velocity": float(vel.mean()),
        "std_forward_velocity": float(vel.std()),
        "fall_rate": sum(bool(e["fell"]) for e in episodes) / max(n, 1),
    }
