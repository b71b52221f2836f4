"""Would moving the held pose relieve a press the release cannot? The least tension the pose allows a released cable
(its floor), at the held pose and at the best of a grid of pose offsets, for each press still over 5 N of contact
1.5 s after detection.

    python tools/studies/pose_shift.py DIR [DIR ...] [--move 0.05] [--turn 0.1]

DIR: runs kept by `hil evaluate --keep-runs DIR`. The grid: each position coordinate by -move, 0, +move (m) and each
orientation angle by -turn, 0, +turn (rad), 729 poses, the wrench the controller balanced before the press kept
(W tau_d a few ticks before detection). `needed`: the tension under which the hand's contact falls under 5 N, from
the record's own ratio of contact force to the cable's true tension once the release has stopped (1.5 s after
detection until the hand leaves), assuming the ratio holds at a lower tension.
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path

import numpy as np
import pandas as pd

from hil.config import DEFAULT_CONFIG, load_config
from hil.runtime.model import build_robot, igem
from hil.runtime.pose import rotation
from hil.runtime.tension import least_tensions, null_space_split

RELIEF_S, CONTACT_N = 1.5, 5.0


def floor(robot, position: np.ndarray, angles: np.ndarray, wrench: np.ndarray, cables: tuple[int, ...],
          tau_min: np.ndarray, tau_max: np.ndarray) -> float | None:
    """The least sum of the `cables`' tensions (N) that the others' bounds allow at a pose, balancing `wrench`."""
    tau_p, basis = null_space_split(igem(robot, position, rotation(angles)).w, -wrench)
    least = least_tensions(tau_p, basis, tau_min, tau_max, cables)
    return None if least is None else sum(least.values())


def best_shift(robot, position, angles, wrench, cables, tau_min, tau_max, move: float, turn: float):
    """(the least floor over the grid, the offset (dx, dy, dz m, dangles rad) that gives it)."""
    best = (np.inf, None)
    for d in itertools.product((-1.0, 0.0, 1.0), repeat=6):
        d = np.array(d)
        f = floor(robot, position + move * d[:3], angles + turn * d[3:], wrench, cables, tau_min, tau_max)
        if f is not None and f < best[0]:
            best = (f, d * np.array([move] * 3 + [turn] * 3))
    return best


def rows(run_dir: Path, robot, tau_min, tau_max, move: float, turn: float) -> list[dict]:
    summary = json.loads((run_dir / "summary.json").read_text())
    df = None
    out = []
    for c in summary["collisions"]:
        relief = c.get("time_to_relief_s")
        if c["t_detected"] is None or (c.get("peak_contact_force_n") or 0.0) < CONTACT_N:
            continue
        if relief is not None and relief <= RELIEF_S:
            continue
        df = pd.read_parquet(run_dir / "record") if df is None else df
        t = df["t"].to_numpy()
        k = int(np.searchsorted(t, c["t_detected"] - 1e-6))
        p = df[[f"p_des_{i}" for i in (1, 2, 3)]].to_numpy()[k]
        a = df[[f"angles_des_{i}" for i in (1, 2, 3)]].to_numpy()[k]
        tau_d = df[[f"tau_d_{i}" for i in range(1, len(tau_min) + 1)]].to_numpy()
        wrench = igem(robot, p, rotation(a)).w @ tau_d[max(k - 5, 0)]
        cables = tuple(int(x) - 1 for x in c["cables_managed"])
        held = floor(robot, p, a, wrench, cables, tau_min, tau_max)
        shifted, offset = best_shift(robot, p, a, wrench, cables, tau_min, tau_max, move, turn)
        cable = c["cable_true"]
        late = (t >= c["t_detected"] + RELIEF_S) & (t <= c["t_end_true"])
        contact = df["contact_force"].to_numpy()[late]
        tension = df[f"tension_true_{cable}"].to_numpy()[late]
        ratio = float(np.median(contact / np.maximum(tension, 1e-6))) if late.any() else float("nan")
        out.append({"run": run_dir.name, "cable": cable, "managed": list(c["cables_managed"]),
                    "t_detected": c["t_detected"], "relief_s": relief, "floor_n": held, "shifted_floor_n": shifted,
                    "offset": None if offset is None else [round(float(x), 3) for x in offset],
                    "contact_per_n": ratio, "needed_n": CONTACT_N / ratio if ratio > 0 else None})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dirs", nargs="+", type=Path)
    ap.add_argument("--move", type=float, default=0.05, help="m, the grid's step in each position coordinate")
    ap.add_argument("--turn", type=float, default=0.1, help="rad, the grid's step in each orientation angle")
    args = ap.parse_args()
    cfg = load_config(DEFAULT_CONFIG)
    robot = build_robot(cfg)
    found = [r for d in args.dirs for run in sorted(p for p in d.iterdir() if (p / "summary.json").exists())
             for r in rows(run, robot, robot.tau_min, robot.tau_max, args.move, args.turn)]
    print(f"{'run':24} cable managed  relief_s  floor  shifted  needed  offset (m, rad)")
    for r in found:
        print(f"{r['run']:24} {r['cable']:5} {r['managed']!s:8} {r['relief_s'] or float('nan'):8.2f} "
              f"{r['floor_n']:6.2f} {r['shifted_floor_n']:8.2f} {r['needed_n'] or float('nan'):7.2f}  {r['offset']}")


if __name__ == "__main__":
    main()
