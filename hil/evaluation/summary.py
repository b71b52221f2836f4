"""summary.json of a run (docs/decisions.md, contracts), computed from the recorded arrays."""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from hil.evaluation.records import Recorder
from hil.evaluation.terms import (
    RELIEF_FORCE_N,
    TENSION_AFTER_S,
    collision_window,
    in_any_window,
    wrapped_difference,
)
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
    ang = np.degrees(np.abs(wrapped_difference(a_true[sel], a_des[sel]))).max()
    return {"position_rms_mm": _f(np.sqrt(np.mean(err**2))), "position_max_mm": _f(err.max()),
            "orientation_max_deg": _f(ang, 4)}


def _pct(values: np.ndarray, q: float, scale: float = 1.0, nd: int = 1) -> float | None:
    """The q-th percentile of the finite values times scale, rounded; None when there are none."""
    v = values[np.isfinite(values)]
    return _f(np.percentile(v, q) * scale, nd) if v.size else None


def timing(rec: Recorder, result: LoopResult, clock: str) -> dict:
    """Tick and stage times (us), missed deadlines and skipped periods, measurement ages (ms) per sensor kind,
    and in real time the wake-up latency (us); None where nothing was measured."""
    stages = rec["stage_s"]
    tick = stages[:, :3].sum(axis=1) * 1e6
    out = {
        "tick_p50_us": _pct(tick, 50), "tick_p99_us": _pct(tick, 99), "tick_max_us": _pct(tick, 100),
        "deadline_misses": int(result.deadline_misses),
        "deadline_rule": ("the tick's command went out after its period's deadline (the start of the next)"
                          if clock == "realtime" else "supervisor tick (read+update+write) longer than the period"),
        "skipped_periods": int(result.skipped_periods),
        "stage_p50_us": {s: _pct(stages[:, i], 50, 1e6) for i, s in enumerate(STAGES)},
        "stage_p99_us": {s: _pct(stages[:, i], 99, 1e6) for i, s in enumerate(STAGES)},
    }
    age = rec["meas_age"] * 1e3
    if np.isfinite(age).any():
        out["measurement_age_p50_ms"] = _pct(age, 50, nd=3)
        out["measurement_age_p99_ms"] = _pct(age, 99, nd=3)
        out["measurement_age_max_ms"] = _pct(age, 100, nd=3)
        for kind, key in (("encoder", "encoder_age"), ("dynamometer", "tension_age")):
            out[f"{kind}_age_p50_ms"] = _pct(rec[key] * 1e3, 50, nd=3)
            out[f"{kind}_age_p99_ms"] = _pct(rec[key] * 1e3, 99, nd=3)
    if clock == "realtime":
        j = rec["jitter_s"] * 1e6
        out["wakeup_jitter_p50_us"], out["wakeup_jitter_p99_us"] = _pct(j, 50), _pct(j, 99)
        out["wakeup_jitter_max_us"] = _pct(j, 100)
        out["wakeup_latency_p50_us"], out["wakeup_latency_p99_us"] = _pct(j, 50), _pct(j, 99)
        out["wakeup_latency_max_us"] = _pct(j, 100)
    return out


def _first(events: list[dict], kind: str, after: float, before: float = np.inf) -> dict | None:
    return next((e for e in events if e["kind"] == kind and after <= e["t"] <= before), None)


@dataclass
class CollisionRecord:
    """One injected collision in summary.json: the plant's truth beside the pipeline's events.

    Times in s on the run's clock, forces in N, cables 1..m; None where it did not happen (not
    detected, not identified, no end detected, never relieved)."""

    cable_true: int
    t_onset: float | None
    trajectory_time_at_onset: float | None
    t_end_true: float | None
    t_detected: float | None = None
    cable_identified: int | None = None
    t_identified: float | None = None
    identification_margin: float | None = None
    identified_by: dict | None = None        # every identifier's pick at the identification
    severity: str | None = None
    strategy: str | None = None
    t_end_detected: float | None = None
    detection_latency_s: float | None = None
    end_detection_delay_s: float | None = None
    infeasible: bool | None = None
    tracking_max_mm_managing: float | None = None
    peak_contact_force_n: float | None = None
    time_to_relief_s: float | None = None
    peak_tension_n: float | None = None
    tension_after_5s_n: float | None = None

    def detected(self, events: list[dict], t_det: float, nxt: float, rec: Recorder) -> None:
        """Fill in what the pipeline did between its detection at t_det and the next detection."""
        ident = _first(events, "identified", t_det, nxt)
        end = _first(events, "end_detected", t_det, nxt)
        until = end["t"] if end else nxt
        sev = [e["severity"] for e in events if e["kind"] in ("classified", "escalated") and t_det <= e["t"] <= until]
        strat = [e["strategy"] for e in events if e["kind"] == "strategy_started" and t_det <= e["t"] <= until]
        self.t_detected, self.detection_latency_s = _f(t_det), _f(t_det - self.t_onset)
        if ident:
            self.cable_identified, self.t_identified = ident["cable"], ident["t"]
            self.identification_margin, self.identified_by = ident.get("margin"), ident.get("all")
        self.severity, self.strategy = (sev[-1] if sev else None), (strat[-1] if strat else None)
        if end:
            self.t_end_detected, self.end_detection_delay_s = end["t"], _f(end["t"] - self.t_end_true)
        self.infeasible = any(e["kind"] == "infeasible" and t_det <= e["t"] <= until for e in events)
        self.tracking_max_mm_managing = _managing_error_mm(rec, t_det, until)


def collision_records(rec: Recorder, scenario: Scenario, events: list[dict]) -> tuple[list[dict], int]:
    """One record per injected collision (CollisionRecord, as dicts), and the number of detections
    that match no collision's window (false alarms)."""
    t = rec["t"]
    # Row k holds the plant's truth after tick k: at t[k] + dt, which is when it touched.
    t_truth = t + (t[1] - t[0] if t.size > 1 else 0.0)
    detections = [e for e in events if e["kind"] == "detected"]
    matched: set[int] = set()
    records: list[CollisionRecord] = []
    # A collision scheduled after the run's end (a run cut short by --duration) did not happen.
    run_end = float(t_truth[-1]) if t.size else 0.0
    ordered = sorted((c for c in scenario.collisions if c.start < run_end), key=lambda c: c.start)
    for n, c in enumerate(ordered):
        i = c.cable - 1
        # This collision's contact only: the same cable may be pressed again later in the run.
        until_next = ordered[n + 1].start if n + 1 < len(ordered) else np.inf
        touching = (rec["contact_cable"] == c.cable) & (t_truth >= c.start) & (t_truth < until_next)
        t_end_true = float(t_truth[touching].max()) if touching.any() else c.end
        window = [collision_window(c.start, t_end_true)]
        det = next((k for k, e in enumerate(detections) if k not in matched and in_any_window(e["t"], window)), None)
        k0 = min(int(np.searchsorted(t, c.start)), rec.count - 1)
        record = CollisionRecord(c.cable, _f(c.start), _f(rec["traj_t"][k0]), _f(t_end_true))
        t_det = None
        if det is not None:
            matched.add(det)
            t_det = detections[det]["t"]
            record.detected(events, t_det, detections[det + 1]["t"] if det + 1 < len(detections) else np.inf, rec)
        # Its contact and what follows for 1 s, on the truth's time, up to the next collision.
        contact = (t_truth >= c.start) & (t_truth <= t_end_true + 1.0) & (t_truth < until_next)
        force = rec["contact_force"][contact]
        record.peak_contact_force_n = _f(np.nanmax(force) if force.size else 0.0, 2)
        record.time_to_relief_s = _relief_s(t_truth[contact], force, t_det)
        record.peak_tension_n = _f(np.nanmax(rec["tension_true"][contact, i]) if contact.any() else None, 2)
        record.tension_after_5s_n = _tension_after(rec, i, t_det, TENSION_AFTER_S)
        records.append(record)
    windows = [collision_window(c.start, r.t_end_true) for c, r in zip(ordered, records, strict=True)]
    false = [e for e in detections if not in_any_window(e["t"], windows)]
    return [asdict(r) for r in records], len(false)


def _relief_s(t: np.ndarray, force: np.ndarray, t_det: float | None) -> float | None:
    """From detection until the contact force (N, at times t), past its first crossing of RELIEF_FORCE_N,
    is back under it; None if not detected, never that strong, or never relieved."""
    if t_det is None or not force.size or np.nanmax(force) < RELIEF_FORCE_N:
        return None
    above = np.flatnonzero(force >= RELIEF_FORCE_N)
    later = np.flatnonzero((force < RELIEF_FORCE_N) & (np.arange(force.size) > above[0]))
    return _f(max(float(t[later[0]]) - t_det, 0.0)) if later.size else None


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


@dataclass(frozen=True)
class RunFacts:
    """What a run knows besides its record: counts from the supervisor, its events, the CAN and telemetry side."""

    period: float                      # s
    qp_failures: int
    missing_measurement_ticks: int
    events: list[dict]                 # sorted by time
    mode: str                          # the supervisor's mode at the end
    can: dict
    telemetry: dict
    plant: dict | None = None          # {"mode": inline | process | none, "process": its report}
    realtime: dict | None = None       # what --rt applied, and what it could not


def build_summary(rec: Recorder, result: LoopResult, clock: str, scenario: Scenario, facts: RunFacts) -> dict:
    """summary.json of one run, from its record and facts (docs/decisions.md lists the contract's keys)."""
    tau_d = rec["tau_d"]
    finite = np.isfinite(tau_d[:, 0])
    collisions, false_alarms = collision_records(rec, scenario, facts.events)
    simulated = rec.count * facts.period
    return {
        "scenario": scenario.name, "seed": scenario.seed,
        "duration_s": _f(simulated), "clock": clock, "ticks": result.ticks,
        "wall_s": _f(result.wall_s), "realtime_factor": _f(simulated / result.wall_s, 2) if result.wall_s > 0 else None,
        "tracking": tracking(rec),
        "tension": {"desired_min_n": _f(tau_d[finite].min() if finite.any() else None),
                    "desired_max_n": _f(tau_d[finite].max() if finite.any() else None),
                    "qp_failures": int(facts.qp_failures),
                    "measured_error_max_n": _f(np.nanmax(np.abs(rec["tau_m"] - tau_d)) if finite.any() else None)},
        "timing": timing(rec, result, clock),
        "events": facts.events,
        "false_alarms": false_alarms,
        "collisions": collisions,
        "can": facts.can,
        "telemetry": facts.telemetry,
        "stopped_by": result.stopped_by,
        "supervisor_mode": str(facts.mode),
        "plant": facts.plant,
        "realtime": facts.realtime,
        "missing_measurement_ticks": facts.missing_measurement_ticks,
    }


TIMING_KEYS = ("wall_s", "realtime_factor", "timing")


def write_summary(path: Path, summary: dict) -> None:
    """summary.json atomically: a temporary file, fsync'd, renamed over the path, the folder fsync'd."""
    tmp = path.with_suffix(".tmp")
    with open(tmp, "w") as f:
        f.write(json.dumps(summary, indent=2))
        f.flush()
        os.fsync(f.fileno())
    tmp.replace(path)
    fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
