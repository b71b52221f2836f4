"""Identification at detection, offline, on kept runs: the paper's composite beside largest-dtau, the same after the
model's own error is removed, the six-row bend test between a twin pair, and the manage-both rule.

    python tools/studies/press_kinds.py config/scenarios/presses-heldout.yaml --keep DIR
    python tools/studies/twin_study.py DIR [--baseline 0.7 0.5] [--both 1.1]

Every run's record is read back at each detection (the tick of the summary's t_detected): dtau averaged over the
20 ms before it, as the pipeline identifies, and W_d, U_d from the desired pose (the nominal model). Removing the
model's error: dtau minus its mean over a window before detection (`--baseline FROM TO`, s before detection), while
nothing touched the robot. The bend test: with the drums held, a hand on cable c changes the platform's six-row
balance by [F; b_c x F] (F the change of the bent cable's pull, b_c its anchor); of the two cables of a twin pair,
the one whose anchor explains W_d (dtau - baseline) better (least squares in F) is the touched one.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd

from hil.config import DEFAULT_CONFIG, load_config
from hil.runtime.model import build_robot, igem
from hil.runtime.pose import rotation
from hil.safety.identification import composite, gx, largest, twins
from hil.safety.machine import pair_partner

WINDOW_TICKS = 20


def columns(df: pd.DataFrame, key: str, n: int) -> np.ndarray:
    return df[[f"{key}_{i}" for i in range(1, n + 1)]].to_numpy()


def detections(run_dir: Path, robot) -> list[dict]:
    """Per detected collision of one kept run: the truth's cable, dtau's history (ticks around detection), U_d, W_d,
    the anchors' levers at the detection tick."""
    summary = json.loads((run_dir / "summary.json").read_text())
    df = pd.read_parquet(run_dir / "record")
    t = df["t"].to_numpy()
    dtau = columns(df, "tau_m", 8) - columns(df, "tau_d", 8)
    p_des, a_des = columns(df, "p_des", 3), columns(df, "angles_des", 3)
    out = []
    for c in summary["collisions"]:
        if c["t_detected"] is None:
            continue
        k = int(np.searchsorted(t, c["t_detected"] - 1e-6))
        geo = igem(robot, p_des[k], rotation(a_des[k]))
        out.append({"run": run_dir.name, "cable": c["cable_true"] - 1, "k": k, "dtau": dtau, "u": geo.u,
                    "w": geo.w, "lever": geo.anchors - p_des[k]})
    return out


def bend_residual(w: np.ndarray, lever: np.ndarray, change: np.ndarray, c: int) -> float:
    """How badly a force F at cable c's anchor explains the six-row change (N^2): min_F |[F; b_c x F] - change|^2."""
    bx, by, bz = lever[c]
    a = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [0, -bz, by], [bz, 0, -bx], [-by, bx, 0]], float)
    f, *_ = np.linalg.lstsq(a, change, rcond=None)
    e = a @ f - change
    return float(e @ e)


def picks(d: dict, baseline: tuple[float, float], both: float) -> dict[str, set[int]]:
    """Every rule's managed cables for one detection."""
    k, dt = d["k"], d["dtau"]
    mean = dt[k - WINDOW_TICKS + 1:k + 1].mean(axis=0)
    k0, k1 = k - round(baseline[0] * 1000), k - round(baseline[1] * 1000)
    base = dt[max(k0, 0):max(k1, 1)].mean(axis=0)
    clean = mean - base
    u, w = d["u"], d["w"]
    a, b = (int(i) for i in np.argsort(mean)[::-1][:2])
    tw = twins(w)
    bend = a
    if tw[a] == b:
        change = w @ clean
        bend = a if bend_residual(w, d["lever"], change, a) <= bend_residual(w, d["lever"], change, b) else b
    out = {"composite": {composite(u, mean)[0]}, "largest": {largest(mean)[0]}, "gx": {gx(u, mean)[0]},
           "composite, error removed": {composite(u, clean)[0]}, "gx, error removed": {gx(u, clean)[0]},
           "largest, error removed": {largest(clean)[0]}, "largest, bend test between twins": {bend}}
    for name in ("composite", "largest"):
        pick = next(iter(out[name]))
        partner = pair_partner(mean, w, pick, both)
        out[f"{name} + both within {both:g}"] = {pick} if partner is None else {pick, partner}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", type=Path, help="a folder of kept runs (press_kinds.py --keep)")
    ap.add_argument("--baseline", type=float, nargs=2, default=(0.7, 0.5), metavar=("FROM", "TO"),
                    help="s before detection: the window whose mean dtau is the model's own error")
    ap.add_argument("--both", type=float, default=1.1, help="the manage-both ratio")
    args = ap.parse_args()
    robot = build_robot(load_config(str(DEFAULT_CONFIG)))
    rows = [d for run in sorted(args.runs.iterdir()) if (run / "summary.json").exists()
            for d in detections(run, robot)]
    right: dict[str, int] = {}
    pairs: dict[str, int] = {}
    for d in rows:
        for name, managed in picks(d, tuple(args.baseline), args.both).items():
            right[name] = right.get(name, 0) + (d["cable"] in managed)
            pairs[name] = pairs.get(name, 0) + (len(managed) > 1)
    print(f"{args.runs}: {len(rows)} detections; baseline {args.baseline[0]}..{args.baseline[1]} s before")
    print("| rule | touched cable managed | both managed |\n|---|---|---|")
    for name in right:
        print(f"| {name} | {right[name]}/{len(rows)} | {pairs[name]} |")


if __name__ == "__main__":
    main()
