"""The prior alone (da = 0) in the Python environment, printed as `actor prior` prints it:
one JSON line with episodes, mean/std return, mean/std forward velocity, fall rate and env
steps per second. Episode k uses seed `--seed` + k.

    python scripts/reference/check_prior.py --config configs/residual_trpo.toml --episodes 4
    python scripts/reference/check_prior.py --config configs/residual_trpo.toml --episodes 1 --reset-noise 0

With `--reset-noise 0` the episode starts exactly in the home pose, so it is the same
trajectory as `actor prior` run on a config with `sim.reset_noise = 0` (which
`--write-config FILE` writes), and the two returns should agree to rounding.
"""

import argparse
import json
import pathlib
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from go1_env import Go1TrotEnv, load_config, run_episode, table_stats  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", required=True)
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--reset-noise", type=float, help="override sim.reset_noise")
    ap.add_argument("--write-config", help="also write the config with the override as TOML here")
    args = ap.parse_args()
    cfg = load_config(args.config)
    if args.reset_noise is not None:
        cfg["sim"]["reset_noise"] = args.reset_noise
        if args.write_config:
            text = pathlib.Path(args.config).read_text()
            lines = [
                f"reset_noise = {args.reset_noise!r}" if line.split("=")[0].strip() == "reset_noise" else line
                for line in text.splitlines()
            ]
            if not any(line.split("=")[0].strip() == "reset_noise" for line in text.splitlines()):
                raise SystemExit(f"{args.config}: no `reset_noise = ...` line to override")
            pathlib.Path(args.write_config).write_text("\n".join(lines) + "\n")
    env = Go1TrotEnv(cfg)
    zero = np.zeros(12)
    t0 = time.perf_counter()
    eps = [run_episode(env, lambda _obs: zero, args.seed + k) for k in range(args.episodes)]
    secs = time.perf_counter() - t0
    stats = table_stats(eps)
    stats["env_steps_per_sec"] = sum(e["length"] for e in eps) / secs
    print(json.dumps(stats))


if __name__ == "__main__":
    main()
