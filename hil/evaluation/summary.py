"""summary.json of a run (docs/decisions.md, contracts), computed from the recorded arrays."""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from hil.evaluation.records import Rows
from hil.evaluation.terms import (
    RELIEF_FORCE_N,
    TENSION_AFTER_S,
    collision_window,
    in_any_window,
    wrapped_difference,
)
from hil.runtime.loop import STAGES, LoopResult
from hil.safety.machine import JOINED_DURING
from hil.safety.state import PHASES, STATE_NAMES, SafetyState
from hil.scenario import Scenario


def _f(x: float | np.floating | None, nd: int = 3) -> float | None:
    return None if x is None or not np.isfinite(x) else round(float(x), nd)


class Quantiles:
    """Percentiles of a stream of values (s) to within 0.01 %: counts in log-spaced bins from 10 ns to 10 s (values at
    or under 10 ns count as 0, over 10 s as the largest), and the exact maximum. Memory does not grow with the run."""

    LO, HI, STEP = 1e-8, 10.0, 2e-4
    BINS = int(np.ceil(np.log(HI / LO) / np.log1p(STEP)))

    def __init__(self) -> None:
        self.counts = np.zeros(self.BINS + 2, np.int64)
        self.n, self.max = 0, -np.inf

    def add(self, values: np.ndarray) -> None:
        v = values[np.isfinite(values)]
        if not v.size:
            return
        idx = np.zeros(v.size, np.int64)
        pos = v > self.LO
        idx[pos] = np.minimum(np.floor(np.log(v[pos] / self.LO) / np.log1p(self.STEP)).astype(np.int64) + 1,
                              self.BINS + 1)
        self.counts += np.bincount(idx, minlength=self.BINS + 2)
        self.n += v.size
        self.max = max(self.max, float(v.max()))

    def percentile(self, q: float) -> float | None:
        """The q-th percentile as numpy's (linear between the two ranks around q), each rank's value its bin's
        geometric centre; None with no values."""
        if not self.n:
            return None
        if q >= 100.0:
            return self.max
        rank = q / 100.0 * (self.n - 1)
        below = int(np.floor(rank))
        cumulative = np.cumsum(self.counts)
        lo, hi = (self._at_rank(cumulative, r) for r in (below, min(below + 1, self.n - 1)))
        return lo + (rank - below) * (hi - lo)

    def _at_rank(self, cumulative: np.ndarray, r: int) -> float:
        b = int(np.searchsorted(cumulative, r, side="right"))
        return 0.0 if b == 0 else min(self.LO * np.exp((b - 0.5) * np.log1p(self.STEP)), self.max)


def _q(qs: Quantiles, q: float, scale: float = 1.0, nd: int = 1) -> float | None:
    v = qs.percentile(q)
    return None if v is None else _f(v * scale, nd)


STREAM_KEYS = ("t", "p_true", "angles_true", "p_des", "angles_des", "tau_d", "tau_m", "stage_s", "meas_age",
               "encoder_age", "tension_age", "jitter_s", "p_meas", "angles_meas")
TRACK_KEYS = ("t", "p_true", "angles_true", "p_des", "angles_des", "p_meas", "angles_meas")
TIMED = ("tick", *STAGES, "meas_age", "encoder_age", "tension_age", "jitter_s")


class RunStats:
    """What the summary says of the whole run, gathered part by part (bounded memory): tracking, tensions, timing."""

    def __init__(self, settle_s: float = 0.0) -> None:
        self.settle_s = settle_s
        self.rows = 0
        self.t_last: float | None = None
        self._carry: dict | None = None           # the previous part's last row: its truth meets this part's desire
        self.err_sq = 0.0
        self.err_n = 0
        self.err_max = self.ang_max = -np.inf
        self.meas_sq, self.meas_n, self.meas_max, self.meas_ang_max = 0.0, 0, -np.inf, -np.inf   # measured - desired
        self.fk_max = self.fk_ang_max = -np.inf                                                   # measured - true
        self.tau_d_min, self.tau_d_max, self.tension_err_max = np.inf, -np.inf, -np.inf
        self.quantiles = {k: Quantiles() for k in TIMED}

    def add(self, part: dict[str, np.ndarray]) -> None:
        n = part["t"].shape[0]
        if not n:
            return
        self.rows += n
        self.t_last = float(part["t"][-1])
        self._tracking(part)
        tau_d = part["tau_d"]
        finite = np.isfinite(tau_d[:, 0])
        if finite.any():
            self.tau_d_min = min(self.tau_d_min, float(tau_d[finite].min()))
            self.tau_d_max = max(self.tau_d_max, float(tau_d[finite].max()))
            err = np.abs(part["tau_m"] - tau_d)
            if np.isfinite(err).any():
                self.tension_err_max = max(self.tension_err_max, float(np.nanmax(err)))
        stages = part["stage_s"]
        self.quantiles["tick"].add(stages[:, :3].sum(axis=1))
        for i, s in enumerate(STAGES):
            self.quantiles[s].add(stages[:, i])
        for k in ("meas_age", "encoder_age", "tension_age", "jitter_s"):
            self.quantiles[k].add(part[k])

    def _tracking(self, part: dict[str, np.ndarray]) -> None:
        """Platform pose error after settle_s: true (plant) against desired, and measured (the supervisor's forward
        kinematics) against desired and against true. p_true of row k is the state after tick k, i.e. at t + dt: it
        meets the desired pose of row k + 1, and the measured pose of row k + 1 (solved from what tick k + 1 read);
        the measured pose of row k meets the desired one of row k. Rows k and k + 1 are paired only when no period
        was skipped between them."""
        rows = {k: part[k] for k in TRACK_KEYS}
        carried = self._carry is not None
        if carried:
            rows = {k: np.concatenate((self._carry[k], rows[k])) for k in TRACK_KEYS}
        self._carry = {k: rows[k][-1:] for k in TRACK_KEYS}
        settled = rows["t"] >= self.settle_s
        true_ok = settled & np.isfinite(rows["p_true"][:, 0])
        des_ok = settled & np.isfinite(rows["p_des"][:, 0])
        meas_ok = settled & np.isfinite(rows["p_meas"][:, 0])
        gap = np.diff(rows["t"])
        # Row k + 1 is the period after row k: a real-time run's skipped periods break the pairing (the truth of
        # the row before a 30 ms gap against the desired pose after it would be 30 ms of motion, not an error).
        next_ok = gap < 1.5 * np.median(gap) if gap.size else np.zeros(0, bool)
        sel = true_ok[:-1] & des_ok[1:] & next_ok
        if sel.any():
            err = np.linalg.norm(rows["p_true"][:-1][sel] - rows["p_des"][1:][sel], axis=1) * 1e3
            ang = np.degrees(np.abs(wrapped_difference(rows["angles_true"][:-1][sel], rows["angles_des"][1:][sel])))
            self.err_sq += float(np.sum(err**2))
            self.err_n += err.size
            self.err_max, self.ang_max = max(self.err_max, float(err.max())), max(self.ang_max, float(ang.max()))
        own = meas_ok & des_ok
        own[0] &= not carried                              # the previous part's last row: counted with it
        if own.any():
            err = np.linalg.norm(rows["p_meas"][own] - rows["p_des"][own], axis=1) * 1e3
            ang = np.degrees(np.abs(wrapped_difference(rows["angles_meas"][own], rows["angles_des"][own])))
            self.meas_sq += float(np.sum(err**2))
            self.meas_n += err.size
            self.meas_max, self.meas_ang_max = max(self.meas_max, float(err.max())), max(self.meas_ang_max,
                                                                                         float(ang.max()))
        fk = true_ok[:-1] & meas_ok[1:] & next_ok
        if fk.any():
            err = np.linalg.norm(rows["p_meas"][1:][fk] - rows["p_true"][:-1][fk], axis=1) * 1e3
            ang = np.degrees(np.abs(wrapped_difference(rows["angles_meas"][1:][fk], rows["angles_true"][:-1][fk])))
            self.fk_max, self.fk_ang_max = max(self.fk_max, float(err.max())), max(self.fk_ang_max, float(ang.max()))

    def tracking(self) -> dict:
        """True against desired (None on the rig: no truth), measured against desired (what the rig has) and the
        measured pose's own error against the truth (mm, deg)."""
        out = {"position_rms_mm": None, "position_max_mm": None, "orientation_max_deg": None}
        if self.err_n:
            out = {"position_rms_mm": _f(np.sqrt(self.err_sq / self.err_n)), "position_max_mm": _f(self.err_max),
                   "orientation_max_deg": _f(self.ang_max, 4)}
        out["measured"] = {
            "position_rms_mm": _f(np.sqrt(self.meas_sq / self.meas_n)) if self.meas_n else None,
            "position_max_mm": _f(self.meas_max) if self.meas_n else None,
            "orientation_max_deg": _f(self.meas_ang_max, 4) if self.meas_n else None,
            "estimate_error_max_mm": _f(self.fk_max) if np.isfinite(self.fk_max) else None,
            "estimate_error_max_deg": _f(self.fk_ang_max, 4) if np.isfinite(self.fk_ang_max) else None,
        }
        return out

    def tension(self, qp_failures: int) -> dict:
        return {"desired_min_n": _f(self.tau_d_min), "desired_max_n": _f(self.tau_d_max),
                "qp_failures": int(qp_failures), "measured_error_max_n": _f(self.tension_err_max)}

    def timing(self, result: LoopResult, clock: str) -> dict:
        """Tick and stage times (us), missed deadlines and skipped periods, measurement ages (ms) per sensor kind,
        and in real time the wake-up latency (us); None where nothing was measured."""
        qs = self.quantiles
        out = {
            "tick_p50_us": _q(qs["tick"], 50, 1e6), "tick_p99_us": _q(qs["tick"], 99, 1e6),
            "tick_max_us": _q(qs["tick"], 100, 1e6),
            "deadline_misses": int(result.deadline_misses),
            "deadline_rule": ("the tick's command went out after its period's deadline (the start of the next)"
                              if clock == "realtime" else "supervisor tick (read+update+write) longer than the period"),
            "skipped_periods": int(result.skipped_periods),
            "stage_p50_us": {s: _q(qs[s], 50, 1e6) for s in STAGES},
            "stage_p99_us": {s: _q(qs[s], 99, 1e6) for s in STAGES},
        }
        if clock == "realtime":
            out["compiled_in_loop"] = list(result.compiled)   # each a stall: a warm-up's gap
        if qs["meas_age"].n:
            age = qs["meas_age"]
            out["measurement_age_p50_ms"], out["measurement_age_p99_ms"] = _q(age, 50, 1e3, 3), _q(age, 99, 1e3, 3)
            out["measurement_age_max_ms"] = _q(age, 100, 1e3, 3)
            for name, key in (("encoder", "encoder_age"), ("dynamometer", "tension_age")):
                out[f"{name}_age_p50_ms"] = _q(qs[key], 50, 1e3, 3)
                out[f"{name}_age_p99_ms"] = _q(qs[key], 99, 1e3, 3)
        if clock == "realtime":
            j = qs["jitter_s"]
            for name in ("wakeup_jitter", "wakeup_latency"):
                out[f"{name}_p50_us"], out[f"{name}_p99_us"] = _q(j, 50, 1e6), _q(j, 99, 1e6)
                out[f"{name}_max_us"] = _q(j, 100, 1e6)
        return out


def run_stats(rec) -> RunStats:
    """RunStats over every part of a record (a Recorder or a hil.evaluation.chunks.RunRecord)."""
    stats = RunStats()
    for part in rec.parts(STREAM_KEYS):
        stats.add(part)
    return stats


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
    cables_managed: list[int] | None = None  # every cable its management covered (two: a twin pair managed both)
    t_end_detected: float | None = None
    detection_latency_s: float | None = None
    end_detection_delay_s: float | None = None
    infeasible: bool | None = None
    tracking_max_mm_managing: float | None = None
    peak_contact_force_n: float | None = None
    t_contact_5n: float | None = None        # when the true contact force first reached 5 N (RELIEF_FORCE_N)
    detected_after_5n_s: float | None = None  # t_detected - t_contact_5n (negative: detected before)
    time_to_relief_s: float | None = None
    peak_tension_n: float | None = None
    tension_after_5s_n: float | None = None
    contact_at_end_n: float | None = None     # the true contact force when the end was declared (> 0: hand there)
    peak_contact_recovering_n: float | None = None   # the most while recovering (> 0: wound into the hand)
    redetected_in_recovery: int | None = None  # detections during its recovery (the hand felt again)
    probes: int | None = None                 # probes of its released cables before the end (end_probe)
    hands_felt: int | None = None             # of them, those that felt the hand (and the ends held by a bend)
    bends_felt: int | None = None             # ends held because a managed cable's length did not close
    peak_contact_probing_n: float | None = None   # the most true contact force while a probe wound back
    state_at_onset: str | None = None         # the pipeline's state when the hand arrived (managing, recovering:
    #                                           another collision was being handled: a second person)
    phase_at_onset: str | None = None         # its phase then (safety.state.PHASES: ramp, armed, probing, ...)
    managed_at_onset: list[int] | None = None  # the cables another collision managed when the hand arrived
    visible: bool | None = None               # whether a passive detector can see a press on this cable with those
    #                                           cables managed (safety.others.visibility at the pose; None: none were)
    contact_rise_n: float | None = None       # the most its contact rose over its value at detection (N)
    made_worse: bool | None = None            # managed cables without it, its contact up over 1 N since detection
    #                                           and still at 5 N or more 1.5 s after it (None: not detected)
    during: str | None = None                 # the phase it was detected in (safety.state.PHASES: monitoring for a
    #                                           first press; ramp, armed, probing or recovering for one that joined)

    def detected(self, events: list[dict], t_det: float, nxt: float, fresh: float, rec: Rows) -> None:
        """Fill in what the pipeline did between its detection at t_det and the next detection (nxt, s), its
        management until the next detection from monitoring (fresh, s: the presses that join it do not end it)."""
        ident = _first(events, "identified", t_det, nxt)
        end = _first(events, "end_detected", t_det, fresh)
        until = _management_end(events, t_det, fresh)
        sev = [e["severity"] for e in events if e["kind"] in ("classified", "escalated") and t_det <= e["t"] <= until]
        # (not the next detection's own: a press that joins this collision during its management starts there)
        started = [e for e in events if e["kind"] == "strategy_started" and t_det <= e["t"] <= until and e["t"] < nxt]
        strat = [e["strategy"] for e in started]
        self.cables_managed = sorted({e["cable"] for e in started}) or None
        det = _first(events, "detected", t_det, t_det)
        if det is not None:
            self.during = det.get("phase") or DURING_PHASE.get(det.get("during"), "monitoring")
        if det is not None and det.get("during") in JOINED_DURING:
            # a press that joined a collision being handled: its own cables, not those the collision already had
            both = _first(events, "managing_both", t_det, t_det)
            self.cables_managed = sorted(set(both["cables"]) if both else {det["cable"]})
        self.t_detected, self.detection_latency_s = _f(t_det), _f(t_det - self.t_onset)
        if ident:
            self.cable_identified, self.t_identified = ident["cable"], ident["t"]
            self.identification_margin, self.identified_by = ident.get("margin"), ident.get("all")
        self.severity, self.strategy = (sev[-1] if sev else None), (strat[-1] if strat else None)
        if end:
            self.t_end_detected, self.end_detection_delay_s = end["t"], _f(end["t"] - self.t_end_true)
        self.infeasible = any(e["kind"] == "infeasible" and t_det <= e["t"] <= until for e in events)
        self.tracking_max_mm_managing = _managing_error_mm(rec, t_det, until)


# The phase of a detection event's `during`, where the event has no `phase` of its own (older records; recovery).
DURING_PHASE = {"monitoring": "monitoring", "recovery": "recovering", JOINED_DURING[1]: "recovering"}
CONTACT_KEYS = ("contact_forces", "contact_force", "contact_cable")
WINDOW_KEYS = (*CONTACT_KEYS, "tension_true", "traj_t", "safety_state", "p_true", "p_des")


def cable_contact(rows, cable: int) -> tuple[np.ndarray, np.ndarray]:
    """The hand on `cable` (1..m) in rows holding CONTACT_KEYS: its true contact force (n,) N, 0 where none, and
    whether it touches (n,) bool. From the per-cable column (NaN where no hand touches), or, in a record from before
    that column (NaN throughout while the one-hand columns name a cable), from the one hand's where it was on that
    cable."""
    forces = rows["contact_forces"][:, cable - 1]
    if np.isnan(forces).all() and (np.nan_to_num(rows["contact_cable"]) > 0).any():
        on = rows["contact_cable"] == cable
        return np.where(on, rows["contact_force"], 0.0), on
    on = np.isfinite(forces)
    return np.where(on, forces, 0.0), on


CONTACT_TAIL_S = 2.0      # s: how long past its scheduled end a contact is looked for (the hand leaves on schedule)


def collision_records(rec, scenario: Scenario, events: list[dict], period: float,
                      robot=None, slack_n: float = 2.0) -> tuple[list[dict], int]:
    """One record per injected collision (CollisionRecord, as dicts), and the number of detections that match no
    collision's window (false alarms). `rec`: a Recorder or a RunRecord, read collision by collision (`window`);
    robot (hil.runtime.model's): where given, the `visible` class of a hand arriving while others are managed (the
    managed cables and those measured under slack_n N taken as the sources, as the pipeline does).
    Hands may overlap in time on different cables: each collision reads its own cable's contact, up to the next
    collision on that cable, and takes the first unmatched detection in its window that names its cable (else the
    first that names no cable another hand touched then)."""
    detections = [e for e in events if e["kind"] == "detected"]
    matched: set[int] = set()
    records: list[CollisionRecord] = []
    # Row k holds the plant's truth after tick k: at t[k] + period, which is when it touched. A collision
    # scheduled after the run's end (a run cut short by --duration) did not happen.
    run_end = rec.t_end + period if rec.count else 0.0
    ordered = sorted((c for c in scenario.collisions if c.start < run_end), key=lambda c: c.start)
    phased = "safety_phase" in rec.shapes
    keys = (*WINDOW_KEYS, "angles_des", "tau_m", *(("safety_phase",) if phased else ()))
    for n, c in enumerate(ordered):
        i = c.cable - 1
        # This collision's contact only: the same cable may be pressed again later in the run.
        until_next = next((o.start for o in ordered[n + 1:] if o.cable == c.cable), np.inf)
        search = min(until_next, c.end + CONTACT_TAIL_S)
        first = rec.window(c.start - 2 * period, search, (*CONTACT_KEYS, "traj_t"))
        t_truth = first["t"] + period
        touching = cable_contact(first, c.cable)[1] & (t_truth >= c.start) & (t_truth < until_next)
        t_end_true = float(t_truth[touching].max()) if touching.any() else c.end
        det = _matching_detection(detections, matched, c, collision_window(c.start, t_end_true), ordered)
        k0 = min(int(np.searchsorted(first["t"], c.start)), first.count - 1)
        record = CollisionRecord(c.cable, _f(c.start), _f(first["traj_t"][k0]) if first.count else None,
                                 _f(t_end_true))
        t_det, hi = None, t_end_true + 1.0
        if det is not None:
            matched.add(det)
            t_det = detections[det]["t"]
            nxt = detections[det + 1]["t"] if det + 1 < len(detections) else np.inf
            fresh = next((e["t"] for e in detections[det + 1:] if e.get("during") not in JOINED_DURING), np.inf)
            hi = max(hi, t_det + TENSION_AFTER_S + 2 * period, min(_management_end(events, t_det, fresh), run_end))
            rows = rec.window(c.start - 2 * period, hi, keys)
            record.detected(events, t_det, nxt, fresh, rows)
        else:
            rows = rec.window(c.start - 2 * period, hi, keys)
        if rows.count:
            k_on = min(int(np.searchsorted(rows["t"], c.start)), rows.count - 1)
            record.state_at_onset = STATE_NAMES.get(int(rows["safety_state"][k_on]))
            if phased and np.isfinite(rows["safety_phase"][k_on]):
                record.phase_at_onset = PHASES[int(rows["safety_phase"][k_on])]
            _class_at_onset(record, events, rows, k_on, robot, slack_n)
        # Its contact and what follows for 1 s, on the truth's time, up to the next collision on its cable.
        t_truth = rows["t"] + period
        contact = (t_truth >= c.start) & (t_truth <= t_end_true + 1.0) & (t_truth < until_next)
        force = cable_contact(rows, c.cable)[0][contact]
        record.peak_contact_force_n = _f(np.nanmax(force) if force.size else 0.0, 2)
        pressed = np.flatnonzero(force >= RELIEF_FORCE_N)
        if pressed.size:
            record.t_contact_5n = _f(float(t_truth[contact][pressed[0]]))
            record.detected_after_5n_s = _f(t_det - record.t_contact_5n) if t_det is not None else None
        record.time_to_relief_s = _relief_s(t_truth[contact], force, t_det)
        _worse(record, t_truth[contact], force, t_det)
        record.peak_tension_n = _f(np.nanmax(rows["tension_true"][contact, i]) if contact.any() else None, 2)
        record.tension_after_5s_n = _tension_after(rows, i, t_det, TENSION_AFTER_S)
        if t_det is not None:
            _probes(record, rec, events, t_det, min(until_next, run_end), period)
        if record.t_end_detected is not None:
            _recovery(record, rec, events, min(until_next, run_end), period)
        records.append(record)
    windows = [collision_window(c.start, r.t_end_true) for c, r in zip(ordered, records, strict=True)]
    false = [e for e in detections if not in_any_window(e["t"], windows)]
    return [asdict(r) for r in records], len(false)


def _matching_detection(detections: list[dict], matched: set[int], c, window, ordered) -> int | None:
    """The index of collision c's detection: the first unmatched one in its window naming its cable, else the first
    naming no cable another hand touched then (its scheduled time and CONTACT_TAIL_S: that hand's); else None."""
    inside = [k for k, e in enumerate(detections) if k not in matched and in_any_window(e["t"], [window])]
    own = [k for k in inside if detections[k].get("cable") == c.cable]
    if own:
        return own[0]

    def others_hand(e: dict) -> bool:
        return any(o is not c and o.cable == e.get("cable") and o.start <= e["t"] <= o.end + CONTACT_TAIL_S
                   for o in ordered)

    free = [k for k in inside if not others_hand(detections[k])]
    return free[0] if free else None


def _class_at_onset(record: CollisionRecord, events: list[dict], rows, k_on: int, robot, slack_n: float) -> None:
    """The cables another collision managed when this hand arrived (the strategies started since the last detection
    from monitoring), and with a robot, whether a press on this cable is visible then (safety.others.visibility at
    the desired pose of that row, those cables and the ones measured under slack_n N its sources)."""
    if record.state_at_onset not in (SafetyState.MANAGING, SafetyState.RECOVERING):
        return
    t_on = record.t_onset
    start = max((e["t"] for e in events if e["kind"] == "detected" and e["t"] <= t_on
                 and e.get("during") not in JOINED_DURING), default=None)
    if start is None:
        return
    managed = sorted({e["cable"] for e in events if e["kind"] == "strategy_started" and start <= e["t"] <= t_on})
    if not managed or record.cable_true in managed:
        return
    record.managed_at_onset = managed
    if robot is not None:
        from hil.runtime.model import igem
        from hil.runtime.pose import rotation
        from hil.safety.others import VISIBLE_SHARE, visibility

        geo = igem(robot, rows["p_des"][k_on], rotation(rows["angles_des"][k_on]))
        sources = rows["tau_m"][k_on] < slack_n
        sources[[k - 1 for k in managed]] = True
        share = visibility(geo.w, robot.stiffness / geo.length, sources)[record.cable_true - 1]
        record.visible = bool(share > VISIBLE_SHARE)


def _management_end(events: list[dict], t_det: float, nxt: float) -> float:
    """When the management that began at t_det ended: its end detected, else the next detection (inf: never)."""
    end = _first(events, "end_detected", t_det, nxt)
    return end["t"] if end else nxt


def _recovery(record: CollisionRecord, rec, events: list[dict], until: float, period: float) -> None:
    """What the collision's end and recovery met of the hand, from its end (detected) until `until` (the next
    collision or the run's end): the true contact force at the end and its most while recovering, and the
    detections during recovery."""
    t_end = record.t_end_detected
    rows = rec.window(t_end - period, until, (*CONTACT_KEYS, "safety_state"))
    if not rows.count:
        return
    force = cable_contact(rows, record.cable_true)[0]
    k = min(int(np.searchsorted(rows["t"], t_end)), rows.count - 1)
    record.contact_at_end_n = _f(force[k], 2)
    recovering = rows["safety_state"] == SafetyState.RECOVERING.code
    record.peak_contact_recovering_n = _f(np.max(force[recovering]) if recovering.any() else 0.0, 2)
    record.redetected_in_recovery = sum(e["kind"] == "detected" and e.get("during") == "recovery"
                                        and t_end <= e["t"] < until for e in events)


PROBE_OVER = ("hand_felt", "probe_stopped", "end_detected")
PROBE_SETTLE_S = 0.2      # s: the contact a felt probe leaves while the release pays out again, counted with it


def _probes(record: CollisionRecord, rec, events: list[dict], t_det: float, until: float, period: float) -> None:
    """The probes between detection and `until`: how many, how many felt the hand, the most contact while probing."""
    inside = [e for e in events if t_det <= e["t"] < until]
    starts = [e["t"] for e in inside if e["kind"] == "probe_started"]
    record.probes = len(starts)
    record.hands_felt = sum(e["kind"] == "hand_felt" for e in inside)
    record.bends_felt = sum(e["kind"] == "hand_felt" and e.get("by") == "length" for e in inside)
    peak = 0.0
    for t0 in starts:
        t1 = next((e["t"] for e in inside if e["kind"] in PROBE_OVER and e["t"] >= t0), until)
        rows = rec.window(t0 - period, min(t1 + PROBE_SETTLE_S, until), CONTACT_KEYS)
        if rows.count:
            peak = max(peak, float(np.max(cable_contact(rows, record.cable_true)[0])))
    record.peak_contact_probing_n = _f(peak, 2)


def _relief_s(t: np.ndarray, force: np.ndarray, t_det: float | None) -> float | None:
    """From detection until the contact force (N, at times t), past its first crossing of RELIEF_FORCE_N,
    is back under it; None if not detected, never that strong, or never relieved."""
    if t_det is None or not force.size or np.nanmax(force) < RELIEF_FORCE_N:
        return None
    above = np.flatnonzero(force >= RELIEF_FORCE_N)
    later = np.flatnonzero((force < RELIEF_FORCE_N) & (np.arange(force.size) > above[0]))
    return _f(max(float(t[later[0]]) - t_det, 0.0)) if later.size else None


WORSE_RISE_N = 1.0       # N over its value at detection: the touched cable loaded by managing others
WORSE_AFTER_S = 1.5      # s after detection by which it must be under RELIEF_FORCE_N again


def _worse(record: CollisionRecord, t: np.ndarray, force: np.ndarray, t_det: float | None) -> None:
    """contact_rise_n and made_worse of a detected collision, from its contact force (N) at times t (s): managed
    cables that exclude the touched one, its contact more than WORSE_RISE_N over its value at detection, and still
    at RELIEF_FORCE_N or more WORSE_AFTER_S after the detection."""
    if t_det is None or not force.size:
        return
    k = min(int(np.searchsorted(t, t_det)), force.size - 1)
    rise = float(np.max(force[k:]) - force[k])
    record.contact_rise_n = _f(rise, 2)
    excluded = record.cable_true not in (record.cables_managed or ())
    late = force[t >= t_det + WORSE_AFTER_S]
    record.made_worse = bool(excluded and rise > WORSE_RISE_N and late.size and np.max(late) >= RELIEF_FORCE_N)


def _managing_error_mm(rec: Rows, t0: float, t1: float) -> float | None:
    """The platform's largest position error while this collision was managed."""
    t = rec["t"]
    managed = (t >= t0) & (t <= t1) & (rec["safety_state"] == SafetyState.MANAGING.code)
    if not managed.any():
        return None
    return _f(1e3 * np.nanmax(np.linalg.norm(rec["p_true"][managed] - rec["p_des"][managed], axis=1)), 3)


def _tension_after(rec: Rows, cable: int, t_det: float | None, delay: float) -> float | None:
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
    record: dict | None = None         # the record on disk: parts, rows written and lost, the writer's error
    started_unix_s: float | None = None    # s, Unix time of loop time 0 (the CAN log's epoch)
    robot: object | None = None        # hil.runtime.model's robot: the collisions' `visible` class (None: not told)
    slack_n: float = 2.0               # N: safety.slack_tension (a cable under it is a source, as the managed ones)


def build_summary(rec, result: LoopResult, clock: str, scenario: Scenario, facts: RunFacts,
                  stats: RunStats | None = None) -> dict:
    """summary.json of one run, from its record (a Recorder, or the run's RunRows read part by part), its stats (read
    from the record when None) and facts (docs/decisions.md lists the contract's keys)."""
    stats = stats if stats is not None else run_stats(rec)
    collisions, false_alarms = collision_records(rec, scenario, facts.events, facts.period, facts.robot,
                                                 facts.slack_n)
    simulated = result.ticks * facts.period
    return {
        "scenario": scenario.name, "seed": scenario.seed, "cables": rec.shapes["q"][0],
        "duration_s": _f(simulated), "clock": clock, "ticks": result.ticks,
        "started_unix_s": facts.started_unix_s,
        "wall_s": _f(result.wall_s), "realtime_factor": _f(simulated / result.wall_s, 2) if result.wall_s > 0 else None,
        "tracking": stats.tracking(),
        "tension": stats.tension(facts.qp_failures),
        "timing": stats.timing(result, clock),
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
        "record": facts.record,
    }


TIMING_KEYS = ("wall_s", "realtime_factor", "timing", "started_unix_s")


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
