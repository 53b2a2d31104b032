#!/usr/bin/env python3
"""One change at a time, on several seeds: training return against env steps.

Each VARIANT is NAME or NAME:section.key=value[,section.key=value...] applied to CONFIG
(a value may be a list: value.hidden=[64,64])
(a line-based edit of the TOML text, so comments survive; the edited config is saved in
each run directory by `learner train`). Every variant trains every seed with the same
command line, and the script prints, per variant, the mean training return (the
learner's `mean_return`: the last 20 finished episodes) at the --at env-step marks with
its standard error over seeds, and the env steps to a training return of --reach.

    scripts/ablation.py --config configs/residual_trpo_scale.toml --seeds 1 2 3 4 5 6 \
        --iterations 375 base fisher4:trpo.fisher_subsample=4 \
        [--at 100000 200000 300000] [--reach 2200] [--runs-dir runs/ablation] \
        [--extra "--actors 2 --threads 1"] [--out FILE.json]

Learning curves against env steps do not depend on the machine's load: a run is
deterministic for its seed, actor count and thread count (metrics.csv's `reproducible`
column says when it stopped being so, and the script reports such runs). Runs whose
directory already holds a finished run of the same command line are not repeated, so an
interrupted sweep continues where it stopped.
"""
import argparse
import csv
import json
import math
import re
import shlex
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def edit_toml(text, section, key, value):
    """Set `key = value` in [section] of TOML `text`, keeping the rest and its comments."""
    lines = text.splitlines()
    start = None
    for i, line in enumerate(lines):
        if line.strip() == f"[{section}]":
            start = i
            break
    if start is None:
        return text.rstrip("\n") + f"\n\n[{section}]\n{key} = {value}\n"
    end = len(lines)
    for i in range(start + 1, len(lines)):
        if lines[i].lstrip().startswith("["):
            end = i
            break
    for i in range(start + 1, end):
        head = lines[i].split("=", 1)[0].strip()
        if "=" in lines[i] and head == key:
            lines[i] = f"{key} = {value}  # ablation"
            return "\n".join(lines) + "\n"
    lines.insert(start + 1, f"{key} = {value}  # ablation")
    return "\n".join(lines) + "\n"


def variant_config(base_text, spec):
    """(name, config text) of a NAME[:section.key=value,...] spec."""
    name, _, edits = spec.partition(":")
    text = base_text
    # commas inside brackets belong to a value (value.hidden=[64,64])
    for edit in filter(None, re.split(r",(?![^\[]*\])", edits)):
        path, _, value = edit.partition("=")
        section, _, key = path.rpartition(".")
        if not section or not value:
            sys.exit(f"ablation: bad edit {edit!r} in {spec!r} (want section.key=value)")
        text = edit_toml(text, section, key, value)
    return name, text


def train(args, name, text, seed):
    """Train one seed of one variant unless done with the same command; return its rows."""
    run_dir = args.runs_dir / name / f"seed{seed}"
    run_dir.mkdir(parents=True, exist_ok=True)
    config = run_dir / "variant.toml"
    cmd = [
        str(args.bin_dir / "learner"), "train", "--config", str(config),
        "--seed", str(seed), "--iterations", str(args.iterations),
        "--run-dir", str(run_dir / "run"), "--progress-every", "60",
    ] + shlex.split(args.extra)
    record = run_dir / "ablation_run.json"
    if not (record.exists() and json.loads(record.read_text()).get("cmd") == cmd
            and config.exists() and config.read_text() == text):
        config.write_text(text)
        subprocess.run(["rm", "-rf", str(run_dir / "run")], check=True)
        print(f"== {name} seed {seed}", file=sys.stderr, flush=True)
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        record.write_text(json.dumps({"cmd": cmd}))
    with open(run_dir / "run" / "metrics.csv") as f:
        return list(csv.DictReader(f))


def at_steps(rows, steps):
    """Training return of the first row at or past `steps` env steps (None if short)."""
    for r in rows:
        if int(r["env_steps"]) >= steps and r["mean_return"]:
            return float(r["mean_return"])
    return None


def steps_to(rows, target):
    """Env steps of the first row whose training return reaches `target` (None if never)."""
    for r in rows:
        # empty until the run's first episode ends
        if r["mean_return"] and float(r["mean_return"]) >= target:
            return int(r["env_steps"])
    return None


def mean_sem(xs):
    xs = [x for x in xs if x is not None]
    if not xs:
        return None, None, 0
    sem = statistics.stdev(xs) / math.sqrt(len(xs)) if len(xs) > 1 else None
    return statistics.fmean(xs), sem, len(xs)


def fmt(m, s):
    if m is None:
        return "—"
    return f"{m:.0f}" + (f" ± {s:.0f}" if s is not None else "")


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("variants", nargs="+", help="NAME[:section.key=value,...]")
    p.add_argument("--config", type=Path, required=True)
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5, 6])
    p.add_argument("--iterations", type=int, required=True)
    p.add_argument("--at", type=int, nargs="+", default=[100_000, 200_000, 300_000])
    p.add_argument("--reach", type=float, default=2200.0)
    p.add_argument("--runs-dir", type=Path, default=ROOT / "runs" / "ablation")
    p.add_argument("--bin-dir", type=Path, default=ROOT / "target" / "release")
    p.add_argument("--extra", default="--actors 2 --threads 1")
    p.add_argument("--out", type=Path)
    args = p.parse_args()
    base_text = args.config.read_text()
    summary = {"config": str(args.config), "seeds": args.seeds, "iterations": args.iterations,
               "extra": args.extra, "reach": args.reach, "variants": []}
    for spec in args.variants:
        name, text = variant_config(base_text, spec)
        per_seed = {}
        for seed in args.seeds:
            rows = train(args, name, text, seed)
            per_seed[seed] = {
                "at": {str(s): at_steps(rows, s) for s in args.at},
                "steps_to_reach": steps_to(rows, args.reach),
                "reproducible": all(r.get("reproducible", "1") == "1" for r in rows),
                "wall_time_s": float(rows[-1]["wall_time_s"]),
            }
        row = {"name": name, "spec": spec, "per_seed": per_seed, "at": {}}
        for s in args.at:
            m, e, n = mean_sem([v["at"][str(s)] for v in per_seed.values()])
            row["at"][str(s)] = {"mean": m, "sem": e, "n": n}
        reached = [v["steps_to_reach"] for v in per_seed.values()]
        m, e, n = mean_sem(reached)
        row["steps_to_reach"] = {"mean": m, "sem": e, "reached": n}
        summary["variants"].append(row)
        marks = " | ".join(fmt(row["at"][str(s)]["mean"], row["at"][str(s)]["sem"])
                           for s in args.at)
        unrep = [s for s, v in per_seed.items() if not v["reproducible"]]
        print(f"{name}: {marks} | to {args.reach:.0f}: {fmt(m, e)} steps "
              f"({n}/{len(args.seeds)} reached)"
              + (f" | not reproducible: seeds {unrep}" if unrep else ""), flush=True)
    if args.out:
        args.out.write_text(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
