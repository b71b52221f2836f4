"""summary.json of a run (BRIEF, contracts), computed from the recorded arrays."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from hil.evaluation.records import Recorder
from hil.runtime.loop import STAGES, LoopResult
from hil.safety.machine import SafetyState
from hil.scenario import Scenario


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


MATCH_GRACE_S = 3.0   # a detection this long after a collision's true end still belongs to it
RELIEF_FORCE_N = 5.0  # contact force under which the person is relieved


def _first(events: list[dict], kind: str, after: float, before: float = np.inf) -> dict | None:
    return next((e for e in events if e["kind"] == kind and after <= e["t"] <= before), None)


def collision_records(rec: Recorder, scenario: Scenario, events: list[dict]) -> tuple[list[dict], int]:
    """One record per injected collision (the plant's truth beside the pipeline's events),
    and the number of detections that match no collision (false alarms)."""
    t = rec["t"]
    # Row k holds the plant's truth after tick k: at t[k] + dt, which is when it touched.
    t_truth = t + (t[1] - t[0] if t.size > 1 else 0.0)
    detections = [e for e in events if e["kind"] == "detected"]
    matched: set[int] = set()
    out = []
    # A collision scheduled after the run's end (a run cut short by --duration) did not happen.
    run_end = float(t_truth[-1]) if t.size else 0.0
    ordered = sorted((c for c in scenario.collisions if c.start < run_end), key=lambda c: c.start)
    for n, c in enumerate(ordered):
        i = c.cable - 1
        # This collision's contact only: the same cable may be pressed again later in the run.
        until_next = ordered[n + 1].start if n + 1 < len(ordered) else np.inf
        touching = (rec["contact_cable"] == c.cable) & (t_truth >= c.start) & (t_truth < until_next)
        t_end_true = float(t_truth[touching].max()) if touching.any() else c.end
        det = next((k for k, e in enumerate(detections) if k not in matched
                    and c.start <= e["t"] <= t_end_true + MATCH_GRACE_S), None)
        k0 = min(int(np.searchsorted(t, c.start)), rec.count - 1)
        record = {"cable_true": c.cable, "t_onset": _f(c.start), "trajectory_time_at_onset": _f(rec["traj_t"][k0]),
                  "t_detected": None, "cable_identified": None, "t_identified": None,
                  "identification_margin": None, "severity": None, "strategy": None, "t_end_true": _f(t_end_true),
                  "t_end_detected": None, "detection_latency_s": None, "end_detection_delay_s": None}
        t_det = None
        if det is not None:
            matched.add(det)
            t_det = detections[det]["t"]
            nxt = detections[det + 1]["t"] if det + 1 < len(detections) else np.inf
            ident = _first(events, "identified", t_det, nxt)
            end = _first(events, "end_detected", t_det, nxt)
            until = end["t"] if end else nxt
            sev = [e["severity"] for e in events
                   if e["kind"] in ("classified", "escalated") and t_det <= e["t"] <= until]
            strat = [e["strategy"] for e in events if e["kind"] == "strategy_started" and t_det <= e["t"] <= until]
            record.update({
                "t_detected": _f(t_det), "detection_latency_s": _f(t_det - c.start),
                "cable_identified": ident["cable"] if ident else None,
                "t_identified": ident["t"] if ident else None,
                "identification_margin": ident.get("margin") if ident else None,
                "identified_by": ident.get("all") if ident else None,
                "severity": sev[-1] if sev else None, "strategy": strat[-1] if strat else None,
                "t_end_detected": end["t"] if end else None,
                "end_detection_delay_s": _f(end["t"] - t_end_true) if end else None,
                "infeasible": any(e["kind"] == "infeasible" and t_det <= e["t"] <= until for e in events),
                "tracking_max_mm_managing": _managing_error_mm(rec, t_det, until),
            })
        # Its contact and what follows for 1 s, on the truth's time, up to the next collision.
        window = (t_truth >= c.start) & (t_truth <= t_end_true + 1.0) & (t_truth < until_next)
        force = rec["contact_force"][window]
        relief = None
        if t_det is not None and force.size and np.nanmax(force) >= RELIEF_FORCE_N:
            # From detection until the contact force, past its first crossing of 5 N, is back under it.
            t_win = t_truth[window]
            above = np.flatnonzero(force >= RELIEF_FORCE_N)
            later = np.flatnonzero((force < RELIEF_FORCE_N) & (np.arange(force.size) > above[0]))
            relief = _f(max(float(t_win[later[0]]) - t_det, 0.0)) if later.size else None
        record.update({
            "peak_contact_force_n": _f(np.nanmax(force) if force.size else 0.0, 2),
            "time_to_relief_s": relief,
            "peak_tension_n": _f(np.nanmax(rec["tension_true"][window, i]) if window.any() else None, 2),
            "tension_after_5s_n": _tension_after(rec, i, t_det, 5.0),
        })
        out.append(record)
    windows = [(c.start, r["t_end_true"] + MATCH_GRACE_S) for c, r in zip(ordered, out, strict=True)]
    false = [e for e in detections if not any(a <= e["t"] <= b for a, b in windows)]
    return out, len(false)


def _managing_error_mm(rec: Recorder, t0: float, t1: float) -> float | None:
    """The platform's largest position error while this collision was managed."""
    t = rec["t"]
    managed = (t >= t0) & (t <= t1) & (rec["safety_state"] == SafetyState.MANAGING.code)
    if not managed.any():
        return None
    return _f(1e3 * np.nanmax(np.linalg.norm(rec["p_true"][managed] - rec["p_des"][managed], axis=1)), 3)


def _tension_after(rec: Recorder, cable: int, t_det: float | None, delay: float) -> float | None:
    """The collided cable's true tension `delay` s after detection (Fig. 9 vs Fig. 11)."""
    if t_det is None:
        return None
    k = np.searchsorted(rec["t"], t_det + delay)
    return _f(rec["tension_true"][k, cable], 2) if k < rec.count else None


def build_summary(rec: Recorder, result: LoopResult, clock: str, scenario: Scenario, extra: dict) -> dict:
    tau_d = rec["tau_d"]
    finite = np.isfinite(tau_d[:, 0])
    collisions, false_alarms = collision_records(rec, scenario, extra.get("events", []))
    return {
        "scenario": scenario.name, "seed": scenario.seed,
        "duration_s": _f(rec.count * extra["period"]), "clock": clock, "ticks": result.ticks,
        "wall_s": _f(result.wall_s), "realtime_factor": _f(rec.count * extra["period"] / result.wall_s, 2)
        if result.wall_s > 0 else None,
        "tracking": tracking(rec),
        "tension": {"desired_min_n": _f(tau_d[finite].min() if finite.any() else None),
                    "desired_max_n": _f(tau_d[finite].max() if finite.any() else None),
                    "qp_failures": int(extra["qp_failures"]),
                    "measured_error_max_n": _f(np.nanmax(np.abs(rec["tau_m"] - tau_d)) if finite.any() else None)},
        "timing": timing(rec, result, clock),
        "events": extra.get("events", []),
        "false_alarms": false_alarms,
        "collisions": collisions,
        "can": extra.get("can", {}),
        "telemetry": extra.get("telemetry", {}),
        "stopped_by": result.stopped_by,
        "supervisor_mode": extra.get("mode", "running"),
        "missing_measurement_ticks": extra.get("missing_measurement_ticks", 0),
    }


TIMING_KEYS = ("wall_s", "realtime_factor", "timing")


def write_summary(path: Path, summary: dict) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(summary, indent=2))
    tmp.replace(path)
