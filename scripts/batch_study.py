#!/usr/bin/env python3
"""The batch-size study: training return and 100-episode evaluations against env steps.

For each batch B of --batches and seed of --seeds: train CONFIG on 2 actors and 1 TRPO
thread with B/2 steps per actor for ceil(--max-steps / B) iterations, keeping a snapshot
every ceil(--snapshot-steps / B) iterations (about every 32k steps); then evaluate with
`actor eval` (mean action, --episodes episodes from seed --eval-seed, 1 thread):

- the checkpoints nearest to the --eval-steps marks (a snapshot, or the final
  checkpoint.ckpt where it is nearer);
- the screen: the snapshots in order from the first whose training return (metrics.csv
  `mean_return`, the last 20 episodes) reaches --screen-return, until one evaluates
  >= --target with no falls: its env steps are the run's steps to the target.

    scripts/batch_study.py [--batches 800 3200 12800] [--seeds 1 2 3] [--jobs 3] \
        [--max-steps 2000000] [--eval-steps 250000 500000 1000000 1500000 2000000] \
        [--episodes 100] [--runs-dir runs/batch_study_2m] [--bin-dir target/release] \
        [--out results/speed/batch_study/scale_2m.json] [--no-train] [--no-eval]

Learning curves against env steps are deterministic for a seed, actor count and thread
count (metrics.csv's `reproducible` column says when a run stopped being so), so --jobs
runs that many trainings (and their evaluations) side by side, all at the caller's
niceness. A training is skipped when its directory already holds a finished run of the
same command line, and every evaluation is cached in the run's evals.json (keyed by the
checkpoint's iteration), so an interrupted study continues where it stopped. A snapshot
interval that is not a multiple of the config's run.checkpoint_every (B = 12800: 3
iterations against 10) trains a copy of the config with run.checkpoint_every set to the
interval: checkpoints are only written more often, the learning is the same.

With --no-train nothing is trained: runs that did not finish (a study stopped early) are
reported with the env steps they reached and marked incomplete. --no-train
--unfinished-only beside a training instance evaluates the snapshots of runs still
training (the choice of checkpoints does not depend on when it runs). With --no-eval only
cached evaluations are used. --out FILE.json gets the per-run records and the per-batch
means with standard errors over seeds, FILE.md the table, and FILE/b<B>/seed<S>/ each
run's metrics.csv, evals.json and summary.json. Paths in them are relative to the
repository; RUNS stands for --runs-dir and BIN for --bin-dir.
"""
import argparse
import concurrent.futures
import csv
import json
import math
import os
import re
import shutil
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RECORD = "batch_study_train.json"
PRINT_LOCK = threading.Lock()


def say(msg):
    with PRINT_LOCK:
        print(time.strftime("%H:%M:%S ") + msg, flush=True)


class Scrub:
    """Replace the machine's absolute paths with RUNS, BIN or repository-relative ones."""

    def __init__(self, runs_dir, bin_dir):
        self.pairs = sorted([(str(runs_dir), "RUNS"), (str(bin_dir), "BIN"),
                             (str(ROOT) + "/", ""), (str(ROOT), ".")],
                            key=lambda p: -len(p[0]))

    def __call__(self, x):
        if isinstance(x, str):
            for a, b in self.pairs:
                x = x.replace(a, b)
            return x
        if isinstance(x, list):
            return [self(v) for v in x]
        if isinstance(x, dict):
            return {k: self(v) for k, v in x.items()}
        return x


def absolute_paths(x):
    """Strings in `x` that still look like absolute paths of this machine."""
    if isinstance(x, str):
        return re.findall(r"(?:/work|/tmp|/root|/home)/\S*", x)
    if isinstance(x, list):
        return [p for v in x for p in absolute_paths(v)]
    if isinstance(x, dict):
        return [p for v in x.values() for p in absolute_paths(v)]
    return []


def set_checkpoint_every(text, every):
    """The config text with run.checkpoint_every = `every` (the rest and comments kept)."""
    lines = text.splitlines()
    section = None
    for i, line in enumerate(lines):
        s = line.strip()
        if s.startswith("["):
            section = s
        elif section == "[run]" and s.split("=", 1)[0].strip() == "checkpoint_every":
            lines[i] = f"checkpoint_every = {every}  # batch_study.py: snapshot interval"
            return "\n".join(lines) + "\n"
    if "[run]" in (l.strip() for l in lines):
        i = [l.strip() for l in lines].index("[run]")
        lines.insert(i + 1, f"checkpoint_every = {every}  # batch_study.py: snapshot interval")
        return "\n".join(lines) + "\n"
    return text.rstrip("\n") + f"\n\n[run]\ncheckpoint_every = {every}\n"


def config_checkpoint_every(text):
    section = None
    for line in text.splitlines():
        s = line.split("#", 1)[0].strip()
        if s.startswith("["):
            section = s
        elif section == "[run]" and s.split("=", 1)[0].strip() == "checkpoint_every":
            return int(s.split("=", 1)[1])
    return 10  # the code's default


def last_json(path):
    """The JSON object on the last line of a file (None if there is none)."""
    try:
        lines = Path(path).read_text().strip().splitlines()
        return json.loads(lines[-1]) if lines else None
    except (OSError, ValueError):
        return None


class Run:
    def __init__(self, args, batch, seed):
        self.args, self.batch, self.seed = args, batch, seed
        self.dir = args.runs_dir / f"b{batch}" / f"seed{seed}"
        self.iterations = math.ceil(args.max_steps / batch)
        self.snapshot_every = math.ceil(args.snapshot_steps / batch)
        self.config = args.config
        self.config_edit = None
        if self.snapshot_every % args.checkpoint_every:
            self.config = args.runs_dir / f"b{batch}" / f"checkpoint_every{self.snapshot_every}.toml"
            self.config_edit = f"run.checkpoint_every = {self.snapshot_every}"
        self.cmd = [
            str(args.bin_dir / "learner"), "train", "--config", str(self.config),
            "--seed", str(seed), "--actors", str(args.actors), "--threads", str(args.threads),
            "--steps-per-actor", str(batch // args.actors),
            "--iterations", str(self.iterations), "--snapshot-every", str(self.snapshot_every),
            "--progress-every", "10", "--run-dir", str(self.dir),
        ]
        self.name = f"B={batch} seed {seed}"

    # -- training --------------------------------------------------------------------------
    def record(self):
        try:
            rec = json.loads((self.dir / RECORD).read_text())
        except (OSError, ValueError):
            return None
        return rec if rec.get("cmd") == self.cmd else None

    def train(self):
        if self.record():
            say(f"{self.name}: trained already")
            return
        if self.config_edit:
            self.config.parent.mkdir(parents=True, exist_ok=True)
            text = set_checkpoint_every(self.args.config_text, self.snapshot_every)
            if not self.config.exists() or self.config.read_text() != text:
                self.config.write_text(text)
        if self.dir.exists():
            shutil.rmtree(self.dir)
        self.dir.mkdir(parents=True)
        say(f"{self.name}: training {self.iterations} iterations, snapshots every "
            f"{self.snapshot_every}")
        start = time.time()
        with open(self.dir / "train.out", "w") as out, open(self.dir / "train.err", "w") as err:
            rc = subprocess.run(self.cmd, cwd=ROOT, stdout=out, stderr=err).returncode
        secs = time.time() - start
        summary = last_json(self.dir / "train.out")
        if rc != 0 or summary is None or summary.get("interrupted"):
            say(f"{self.name}: training FAILED (exit {rc}) after {secs:.0f} s; see "
                f"{self.dir}/train.err")
            return
        (self.dir / RECORD).write_text(json.dumps(
            {"cmd": self.cmd, "start_epoch_s": start, "process_s": secs, "summary": summary}))
        say(f"{self.name}: trained in {secs:.0f} s, training return "
            f"{summary['mean_return']:.1f}, actor restarts {summary['actor_restarts']}")

    # -- what the run holds ----------------------------------------------------------------
    def rows(self):
        """iteration -> (env_steps, training return or None, reproducible)."""
        rows = {}
        try:
            with open(self.dir / "metrics.csv") as f:
                for r in csv.DictReader(f):
                    ret = r.get("mean_return", "")
                    rows[int(r["iteration"])] = (int(r["env_steps"]),
                                                 float(ret) if ret else None,
                                                 r.get("reproducible", "1") == "1")
        except OSError:
            pass
        return rows

    def summary(self):
        rec = self.record()
        if rec:
            return rec["summary"]
        return last_json(self.dir / "train.out")  # an interrupted run's summary, if any

    def checkpoints(self, rows):
        """Sorted [(iteration, env_steps, path relative to the run dir)]: the snapshots and
        the final checkpoint.ckpt when its iteration is known and not a snapshot."""
        out = {}
        for snap in (self.dir / "snapshots").glob("iter_*.ckpt"):
            it = int(snap.stem.split("_")[1])
            out[it] = (it, rows.get(it, (it * self.batch,))[0], f"snapshots/{snap.name}")
        s = self.summary()
        if s and (self.dir / "checkpoint.ckpt").exists() and s["iterations"] not in out:
            out[s["iterations"]] = (s["iterations"], s["env_steps"], "checkpoint.ckpt")
        return [out[k] for k in sorted(out)]

    # -- evaluations -----------------------------------------------------------------------
    def load_evals(self):
        try:
            return json.loads((self.dir / "evals.json").read_text())
        except (OSError, ValueError):
            return {}

    def evaluate(self, evals, ck, rows):
        """The cached or new evaluation of checkpoint `ck` (None if not evaluated)."""
        it, steps, rel = ck
        e = evals.get(str(it))
        if e and e["episodes"] == self.args.episodes and e["eval_seed"] == self.args.eval_seed:
            return e
        if self.args.no_eval:
            return None
        if self.args.unfinished_only and self.record():
            return None  # the training instance evaluates it now
        cmd = [str(self.args.bin_dir / "actor"), "eval", "--checkpoint", str(self.dir / rel),
               "--episodes", str(self.args.episodes), "--seed", str(self.args.eval_seed),
               "--threads", str(self.args.eval_threads)]
        start = time.time()
        p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        if p.returncode != 0:
            say(f"{self.name}: eval of {rel} FAILED (exit {p.returncode}): "
                f"{p.stderr.strip()[-300:]}")
            return None
        ev = json.loads(p.stdout.strip().splitlines()[-1])
        e = {"iteration": it, "env_steps": steps, "checkpoint": rel,
             "training_return": rows.get(it, (None, None))[1],
             "episodes": self.args.episodes, "eval_seed": self.args.eval_seed,
             "eval_return": ev["mean_return"], "fall_rate": ev["fall_rate"],
             "velocity": ev["mean_forward_velocity"], "seconds": round(time.time() - start, 1),
             "eval": ev}
        evals.update({k: v for k, v in self.load_evals().items() if k not in evals})
        evals[str(it)] = e
        tmp = self.dir / f"evals.json.tmp{os.getpid()}"  # another instance may write too
        tmp.write_text(json.dumps(evals, indent=1, sort_keys=True) + "\n")
        tmp.replace(self.dir / "evals.json")
        say(f"{self.name}: eval at {steps} steps (iteration {it}): {ev['mean_return']:.1f}, "
            f"falls {ev['fall_rate']:.2f}, {ev['mean_forward_velocity']:.2f} m/s "
            f"({e['seconds']:.0f} s)")
        return e

    def report(self):
        """Evaluate what is due (unless --no-eval) and return the run's record."""
        args = self.args
        rows = self.rows()
        finished = self.record() is not None
        summary = self.summary()
        last_it = max(rows) if rows else 0
        reached_steps = rows[last_it][0] if rows else 0
        cks = self.checkpoints(rows)
        evals = self.load_evals()
        spacing = self.snapshot_every * self.batch
        fixed = {}
        for mark in args.eval_steps:
            if not cks or cks[-1][1] < mark - spacing / 2:
                fixed[str(mark)] = None  # not reached (an incomplete run)
                continue
            ck = min(cks, key=lambda c: (abs(c[1] - mark), c[0]))
            e = self.evaluate(evals, ck, rows)
            fixed[str(mark)] = None if e is None else {
                k: e[k] for k in ("iteration", "env_steps", "checkpoint", "training_return",
                                  "eval_return", "fall_rate", "velocity")}
        screen, found, screen_done = [], None, False
        start = None
        for i, ck in enumerate(cks):
            ret = rows.get(ck[0], (None, None))[1]
            if ret is not None and ret >= args.screen_return:
                start = i
                break
        if start is not None:
            for ck in cks[start:]:
                e = self.evaluate(evals, ck, rows)
                if e is None:
                    break
                screen.append({k: e[k] for k in ("iteration", "env_steps", "training_return",
                                                 "eval_return", "fall_rate", "velocity")})
                if e["eval_return"] >= args.target and e["fall_rate"] == 0.0:
                    found = e
                    break
            else:
                screen_done = True
        else:
            screen_done = True
        train_at = {}
        for mark in args.eval_steps:
            near = [(abs(s - mark), it) for it, (s, r, _) in rows.items() if r is not None]
            if rows and reached_steps >= mark - self.batch:
                it = min(near)[1] if near else None
                train_at[str(mark)] = None if it is None else {
                    "iteration": it, "env_steps": rows[it][0], "training_return": rows[it][1]}
            else:
                train_at[str(mark)] = None
        rec = {
            "batch": self.batch, "seed": self.seed, "complete": finished,
            "iterations": self.iterations, "snapshot_every": self.snapshot_every,
            "config_edit": self.config_edit,
            "env_steps_reached": reached_steps, "iterations_reached": last_it,
            "final_training_return": rows[last_it][1] if rows else None,
            "reproducible": all(r[2] for r in rows.values()) if rows else None,
            "fixed_point_evals": fixed, "training_return_at": train_at,
            "steps_to_target": found["env_steps"] if found else None,
            "target_iteration": found["iteration"] if found else None,
            # False: the screen stopped short (an evaluation is missing or the run is cut)
            "screen_complete": bool(found) or (screen_done and finished),
            "screen": screen,
            "cmd": self.cmd,
        }
        if summary:
            rec["train_wall_time_s"] = summary.get("wall_time_s")
            for k in ("actor_restarts", "actors_lost", "actors_killed", "shares_reassigned",
                      "stale_chunks_dropped", "malformed_chunks_dropped",
                      "foreign_config_chunks", "interrupted"):
                rec[k] = summary.get(k)
        r = self.record()
        if r:
            rec["train_process_s"] = round(r["process_s"], 1)
        rec["eval_seconds"] = round(sum(e.get("seconds", 0) for e in evals.values()), 1)
        rec["evaluations"] = len(evals)
        return rec

    def copy_out(self, dest, scrub):
        dest.mkdir(parents=True, exist_ok=True)
        if (self.dir / "metrics.csv").exists():
            shutil.copyfile(self.dir / "metrics.csv", dest / "metrics.csv")
        if (self.dir / "evals.json").exists():
            evals = scrub(self.load_evals())
            (dest / "evals.json").write_text(json.dumps(evals, indent=1, sort_keys=True) + "\n")
        s = self.summary()
        if s:
            (dest / "summary.json").write_text(json.dumps(scrub(s), indent=1) + "\n")


def mean_sem(xs):
    xs = [x for x in xs if x is not None]
    if not xs:
        return {"mean": None, "sem": None, "n": 0}
    return {"mean": statistics.fmean(xs),
            "sem": statistics.stdev(xs) / math.sqrt(len(xs)) if len(xs) > 1 else None,
            "n": len(xs)}


def fmt(m, digits=0, scale=1.0, unit=""):
    if m is None or m["mean"] is None:
        return "—"
    s = f"{m['mean'] / scale:.{digits}f}"
    if m["sem"] is not None:
        s += f" ± {m['sem'] / scale:.{digits}f}"
    return s + unit


def steps_label(n):
    return f"{n / 1e6:g}M" if n >= 1_000_000 else f"{n / 1e3:g}k"


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", type=Path, default=Path("configs/residual_trpo_scale.toml"))
    p.add_argument("--batches", type=int, nargs="+", default=[800, 3200, 12800])
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--max-steps", type=int, default=2_000_000)
    p.add_argument("--eval-steps", type=int, nargs="+",
                   default=[250_000, 500_000, 1_000_000, 1_500_000, 2_000_000])
    p.add_argument("--snapshot-steps", type=int, default=32_000,
                   help="a snapshot every ceil(this / B) iterations")
    p.add_argument("--actors", type=int, default=2)
    p.add_argument("--threads", type=int, default=1, help="the learner's --threads")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--eval-seed", type=int, default=100000)
    p.add_argument("--eval-threads", type=int, default=1)
    p.add_argument("--target", type=float, default=2300.0)
    p.add_argument("--screen-return", type=float, default=2150.0,
                   help="screen snapshots from the first whose training return reaches this")
    p.add_argument("--jobs", type=int, default=3, help="runs trained and evaluated at once")
    p.add_argument("--runs-dir", type=Path, default=ROOT / "runs" / "batch_study_2m")
    p.add_argument("--bin-dir", type=Path, default=ROOT / "target" / "release")
    p.add_argument("--out", type=Path, help="FILE.json; FILE.md and FILE/b<B>/seed<S>/ too")
    p.add_argument("--no-train", action="store_true", help="report what the runs dir holds")
    p.add_argument("--no-eval", action="store_true", help="use cached evaluations only")
    p.add_argument("--unfinished-only", action="store_true",
                   help="with --no-train: only evaluate runs still training (beside the "
                        "instance that trains them, which evaluates the finished ones)")
    args = p.parse_args()
    args.runs_dir = args.runs_dir.resolve()
    args.bin_dir = args.bin_dir.resolve()
    cfg = args.config if args.config.is_absolute() else ROOT / args.config
    if cfg.resolve().is_relative_to(ROOT):
        args.config = cfg.resolve().relative_to(ROOT)  # learner runs in the repository
    else:
        args.config = cfg.resolve()
    args.config_text = cfg.read_text()
    args.checkpoint_every = config_checkpoint_every(args.config_text)
    for b in args.batches:
        if b % args.actors:
            sys.exit(f"batch_study: batch {b} is not a multiple of {args.actors} actors")
    scrub = Scrub(args.runs_dir, args.bin_dir)
    t0 = time.time()
    # seed-major order: with the study stopped early, every batch has its first seeds
    runs = [Run(args, b, s) for s in args.seeds for b in args.batches]

    def work(run):
        if not args.no_train:
            run.train()
        rec = run.report()
        if args.out:
            run.copy_out(args.out.with_suffix("") / f"b{run.batch}" / f"seed{run.seed}", scrub)
        say(f"{run.name}: {'complete' if rec['complete'] else 'INCOMPLETE'} at "
            f"{rec['env_steps_reached']} steps; steps to {args.target:.0f}: "
            f"{rec['steps_to_target']}")
        return rec

    with concurrent.futures.ThreadPoolExecutor(max_workers=args.jobs) as pool:
        futures = [pool.submit(work, r) for r in runs]
        records = []
        for f in futures:
            try:
                records.append(f.result())
            except Exception as e:  # one run's failure does not lose the others
                say(f"run failed: {e!r}")
                records.append(None)
    records = [scrub(r) for r in records if r is not None]

    batches = []
    for b in args.batches:
        rs = [r for r in records if r["batch"] == b]
        reached = [r["steps_to_target"] for r in rs if r["steps_to_target"] is not None]
        row = {
            "batch": b, "seeds": [r["seed"] for r in rs],
            "complete": sum(r["complete"] for r in rs),
            "eval_return_at": {str(m): mean_sem([(r["fixed_point_evals"][str(m)] or {}).get(
                "eval_return") for r in rs]) for m in args.eval_steps},
            "eval_fall_rate_at": {str(m): mean_sem([(r["fixed_point_evals"][str(m)] or {}).get(
                "fall_rate") for r in rs]) for m in args.eval_steps},
            "training_return_at": {str(m): mean_sem([(r["training_return_at"][str(m)] or {}).get(
                "training_return") for r in rs]) for m in args.eval_steps},
            "final_training_return": mean_sem([r["final_training_return"] for r in rs
                                               if r["complete"]]),
            "steps_to_target": mean_sem(reached),
            "reached": len(reached), "of": len(args.seeds),
            # seeds still screening (an incomplete run, or an evaluation missing)
            "undecided": sum(1 for r in rs if r["steps_to_target"] is None
                             and not r["screen_complete"]) + len(args.seeds) - len(rs),
        }
        batches.append(row)

    out = {
        "config": str(args.config), "batches": args.batches, "seeds": args.seeds,
        "max_steps": args.max_steps, "eval_steps": args.eval_steps,
        "snapshot_steps": args.snapshot_steps, "actors": args.actors,
        "threads": args.threads, "episodes": args.episodes, "eval_seed": args.eval_seed,
        "target": args.target, "screen_return": args.screen_return,
        "paths": "RUNS is the study's --runs-dir, BIN the --bin-dir of the binaries",
        "wall_time_s": round(time.time() - t0, 1),
        "per_batch": batches, "runs": records,
    }
    out = scrub(out)
    leaks = absolute_paths(out)
    if leaks:
        say(f"warning: absolute paths left in the results: {sorted(set(leaks))[:5]}")

    marks = args.eval_steps
    lines = [
        f"Batch study, `{args.config}`, {args.actors} actors, {args.threads} TRPO thread; "
        f"evaluations of {args.episodes} episodes (mean action, seeds {args.eval_seed}+); "
        f"mean ± standard error over seeds.",
        "",
        "| B | " + " | ".join(f"eval {steps_label(m)}" for m in marks)
        + f" | training return at {steps_label(args.max_steps)} | steps to {args.target:.0f}"
        " (no falls) |",
        "|---" * (len(marks) + 3) + "|",
    ]
    for row in batches:
        cells = [str(row["batch"])]
        for m in marks:
            c = fmt(row["eval_return_at"][str(m)])
            n = row["eval_return_at"][str(m)]["n"]
            if n and n < row["of"]:
                c += f" (n={n})"
            cells.append(c)
        c = fmt(row["final_training_return"])
        if row["complete"] < row["of"]:
            c += f" ({row['complete']} of {row['of']} complete)"
        cells.append(c)
        st = fmt(row["steps_to_target"], digits=0, scale=1e3, unit="k")
        st += f" ({row['reached']} of {row['of']} reached"
        st += f", {row['undecided']} undecided)" if row["undecided"] else ")"
        cells.append(st)
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Per run:", "",
              "| B | seed | env steps | " + " | ".join(f"eval {steps_label(m)}" for m in marks)
              + f" | training return (final) | steps to {args.target:.0f} | evaluated |",
              "|---" * (len(marks) + 6) + "|"]
    for r in records:
        cells = [str(r["batch"]), str(r["seed"]),
                 f"{r['env_steps_reached']}" + ("" if r["complete"] else " (incomplete)")]
        for m in marks:
            e = r["fixed_point_evals"][str(m)]
            cells.append("—" if e is None else
                         f"{e['eval_return']:.0f}" + (f" ({e['fall_rate']:.2f} falls)"
                                                     if e["fall_rate"] else ""))
        ftr = r["final_training_return"]
        cells.append("—" if ftr is None else f"{ftr:.0f}")
        cells.append("—" if r["steps_to_target"] is None else f"{r['steps_to_target']}")
        cells.append(str(r["evaluations"]))
        lines.append("| " + " | ".join(cells) + " |")
    md = "\n".join(lines) + "\n"
    print(md, flush=True)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(out, indent=1) + "\n")
        args.out.with_suffix(".md").write_text(md)
    say(f"study done in {time.time() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
