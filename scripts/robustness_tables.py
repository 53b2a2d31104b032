#!/usr/bin/env python3
"""Markdown tables of the push measurements in results/robustness/ (written by
scripts/robustness_measure.sh), as used in docs/robustness.md.

    scripts/robustness_tables.py [DIR]
"""
import json
import os
import sys

DIR = sys.argv[1] if len(sys.argv) > 1 else "results/robustness"
POLICIES = [
    ("residual", "residual α = 0.2"),
    ("alpha_0.05", "residual α = 0.05"),
    ("alpha_0.1", "residual α = 0.1"),
    ("alpha_0.5", "residual α = 0.5"),
    ("vanilla", "vanilla"),
    ("prior", "prior alone"),
]
DIRS = ["random", "forward", "backward", "left", "right"]


def load(name):
    path = os.path.join(DIR, name + ".json")
    if not os.path.exists(path):
        return None
    with open(path) as f:
        return json.load(f)


def pct(x):
    return "—" if x is None else f"{100 * x:.0f} %"


def f2(x, digits=2):
    return "—" if x is None else f"{x:.{digits}f}"


def survival_table():
    print("| policy | no push | " + " | ".join(f"20 N {d}" for d in DIRS) + " | 10 N random | 40 N random |")
    print("|---|" + "---|" * (len(DIRS) + 3))
    for key, label in POLICIES:
        cells = []
        r = load(f"{key}_nopush")
        cells.append(pct(None if r is None else 1 - r["fall_rate"]))
        for d in DIRS + ["10", "40"]:
            name = f"{key}_20N_{d}" if d in DIRS else f"{key}_{d}N_random"
            r = load(name)
            cells.append(pct(None if r is None else r["push_survival_rate"]))
        print(f"| {label} | " + " | ".join(cells) + " |")


def operating_table():
    print("| policy | speed m/s | return | height m | roll mean / RMS / max rad | pitch mean / RMS / max rad "
          "| stance width front / rear m | stance length m | at ±α: hip / thigh / calf | mean min(abs Δa / α, 1) |")
    print("|---|" + "---|" * 9)
    for key, label in POLICIES:
        r = load(f"{key}_nopush")
        if r is None:
            continue
        o = r["operating_point"]
        sat = o["residual_saturation"]
        m = o["residual_mean_abs_over_alpha"]
        sat_s = "—" if sat is None else f"{pct(sat['hip'])} / {pct(sat['thigh'])} / {pct(sat['calf'])}"
        m_s = "—" if m is None else f2(m["all"])
        print(
            f"| {label} | {f2(r['mean_forward_velocity'])} | {r['mean_return']:.0f} "
            f"| {f2(o['trunk_height_mean_m'], 3)} "
            f"| {f2(o['roll_mean_rad'], 3)} / {f2(o['roll_rms_rad'], 3)} / {f2(o['roll_max_abs_rad'], 3)} "
            f"| {f2(o['pitch_mean_rad'], 3)} / {f2(o['pitch_rms_rad'], 3)} / {f2(o['pitch_max_abs_rad'], 3)} "
            f"| {f2(o['front_stance_width_m'], 3)} / {f2(o['rear_stance_width_m'], 3)} "
            f"| {f2(o['stance_length_m'], 3)} | {sat_s} | {m_s} |"
        )


def attribution_table():
    print("| policy, 20 N random | falls | after a push: fwd / back / left / right (falls / pushes) "
          "| fall time after push start: min / median / max s | histogram (0–0.2, –0.5, –1, –2, –4, >4 s) "
          "| survived peak abs(roll): fwd / back / left / right rad | at ±α in the 1 s after a push (all joints) |")
    print("|---|" + "---|" * 6)
    for key, label in POLICIES:
        r = load(f"{key}_20N_random")
        if r is None:
            continue
        a = r["push_attribution"]
        per = {d["direction"]: d for d in a["per_direction"]}
        order = ["forward", "backward", "left", "right"]
        fp = " / ".join(f"{per[d]['falls']}/{per[d]['pushes']}" for d in order)
        peaks = " / ".join(f2(per[d]["survived_peak_abs_roll_rad"], 3) for d in order)
        hist = ", ".join(str(b["falls"]) for b in a["fall_time_after_push_histogram"])
        sat = [per[d]["saturation_after_push"] for d in order]
        sat_s = "—" if sat[0] is None else " / ".join(pct(s["all"]) for s in sat)
        times = (
            "—"
            if a["falls"] == 0
            else f"{f2(a['fall_time_after_push_min_s'])} / {f2(a['fall_time_after_push_median_s'])} "
            f"/ {f2(a['fall_time_after_push_max_s'])}"
        )
        print(f"| {label} | {a['falls']} | {fp} | {times} | {hist} | {peaks} | {sat_s} |")


def pooled_fall_times():
    print("| policy | falls at 20 N (all directions pooled) | fall time after push start: min / median / max s "
          "| falls in 0–0.2 / 0.2–0.5 / 0.5–1 / 1–2 / 2–4 / >4 s |")
    print("|---|---|---|---|")
    for key, label in POLICIES:
        times = []
        for d in DIRS:
            r = load(f"{key}_20N_{d}")
            if r is None:
                continue
            times += [
                f["time_since_push_start_s"]
                for f in r["push_attribution"]["fall_records"]
                if f["time_since_push_start_s"] is not None
            ]
        if not times:
            print(f"| {label} | 0 | — | — |")
            continue
        times.sort()
        edges = [0.0, 0.2, 0.5, 1.0, 2.0, 4.0, float("inf")]
        eps = 0.005
        bins = [
            sum(1 for t in times if (t > lo + eps or i == 0) and t <= hi + eps)
            for i, (lo, hi) in enumerate(zip(edges, edges[1:]))
        ]
        med = times[len(times) // 2] if len(times) % 2 else 0.5 * (times[len(times) // 2 - 1] + times[len(times) // 2])
        print(f"| {label} | {len(times)} | {times[0]:.2f} / {med:.2f} / {times[-1]:.2f} | {' / '.join(map(str, bins))} |")


for title, table in [
    ("Survival", survival_table),
    ("Operating point without pushes", operating_table),
    ("Attribution, 20 N random", attribution_table),
    ("Fall times, 20 N, all runs", pooled_fall_times),
]:
    print(f"### {title}\n")
    table()
    print()
