"""A second person (issue 16, item 5), offline on kept runs: what the cables outside a handled collision carry beyond
what the managed and slack cables make them carry (safety.others), with no second hand, per phase of the handling,
against their raw dtau; for the hands that came while another collision was handled, how far over it they went; and
whether each join (a cable detected outside a handled collision) had a hand on an unmanaged cable just before it.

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
from numpy.lib.stride_tricks import sliding_window_view

from hil.config import DEFAULT_CONFIG, load_config
from hil.evaluation.chunks import RunRecord
from hil.runtime.model import build_robot, igem
from hil.runtime.pose import rotation
from hil.safety.identification import twins
from hil.safety.machine import JOINED_DURING, QUIET_EVERY, SafetyState
from hil.safety.others import VISIBLE_SHARE, expected_errors, outside_pinv, visibility

WINDOW = 20          # ticks of the pipeline's window (identify_window at 1 kHz)
REGEOMETRY = 20      # ticks between geometry updates (the pose is held while a collision is handled)
JOIN_LOOKBACK_S = 0.5  # s before a join in which a hand on an unmanaged cable makes it a second person


POSE = "des"          # the pose the wrench matrix is taken at: des (the desired one, as the pipeline) or meas
VISIBLE_ONLY = False  # the excess only on the cables a press can show on (safety.visible_only)


def load(run: Path, robot) -> dict:
    """A kept run's summary and the record columns the study needs (hil.evaluation.chunks.RunRecord); the pose
    (`p`, `a`) the desired one, or with POSE meas the measured one (the encoders' forward kinematics)."""
    rec = RunRecord(run / "record", len(robot.l_ref))
    tau_m, q = rec["tau_m"], rec["q"]
    dtau = tau_m - rec["tau_d"]
    kernel = np.ones(WINDOW) / WINDOW
    mean = np.column_stack([np.convolve(col, kernel)[: len(col)] for col in dtau.T])
    return {"summary": json.loads((run / "summary.json").read_text()), "t": rec["t"], "mean": mean,
            "tau_m": tau_m, "p": rec[f"p_{POSE}"], "a": rec[f"angles_{POSE}"], "q": q,
            "drum": robot.drum_radius * (rec["q_d"] - q), "l_u": robot.l_ref - robot.drum_radius * q,
            "contact": np.isfinite(rec["contact_forces"]), "state": rec["safety_state"]}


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


def joined_with_a_hand(events: list[dict], join: dict, t: np.ndarray, contact: np.ndarray) -> bool:
    """Whether the plant's truth had a hand on a cable its collision did not manage yet within JOIN_LOOKBACK_S
    before the join (a detection `during` JOINED_DURING): a second person, not a false alarm."""
    t0 = max(e["t"] for e in events if e["kind"] == "detected" and e.get("during") == "monitoring"
             and e["t"] <= join["t"])
    managed = {e["cable"] for e in events if e["kind"] == "strategy_started" and t0 <= e["t"] < join["t"]}
    k0, k1 = np.searchsorted(t, [join["t"] - JOIN_LOOKBACK_S, join["t"] + 0.01])
    return bool(set(int(c) + 1 for c in np.flatnonzero(contact[k0:k1].any(axis=0))) - managed)


def phases(events: list[dict], t: np.ndarray, state: np.ndarray, t0: float,
           ramp_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Per tick of t: ramp / armed / probing / recovering / other, and the time since the latest strategy start (s)."""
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
    return out, t - last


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
        if VISIBLE_ONLY:
            out[k - k0][~(np.nan_to_num(visibility(w, k_stiff, sources)) > VISIBLE_SHARE)] = np.nan
    return out


def twin_pair_sourced(run: dict, robot, k0: int, k1: int, managed: np.ndarray, slack_n: float) -> np.ndarray:
    """(k1 - k0,) bool: the sources (managed, or under slack_n) hold both cables of a twin pair (at the pose of k0,
    held while a collision is handled): the six others then have no redundancy left (safety.others)."""
    pair = twins(igem(robot, run["p"][k0], rotation(run["a"][k0])).w)
    sources = managed | (run["tau_m"][k0:k1] < slack_n)
    return (sources & sources[:, pair]).any(axis=1)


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
    ap.add_argument("--pose", choices=("des", "meas"), default="des",
                    help="the wrench matrix at the desired pose (the pipeline's) or the measured one")
    ap.add_argument("--visible-only", action="store_true", help="the excess on the visible cables only")
    args = ap.parse_args()
    global POSE, VISIBLE_ONLY
    POSE, VISIBLE_ONLY = args.pose, args.visible_only
    cfg = load_config(DEFAULT_CONFIG)
    s = cfg.safety
    robot = build_robot(cfg)
    hold = args.hold_ms or round(s.others_hold * cfg.control.rate_hz)
    quiet: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    seconds = []
    by_pair: dict[tuple[str, str], list[float]] = defaultdict(list)
    joins = {"with a hand": 0, "without": []}
    for d in args.dirs:
        for path in sorted(p for p in d.iterdir() if (p / "summary.json").exists()):
            run = load(path, robot)
            events, t = run["summary"]["events"], run["t"]
            for j in (e for e in events if e["kind"] == "detected" and e.get("during") in JOINED_DURING):
                hand = joined_with_a_hand(events, j, t, run["contact"])
                joins["with a hand"] += hand
                if not hand:
                    joins["without"].append((path.name, j["t"], j["cable"]))
            for k0, k1, managed in handlings(events, t, len(robot.l_ref)):
                x = sustained(excess(run, robot, k0, k1, managed, s.slack_tension), hold)
                raw = sustained(np.where(managed, np.nan, run["mean"][k0:k1]), hold)
                phase, _ = phases(events, t[k0:k1], run["state"][k0:k1], t[k0], s.management_duration)
                c = run["contact"][k0:k1]
                # a hand on a cable not managed at that tick: a second one (the first may still be on its cable)
                second = (c & ~managed).any(axis=1)
                clean = sustained((~second).astype(float)[:, None], hold)[:, 0] > 0.5
                for name in ("ramp", "armed", "probing", "recovering"):
                    sel = clean & (phase == name)
                    if sel.any():
                        quiet[name]["excess"].append(float(x[sel].max()))
                        quiet[name]["raw"].append(float(raw[sel].max()))
                paired = twin_pair_sourced(run, robot, k0, k1, managed, s.slack_tension)
                first_on = (c & managed).any(axis=1)        # the first hand still on a managed cable
                for name in ("ramp", "armed", "probing"):
                    for split, rows in (("a twin pair among the sources", paired), ("no twin pair", ~paired),
                                        ("a hand on a managed cable", first_on), ("no hand on it", ~first_on)):
                        sel = clean & (phase == name) & rows
                        if sel.any():
                            by_pair[(name, split)].append(float(x[sel].max()))
                if second.any():
                    ks = int(np.argmax(second))
                    b = int(np.flatnonzero(c[ks] & ~managed[ks])[0])
                    seconds.append({"run": path.name, "t": round(float(t[k0 + ks]), 3), "cable": b + 1,
                                    "managed": [int(i) + 1 for i in np.flatnonzero(managed[ks])], "phase": phase[ks],
                                    "excess_on_it": round(float(x[ks:, b].max()), 2),
                                    "twin_pair_sourced": bool(paired[ks]),
                                    "excess_any": round(float(x[ks:].max()), 2)})
    print(f"no second hand, each handled collision's most (N) sustained over {hold} ms, per phase:")
    print("| phase | collisions | raw dtau p50 / p90 / max | excess p50 / p90 / max |")
    print("|---|---|---|---|")
    for name in ("ramp", "armed", "probing", "recovering"):
        if name in quiet:
            r, x = np.array(quiet[name]["raw"]), np.array(quiet[name]["excess"])
            print(f"| {name} | {len(x)} | " + " / ".join(f"{v:.2f}" for v in np.percentile(r, [50, 90, 100]))
                  + " | " + " / ".join(f"{v:.2f}" for v in np.percentile(x, [50, 90, 100])) + " |")
    print("\nno second hand, the excess while the sources (managed and slack cables) hold a twin pair or not, and "
          "while a hand is on a managed cable or not (each collision's most), p50 / p90 / max (N):")
    for (name, split), v in sorted(by_pair.items()):
        q = np.percentile(v, [50, 90, 100])
        print(f"  {name:8} {split:30} n {len(v):3d}  " + " / ".join(f"{x:.2f}" for x in q))
    print(f"\nsecond hands (a contact outside the handled collision): {len(seconds)}")
    for row in seconds:
        print(row)
    print(f"\njoins (a cable detected outside a handled collision): {joins['with a hand']} with a hand on a cable not "
          f"managed in the {JOIN_LOOKBACK_S} s before, {len(joins['without'])} without {joins['without']}")


if __name__ == "__main__":
    main()
