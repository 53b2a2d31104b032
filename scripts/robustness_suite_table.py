#!/usr/bin/env python3
"""Side-by-side Markdown table of `actor robustness --json` reports (survival, speed and
return per perturbation), as used in docs/robustness.md, "Training with perturbations".

    scripts/robustness_suite_table.py LABEL=FILE.json [LABEL=FILE.json ...]
"""
import json
import sys


def main(args):
    if not args:
        sys.exit(__doc__)
    reports = []
    for a in args:
        label, _, path = a.partition("=")
        with open(path) as f:
            reports.append((label, json.load(f)))
    names = [r["name"] for r in reports[0][1]["rows"]]
    head = "| perturbation | " + " | ".join(
        f"{label} ({rep['episodes']} ep.): survival / m/s / return" for label, rep in reports
    ) + " |"
    print(head)
    print("|---" * (len(reports) + 1) + "|")
    for name in names:
        cells = []
        for _, rep in reports:
            row = next((r for r in rep["rows"] if r["name"] == name), None)
            if row is None:
                cells.append("—")
            else:
                cells.append(
                    f"{100 * row['survival']:.0f} % / {row['mean_forward_velocity']:.2f} / "
                    f"{row['mean_return']:.0f}"
                )
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main(sys.argv[1:])
