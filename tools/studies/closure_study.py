"""Whether a managed cable's length closes: its path excess over the straight line, from the encoders and tensions,
with and without a hand on it (docs/safety.md, "The end of a Strategy 1 collision").

    python tools/studies/closure_study.py DIR [DIR ...] [--every-ms 10]

DIR from `hil evaluate --keep-runs`. Each cable's unstretched length (its encoder) stretched by its measured
tension, l_u (1 + tau_m / ES), is the length of its path; the straight line to the desired pose is L(x_d). Their
difference e is explained by a pose error along W^T and by a hand's bend (path excess p on the pressed cable)
elsewhere: N^T e, N the null space of W over the taut cables, sees p N[c] alone (safety.closure.path_excess, e0
--baseline-s before the detection, as the pipeline keeps it). Printed: p (mm, every
--every-ms) of the first managed cable while its tension is over 2 N, split by what the truth says of a hand on it
or its twin, per phase; and at each declared end.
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
from hil.safety.closure import length_residual, path_excess
from hil.safety.identification import twins

TAUT_N = 2.0


def columns(df: pd.DataFrame, key: str, n: int) -> np.ndarray:
    return df[[f"{key}_{i}" for i in range(1, n + 1)]].to_numpy()


def residual_at(robot, k: int, q: np.ndarray, tau: np.ndarray, p: np.ndarray, angles: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """(W (6, m), the length residuals e (m,) m) at record row k, as the pipeline reads them (safety.closure), on
    the tensions as recorded."""
    geo = igem(robot, p[k], rotation(angles[k]))
    return geo.w, length_residual(robot.l_ref - robot.drum_radius * q[k], tau[k], robot.stiffness, geo.length)


def excess(robot, k: int, q: np.ndarray, tau: np.ndarray, p: np.ndarray, angles: np.ndarray, e0: np.ndarray,
           cable: int) -> float:
    """The path excess (m) of `cable` at row k against e0, a cable under TAUT_N left out (NaN if unreadable)."""
    w, e = residual_at(robot, k, q, tau, p, angles)
    return path_excess(w, e, e0, tau[k] > TAUT_N, cable)


def collisions(run: Path, robot, every: int, baseline_s: float) -> list[dict]:
    summary = json.loads((run / "summary.json").read_text())
    df = pd.read_parquet(run / "record")
    m = len(robot.l_ref)
    t = df["t"].to_numpy()
    q, tau = columns(df, "q", m), columns(df, "tau_m", m)
    p_des, a_des = columns(df, "p_des", 3), columns(df, "angles_des", 3)
    contact, contact_cable = df["contact_force"].to_numpy(), df["contact_cable"].to_numpy()
    out = []
    for c in summary["collisions"]:
        if c["t_detected"] is None:
            continue
        a = c["cables_managed"][0] - 1
        k0 = int(np.searchsorted(t, c["t_detected"] - baseline_s))
        w0, e0 = residual_at(robot, k0, q, tau, p_des, a_des)
        pair = {a + 1, int(twins(w0)[a]) + 1}
        kd = int(np.searchsorted(t, c["t_detected"]))
        t_rec = next((e["t"] for e in summary["events"] if e["kind"] == "recovered" and e["t"] > c["t_detected"]),
                     t[-1])
        k1 = int(np.searchsorted(t, t_rec))
        ke = None if c["t_end_detected"] is None else int(np.searchsorted(t, c["t_end_detected"]))
        samples = []
        for k in range(kd, k1, every):
            if tau[k, a] < TAUT_N:
                continue
            p = excess(robot, k, q, tau, p_des, a_des, e0, a)
            hand = float(contact[k]) if int(contact_cable[k]) in pair else 0.0
            phase = "recovering" if ke is not None and k >= ke else "managing"
            samples.append((t[k], p, hand, phase))
        at_end = None
        if ke is not None and tau[ke, a] >= TAUT_N:
            at_end = (excess(robot, ke, q, tau, p_des, a_des, e0, a),
                      float(contact[ke]) if int(contact_cable[ke]) in pair else 0.0)
        out.append({"run": run.name, "cable": c["cable_true"], "managed": c["cables_managed"],
                    "strategy": c["strategy"], "samples": samples, "at_end": at_end})
    return out


def spread(values: list[float]) -> str:
    """p50 / p99 / max / min in mm of the readable values (m), and how many were not (NaN: safety.closure)."""
    v = np.array(values, float) * 1e3
    ok = v[np.isfinite(v)]
    if not ok.size:
        return f"none readable (n {len(v)})"
    return (f"p50 {np.median(ok):+.2f} / p99 {np.percentile(ok, 99):+.2f} / max {ok.max():+.2f} / min {ok.min():+.2f}"
            f" mm (n {len(ok)}, not readable {len(v) - len(ok)})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dirs", nargs="+", type=Path)
    ap.add_argument("--every-ms", type=int, default=10)
    ap.add_argument("--baseline-s", type=float, default=0.5, help="r0 this long before the detection")
    args = ap.parse_args()
    cfg = load_config(DEFAULT_CONFIG)
    robot = build_robot(cfg)
    every = max(1, round(args.every_ms * 1e-3 / cfg.period))
    found = []
    for d in args.dirs:
        for run in sorted(p for p in d.iterdir() if (p / "summary.json").exists()):
            found += collisions(run, robot, every, args.baseline_s)
    for strategy in ("1", "2"):
        group = [c for c in found if c["strategy"] == strategy]
        print(f"Strategy {strategy}: {len(group)} collisions; path excess of the managed cable while taut")
        for phase in ("managing", "recovering"):
            s = [x for c in group for x in c["samples"] if x[3] == phase]
            print(f"  {phase}, no hand:       {spread([p for _, p, h, _ in s if h <= 0.0])}")
            for lo, hi in ((0.0, 0.5), (0.5, 1.0), (1.0, 2.0), (2.0, 5.0), (5.0, 1e9)):
                sel = [p for _, p, h, _ in s if lo < h <= hi]
                if sel:
                    print(f"  {phase}, hand {lo:g}-{hi:g} N: {spread(sel)}")
        ends = [c["at_end"] for c in group if c["at_end"] is not None]
        print(f"  at the declared end, no hand: {spread([p for p, h in ends if h <= 0.0])}; "
              f"hand there: {spread([p for p, h in ends if h > 0.0])}")
        for c in group:
            if c["at_end"] is not None and c["at_end"][1] > 0.0:
                print(f"    {c['run']} cable {c['cable']} (managed {c['managed']}): {c['at_end'][0] * 1e3:+.2f} mm "
                      f"with {c['at_end'][1]:.2f} N of contact at the end")


if __name__ == "__main__":
    main()
