"""Evaluation metrics over many runs (`hil evaluate`): pure functions of the runs'
summaries (their `collisions` records, `false_alarms` and durations), so that they can
be checked on hand-made records whose metrics are known.

Definitions (docs/paper-reproduction.md repeats them beside the figures):
- a collision is detected when a detection falls in its window (onset .. true end +
  terms.MATCH_GRACE_S); any other detection is a false alarm;
- collision-free time: a run's duration minus its collision windows; false alarms per
  collision-free hour are counted on it;
- identification: right when the identified cable is the collided one; undetected or
  unidentified collisions count as wrong, in the confusion matrix's column "none";
- true severity, from the plant's ground truth: severe when the hand's true peak contact
  force reaches TRUE_SEVERE_CONTACT_N. 5 N is the force the relief time is measured
  against (a push that is no longer relieved), and it separates the paper's minor
  experiment (Fig. 8, a light touch) from its severe ones (Figs. 9 and 11, a firm press)
  as we reproduce them (3.0 N against 6.4 to 7.6 N);
- time to relief: from detection until the contact force is back under 5 N (summary);
- management (issue 16's figures): of the detected collisions, the touched cable among the managed ones
  (`cables_managed`), a twin pair managed both; of those whose contact force reached 5 N, detected within
  DETECT_WITHIN_S of reaching it, relieved within RELIEF_WITHIN_S of detection, split by whether the pose could
  do without the cable (no `infeasible` event);
- the end and the recovery (issue 16's item 4): of the collisions whose end was detected, those declared before the
  hand left on its schedule (`end_detection_delay_s` < 0), those whose recovery met the hand (a true contact force
  over TOUCH_FORCE_N while recovering: the cable wound into it) and the detections during recovery; the probes of
  released cables before the end (end_probe), those that felt the hand, and the most contact force while probing.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from hil.evaluation.terms import PRESSED_FORCE_N, TOUCH_FORCE_N, TRUE_SEVERE_CONTACT_N, collision_window, in_any_window
from hil.safety.machine import JOINED_DURING
from hil.safety.state import PHASES

NONE = "none"
DETECT_WITHIN_S = 0.5      # s: a press reaching 5 N of contact is detected within this of reaching it
RELIEF_WITHIN_S = 1.5      # s: and relieved within this of its detection


def stats(values: Iterable[float | None]) -> dict:
    """n, p50, p90 and max of the values that exist (None when there are none)."""
    v = np.array([x for x in values if x is not None], float)
    if v.size == 0:
        return {"n": 0, "p50": None, "p90": None, "max": None}
    return {"n": int(v.size), "p50": round(float(np.percentile(v, 50)), 4),
            "p90": round(float(np.percentile(v, 90)), 4), "max": round(float(v.max()), 4)}


def collision_free_s(duration_s: float, collisions: Sequence[dict]) -> float:
    """The run's time outside every collision window (their union: several hands may overlap in time)."""
    windows = sorted(collision_window(c["t_onset"], c["t_end_true"]) for c in collisions)
    inside, reach = 0.0, -np.inf
    for a, b in windows:
        a, b = max(a, reach), min(b, duration_s)
        if b > a:
            inside += b - a
        reach = max(reach, b)
    return max(0.0, duration_s - inside)


def detection_metrics(runs: Sequence[dict]) -> dict:
    cols = [c for r in runs for c in r["collisions"]]
    detected = [c for c in cols if c["t_detected"] is not None]
    free_h = sum(collision_free_s(r["duration_s"], r["collisions"]) for r in runs) / 3600.0
    false = sum(r["false_alarms"] for r in runs)
    return {
        "collisions": len(cols), "detected": len(detected),
        "detection_rate": round(len(detected) / len(cols), 4) if cols else None,
        "false_alarms": false, "collision_free_hours": round(free_h, 4),
        "false_alarms_per_hour": round(false / free_h, 3) if free_h > 0 else None,
        "latency_s": stats(c["detection_latency_s"] for c in detected),
    }


def confusion(pairs: Iterable[tuple[int, int | None]], m: int) -> dict:
    """Rows: the collided cable 1..m; columns: the identified one 1..m and "none"."""
    cables = list(range(1, m + 1))
    columns = [*cables, NONE]
    counts = np.zeros((m, len(columns)), int)
    for true, picked in pairs:
        counts[true - 1, columns.index(NONE if picked is None else picked)] += 1
    return {"rows": cables, "columns": columns, "counts": counts.tolist()}


def identified_by(c: dict, identifier: str) -> int | None:
    """What `identifier` picked for this collision: the managing one is `cable_identified`; the
    others were evaluated on the same signal at the same tick (`identified_by`)."""
    if c.get("identified_by") and identifier in c["identified_by"]:
        return c["identified_by"][identifier]
    return None


def identification_metrics(runs: Sequence[dict], identifiers: Sequence[str]) -> dict:
    """Per identifier: right of all collisions, the wrong pairs, the confusion matrix (over the runs' most cables,
    summary key `cables`; 8 in summaries without it)."""
    cols = [c for r in runs for c in r["collisions"]]
    m = max((r.get("cables", 8) for r in runs), default=8)
    out = {}
    for name in identifiers:
        pairs = [(c["cable_true"], identified_by(c, name)) for c in cols]
        right = sum(t == p for t, p in pairs)
        out[name] = {"right": right, "of": len(pairs), "accuracy": round(right / len(pairs), 4) if pairs else None,
                     "wrong": sorted({f"{t}->{NONE if p is None else p}" for t, p in pairs if t != p}),
                     "confusion": confusion(pairs, m)}
    return out


def detected_in_time(c: dict) -> bool:
    """A collision record detected within DETECT_WITHIN_S of its contact force reaching 5 N (or before)."""
    return c.get("detected_after_5n_s") is not None and c["detected_after_5n_s"] <= DETECT_WITHIN_S


def management_metrics(runs: Sequence[dict]) -> dict:
    """The touched cable managed, both of a pair managed, detection and relief against 5 N of contact (counts)."""
    cols = [c for r in runs for c in r["collisions"]]
    detected = [c for c in cols if c["t_detected"] is not None]
    managed = [c.get("cables_managed") or [] for c in detected]
    pressed = [c for c in cols if (c["peak_contact_force_n"] or 0.0) >= PRESSED_FORCE_N]
    in_time = [c for c in pressed if detected_in_time(c)]

    def relieved(cs: list[dict]) -> int:
        return sum(c["time_to_relief_s"] is not None and c["time_to_relief_s"] <= RELIEF_WITHIN_S for c in cs)

    feasible = [c for c in pressed if c["t_detected"] is not None and not c["infeasible"]]
    infeasible = [c for c in pressed if c["t_detected"] is not None and c["infeasible"]]
    return {
        "detected": len(detected),
        "touched_managed": sum(c["cable_true"] in m for c, m in zip(detected, managed, strict=True)),
        "managed_both": sum(len(m) > 1 for m in managed),
        "reached_5n": len(pressed), "detected_within_s": DETECT_WITHIN_S, "detected_in_time": len(in_time),
        "detected_after_5n_s": stats(c.get("detected_after_5n_s") for c in pressed),
        "relief_within_s": RELIEF_WITHIN_S,
        "relieved_feasible": relieved(feasible), "feasible": len(feasible),
        "relieved_infeasible": relieved(infeasible), "infeasible": len(infeasible),
        "not_relieved": sum(c["time_to_relief_s"] is None for c in pressed if c["t_detected"] is not None),
        "tracking_max_mm_managing": stats(c.get("tracking_max_mm_managing") for c in detected),
        **recovery_metrics(cols),
    }


def recovery_metrics(cols: Sequence[dict]) -> dict:
    """The ends detected; of them, declared before the hand left, recovered into the hand, detected again."""
    ended = [c for c in cols if c.get("t_end_detected") is not None and c.get("peak_contact_recovering_n") is not None]
    return {
        "ends": len(ended),
        "ended_before_hand_left": sum((c.get("end_detection_delay_s") or 0.0) < 0.0 for c in ended),
        "ended_touching": sum((c.get("contact_at_end_n") or 0.0) > TOUCH_FORCE_N for c in ended),
        "touch_force_n": TOUCH_FORCE_N,
        "recovered_into_hand": sum(c["peak_contact_recovering_n"] > TOUCH_FORCE_N for c in ended),
        "redetected_in_recovery": sum(c.get("redetected_in_recovery") or 0 for c in ended),
        "peak_contact_recovering_n": stats(c["peak_contact_recovering_n"] for c in ended),
        "probes": sum(c.get("probes") or 0 for c in cols),
        "hands_felt": sum(c.get("hands_felt") or 0 for c in cols),
        "bends_felt": sum(c.get("bends_felt") or 0 for c in cols),
        "peak_contact_probing_n": stats(c.get("peak_contact_probing_n") for c in cols if c.get("probes")),
        "made_worse": sum(bool(c.get("made_worse")) for c in cols),
        "wrong_managed": sum(c["t_detected"] is not None and c["cable_true"] not in (c.get("cables_managed") or ())
                             for c in cols),
    }


def true_severity(peak_contact_force_n: float, threshold: float = TRUE_SEVERE_CONTACT_N) -> str:
    return "severe" if peak_contact_force_n >= threshold else "minor"


def severity_metrics(runs: Sequence[dict], threshold: float = TRUE_SEVERE_CONTACT_N) -> dict:
    """Classified severity (the last one of the collision: escalation counts) against the truth."""
    labels = ("minor", "severe", NONE)
    m = np.zeros((2, 3), int)
    for c in (c for r in runs for c in r["collisions"]):
        truth = true_severity(c["peak_contact_force_n"], threshold)
        m[labels.index(truth), labels.index(c["severity"] or NONE)] += 1
    n = int(m.sum())
    right = int(m[0, 0] + m[1, 1])
    return {"truth_threshold_n": threshold, "right": right, "of": n, "accuracy": round(right / n, 4) if n else None,
            "rows": list(labels[:2]), "columns": list(labels), "counts": m.tolist()}


def strategy_metrics(runs: Sequence[dict]) -> dict:
    """Per strategy the collision ended with (Strategy 1 escalated to 2 counts as 2)."""
    groups: dict[str, list[dict]] = {}
    for c in (c for r in runs for c in r["collisions"] if c["strategy"] is not None):
        groups.setdefault(c["strategy"], []).append(c)
    out = {}
    for name, cs in sorted(groups.items()):
        pressed = [c for c in cs if c["peak_contact_force_n"] >= PRESSED_FORCE_N]
        out[name] = {
            "collisions": len(cs),
            "peak_contact_force_n": stats(c["peak_contact_force_n"] for c in cs),
            "peak_tension_n": stats(c["peak_tension_n"] for c in cs),
            "tension_after_5s_n": stats(c.get("tension_after_5s_n") for c in cs),
            "reached_5n": len(pressed),
            "time_to_relief_s": stats(c["time_to_relief_s"] for c in pressed),
            "not_relieved": sum(c["time_to_relief_s"] is None for c in pressed),
            "end_detection_delay_s": stats(c["end_detection_delay_s"] for c in cs),
            "end_not_detected": sum(c["t_end_detected"] is None for c in cs),
            "tracking_max_mm_managing": stats(c.get("tracking_max_mm_managing") for c in cs),
        }
    return out


def _second_hands(cols: list[dict]) -> dict:
    """Counts over second hands: how many, detected, reaching 5 N, detected within DETECT_WITHIN_S of it, and of the
    detected those whose touched cable was managed (alone or with its twin)."""
    pressed = [c for c in cols if (c["peak_contact_force_n"] or 0.0) >= PRESSED_FORCE_N]
    detected = [c for c in cols if c["t_detected"] is not None]
    return {"collisions": len(cols), "detected": len(detected), "reached_5n": len(pressed),
            "detected_in_time": sum(detected_in_time(c) for c in pressed),
            "touched_managed": sum(c["cable_true"] in (c.get("cables_managed") or ()) for c in detected)}


def false_joins(run: dict) -> int:
    """A run's joins (a detection during another collision's handling) that match no collision of their own: a cable
    joined that no hand touched then."""
    own = {c["t_detected"] for c in run["collisions"] if c["t_detected"] is not None}
    return sum(e["kind"] == "detected" and e.get("during") in JOINED_DURING and e["t"] not in own
               for e in run.get("events", ()))


def second_person_metrics(runs: Sequence[dict]) -> dict:
    """The collisions whose hand arrived while another was handled (`state_at_onset` managing or recovering): how
    many, of those reaching 5 N of contact how many detected, and within DETECT_WITHIN_S of reaching it; the same
    split by the phase they arrived in and by their class (`visible`: a passive detector can see them); the joins
    that matched no hand (false joins)."""
    cols = [c for r in runs for c in r["collisions"] if c.get("state_at_onset") in ("managing", "recovering")]
    out = _second_hands(cols)
    pressed = [c for c in cols if (c["peak_contact_force_n"] or 0.0) >= PRESSED_FORCE_N]
    out.update({"while_managing": sum(c["state_at_onset"] == "managing" for c in cols),
                "while_recovering": sum(c["state_at_onset"] == "recovering" for c in cols),
                "detected_after_5n_s": stats(c.get("detected_after_5n_s") for c in pressed),
                "false_joins": sum(false_joins(r) for r in runs)})
    order = {name: k for k, name in enumerate(PHASES)}
    phases = sorted({c.get("phase_at_onset") or "unknown" for c in cols}, key=lambda p: order.get(p, len(order)))
    out["by_phase"] = {p: _second_hands([c for c in cols if (c.get("phase_at_onset") or "unknown") == p])
                       for p in phases}
    out["by_class"] = {name: _second_hands([c for c in cols if c.get("visible") is flag])
                       for name, flag in (("visible", True), ("blind", False), ("unknown", None))
                       if any(c.get("visible") is flag for c in cols)}
    return out


def aggregate(runs: Sequence[dict], identifiers: Sequence[str], truth_threshold: float = TRUE_SEVERE_CONTACT_N) -> dict:
    return {"runs": len(runs), "simulated_s": round(sum(r["duration_s"] for r in runs), 3),
            "detection": detection_metrics(runs),
            "identification": identification_metrics(runs, identifiers),
            "management": management_metrics(runs),
            "second_person": second_person_metrics(runs),
            "severity": severity_metrics(runs, truth_threshold),
            "strategies": strategy_metrics(runs)}


# -- the threshold sweep ----------------------------------------------------------------

def alarm_onsets(t: np.ndarray, over: np.ndarray, refractory_s: float) -> np.ndarray:
    """The times a detector would fire on the boolean series `over`: the first tick over, and
    again only once `refractory_s` has passed since the last firing (the pipeline is busy
    managing that long after every detection, false or not)."""
    onsets: list[float] = []
    for k in np.flatnonzero(over):
        if not onsets or t[k] - onsets[-1] >= refractory_s:
            onsets.append(float(t[k]))
    return np.array(onsets)


def lost_track_at(t: np.ndarray, off_track: np.ndarray, windows: Sequence[tuple[float, float]]) -> float | None:
    """The first time outside every collision window at which the platform is off its track,
    or None. An unmanaged press can leave the platform in another equilibrium (slack cables,
    a tumbled platform) that it never leaves: from then on, a tension error is the wreck's,
    not the detector's noise, and the time is not collision-free in any useful sense."""
    outside = np.ones(len(t), bool)
    for a, b in windows:
        outside &= (t < a) | (t > b)
    k = np.flatnonzero(off_track & outside)
    return float(t[k[0]]) if k.size else None


def threshold_sweep(t: np.ndarray, dtau_max: np.ndarray, windows: Sequence[tuple[float, float]],
                    thresholds: Sequence[float], refractory_s: float) -> list[dict]:
    """Detection against each threshold on one run whose pipeline did not act (so the signal
    after the first crossing is still the unmanaged one): per threshold, the latency of every
    collision window (None: missed) and the false alarms outside the windows."""
    rows = []
    for th in thresholds:
        fired = alarm_onsets(t, dtau_max > th, refractory_s)
        latencies = []
        for a, b in windows:
            first = np.flatnonzero((t >= a) & (t <= b) & (dtau_max > th))
            latencies.append(round(float(t[first[0]]) - a, 4) if first.size else None)
        false = sum(not in_any_window(f, windows) for f in fired)
        rows.append({"threshold_n": th, "latencies_s": latencies, "false_alarms": int(false)})
    return rows


def sweep_table(per_run: Sequence[tuple[float, list[dict]]]) -> list[dict]:
    """Combine the per-run sweeps ((collision-free seconds, rows) each) threshold by threshold."""
    if not per_run:
        return []
    out = []
    for k, row in enumerate(per_run[0][1]):
        lat = [x for _, rows in per_run for x in rows[k]["latencies_s"]]
        false = sum(rows[k]["false_alarms"] for _, rows in per_run)
        free_h = sum(free for free, _ in per_run) / 3600.0
        found = [x for x in lat if x is not None]
        out.append({"threshold_n": row["threshold_n"], "collisions": len(lat), "detected": len(found),
                    "latency_s": stats(found), "false_alarms": false,
                    "false_alarms_per_hour": round(false / free_h, 3) if free_h > 0 else None})
    return out
