"""The comparison table of scripts/compare_reference.sh: for each group of run directories
(GROUP_s1, GROUP_s2, ... under --runs-dir), the training return (mean_return of metrics.csv,
the last 20 finished episodes) at each milestone of env steps, the end-to-end env steps per
second (env_steps / wall_time_s of the last row), and the final evaluation (eval.json), each
as the mean over the seeds, with the per-seed values beside it.

    python scripts/reference/summarize.py --runs-dir runs/reference --groups sb3 ours \
        --seeds 1 2 3 --milestones 100000 200000 300000 [--json FILE] [--markdown FILE]

Standard library only.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import pathlib


def read_metrics(path: pathlib.Path) -> list[dict]:
    with open(path, newline="") as f:
        return [row for row in csv.DictReader(f) if row.get("env_steps")]


def value(cell: str | None) -> float:
    try:
        return float(cell) if cell not in (None, "") else math.nan
    except ValueError:
        return math.nan


def return_at(rows: list[dict], steps: int) -> float:
    """mean_return of the last row with env_steps <= steps (nan if there is none, or if the
    run stopped more than one batch before `steps`)."""
    best = None
    for row in rows:
        s = value(row["env_steps"])
        if s <= steps and not math.isnan(value(row.get("mean_return"))):
            best = row
    if best is None:
        return math.nan
    batch = value(best.get("batch_steps")) if best.get("batch_steps") else 0.0
    if steps - value(best["env_steps"]) > max(batch, 1.0):
        return math.nan
    return value(best["mean_return"])


def run_summary(run: pathlib.Path, milestones: list[int]) -> dict:
    out: dict = {"run_dir": str(run)}
    metrics = run / "metrics.csv"
    if metrics.exists():
        rows = read_metrics(metrics)
        if rows:
            last = rows[-1]
            out["env_steps"] = value(last["env_steps"])
            out["wall_time_s"] = value(last["wall_time_s"])
            out["steps_per_sec"] = out["env_steps"] / out["wall_time_s"] if out["wall_time_s"] > 0 else math.nan
            out["return_at"] = {str(m): return_at(rows, m) for m in milestones}
    ev = run / "eval.json"
    if ev.exists():
        e = json.loads(ev.read_text().strip().splitlines()[-1])
        out["eval"] = {k: e.get(k) for k in ("episodes", "mean_return", "std_return", "mean_forward_velocity", "fall_rate")}
    return out


def mean(xs) -> float:
    xs = [x for x in xs if x is not None and not math.isnan(x)]
    return sum(xs) / len(xs) if xs else math.nan


def clean(x):
    """NaN -> None, so that the JSON is strict."""
    if isinstance(x, dict):
        return {k: clean(v) for k, v in x.items()}
    if isinstance(x, float) and math.isnan(x):
        return None
    return x


def fmt(x, digits=0) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x:.{digits}f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs-dir", required=True)
    ap.add_argument("--groups", nargs="+", required=True)
    ap.add_argument("--labels", nargs="+", help="names for the groups in the table")
    ap.add_argument("--seeds", nargs="+", type=int, required=True)
    ap.add_argument("--milestones", nargs="+", type=int, required=True)
    ap.add_argument("--json")
    ap.add_argument("--markdown")
    args = ap.parse_args()
    labels = args.labels or args.groups
    base = pathlib.Path(args.runs_dir)
    data = {}
    for g in args.groups:
        runs = {s: run_summary(base / f"{g}_s{s}", args.milestones) for s in args.seeds}
        data[g] = {
            "seeds": runs,
            "return_at": {
                str(m): mean(r.get("return_at", {}).get(str(m)) for r in runs.values()) for m in args.milestones
            },
            "steps_per_sec": mean(r.get("steps_per_sec") for r in runs.values()),
            "eval": {
                k: mean((r.get("eval") or {}).get(k) for r in runs.values())
                for k in ("mean_return", "mean_forward_velocity", "fall_rate")
            },
        }

    def per_seed(g, get, digits=0):
        return ", ".join(fmt(get(data[g]["seeds"][s]), digits) for s in args.seeds)

    lines = [
        "| | " + " | ".join(labels) + " |",
        "|---|" + "---|" * len(labels),
    ]
    for m in args.milestones:
        cells = [
            f"{fmt(data[g]['return_at'][str(m)])} ({per_seed(g, lambda r: r.get('return_at', {}).get(str(m)))})"
            for g in args.groups
        ]
        at = f"{m // 1000}k" if m % 1000 == 0 else str(m)
        lines.append(f"| training return at {at} steps | " + " | ".join(cells) + " |")
    cells = [f"{fmt(data[g]['steps_per_sec'])} ({per_seed(g, lambda r: r.get('steps_per_sec'))})" for g in args.groups]
    lines.append("| env steps/s, end to end | " + " | ".join(cells) + " |")
    ev = lambda k: lambda r: (r.get("eval") or {}).get(k)  # noqa: E731
    for key, name, d in (
        ("mean_return", "evaluation return", 0),
        ("mean_forward_velocity", "evaluation velocity (m/s)", 3),
        ("fall_rate", "evaluation fall rate", 2),
    ):
        cells = [f"{fmt(data[g]['eval'][key], d)} ({per_seed(g, ev(key), d)})" for g in args.groups]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    episodes = {(r.get("eval") or {}).get("episodes") for g in args.groups for r in data[g]["seeds"].values()}
    episodes.discard(None)
    note = (
        f"Means over seeds {', '.join(map(str, args.seeds))} (per seed in brackets). Training return: "
        "the last 20 finished episodes at that many env steps. Evaluation: "
        f"{'/'.join(map(str, sorted(episodes))) or '-'} episodes, mean action."
    )
    table = "\n".join(lines) + "\n\n" + note + "\n"
    print(table)
    if args.markdown:
        pathlib.Path(args.markdown).write_text(table)
    if args.json:
        pathlib.Path(args.json).write_text(json.dumps(clean(data), indent=2) + "\n")


if __name__ == "__main__":
    main()
