"""sb3-contrib's TRPO on our Go1 task (go1_env.py), for a side-by-side comparison with
`learner train`.

    python scripts/reference/train_sb3.py --config configs/residual_trpo.toml --seed 1 \
        --total-steps 300000 --run-dir runs/reference/sb3_s1

Hyperparameters: the paper's, read from the config (trpo.max_kl -> target_kl, gamma,
lambda -> gae_lambda, cg_iterations -> cg_max_steps, cg_damping, line_search_steps ->
line_search_max_iter, trpo.batch_steps = n_envs x n_steps, value.learning_rate,
policy.hidden / value.hidden with ReLU, policy.init_log_std -> log_std_init, obs_norm.clip ->
VecNormalize's clip_obs); everything else is sb3's default: 10 critic epochs of minibatch
128, line-search shrink factor 0.8, no Fisher subsampling, orthogonal initialization,
advantage normalization. 2 environments in a DummyVecEnv, observations normalized by
VecNormalize (rewards not). `--critic config` fits the critic with the config's value.epochs and
value.minibatch instead (the same critic on both sides).

The run directory gets, one row per update, a `metrics.csv` with the column names of
learner/src/metrics.rs (so `learner plot --runs DIR...` draws it next to our runs):

- iteration, env_steps, wall_time_s (since the start of this script's training setup),
  steps_per_sec (this update's steps over its collection + update time), episodes (finished
  in this update), batch_steps, collect_s, update_s;
- mean_return, mean_forward_velocity, fall_rate: over the last 20 finished episodes, each
  with its own return, mean forward velocity and fall flag (empty before the first one);
- kl: the KL of the accepted step (0 when the line search failed; sb3 measures
  KL(new || old), we KL(old || new)); surrogate_improvement: the surrogate after the accepted
  step minus before (the objective before is 0 with normalized advantages; 0 when rejected);
  line_search_steps: line-search iterations tried (counted by wrapping sb3-contrib's
  kl_divergence, which it calls once per iteration plus once before); step_accepted;
  value_loss: the MSE of the value function on the whole batch after its fit; entropy of
  the Gaussian policy after the step; explained_variance of the returns by the values the
  batch was collected with.

At the end: `model.zip` and `vecnormalize.pkl` (the trained policy and its observation
statistics), `eval.json` (an evaluation of the final policy: `--eval-episodes` episodes,
seeds `--eval-seed` + k, the mean action; Table I statistics as `actor eval` prints them)
and `run_info.json` (versions, settings, timings). The last line on stdout is a JSON
summary; progress goes to stderr.
"""

from __future__ import annotations

import argparse
import collections
import csv
import json
import math
import pathlib
import platform
import sys
import time
import warnings

import numpy as np
import torch as th
from torch import nn

import sb3_contrib
import sb3_contrib.trpo.trpo as sb3_trpo_module
import stable_baselines3
from sb3_contrib import TRPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from go1_env import Go1TrotEnv, load_config, table_stats  # noqa: E402

# Our metrics.csv columns that sb3 can fill, in the order of learner/src/metrics.rs.
COLUMNS = [
    "iteration",
    "env_steps",
    "wall_time_s",
    "steps_per_sec",
    "episodes",
    "mean_return",
    "mean_forward_velocity",
    "fall_rate",
    "kl",
    "surrogate_improvement",
    "line_search_steps",
    "step_accepted",
    "value_loss",
    "entropy",
    "explained_variance",
    "batch_steps",
    "collect_s",
    "update_s",
]
# Finished episodes behind mean_return, mean_forward_velocity and fall_rate (as ours).
EPISODE_WINDOW = 20

# sb3-contrib's TRPO calls kl_divergence once before its line search and once per
# line-search iteration: counting the calls gives the iterations tried. The wrapper returns
# what the original returns.
_kl_calls = [0]
_sb3_kl_divergence = sb3_trpo_module.kl_divergence


def _counting_kl_divergence(*args, **kwargs):
    _kl_calls[0] += 1
    return _sb3_kl_divergence(*args, **kwargs)


sb3_trpo_module.kl_divergence = _counting_kl_divergence


class DeferredObsStats(RunningMeanStd):
    """VecNormalize's obs_rms with our learner's timing (ablation `--obs-norm-update
    per-batch`): normalization reads statistics frozen for the whole rollout, `update` only
    collects the raw observations, and `merge` folds them in at the rollout's end. Before the
    first merge they are mean 0, variance 1 (raw observations, clipped), as ours are before
    the first batch."""

    def __init__(self, shape):
        super().__init__(shape=shape)
        self.pending = []

    def update(self, x):
        self.pending.append(np.array(x, dtype=np.float64))

    def merge(self):
        if self.pending:
            super().update(np.concatenate(self.pending))
            self.pending = []


class EpisodeWindow(BaseCallback):
    """Collects the `go1_episode` summaries the environments attach to an episode's last step."""

    def __init__(self):
        super().__init__()
        self.recent = collections.deque(maxlen=EPISODE_WINDOW)
        self.finished_in_update = 0
        self.finished_total = 0

    def _on_rollout_end(self) -> None:
        # per-batch normalizer timing: the rollout's statistics join after it (ours)
        stats = getattr(self.training_env, "obs_rms", None)
        if isinstance(stats, DeferredObsStats):
            stats.merge()

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            ep = info.get("go1_episode")
            if ep is not None:
                self.recent.append(ep)
                self.finished_in_update += 1
                self.finished_total += 1
        return True

    def window(self):
        n = len(self.recent)
        if n == 0:
            return None, None, None
        return (
            sum(e["return"] for e in self.recent) / n,
            sum(e["mean_forward_velocity"] for e in self.recent) / n,
            sum(bool(e["fell"]) for e in self.recent) / n,
        )


class MetricsRecorder:
    """Writes one metrics.csv row per update of a MeasuredTRPO (kept apart from the model so
    that saving the model does not try to pickle an open file)."""

    def __init__(self, path: pathlib.Path, episodes: EpisodeWindow, t_start: float):
        self.file = open(path, "w", newline="")
        self.csv = csv.writer(self.file)
        self.csv.writerow(COLUMNS)
        self.file.flush()
        self.episodes = episodes
        self.t_start = t_start
        self.iteration = 0
        self.collect_start = t_start
        self.collect_s = 0.0
        self.last_progress = 0.0
        self.last_row: dict = {}

    def write(self, row: dict) -> None:
        self.csv.writerow([row[c] for c in COLUMNS])
        self.file.flush()
        self.last_row = row

    def close(self) -> None:
        self.file.close()


class MeasuredTRPO(TRPO):
    """sb3-contrib's TRPO unchanged, with a metrics.csv row written after every update
    (when a `recorder` is attached)."""

    recorder: MetricsRecorder | None = None

    def collect_rollouts(self, *args, **kwargs):
        rec = self.recorder
        if rec is None:
            return super().collect_rollouts(*args, **kwargs)
        rec.collect_start = time.perf_counter()
        rec.episodes.finished_in_update = 0
        keep_going = super().collect_rollouts(*args, **kwargs)
        rec.collect_s = time.perf_counter() - rec.collect_start
        return keep_going

    def train(self) -> None:
        rec = self.recorder
        if rec is None:
            return super().train()
        t0 = time.perf_counter()
        _kl_calls[0] = 0
        super().train()
        line_search_steps = _kl_calls[0] - 1
        values = self.logger.name_to_value
        buf = self.rollout_buffer
        with th.no_grad():
            obs = th.as_tensor(buf.observations.reshape(-1, *self.observation_space.shape), device=self.device)
            v = self.policy.predict_values(obs).flatten().cpu().numpy()
        value_loss = float(np.mean((v - buf.returns.flatten()) ** 2))
        log_std = self.policy.log_std.detach().cpu().numpy()
        entropy = float(np.sum(log_std + 0.5 * math.log(2.0 * math.pi * math.e)))
        accepted = float(values["train/is_line_search_success"]) >= 1.0
        now = time.perf_counter()
        update_s = now - t0
        batch = buf.buffer_size * buf.n_envs
        rec.iteration += 1
        ret, vel, fall = rec.episodes.window()
        row = {
            "iteration": rec.iteration,
            "env_steps": self.num_timesteps,
            "wall_time_s": f"{now - rec.t_start:.3f}",
            "steps_per_sec": f"{batch / (now - rec.collect_start):.1f}",
            "episodes": rec.episodes.finished_in_update,
            "mean_return": "" if ret is None else repr(ret),
            "mean_forward_velocity": "" if vel is None else repr(vel),
            "fall_rate": "" if fall is None else repr(fall),
            "kl": repr(float(values["train/kl_divergence_loss"])),
            "surrogate_improvement": repr(float(values["train/policy_objective"]) if accepted else 0.0),
            "line_search_steps": line_search_steps,
            "step_accepted": int(accepted),
            "value_loss": repr(value_loss),
            "entropy": repr(entropy),
            "explained_variance": repr(float(values["train/explained_variance"])),
            "batch_steps": batch,
            "collect_s": f"{rec.collect_s:.4f}",
            "update_s": f"{update_s:.4f}",
        }
        rec.write(row)
        if now - rec.last_progress >= 30.0:
            rec.last_progress = now
            print(
                f"sb3 iter {rec.iteration} steps {self.num_timesteps} "
                f"return {row['mean_return'][:7] or '-'} v {row['mean_forward_velocity'][:6] or '-'} "
                f"falls {row['fall_rate'][:4] or '-'} kl {float(row['kl']):.4f} ls {line_search_steps} "
                f"{row['steps_per_sec']} steps/s",
                file=sys.stderr,
                flush=True,
            )


def make_model(
    cfg: dict,
    config_path: str,
    seed: int,
    n_envs: int,
    device: str,
    obs_norm_update: str = "per-step",
    critic: str = "sb3",
):
    t, pol, val = cfg["trpo"], cfg["policy"], cfg["value"]
    if t["batch_steps"] % n_envs:
        raise SystemExit(f"trpo.batch_steps {t['batch_steps']} is not a multiple of {n_envs} envs")
    venv = DummyVecEnv([lambda: Go1TrotEnv(config_path) for _ in range(n_envs)])
    venv = VecNormalize(
        venv,
        norm_obs=bool(cfg["obs_norm"]["enabled"]),
        norm_reward=False,
        clip_obs=float(cfg["obs_norm"]["clip"]),
        gamma=t["gamma"],
    )
    if obs_norm_update == "per-batch":
        venv.obs_rms = DeferredObsStats(venv.obs_rms.mean.shape)
    # sb3-contrib's default critic (10 epochs of minibatch 128) or the config's value.epochs and
    # value.minibatch (an ablation: the same critic fit on both sides).
    critic_epochs, critic_minibatch = (10, 128) if critic == "sb3" else (val["epochs"], val["minibatch"])
    with warnings.catch_warnings():
        # 800 steps in minibatches of 128 leave one of 32 per epoch: sb3's default, intended.
        warnings.filterwarnings("ignore", message=".*mini-batch size.*")
        model = MeasuredTRPO(
            "MlpPolicy",
            venv,
            learning_rate=val["learning_rate"],
            n_steps=t["batch_steps"] // n_envs,
            batch_size=critic_minibatch,
            gamma=t["gamma"],
            gae_lambda=t["lambda"],
            cg_max_steps=t["cg_iterations"],
            cg_damping=t["cg_damping"],
            line_search_shrinking_factor=0.8,
            line_search_max_iter=t["line_search_steps"],
            n_critic_updates=critic_epochs,
            normalize_advantage=bool(t["normalize_advantages"]),
            target_kl=t["max_kl"],
            sub_sampling_factor=1,
            policy_kwargs=dict(
                net_arch=dict(pi=list(pol["hidden"]), vf=list(val["hidden"])),
                activation_fn=nn.ReLU,
                log_std_init=float(pol["init_log_std"]),
            ),
            seed=seed,
            device=device,
            verbose=0,
        )
    return model, venv


# Episodes an evaluation steps side by side (one batched policy call per step for all).
EVAL_BATCH = 10


def evaluate(model, obs_rms_env: VecNormalize, config_path: str, episodes: int, seed: int) -> dict:
    """Episodes k = 0..episodes-1, each from env.reset(seed=seed + k), with the policy's mean
    action (clipped to the action box, as in training); EVAL_BATCH of them step side by side."""
    obs_rms_env.training = False
    envs = [Go1TrotEnv(config_path) for _ in range(min(EVAL_BATCH, episodes))]
    results: list[dict | None] = [None] * episodes
    active: dict[int, tuple[int, np.ndarray]] = {}  # env index -> (episode, observation)
    next_episode = 0
    t0 = time.perf_counter()

    def start(i: int) -> None:
        nonlocal next_episode
        if next_episode < episodes:
            obs, _ = envs[i].reset(seed=seed + next_episode)
            active[i] = (next_episode, obs)
            next_episode += 1
        else:
            active.pop(i, None)

    for i in range(len(envs)):
        start(i)
    while active:
        idx = sorted(active)
        obs = np.stack([active[i][1] for i in idx])
        actions, _ = model.predict(obs_rms_env.normalize_obs(obs), deterministic=True)
        for i, a in zip(idx, actions):
            k = active[i][0]
            obs_i, _, terminated, truncated, info = envs[i].step(a)
            if terminated or truncated:
                results[k] = info["go1_episode"]
                start(i)
            else:
                active[i] = (k, obs_i)
    secs = time.perf_counter() - t0
    eps = [e for e in results if e is not None]
    report = table_stats(eps)
    steps = sum(e["length"] for e in eps)
    report.update(
        seed=seed,
        policy="sb3_trpo_mean_action",
        env_steps=steps,
        env_steps_per_sec=steps / secs,
        eval_s=secs,
    )
    return report


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default="configs/residual_trpo.toml")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--total-steps", type=int, default=300_000)
    ap.add_argument("--run-dir", required=True)
    ap.add_argument("--n-envs", type=int, default=2)
    ap.add_argument("--eval-episodes", type=int, default=100, help="0: no evaluation")
    ap.add_argument("--eval-seed", type=int, default=100_000)
    ap.add_argument("--eval-only", action="store_true", help="evaluate RUN_DIR/model.zip again")
    ap.add_argument(
        "--torch-threads",
        type=int,
        default=1,
        help="torch threads (default 1; 0: torch's own choice, one per core)",
    )
    ap.add_argument("--device", default="cpu")
    ap.add_argument(
        "--obs-norm-update",
        choices=["per-step", "per-batch"],
        default="per-step",
        help="when the observation statistics change: VecNormalize's own per-step update "
        "(default) or ours, frozen during a rollout and merged after it (an ablation)",
    )
    ap.add_argument(
        "--critic",
        choices=["sb3", "config"],
        default="sb3",
        help="the critic's fit: sb3-contrib's default 10 epochs of minibatch 128 (default) or "
        "the config's value.epochs x value.minibatch (an ablation)",
    )
    args = ap.parse_args()
    # One thread by default: the batches are small, and torch's one thread per core spins
    # against the environment stepping and any other load (on the 2-core VM, under load, an
    # update took 2.5-13 s with 2 threads and 0.3 s with 1).
    if args.torch_threads > 0:
        th.set_num_threads(args.torch_threads)
    run_dir = pathlib.Path(args.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    cfg = load_config(args.config)

    if args.eval_only:
        model = TRPO.load(run_dir / "model.zip", device=args.device)
        venv = DummyVecEnv([lambda: Go1TrotEnv(args.config)])
        norm = VecNormalize.load(str(run_dir / "vecnormalize.pkl"), venv)
        report = evaluate(model, norm, args.config, args.eval_episodes, args.eval_seed)
        (run_dir / "eval.json").write_text(json.dumps(report) + "\n")
        print(json.dumps(report))
        return

    t_start = time.perf_counter()
    model, venv = make_model(cfg, args.config, args.seed, args.n_envs, args.device, args.obs_norm_update, args.critic)
    episodes = EpisodeWindow()
    model.recorder = MetricsRecorder(run_dir / "metrics.csv", episodes, t_start)
    print(
        f"sb3 TRPO: {args.config}, seed {args.seed}, {args.total_steps} steps, "
        f"{args.n_envs} envs x {model.n_steps} steps, torch threads {th.get_num_threads()}",
        file=sys.stderr,
        flush=True,
    )
    model.learn(total_timesteps=args.total_steps, callback=episodes, log_interval=1)
    model.recorder.close()
    train_s = time.perf_counter() - t_start
    last_row = model.recorder.last_row
    model.save(run_dir / "model.zip", exclude=["recorder"])
    if isinstance(venv.obs_rms, DeferredObsStats):
        venv.obs_rms.merge()
        plain = RunningMeanStd(shape=venv.obs_rms.mean.shape)
        plain.mean, plain.var, plain.count = venv.obs_rms.mean, venv.obs_rms.var, venv.obs_rms.count
        venv.obs_rms = plain
    venv.save(str(run_dir / "vecnormalize.pkl"))

    summary = {
        "iterations": last_row.get("iteration"),
        "env_steps": model.num_timesteps,
        "wall_time_s": train_s,
        "env_steps_per_sec": model.num_timesteps / train_s,
        "episodes": episodes.finished_total,
        "mean_return": last_row.get("mean_return"),
        "mean_forward_velocity": last_row.get("mean_forward_velocity"),
        "fall_rate": last_row.get("fall_rate"),
    }
    for k in ("mean_return", "mean_forward_velocity", "fall_rate"):
        summary[k] = float(summary[k]) if summary[k] else None
    info = {
        "config": args.config,
        "seed": args.seed,
        "total_steps": args.total_steps,
        "n_envs": args.n_envs,
        "obs_norm_update": args.obs_norm_update,
        "critic": args.critic,
        "n_steps": model.n_steps,
        "torch_threads": th.get_num_threads(),
        "device": args.device,
        "hyperparameters": {
            "target_kl": model.target_kl,
            "gamma": model.gamma,
            "gae_lambda": model.gae_lambda,
            "cg_max_steps": model.cg_max_steps,
            "cg_damping": model.cg_damping,
            "line_search_max_iter": model.line_search_max_iter,
            "line_search_shrinking_factor": model.line_search_shrinking_factor,
            "n_critic_updates": model.n_critic_updates,
            "batch_size": model.batch_size,
            "learning_rate": cfg["value"]["learning_rate"],
            "net_arch": {"pi": cfg["policy"]["hidden"], "vf": cfg["value"]["hidden"]},
            "activation_fn": "ReLU",
            "log_std_init": cfg["policy"]["init_log_std"],
            "clip_obs": cfg["obs_norm"]["clip"],
        },
        "versions": {
            "python": platform.python_version(),
            "sb3_contrib": sb3_contrib.__version__,
            "stable_baselines3": stable_baselines3.__version__,
            "torch": th.__version__,
            "mujoco": __import__("mujoco").__version__,
            "gymnasium": __import__("gymnasium").__version__,
            "numpy": np.__version__,
        },
        "train_summary": summary,
    }
    if args.eval_episodes > 0:
        print(f"sb3 TRPO: evaluating {args.eval_episodes} episodes", file=sys.stderr, flush=True)
        report = evaluate(model, venv, args.config, args.eval_episodes, args.eval_seed)
        (run_dir / "eval.json").write_text(json.dumps(report) + "\n")
        summary["eval"] = report
    (run_dir / "run_info.json").write_text(json.dumps(info, indent=2) + "\n")
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
