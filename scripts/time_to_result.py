#!/usr/bin/env python3
"""Wall-clock time from `learner train` start to a checkpoint that evaluates well.

For each seed: train CONFIG with snapshots every K iterations, timing the process from its
start; then evaluate the snapshots in order (from the first whose 20-episode training return
reaches --screen-return) with `actor eval` (mean action, --episodes episodes from seed
--eval-seed) until one reaches --target return with no falls. Its time is the snapshot file's
modification time minus the moment `learner train` was started: the learner's start-up, the
actors' start-up and every iteration up to that checkpoint, as a user waits for it.

    scripts/time_to_result.py --config configs/residual_trpo_2core.toml --seeds 1 2 3 \
        [--iterations N] [--snapshot-every K] [--episodes 100] [--target 2300] \
        [--runs-dir runs/time_to_result] [--out FILE.json] [--extra "--actors 2"]

Prints one line per seed and a JSON summary (also written to --out). Training runs are
skipped when their directory already holds a finished run with the same command line, so an
interrupted sweep continues where it stopped.
"""
import argparse
import csv
import json
import os
import shlex
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def run_json(cmd):
    """Run `cmd`, return the JSON object on its last stdout line."""
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def train(args, seed, run_dir):
    """Train one seed (unless already done with the same command); return its record."""
    record_path = run_dir / "time_to_result_train.json"
    cmd = [
        str(args.bin_dir / "learner"), "train", "--config", str(args.config),
        "--seed", str(seed), "--iterations", str(args.iterations),
        "--run-dir", str(run_dir), "--snapshot-every", str(args.snapshot_every),
        "--progress-every", "10",
    ] + shlex.split(args.extra)
    if record_path.exists():
        rec = json.loads(record_path.read_text())
        if rec.get("cmd") == cmd:
            return rec
    if run_dir.exists():
        subprocess.run(["rm", "-rf", str(run_dir)], check=True)
    start = time.time()
    summary = run_json(cmd)
    rec = {"cmd": cmd, "start_epoch_s": start, "process_s": time.time() - start,
           "summary": summary}
    record_path.write_text(json.dumps(rec))
    return rec


def training_returns(run_dir):
    """iteration -> (env_steps, 20-episode training return) from metrics.csv."""
    rows = {}
    with open(run_dir / "metrics.csv") as f:
        for r in csv.DictReader(f):
            ret = r.get("mean_return", "")
            rows[int(r["iteration"])] = (int(r["env_steps"]), float(ret) if ret else float("nan"))
    return rows


def evaluate(args, ckpt):
    return run_json([
        str(args.bin_dir / "actor"), "eval", "--checkpoint", str(ckpt),
        "--episodes", str(args.episodes), "--seed", str(args.eval_seed),
    ])


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", type=Path, required=True)
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--iterations", type=int, default=600)
    p.add_argument("--snapshot-every", type=int, default=20)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--eval-seed", type=int, default=100000)
    p.add_argument("--target", type=float, default=2300.0)
    p.add_argument("--screen-return", type=float, default=2000.0,
                   help="evaluate snapshots from the first whose training return reaches this")
    p.add_argument("--runs-dir", type=Path, default=ROOT / "runs" / "time_to_result")
    p.add_argument("--bin-dir", type=Path, default=ROOT / "target" / "release")
    p.add_argument("--extra", default="", help="more `learner train` arguments")
    p.add_argument("--out", type=Path)
    args = p.parse_args()
    name = args.config.stem
    results = []
    for seed in args.seeds:
        run_dir = args.runs_dir / f"{name}_seed{seed}"
        rec = train(args, seed, run_dir)
        rows = training_returns(run_dir)
        snaps = sorted((run_dir / "snapshots").glob("iter_*.ckpt"))
        found = None
        evaluated = []
        for snap in snaps:
            it = int(snap.stem.split("_")[1])
            steps, ret = rows.get(it, (None, float("nan")))
            if not ret >= args.screen_return:
                continue
            ev = evaluate(args, snap)
            t = snap.stat().st_mtime - rec["start_epoch_s"]
            e = {"iteration": it, "env_steps": steps, "seconds": t,
                 "training_return": ret, "eval_return": ev["mean_return"],
                 "eval_fall_rate": ev["fall_rate"],
                 "eval_velocity": ev["mean_forward_velocity"]}
            evaluated.append(e)
            if ev["mean_return"] >= args.target and ev["fall_rate"] == 0.0:
                found = e
                break
        res = {"seed": seed, "reached": found, "evaluated": evaluated,
               "train_process_s": rec["process_s"],
               "final_env_steps": rec["summary"]["env_steps"]}
        results.append(res)
        if found:
            print(f"seed {seed}: {found['seconds']:.1f} s, {found['env_steps']} env steps, "
                  f"iteration {found['iteration']}: eval {found['eval_return']:.1f} at "
                  f"{found['eval_velocity']:.2f} m/s, no falls", flush=True)
        else:
            print(f"seed {seed}: did not reach {args.target} with no falls in "
                  f"{rec['summary']['env_steps']} env steps", flush=True)
    reached = [r["reached"] for r in results if r["reached"]]
    secs = [r["seconds"] for r in reached]
    steps = [r["env_steps"] for r in reached]
    summary = {
        "config": str(args.config), "seeds": args.seeds, "target": args.target,
        "episodes": args.episodes, "extra": args.extra, "cores": os.cpu_count(),
        "reached": len(reached),
        "mean_seconds": statistics.mean(secs) if secs else None,
        "max_seconds": max(secs) if secs else None,
        "sem_seconds": statistics.stdev(secs) / len(secs) ** 0.5 if len(secs) > 1 else None,
        "mean_env_steps": statistics.mean(steps) if steps else None,
        "runs": results,
    }
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(summary, indent=1) + "\n")
    print(json.dumps({k: v for k, v in summary.items() if k != "runs"}))
    return 0 if len(reached) == len(results) else 1


if __name__ == "__main__":
    sys.exit(main())
