"""After a single-cable Strategy 2 release: the pressed cable's and the released cable's twin's windowed dtau, right
picks against wrong ones, and the wrong picks' contact force.

    hil evaluate --scenarios config/scenarios/presses-tuning.yaml --keep-runs DIR
    python tools/studies/after_release.py DIR [DIR ...] [--after 0.5]

For every detected collision that managed one cable on Strategy 2: dtau (measured minus desired, N) averaged over the
20 ms before t_detected + AFTER: after a right pick, of the released cable's twin (at the detection's desired pose,
from W's null space), the untouched partner; after a wrong one, of the pressed cable.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from hil.config import DEFAULT_CONFIG, load_config
from hil.evaluation.chunks import RunRecord
from hil.runtime.model import build_robot, igem
from hil.runtime.pose import rotation
from hil.safety.identification import twins

WINDOW_TICKS = 20


def releases(run_dir: Path, robot, after: float) -> list[dict]:
    """One row per single-cable Strategy 2 collision of a kept run: the truth, the released cable, its twin's dtau."""
    summary = json.loads((run_dir / "summary.json").read_text())
    rec = RunRecord(run_dir / "record", len(robot.tau_min))
    t, dtau = rec["t"], rec["tau_m"] - rec["tau_d"]
    p_des, a_des = rec["p_des"], rec["angles_des"]
    rows = []
    for c in summary["collisions"]:
        if c["t_detected"] is None or c["strategy"] != "2" or len(c["cables_managed"] or []) != 1:
            continue
        k = int(np.searchsorted(t, c["t_detected"] - 1e-6))
        released = c["cables_managed"][0] - 1
        twin = int(twins(igem(robot, p_des[k], rotation(a_des[k])).w)[released])
        j = int(np.searchsorted(t, c["t_detected"] + after))
        window = dtau[max(j - WINDOW_TICKS + 1, 0):j + 1].mean(axis=0)
        rows.append({"run": run_dir.name, "pressed": c["cable_true"], "released": released + 1, "twin": twin + 1,
                     "twin_dtau": float(window[twin]), "pressed_dtau": float(window[c["cable_true"] - 1]),
                     "peak_contact": c["peak_contact_force_n"]})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, nargs="+", help="folders of kept runs (hil evaluate --keep-runs)")
    ap.add_argument("--after", type=float, default=0.5, help="s after detection")
    args = ap.parse_args()
    robot = build_robot(load_config(str(DEFAULT_CONFIG)))
    rows = [r for folder in args.runs for run in sorted(folder.iterdir()) if (run / "summary.json").exists()
            for r in releases(run, robot, args.after)]
    right = np.array([r["twin_dtau"] for r in rows if r["pressed"] == r["released"]])
    wrong = [r for r in rows if r["pressed"] != r["released"]]
    print(f"{len(rows)} single-cable Strategy 2 releases; the released cable's twin's dtau {args.after:g} s after "
          "detection (N)")
    if right.size:
        print(f"right picks ({right.size}): p50 {np.median(right):.2f}, p90 {np.percentile(right, 90):.2f}, "
              f"max {right.max():.2f} (the untouched twin)")
    print(f"wrong picks ({len(wrong)}): the pressed cable's dtau, and the press's peak contact force")
    for r in wrong:
        kind = "its twin" if r["twin"] == r["pressed"] else "not its twin"
        print(f"  {r['run']}: pressed {r['pressed']}, released {r['released']} ({kind}): "
              f"{r['pressed_dtau']:.2f} N, peak contact {r['peak_contact']} N")


if __name__ == "__main__":
    main()
