"""summary.json of a run (BRIEF, contracts), computed from the recorded arrays."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .loop import STAGES, LoopResult, Recorder
from .scenario import Scenario


def _f(x: float | np.floating | None, nd: int = 3) -> float | None:
    return None if x is None or not np.isfinite(x) else round(float(x), nd)


def tracking(rec: Recorder, settle_s: float = 0.0) -> dict:
    """Platform pose error, true (plant) against desired, after `settle_s`."""
    ok = (rec["t"] >= settle_s) & np.isfinite(rec["p_true"][:, 0]) & np.isfinite(rec["p_des"][:, 0])
    if not ok.any():
        return {"position_rms_mm": None, "position_max_mm": None, "orientation_max_deg": None}
    # p_true is the state after tick k, i.e. at t + dt: compare with the desired pose of tick k + 1.
    p_true, a_true = rec["p_true"][:-1], rec["angles_true"][:-1]
    p_des, a_des = rec["p_des"][1:], rec["angles_des"][1:]
    sel = ok[1:] & ok[:-1]
    err = np.linalg.norm(p_true[sel] - p_des[sel], axis=1) * 1e3
    ang = np.degrees(np.abs(np.angle(np.exp(1j * (a_true[sel] - a_des[sel]))))).max()
    return {"position_rms_mm": _f(np.sqrt(np.mean(err**2))), "position_max_mm": _f(err.max()),
            "orientation_max_deg": _f(ang, 4)}


def timing(rec: Recorder, result: LoopResult, clock: str) -> dict:
    stages = rec["stage_s"]
    tick = stages[:, :3].sum(axis=1) * 1e6
    out = {
        "tick_p50_us": _f(np.percentile(tick, 50), 1), "tick_p99_us": _f(np.percentile(tick, 99), 1),
        "tick_max_us": _f(tick.max(), 1), "deadline_misses": int(result.deadline_misses),
        "deadline_rule": ("tick ended after the next period began" if clock == "realtime"
                          else "supervisor tick (read+update+write) longer than the period"),
        "stage_p50_us": {s: _f(np.percentile(stages[:, i], 50) * 1e6, 1) for i, s in enumerate(STAGES)},
        "stage_p99_us": {s: _f(np.percentile(stages[:, i], 99) * 1e6, 1) for i, s in enumerate(STAGES)},
    }
    age = rec["meas_age"][np.isfinite(rec["meas_age"])] * 1e3
    if age.size:
        out["measurement_age_p50_ms"] = _f(np.percentile(age, 50), 3)
        out["measurement_age_p99_ms"] = _f(np.percentile(age, 99), 3)
        out["measurement_age_max_ms"] = _f(age.max(), 3)
    if clock == "realtime":
        j = rec["jitter_s"] * 1e6
        out["wakeup_jitter_p50_us"], out["wakeup_jitter_p99_us"] = _f(np.percentile(j, 50), 1), _f(
            np.percentile(j, 99), 1)
        out["wakeup_jitter_max_us"] = _f(j.max(), 1)
    return out


def collision_truth(rec: Recorder, scenario: Scenario) -> list[dict]:
    """One record per injected collision, from the plant's ground truth (the detection
    fields are filled by the safety pipeline's events where it ran)."""
    t = rec["t"]
    out = []
    for c in scenario.collisions:
        sel = (t >= c.start) & (t <= c.end + 5.0)
        i = c.cable - 1
        force = rec["contact_force"][sel]
        touching = sel & (rec["contact_cable"] == c.cable)
        out.append({
            "cable_true": c.cable, "t_onset": _f(c.start), "t_detected": None, "cable_identified": None,
            "severity": None, "strategy": None, "t_end_true": _f(t[touching].max() if touching.any() else c.end),
            "t_end_detected": None, "peak_contact_force_n": _f(np.nanmax(force) if force.size else 0.0, 2),
            "time_to_relief_s": None,
            "peak_tension_n": _f(np.nanmax(rec["tension_true"][sel, i]) if sel.any() else None, 2),
        })
    return out


def build_summary(rec: Recorder, result: LoopResult, clock: str, scenario: Scenario, extra: dict) -> dict:
    tau_d = rec["tau_d"]
    finite = np.isfinite(tau_d[:, 0])
    return {
        "scenario": scenario.name, "seed": scenario.seed,
        "duration_s": _f(rec.count * extra["period"]), "clock": clock, "ticks": result.ticks,
        "wall_s": _f(result.wall_s), "realtime_factor": _f(rec.count * extra["period"] / result.wall_s, 2),
        "tracking": tracking(rec),
        "tension": {"desired_min_n": _f(tau_d[finite].min() if finite.any() else None),
                    "desired_max_n": _f(tau_d[finite].max() if finite.any() else None),
                    "qp_failures": int(extra["qp_failures"]),
                    "measured_error_max_n": _f(np.nanmax(np.abs(rec["tau_m"] - tau_d)) if finite.any() else None)},
        "timing": timing(rec, result, clock),
        "events": extra.get("events", []),
        "false_alarms": extra.get("false_alarms", 0),
        "collisions": collision_truth(rec, scenario),
        "can": extra.get("can", {}),
        "stopped_by": result.stopped_by,
        "missing_measurement_ticks": extra.get("missing_measurement_ticks", 0),
    }


TIMING_KEYS = ("wall_s", "realtime_factor", "timing")


def write_summary(path: Path, summary: dict) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(summary, indent=2))
    tmp.replace(path)
