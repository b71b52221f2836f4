"""The sweep's collisions by press depth: `hil evaluate --json` joined with the scenario file.

    .venv/bin/python tools/sweep_by_depth.py sweep.json [config/scenarios/sweep.yaml]

Prints a markdown table: presses, detected, composite (the configured identifier) right,
median peak contact force, per depth band.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import yaml

BANDS = ((0.04, 0.07), (0.07, 0.10), (0.10, 0.13), (0.13, 0.19))


def by_depth(report: dict, scenarios: list[dict]) -> dict[tuple[float, float], list[dict]]:
    depth_of = {(s["name"], round(c["start"], 3)): c["depth"] for s in scenarios for c in s.get("collisions") or []}
    rows: dict[tuple[float, float], list[dict]] = {b: [] for b in BANDS}
    for s in report["scenarios"]:
        for case in s["cases"]:
            d = depth_of[s["scenario"], round(case["t_onset"], 3)]
            rows[next(b for b in BANDS if b[0] <= d < b[1])].append(case)
    return rows


def main() -> None:
    report = json.loads(Path(sys.argv[1]).read_text())
    scenarios = yaml.safe_load(Path(sys.argv[2] if len(sys.argv) > 2 else "config/scenarios/sweep.yaml").read_text())
    print("| depth | presses | detected | identified right | peak contact force, median |")
    print("|---|---|---|---|---|")
    for (lo, hi), cases in by_depth(report, scenarios).items():
        detected = sum(c["detection_latency_s"] is not None for c in cases)
        right = sum(c["cable_identified"] == c["cable_true"] for c in cases)
        peak = np.median([c["peak_contact_force_n"] for c in cases])
        print(f"| {100 * lo:.0f}-{100 * hi:.0f} cm | {len(cases)} | {detected} | {right} | {peak:.1f} N |")


if __name__ == "__main__":
    main()
