#!/usr/bin/env python3
"""Project wall-clock time to a good policy at more cores from per-sample costs measured here.

    scripts/project_cores.py MEASURED.json [MORE.json ...] [--cores 2 16 64 256] [--efficiency 0.8]

With several files (one per config, each naming it in "config"), every batch of every file
is tried and the fastest kept; the table then names the config of each row.

MEASURED.json holds what was measured on this machine (see docs/speed.md):
  physics_us_per_step   CPU µs of one env step with the policy (actor bench --with-policy)
  ingest_steps_per_sec  validated env steps/s of the learner's ingest (bench-ingest, 64 senders)
  startup_s             seconds from `learner train` to its first iteration
  batches: {B: {"value_fit_cpu_us": µs/sample, "trpo_step_cpu_us": µs/sample,
                "other_cpu_us": µs/sample (GAE, log-probs), "value_fit_serial_s": s,
                "samples_to_target": env steps}}
For N cores every measured batch B (run with `--steps-per-actor B / A`) and every split of the
N cores into A actors and N − A value-fit threads is tried, and the fastest kept:
  collect    = B · physics / A                 (actors in parallel)
  value fit  = serial + B · value_fit / ((N − A) · e)   runs beside the collection
  TRPO step  = B · (trpo_step + other) / (N · e)       the actors wait for it: the step and
                                                   GAE's passes (other) on all N cores
  ingest     = B / ingest rate                         beside the collection
  iteration  = max(collect, value fit, ingest) + TRPO step
  time       = startup + samples_to_target / (B / iteration)
e is the parallel efficiency of the learner's block sums (measured 0.80 on 2 threads at B = 6400).
Prints a Markdown table: cores, batch, best split, env steps/s and its share of the physics limit
(N / physics), seconds to the target, and which part limits the iteration.
"""
import argparse
import json
import sys


def project(m, n, e):
    best = None
    for b_key, b in m["batches"].items():
        b = dict(b, config=m.get("config", ""))
        B = int(b_key)
        for a in range(1, n):
            t = n - a
            collect = B * m["physics_us_per_step"] * 1e-6 / a
            value = b.get("value_fit_serial_s", 0.0) + B * b["value_fit_cpu_us"] * 1e-6 / (t * e)
            ingest = B / m["ingest_steps_per_sec"]
            # the TRPO step's block sums and GAE's passes (other) on all N cores
            trpo = B * (b["trpo_step_cpu_us"] + b.get("other_cpu_us", 0.0)) * 1e-6 / (n * e)
            parts = {"collect": collect, "value fit": value, "ingest": ingest}
            limit = max(parts, key=parts.get)
            it = parts[limit] + trpo
            if trpo > parts[limit]:
                limit = "TRPO step"
            sps = B / it
            secs = m["startup_s"] + b["samples_to_target"] / sps
            row = (secs, n, B, a, t, sps, sps / (n * 1e6 / m["physics_us_per_step"]), limit,
                   b["config"])
            if best is None or row < best:
                best = row
    return best


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("measured", type=argparse.FileType(), nargs="+")
    p.add_argument("--cores", type=int, nargs="+", default=[2, 16, 64, 256])
    p.add_argument("--efficiency", type=float, default=0.8)
    args = p.parse_args()
    ms = [json.load(f) for f in args.measured]
    named = len(ms) > 1
    print(("| cores | config " if named else "| cores ") +
          "| batch | actors + value-fit threads | env steps/s | of the physics limit "
          "| seconds to the target | limited by |")
    print("|---|---|---|---|---|---|---|" + ("---|" if named else ""))
    for n in args.cores:
        rows = [r for r in (project(m, n, args.efficiency) for m in ms) if r is not None]
        if not rows:
            print(f"| {n} | no batch fits | | | | | |" + (" |" if named else ""))
            continue
        secs, n, B, a, t, sps, share, limit, config = min(rows)
        cfg = f" {config} |" if named else ""
        print(f"| {n} |{cfg} {B} | {a} + {t} | {sps / 1000:.0f}k | {share:.2f} | {secs:.1f} | {limit} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
