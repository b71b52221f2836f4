"""A second person (issue 16, item 5), offline on kept runs: what the cables outside a handled collision carry beyond
what the managed and slack cables make them carry (safety.others), with no second hand, per phase of the handling,
against their raw dtau; and, for the hands that came while another collision was handled, how far over it they went.

    python tools/studies/second_person.py DIR [DIR ...] [--hold-ms 50]

DIR: run folders kept by `hil evaluate --keep-runs DIR` or `tools/studies/press_kinds.py --keep DIR` (each with its
summary.json and record/). Phases: `ramp` (managing, within management_duration of the strategy's start),
`armed` (managing after it, no probe winding back), `probing`, `recovering`. "No second hand": no contact on a cable
outside the collision (the first hand may still be on its cable).
"""

from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.lib.stride_tricks import sliding_window_view

from hil.config import DEFAULT_CONFIG, load_config
from hil.runtime.model import build_robot, igem
from hil.runtime.pose import rotation
from hil.safety.machine import QUIET_EVERY, SafetyState
from hil.safety.others import expected_errors, outside_pinv

WINDOW = 20          # ticks of the pipeline's window (identify_window at 1 kHz)
REGEOMETRY = 20      # ticks between geometry updates (the pose is held while a collision is handled)


def load(run: Path, robot) -> dict:
    df = pd.read_parquet(run / "record")
    m = len(robot.l_ref)

    def cols(key: str, n: int = m) -> np.ndarray:
        return df[[f"{key}_{i + 1}" for i in range(n)]].to_numpy()

    tau_m = cols("tau_m")
    dtau = tau_m - cols("tau_d")
    mean = np.vstack([np.convolve(dtau[:, i], np.ones(WINDOW) / WINDOW)[: len(df)] for i in range(m)]).T
    q = cols("q")
    return {"summary": json.loads((run / "summary.json").read_text()), "t": df["t"].to_numpy(), "mean": mean,
            "tau_m": tau_m, "p": cols("p_des", 3), "a": cols("angles_des", 3), "q": q,
            "drum": robot.drum_radius * (cols("q_d") - q), "l_u": robot.l_ref - robot.drum_radius * q,
            "contact": df["contact_cable"].to_numpy().astype(int), "state": df["safety_state"].to_numpy()}


def handlings(events: list[dict], t: np.ndarray, m: int) -> list[tuple[int, int, np.ndarray]]:
    """(first tick, last tick, (ticks, m) bool: the cables managed at each tick) of every collision the pipeline
    handled from a detection in monitoring until its recovery (a cable joins at its strategy_started)."""
    out = []
    for d in (e for e in events if e["kind"] == "detected" and e.get("during") == "monitoring"):
        t0 = d["t"]
        t1 = next((e["t"] for e in events if e["kind"] == "recovered" and e["t"] > t0), t[-1])
        k0, k1 = (int(k) for k in np.searchsorted(t, [t0, t1]))
        managed = np.zeros((k1 - k0, m), bool)
        for e in (e for e in events if e["kind"] == "strategy_started" and t0 <= e["t"] <= t1):
            managed[int(np.searchsorted(t[k0:k1], e["t"])):, e["cable"] - 1] = True
        out.append((k0, k1, managed))
    return out


def phases(events: list[dict], t: np.ndarray, state: np.ndarray, t0: float, ramp_s: float) -> np.ndarray:
    """Per tick of t: ramp / armed / probing / recovering / other."""
    starts = sorted(e["t"] for e in events if e["kind"] == "strategy_started" and e["t"] >= t0)
    probing = np.zeros(len(t), bool)
    for e in (e for e in events if e["kind"] == "probe_started" and e["t"] >= t0):
        over = next((x["t"] for x in events if x["kind"] in ("hand_felt", "probe_stopped", "end_detected")
                     and x["t"] >= e["t"]), np.inf)
        probing |= (t >= e["t"]) & (t < over)
    last = np.array([max([s for s in starts if s <= x] or [-np.inf]) for x in t])
    out = np.full(len(t), "other", dtype=object)
    managing = state == SafetyState.MANAGING.code
    out[managing & (t - last < ramp_s)] = "ramp"
    out[managing & (t - last >= ramp_s) & ~probing] = "armed"
    out[managing & probing] = "probing"
    out[state == SafetyState.RECOVERING.code] = "recovering"
    return out


def excess(run: dict, robot, k0: int, k1: int, managed: np.ndarray, slack_n: float) -> np.ndarray:
    """(k1 - k0, m): windowed dtau over what the sources (the cables managed at each tick, (k1 - k0, m) bool, and
    the slack ones) make each outside cable carry (NaN: a source)."""
    m = len(robot.l_ref)
    kb = max(0, k0 - 2 * QUIET_EVERY)
    out = np.full((k1 - k0, m), np.nan)
    for k in range(k0, k1):
        if (k - k0) % REGEOMETRY == 0:
            w = igem(robot, run["p"][k], rotation(run["a"][k])).w
            if k == k0:
                e = w @ run["mean"][kb]
        sources = managed[k - k0] | (run["tau_m"][k] < slack_n)
        if sources.all():
            continue
        k_stiff = robot.stiffness / run["l_u"][k]
        pinv = outside_pinv(w, k_stiff, sources)
        out[k - k0] = run["mean"][k] - expected_errors(w, k_stiff, run["mean"][k], sources, e, run["drum"][k], pinv)
    return out


def sustained(x: np.ndarray, h: int) -> np.ndarray:
    """Row j: the least of rows j - h + 1 .. j (per column; -inf before h rows); NaN counts as -inf."""
    x = np.nan_to_num(x, nan=-np.inf)
    if h <= 1:
        return x
    out = np.full_like(x, -np.inf)
    out[h - 1:] = sliding_window_view(x, h, axis=0).min(axis=-1)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dirs", nargs="+", type=Path)
    ap.add_argument("--hold-ms", type=int, default=None, help="the hold (default: the config's others_hold)")
    args = ap.parse_args()
    cfg = load_config(DEFAULT_CONFIG)
    s = cfg.safety
    robot = build_robot(cfg)
    hold = args.hold_ms or round(s.others_hold * cfg.control.rate_hz)
    quiet: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    seconds = []
    for d in args.dirs:
        for path in sorted(p for p in d.iterdir() if (p / "summary.json").exists()):
            run = load(path, robot)
            events, t = run["summary"]["events"], run["t"]
            for k0, k1, managed in handlings(events, t, len(robot.l_ref)):
                x = sustained(excess(run, robot, k0, k1, managed, s.slack_tension), hold)
                raw = sustained(np.where(managed, np.nan, run["mean"][k0:k1]), hold)
                phase = phases(events, t[k0:k1], run["state"][k0:k1], t[k0], s.management_duration)
                c = run["contact"][k0:k1]
                # a hand on a cable not managed at that tick: a second one (the first may still be on its cable)
                second = (c > 0) & ~managed[np.arange(k1 - k0), np.maximum(c - 1, 0)]
                clean = sustained((~second).astype(float)[:, None], hold)[:, 0] > 0.5
                for name in ("ramp", "armed", "probing", "recovering"):
                    sel = clean & (phase == name)
                    if sel.any():
                        quiet[name]["excess"].append(float(x[sel].max()))
                        quiet[name]["raw"].append(float(raw[sel].max()))
                if second.any():
                    ks = int(np.argmax(second))
                    b = int(c[ks]) - 1
                    seconds.append({"run": path.name, "t": round(float(t[k0 + ks]), 3), "cable": b + 1,
                                    "managed": [int(i) + 1 for i in np.flatnonzero(managed[ks])], "phase": phase[ks],
                                    "excess_on_it": round(float(x[ks:, b].max()), 2),
                                    "excess_any": round(float(x[ks:].max()), 2)})
    print(f"no second hand, each handled collision's most (N) sustained over {hold} ms, per phase:")
    print("| phase | collisions | raw dtau p50 / p90 / max | excess p50 / p90 / max |")
    print("|---|---|---|---|")
    for name in ("ramp", "armed", "probing", "recovering"):
        if name in quiet:
            r, x = np.array(quiet[name]["raw"]), np.array(quiet[name]["excess"])
            print(f"| {name} | {len(x)} | " + " / ".join(f"{v:.2f}" for v in np.percentile(r, [50, 90, 100]))
                  + " | " + " / ".join(f"{v:.2f}" for v in np.percentile(x, [50, 90, 100])) + " |")
    print(f"\nsecond hands (a contact outside the handled collision): {len(seconds)}")
    for row in seconds:
        print(row)


if __name__ == "__main__":
    main()
