#!/usr/bin/env python3
"""Assemble the reproduction's results (python3 standard library only).

Called by scripts/reproduce.sh:
  reproduce_report.py best   --runs-dir D --config C --seeds K
      prints the run directory of C's best seed (highest mean evaluation return).
  reproduce_report.py report --runs-dir D --out O --configs "a b" --seeds K ...
      reads every run's train_summary.json, eval.json and eval_stochastic.json (sampled
      actions, where present), O/raw/*.json (prior-only and push
      evaluations), and writes O/results.json and O/results.md: Table I with the paper's
      numbers beside ours, the residual-bound ablation, the prior-only row and gait metrics.

"Ours" pools the evaluation episodes of all seeds of a config: mean ± standard deviation over
seeds × episodes (exact, from each seed's mean, standard deviation and episode count); the
spread of the per-seed means is reported beside it.
"""

import argparse
import json
import math
import os
import platform
import sys
import time
import tomllib

# The paper's Table I (100 evaluation episodes) and Sec. V-D (final velocity per alpha).
PAPER = {
    "table1": {
        "vanilla_trpo": {
            "mean_return": 156.3,
            "std_return": 42.1,
            "mean_forward_velocity": 0.10,
            "std_forward_velocity": 0.18,
            "fall_rate": 0.80,
        },
        "residual_trpo": {
            "mean_return": 2300.0,
            "std_return": 200.0,
            "mean_forward_velocity": 0.73,
            "std_forward_velocity": 0.09,
            "fall_rate": 0.007,
        },
    },
    "ablation_velocity": {"0.05": 0.51, "0.1": 0.68, "0.2": 0.73, "0.5": 0.40},
    "gait_frequency_hz": 1.5,
    "forward_velocity_range": [0.6, 0.8],
    "training": "5000 iterations (about 4M environment steps) per method",
}

# Residual-bound ablation rows: (alpha as the paper writes it, config name).
ABLATION = [("0.05", "alpha_0.05"), ("0.1", "alpha_0.1"), ("0.2", "residual_trpo"), ("0.5", "alpha_0.5")]

GAIT_KEYS = [
    "gait_frequency_hz",
    "diagonal_pairing",
    "symmetry_index",
    "mean_abs_jerk",
    "lateral_drift_m",
    "duty_factor",
]


def load_json(path):
    try:
        with open(path) as f:
            return json.load(f)
    except FileNotFoundError:
        return None


def run_dir(runs_dir, config, seed):
    return os.path.join(runs_dir, f"{config}_seed{seed}")


def finite(x):
    return isinstance(x, (int, float)) and math.isfinite(x)


def pooled(evals, mean_key, std_key):
    """Mean and population std over all episodes of several evaluations."""
    evals = [e for e in evals if finite(e.get(mean_key)) and finite(e.get(std_key))]
    n = sum(e["episodes"] for e in evals)
    if n == 0:
        return None, None
    m = sum(e["episodes"] * e[mean_key] for e in evals) / n
    second = sum(e["episodes"] * (e[std_key] ** 2 + e[mean_key] ** 2) for e in evals) / n
    return m, math.sqrt(max(second - m * m, 0.0))


def mean_of(values):
    values = [v for v in values if finite(v)]
    return sum(values) / len(values) if values else None


def aggregate(evals):
    """Pooled Table I statistics, per-seed spread and mean gait metrics of a config's seeds."""
    if not evals:
        return None
    n = sum(e["episodes"] for e in evals)
    ret_m, ret_s = pooled(evals, "mean_return", "std_return")
    vel_m, vel_s = pooled(evals, "mean_forward_velocity", "std_forward_velocity")
    agg = {
        "seeds": len(evals),
        "episodes": n,
        "mean_return": ret_m,
        "std_return": ret_s,
        "mean_forward_velocity": vel_m,
        "std_forward_velocity": vel_s,
        "fall_rate": sum(e["episodes"] * e["fall_rate"] for e in evals) / n,
        "seed_mean_return_min": min(e["mean_return"] for e in evals),
        "seed_mean_return_max": max(e["mean_return"] for e in evals),
        "seed_mean_velocity_min": min(e["mean_forward_velocity"] for e in evals),
        "seed_mean_velocity_max": max(e["mean_forward_velocity"] for e in evals),
    }
    for k in GAIT_KEYS:
        agg[k] = mean_of(e.get(k) for e in evals)
    return agg


def best_run(runs_dir, config, seeds):
    best = None
    for s in range(seeds):
        d = run_dir(runs_dir, config, s)
        ev = load_json(os.path.join(d, "eval.json"))
        if ev is None or not finite(ev.get("mean_return")):
            continue
        if best is None or ev["mean_return"] > best[1]:
            best = (d, ev["mean_return"])
    return best[0] if best else None


def config_info(config):
    path = os.path.join("configs", f"{config}.toml")
    with open(path, "rb") as f:
        c = tomllib.load(f)
    p = c.get("policy", {})
    return {
        "file": path,
        "mode": p.get("mode"),
        "alpha": p.get("alpha"),
        "init_log_std": p.get("init_log_std"),
        "phase_in_state": p.get("phase_in_state", False),
        "batch_steps": c.get("trpo", {}).get("batch_steps", 800),
    }


def machine():
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "system": platform.platform()}


# ---- markdown ----


def fmt(x, digits):
    return f"{x:.{digits}f}" if finite(x) else "—"


def pm(m, s, digits):
    if not finite(m):
        return "—"
    return f"{m:.{digits}f} ± {s:.{digits}f}" if finite(s) else f"{m:.{digits}f}"


def duration(seconds):
    if seconds >= 3600:
        return f"{seconds / 3600:.2f} h"
    if seconds >= 60:
        return f"{seconds / 60:.1f} min"
    return f"{seconds:.1f} s"


def pct(x, digits=1):
    return f"{100 * x:.{digits}f} %" if finite(x) else "—"


# Table I's two columns for each contact model: the pyramidal configs and the "_ref" ones
# (the reference Go1 model's contacts).
TABLE1_VARIANTS = [("", "our contacts (pyramidal cones)"), ("_ref", "the reference model's contacts (elliptic cones, impratio 100)")]


def table1(configs, key="aggregate", suffix=""):
    rows = [
        ("Avg. episode return", "mean_return", "std_return", 1, False),
        ("Forward velocity (m/s)", "mean_forward_velocity", "std_forward_velocity", 2, False),
        ("Fall rate", "fall_rate", None, None, True),
    ]
    out = [
        "| Metric | Vanilla TRPO (paper) | Vanilla TRPO (ours) | Residual TRPO (paper) | Residual TRPO (ours) |",
        "|---|---|---|---|---|",
    ]
    for label, mk, sk, digits, is_rate in rows:
        cells = [label]
        for name in ["vanilla_trpo", "residual_trpo"]:
            p = PAPER["table1"][name]
            a = (configs.get(name + suffix) or {}).get(key)
            if is_rate:
                cells.append(pct(p[mk]))
                cells.append(pct(a[mk]) if a else "—")
            else:
                cells.append(pm(p[mk], p[sk], digits))
                cells.append(pm(a[mk], a[sk], digits) if a else "—")
        out.append("| " + " | ".join(cells) + " |")
    return out


def table1_sections(configs):
    """Table I for every contact model with a vanilla or residual config here, with the
    mean action and, where evaluated, with sampled actions."""
    out = []
    for suffix, contacts in TABLE1_VARIANTS:
        have = [configs.get(n + suffix) for n in ("vanilla_trpo", "residual_trpo")]
        if not any(have):
            continue
        out += [f"Contacts: {contacts}; mean action:", "", *table1(configs, "aggregate", suffix), ""]
        if any(c and c.get("aggregate_sampled") for c in have):
            out += [
                f"Contacts: {contacts}; actions sampled from the policy (same episodes):",
                "",
                *table1(configs, "aggregate_sampled", suffix),
                "",
            ]
    return out or ["No vanilla or residual config in this reproduction.", ""]


def ablation(configs):
    out = [
        "| α (rad) | velocity, paper (m/s) | velocity, ours (m/s) | return, ours | fall rate, ours |",
        "|---|---|---|---|---|",
    ]
    for alpha, name in ABLATION:
        a = (configs.get(name) or {}).get("aggregate")
        out.append(
            f"| {alpha} | {PAPER['ablation_velocity'][alpha]:.2f} | "
            + (
                f"{pm(a['mean_forward_velocity'], a['std_forward_velocity'], 2)} | "
                f"{pm(a['mean_return'], a['std_return'], 1)} | {pct(a['fall_rate'])} |"
                if a
                else "— | — | — |"
            )
        )
    return out


def all_rows(configs, prior, prior_push):
    out = [
        "| Controller | seeds × episodes | return | velocity (m/s) | seed means: return, velocity | falls "
        "| gait f (Hz) | diagonal pairing | symmetry index | jerk (rad/s³) | lateral drift (m) "
        "| duty factor | push survival |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def row(label, a, push, spread):
        if a is None:
            return f"| {label} | not run |" + " |" * 11
        return (
            f"| {label} | {a.get('seeds', 1)} × {a['episodes'] // a.get('seeds', 1)} "
            f"| {pm(a['mean_return'], a['std_return'], 1)} "
            f"| {pm(a['mean_forward_velocity'], a['std_forward_velocity'], 3)} | {spread} "
            f"| {pct(a['fall_rate'])} | {fmt(a['gait_frequency_hz'], 2)} "
            f"| {fmt(a['diagonal_pairing'], 2)} | {fmt(a['symmetry_index'], 3)} "
            f"| {fmt(a['mean_abs_jerk'], 0)} | {fmt(a['lateral_drift_m'], 2)} "
            f"| {fmt(a['duty_factor'], 2)} "
            f"| {pct(push.get('push_survival_rate'), 0) if push else '—'} |"
        )

    if prior:
        out.append(row("prior only (Δa = 0)", prior, prior_push, "—"))
    for name, c in configs.items():
        a = c.get("aggregate")
        spread = (
            f"{fmt(a['seed_mean_return_min'], 0)}–{fmt(a['seed_mean_return_max'], 0)}, "
            f"{fmt(a['seed_mean_velocity_min'], 2)}–{fmt(a['seed_mean_velocity_max'], 2)}"
            if a
            else "—"
        )
        out.append(row(name, a, c.get("push_best_seed"), spread))
        sa = c.get("aggregate_sampled")
        if sa:
            out.append(
                row(
                    f"{name}, sampled actions",
                    sa,
                    None,
                    f"{fmt(sa['seed_mean_return_min'], 0)}–{fmt(sa['seed_mean_return_max'], 0)}, "
                    f"{fmt(sa['seed_mean_velocity_min'], 2)}–{fmt(sa['seed_mean_velocity_max'], 2)}",
                )
            )
    return out


def markdown(r):
    m = r["machine"]
    lines = [
        "# Reproduction results",
        "",
        f"Generated by `scripts/reproduce.sh` on {r['generated']}.",
        "",
        f"- Budget: {r['budget_steps']:,} environment steps per run "
        f"({r['iterations']} iterations of {r['batch_steps']} steps); {r['seeds']} seed(s) per config "
        f"(the paper: {PAPER['training']}).",
        f"- Evaluation: {r['episodes']} episodes per run, seeds {r['eval_seed']}…"
        f"{r['eval_seed'] + r['episodes'] - 1} (the same episodes for every run), mean action "
        f"of the policy; 'ours' pools all seeds × episodes of a config (mean ± std).",
        f"- Pushes: {r['push_newtons']} N for 0.2 s, forward/backward/left/right, every 2–4 s, "
        f"on each config's best seed and on the prior."
        if r["push_newtons"]
        else "- Pushes: not evaluated.",
        f"- Machine: {m['cpu']}, {m['cores']} cores ({m['system']}); "
        f"training wall time {duration(r['train_wall_time_s'])} in total over "
        f"{r['runs_trained']} runs, {fmt(r['train_steps_per_s'], 0)} env steps/s on average.",
        "",
        "## Table I",
        "",
        *table1_sections(r["configs"]),
        "## Residual bound α (Sec. V-D)",
        "",
        *ablation(r["configs"]),
        "",
        "## Every controller, with gait metrics",
        "",
        "Gait metrics are means over episodes (see docs/evaluation.md for their definitions). "
        "Push survival is measured on the best seed, with the mean action. Rows marked "
        "'sampled actions' are the same episodes with actions drawn from the policy.",
        "",
        *all_rows(r["configs"], r["prior_only"], r["prior_only_push"]),
        "",
        "## Plots",
        "",
    ]
    for p in r["plots"]:
        lines.append(f"- [{p}]({p})")
    if r["missing"]:
        lines += ["", "## Missing", ""] + [f"- {x}" for x in r["missing"]]
    lines.append("")
    return "\n".join(lines)


# ---- commands ----


def report(a):
    configs = {}
    missing = []
    wall = 0.0
    steps = 0
    trained = 0
    for name in a.configs.split():
        info = config_info(name)
        runs = []
        for s in range(a.seeds):
            d = run_dir(a.runs_dir, name, s)
            summary = load_json(os.path.join(d, "train_summary.json"))
            ev = load_json(os.path.join(d, "eval.json"))
            if summary is None or ev is None:
                missing.append(f"{name} seed {s}: " + ("no training summary" if summary is None else "no evaluation"))
                continue
            trained += 1
            wall += summary.get("wall_time_s") or 0.0
            steps += summary.get("env_steps") or 0
            runs.append(
                {
                    "seed": s,
                    "run_dir": d,
                    "iterations": summary.get("iterations"),
                    "env_steps": summary.get("env_steps"),
                    "train_wall_time_s": summary.get("wall_time_s"),
                    "eval": ev,
                    "eval_sampled": load_json(os.path.join(d, "eval_stochastic.json")),
                }
            )
        best = best_run(a.runs_dir, name, a.seeds)
        configs[name] = {
            "config": info,
            "runs": runs,
            "aggregate": aggregate([r["eval"] for r in runs]),
            # only when every run has it, so that both tables pool the same seeds
            "aggregate_sampled": aggregate([r["eval_sampled"] for r in runs])
            if runs and all(r["eval_sampled"] for r in runs)
            else None,
            "best_seed_run_dir": best,
            "best_checkpoint": os.path.join(a.out_rel, "checkpoints", f"{name}.ckpt") if best else None,
            "push_best_seed": load_json(os.path.join(a.out, "raw", f"{name}_push.json")),
        }
    prior = load_json(os.path.join(a.out, "raw", "prior_only.json"))
    if prior is None:
        missing.append("prior-only evaluation")
    batch = config_info(a.configs.split()[0])["batch_steps"] if a.configs.split() else 800
    # this reproduction's own figures: not those of other reproductions written into
    # subdirectories of it (each with its own results.json)
    def own(rel):
        top = rel.split(os.sep)[0]
        return rel == top or not os.path.exists(os.path.join(a.out, top, "results.json"))

    plots = sorted(
        rel
        for root, _, files in os.walk(a.out)
        for f in files
        if f.endswith(".png")
        for rel in [os.path.relpath(os.path.join(root, f), a.out)]
        if own(rel)
    )
    r = {
        "generated": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
        "budget_steps": a.budget_steps,
        "iterations": math.ceil(a.budget_steps / batch),
        "batch_steps": batch,
        "seeds": a.seeds,
        "episodes": a.episodes,
        "eval_seed": a.eval_seed,
        "push_newtons": a.push_newtons,
        "machine": machine(),
        "train_wall_time_s": wall,
        "runs_trained": trained,
        "train_steps_per_s": steps / wall if wall > 0 else None,
        "paper": PAPER,
        "configs": configs,
        "prior_only": prior,
        "prior_only_push": load_json(os.path.join(a.out, "raw", "prior_only_push.json")),
        "plots": plots,
        "missing": missing,
    }
    with open(os.path.join(a.out, "results.json"), "w") as f:
        json.dump(relative_paths(nan_to_none(r)), f, indent=1, allow_nan=False)
        f.write("\n")
    with open(os.path.join(a.out, "results.md"), "w") as f:
        f.write(markdown(r))
    return 0


def relative_paths(x):
    """Absolute paths become relative to the repository root (the working directory), so
    committed results name no directory of the machine they were made on."""
    if isinstance(x, str) and os.path.isabs(x) and os.path.exists(os.path.dirname(x)):
        return os.path.relpath(x, os.getcwd())
    if isinstance(x, dict):
        return {k: relative_paths(v) for k, v in x.items()}
    if isinstance(x, list):
        return [relative_paths(v) for v in x]
    return x


def nan_to_none(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: nan_to_none(v) for k, v in x.items()}
    if isinstance(x, list):
        return [nan_to_none(v) for v in x]
    return x


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("best")
    b.add_argument("--runs-dir", required=True)
    b.add_argument("--config", required=True)
    b.add_argument("--seeds", type=int, required=True)
    r = sub.add_parser("report")
    r.add_argument("--runs-dir", required=True)
    r.add_argument("--out", required=True)
    r.add_argument("--out-rel", default="results", help="how results.json names the output dir")
    r.add_argument("--configs", required=True)
    r.add_argument("--seeds", type=int, required=True)
    r.add_argument("--budget-steps", type=int, required=True)
    r.add_argument("--episodes", type=int, required=True)
    r.add_argument("--eval-seed", type=int, required=True)
    r.add_argument("--push-newtons", type=float, default=0.0)
    a = ap.parse_args()
    if a.cmd == "best":
        d = best_run(a.runs_dir, a.config, a.seeds)
        if d is None:
            print(f"reproduce_report: no evaluated run of {a.config}", file=sys.stderr)
            return 1
        print(d)
        return 0
    return report(a)


if __name__ == "__main__":
    sys.exit(main())
