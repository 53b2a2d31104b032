#!/usr/bin/env python3
"""Tune the velocity-conditioned prior's gains open-loop (Δa = 0) over the command grid.

For each setting NAME:key=value,... (keys of `[prior.gains]`: stride, pitch, lateral, turn,
frequency, stride_phase, reverse, turn_swing; stride_phase may be written as an expression in
psi_thigh, psi_calf and pi), write CONFIG with its `[prior.gains]` replaced, run

    actor eval --prior-only --config C --command-grid --grid-episodes E --grid-seconds S

and report the grid's mean |v_cmd − v| and |ω_cmd − ω|, the falls, and how the measured
velocities follow the commands: the least-squares slope of measured against commanded v_x,
v_y and ω_z over the 36 commands (1: the prior moves as commanded, 0: it ignores them), and
the mean measured v_x at each commanded v_x and ω_z at each commanded ω_z.

    scripts/tune_prior.py --config configs/residual_trpo_commanded.toml \
        base: quad:stride=0.3,stride_phase=psi_calf+pi/2 [--out FILE.json]

A setting with no keys (`base:`) keeps the config's gains.
"""
import argparse
import json
import math
import re
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
KEYS = ["stride", "pitch", "lateral", "turn", "frequency", "stride_phase", "reverse", "turn_swing"]


def slope(xs, ys):
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    sxx = sum((x - mx) ** 2 for x in xs)
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sxx if sxx else float("nan")


def by_command(rows, key, measured):
    """{commanded value: mean of `measured` over the grid's rows with that value of `key`}."""
    values = sorted({r[key] for r in rows})
    return {str(v): sum(r[measured] for r in rows if r[key] == v)
            / sum(1 for r in rows if r[key] == v) for v in values}


def with_gains(text, gains):
    """CONFIG's text with its [prior.gains] table replaced by `gains`."""
    body = re.sub(r"(?ms)^\[prior\.gains\]\n.*?(?=^\[)", "", text)
    table = "[prior.gains]\n" + "".join(f"{k} = {v!r}\n" for k, v in gains.items()) + "\n"
    # the table goes right after [prior]'s own keys, before the next table
    m = re.search(r"(?ms)^\[prior\]\n.*?(?=^\[)", body)
    if not m:
        sys.exit("tune_prior: the config has no [prior] table followed by another table")
    return body[: m.end()] + table + body[m.end():]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", required=True)
    ap.add_argument("--bin-dir", default=str(ROOT / "target" / "release"))
    ap.add_argument("--grid-episodes", type=int, default=1)
    ap.add_argument("--grid-seconds", type=float, default=10.0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--work-dir", default=str(ROOT / "runs" / "tune_prior"))
    ap.add_argument("--out")
    ap.add_argument("settings", nargs="+", help="NAME:key=value,... (keys of [prior.gains])")
    args = ap.parse_args()

    text = Path(args.config).read_text()
    cfg = tomllib.loads(text)
    prior = cfg["prior"]
    env = {"psi_thigh": prior["psi_thigh"], "psi_calf": prior["psi_calf"], "pi": math.pi}
    work = Path(args.work_dir)
    work.mkdir(parents=True, exist_ok=True)
    results = []
    print(f"{'setting':<28} {'|v err|':>8} {'|wz err|':>8} {'falls':>6} "
          f"{'dvx':>6} {'dvy':>6} {'dwz':>6}", file=sys.stderr)
    for spec in args.settings:
        name, _, kvs = spec.partition(":")
        gains = dict(prior.get("gains", {}))
        for kv in filter(None, kvs.split(",")):
            k, _, v = kv.partition("=")
            if k not in KEYS:
                sys.exit(f"tune_prior: unknown gain {k!r} in {spec!r} (known: {', '.join(KEYS)})")
            gains[k] = float(eval(v, {"__builtins__": {}}, env))  # numbers and psi_*/pi only
        path = work / f"{name}.toml"
        path.write_text(with_gains(text, gains))
        out = subprocess.run(
            [str(Path(args.bin_dir) / "actor"), "eval", "--prior-only", "--config", str(path),
             "--command-grid", "--grid-episodes", str(args.grid_episodes),
             "--grid-seconds", str(args.grid_seconds), "--threads", str(args.threads)],
            check=True, capture_output=True, text=True).stdout
        grid = json.loads(out)
        rows = grid["rows"]
        rec = {
            "name": name,
            "gains": gains,
            "mean_v_error": grid["mean_v_error"],
            "mean_wz_error": grid["mean_wz_error"],
            "falls": grid["falls"],
            "episodes": grid["episodes"],
            # the mean measured v_x at each commanded v_x, and ω_z at each ω_z
            "vx_by_command": by_command(rows, "vx", "mean_vx"),
            "wz_by_command": by_command(rows, "wz", "mean_wz"),
            "slope_vx": slope([r["vx"] for r in rows], [r["mean_vx"] for r in rows]),
            "slope_vy": slope([r["vy"] for r in rows], [r["mean_vy"] for r in rows]),
            "slope_wz": slope([r["wz"] for r in rows], [r["mean_wz"] for r in rows]),
        }
        results.append(rec)
        print(f"{name:<28} {rec['mean_v_error']:8.3f} {rec['mean_wz_error']:8.3f} "
              f"{rec['falls']:>3}/{rec['episodes']:<2} {rec['slope_vx']:6.2f} "
              f"{rec['slope_vy']:6.2f} {rec['slope_wz']:6.2f}  v_x at "
              + " ".join(f"{k}: {v:+.2f}" for k, v in rec["vx_by_command"].items())
              + "; w_z at "
              + " ".join(f"{k}: {v:+.2f}" for k, v in rec["wz_by_command"].items()),
              file=sys.stderr)
    summary = {"config": args.config, "grid_episodes": args.grid_episodes,
               "grid_seconds": args.grid_seconds, "settings": results}
    if args.out:
        Path(args.out).write_text(json.dumps(summary, indent=1) + "\n")
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
