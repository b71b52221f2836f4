"""The collision state machine: one per supervisor, stepped once a tick; it sequences the pure functions of the package.

Its diagram, safety.state.TRANSITIONS as safety.state.diagram() writes it (a test holds this text to the table):

    monitoring  --detected--> identifying
    identifying --strategy_started--> managing
    managing    --joined--> managing
    managing    --end_detected--> recovering
    recovering  --loaded_again--> managing
    recovering  --joined--> managing
    recovering  --recovered--> monitoring

monitoring: dtau against T_h (eq. 10); on detection the trajectory is held at once (docs/decisions.md, point 6).
identifying: identify_delay later (point 7), identify on dtau averaged over identify_window, classify (eq. 17),
    start the strategy. When the two largest dtau are twins (identification.twins: the cables a press raises
    alike) within a ratio of both_within, the touched one cannot be told apart: both are managed.
managing: the strategy's action on every managed cable; |f_eq| (eq. 17 without the managed cables, same window)
    above severe_force
    makes a minor collision severe (with strategy `auto`, Strategy 2's release starts then). The end:
    |f_eq| < end_force held for end_hold, counted once the management ramp is over (point 10). With end_probe, a
    released cable hangs slack and tells nothing of a hand still on it: it is first wound back at probe_speed
    (the probe), and the end is declared once every release is wound back, |f_eq| quiet, with no released cable's
    windowed dtau over probe_threshold (and over what it carried 0.5 s before, if taut then); one over it is
    the hand (event `hand_felt`): paid out again, probed end_hold later. |f_eq| over severe_force stops a probe
    (`probe_stopped`).
recovering: back to nominal over recovery_duration (point 11); a recovering cable loaded T_h (windowed) over both
    its desired tension and the tension it held when the end was declared sends them back to managing (a managed
    cable's locked drum can hold it a few N over its lowered desired tension: that is not a hand).
A second person (point 12): while recovering (detect_in_recovery) and in every phase of the management
    (detect_in_management), a cable outside the collision whose windowed dtau exceeds what the managed and slack
    cables make it carry (safety.others) by the phase's limit for others_hold is pressed (recovering: T_h; the
    ramp: ramp_excess; a probe: probe_excess; after: managing_excess; None: that phase not watched). It joins the
    collision's managed cables: during management on a ramp of its own (the others' go on, a probe stops), during
    recovery with the whole collision managed again.
end_rule "paper", escalate False, release_ratchet False: the paper as printed (config/craft-paper-literal.yaml):
    eq. (17) alone from the strategy's start, classification once, one eq. (19) release.
Every transition is a time-stamped event (cables 1..m in events); the action computed at tick k is
applied at tick k + 1 (point 5).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .action import Action
from .classification import equivalent_force, severity
from .closure import length_residual, path_excess
from .identification import (
    IDENTIFIERS,
    RISE_BASE_S,
    RISE_WINDOW_S,
    composite_ranking,
    identify,
    rise_lead,
    twins,
)
from .management import CableAction, next_release, recovery_action, release_floor, release_length, strategy1_action
from .others import VISIBLE_SHARE, expected_errors, outside_pinv, visibility
from .signals_kernel import signals_into
from .state import (
    TRANSITIONS,
    Collision,
    Managed,
    SafetyConfig,
    SafetyInputs,
    SafetyState,
    TickSignals,
    Transition,
)

__all__ = [
    "Collision",
    "CollisionSupervisor",
    "Managed",
    "SafetyConfig",
    "SafetyInputs",
    "SafetyState",
    "TickSignals",
    "TransitionError",
    "pair_partner",
]

PROBED_M = 5e-4     # m: a release wound back to within this is wound back (the probe is over)
PROBE_SAMPLE_S = 0.05     # s between the probe's kept samples
PROBE_LOOKBACK_S = 0.5    # s: a hand felt is a rise of probe_threshold within this (5 mm of wind-back at 10 mm/s)
JOINED_DURING = ("another cable's management", "another cable's recovery")   # `during` of a press that joins
SOURCES_KEPT = 16   # sets of sources whose pseudo-inverse and visible cables are kept (then all dropped)
QUIET_EVERY = 250   # ticks between the kept quiet dtau (the model's own error, before a detection)


class TransitionError(RuntimeError):
    """A state change that is not an edge of safety.state.TRANSITIONS (a bug of the machine, never of its input)."""


_EDGES = {(t.source, t.target, t.trigger): t for t in TRANSITIONS}


class CollisionSupervisor:
    """The pipeline's state machine (the module's docstring); `step` once a tick. Its state changes only through
    `_enter`, along the edges of safety.state.TRANSITIONS; `taken` counts the edges taken."""

    def __init__(self, cfg: SafetyConfig, tau_min: np.ndarray, tau_max: np.ndarray, rate_hz: float):
        self.cfg = cfg
        self.dt = 1.0 / rate_hz
        self.tau_min, self.tau_max = tau_min.copy(), tau_max.copy()
        # The last identify_window of dtau, oldest row first (rows shift by one each tick), and how many are real.
        self.window = np.zeros((max(1, round(cfg.identify_window * rate_hz)), len(tau_min)))
        self.window_rows = 0
        self._state = SafetyState.MONITORING
        self.taken: dict[Transition, int] = {}
        self._handlers = {SafetyState.MONITORING: self._on_monitoring, SafetyState.IDENTIFYING: self._on_identifying,
                          SafetyState.MANAGING: self._on_managing, SafetyState.RECOVERING: self._on_recovering}
        self.t_detected = 0.0
        self.collision: Collision | None = None
        self.recovery_start: tuple[float, CableAction] | None = None
        self.events: list[dict] = []
        self.signals = TickSignals(np.zeros(len(tau_min)), np.zeros(len(tau_min)))
        self.action = Action.nominal(tau_max)
        self._mask_cables: tuple[int, ...] = ()
        self._mask = np.zeros(len(tau_min), np.bool_)
        # The model's own error before a detection: the window's mean dtau kept every QUIET_EVERY ticks while
        # monitoring, the older of the last two used (0.25 to 0.5 s before the detection, before the press rose).
        self._before = np.zeros((2, len(tau_min)))
        self._before_length = np.full((2, len(tau_min)), np.nan)   # the length residuals at the same ticks
        self._before_ticks = 0
        self._over = np.zeros(len(tau_min), np.int64)       # ticks each outside cable has been over (others_hold)
        self._hold_ticks = max(1, round(cfg.others_hold * rate_hz))
        self._pinv_key: tuple | None = None
        self._pinv = np.zeros((6, 6))
        self._visible = np.ones(len(tau_min), np.bool_)   # the cables a press shows on, with the current sources
        self._by_sources: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}   # (pinv, visible) per sources and pose
        self.residual = np.full(len(tau_min), np.nan)       # the last tick's outside excess (N), NaN when not watched
        # dtau's last RISE_WINDOW_S + RISE_BASE_S (a ring, row k % n), for the twins' rise times (twin_lead only).
        self.rate_hz = rate_hz
        n_rise = round((RISE_WINDOW_S + RISE_BASE_S) * rate_hz) + 1 if cfg.twin_lead > 0 else 0
        self._rise, self._rise_rows = np.zeros((n_rise, len(tau_min))), 0

    @property
    def state(self) -> SafetyState:
        return self._state

    def _enter(self, target: SafetyState, trigger: str) -> None:
        """The one place the state changes: along the edge (state, target, trigger) of TRANSITIONS, or
        TransitionError."""
        edge = _EDGES.get((self._state, target, trigger))
        if edge is None:
            raise TransitionError(f"no transition {self._state} --{trigger}--> {target} in safety.state.TRANSITIONS")
        self.taken[edge] = self.taken.get(edge, 0) + 1
        self._state = target

    # -- events -----------------------------------------------------------------------

    def _event(self, t: float, kind: str, cable: int | None = None, **data: object) -> None:
        ev = {"t": round(t, 4), "kind": kind}
        if cable is not None:
            ev["cable"] = cable + 1
        ev.update({k: (round(v, 4) if isinstance(v, float) else v) for k, v in data.items()})
        self.events.append(ev)

    # -- the tick ---------------------------------------------------------------------

    def step(self, inp: SafetyInputs) -> Action:
        """One tick of the pipeline: the action for the next tick; `signals` and `events` updated."""
        m = len(self.tau_min)
        dtau, g, mean = np.empty(m), np.empty(m), np.empty(m)
        self.window_rows = min(self.window_rows + 1, len(self.window))
        c = self.collision
        f_eq, over = signals_into(inp.u, inp.tau_m, inp.tau_d, self.window, self.window_rows, self._managed_mask(c),
                                  c is not None and self.cfg.end_rule != "paper", self.cfg.threshold, dtau, g, mean)
        sig = self.signals
        sig.dtau, sig.g, sig.f_eq = dtau, g, f_eq
        if len(self._rise):
            self._rise[self._rise_rows % len(self._rise)] = dtau
            self._rise_rows += 1
        self._handlers[self._state](inp, dtau, mean, over)
        sig.state, sig.phase = self.state, self._phase(inp.t)
        sig.collided = 0 if self.collision is None else self.collision.cable + 1
        return self.action

    # -- one handler per state --------------------------------------------------------

    def _on_monitoring(self, inp: SafetyInputs, dtau: np.ndarray, mean: np.ndarray, over: bool) -> None:
        """Eq. (10) on this tick's dtau: a detection, or the quiet signals kept."""
        if over:
            self._detected(inp, dtau, mean)
        else:
            self._keep_quiet(inp, mean)

    def _on_identifying(self, inp: SafetyInputs, dtau: np.ndarray, mean: np.ndarray, over: bool) -> None:
        """identify_delay after the detection: identify, classify, start the strategy."""
        if inp.t - self.t_detected >= self.cfg.identify_delay - 1e-9:
            self._start(inp, mean)

    def _on_managing(self, inp: SafetyInputs, dtau: np.ndarray, mean: np.ndarray, over: bool) -> None:
        """A press elsewhere joins the collision; else the management's tick (escalation, release, the end)."""
        pressed = self._pressed_elsewhere(inp, mean, self._management_limit(inp.t))
        if pressed:
            self._join(inp, mean, pressed, JOINED_DURING[0])
        else:
            self._manage(inp, mean)

    def _on_recovering(self, inp: SafetyInputs, dtau: np.ndarray, mean: np.ndarray, over: bool) -> None:
        """A recovering cable loaded again, or a press elsewhere, manages the collision again; else recovery."""
        c = self.collision
        # windowed, as end_tension: one tick of noise on a cable taking the weight back is not a hand
        again = [i for i in c.cables
                 if mean[i] + inp.tau_d[i] - max(inp.tau_d[i], c.end_tension[i]) > self.cfg.threshold]
        watching = self.cfg.detect_in_recovery and not again
        pressed = self._pressed_elsewhere(inp, mean, self.cfg.threshold if watching else None)
        if again:
            self._resume(inp, mean, again[0])
        elif pressed:
            self._join(inp, mean, pressed, JOINED_DURING[1])
        else:
            self._recover(inp)

    # -- the steps -----------------------------------------------------------------------

    def _managed_mask(self, c: Collision | None) -> np.ndarray:
        """(m,) bool: the cables of collision c (none without one), the ones f_eq leaves out."""
        cables = () if c is None else c.cables
        if cables != self._mask_cables:
            self._mask = np.zeros(len(self.tau_min), np.bool_)
            self._mask[list(cables)] = True
            self._mask_cables = cables
        return self._mask

    def _detected(self, inp: SafetyInputs, dtau: np.ndarray, mean: np.ndarray) -> None:
        """Eq. (10) fired on this tick's dtau (m,) N: hold the trajectory at once; identify identify_delay later (at
        once on the window's mean (m,) N when that delay is 0)."""
        self._event(inp.t, "detected", int(np.argmax(dtau)), dtau_max=float(np.max(dtau)),
                    during=SafetyState.MONITORING)
        self._enter(SafetyState.IDENTIFYING, "detected")
        self.t_detected = inp.t
        self.action = replace(self.action, time_scale=0.0 if self.cfg.pause else 1.0)
        if self.cfg.identify_delay <= 0.0:
            self._start(inp, mean)

    def _start(self, inp: SafetyInputs, mean: np.ndarray) -> None:
        t, cfg = inp.t, self.cfg
        # Every identifier on the same signal (for the reports); the configured one decides.
        picks = self._picks(inp, mean)
        cable, margin = picks[cfg.identifier]
        first = self._twin_first(inp, mean) if cfg.twin_lead > 0 else None
        if first is not None:
            cable, lead_s = first
            self._identified(inp, mean, picks, cable, margin, identifier="twin_lead",
                             detail=f"rose {1e3 * lead_s:.0f} ms before its twin "
                                    f"(twin_lead {1e3 * cfg.twin_lead:g} ms)")
        else:
            self._identified(inp, mean, picks, cable, margin)
        cables = [cable]
        partner = None if first is not None else pair_partner(mean, inp.w, cable, cfg.both_within)
        if partner is not None:
            cables.append(partner)
            ratio = float(max(mean[cable], mean[partner]) / min(mean[cable], mean[partner]))
            self._event(t, "managing_both", cable, cables=[cable + 1, partner + 1], ratio=ratio,
                        detail=f"the two largest dtau are twins within {cfg.both_within:g} times: "
                               "which one is touched is not told apart, both are managed")
        sev = self._classified(inp, mean, cable, cables)
        strategy = cfg.strategy if cfg.strategy != "auto" else ("2" if sev == "severe" else "1")
        # v_col: the desired tension at detection, or the bound as it stands if lower (recovery).
        managed = [Managed(i, float(min(inp.tau_d[i], self._cable_action(i).tau_max))) for i in cables]
        self.collision = Collision(managed, sev, strategy, t, model_error=inp.w @ self._before[0],
                                   length_before=self._before_length[0].copy())
        if strategy == "2":
            for m in managed:
                self._begin_release(inp, m)
        for m in managed:
            self._event(t, "strategy_started", m.cable, strategy=strategy, v_col=m.v_col)
        self._enter(SafetyState.MANAGING, "strategy_started")
        self.recovery_start = None
        self._apply(inp, mean)

    def _twin_first(self, inp: SafetyInputs, mean: np.ndarray) -> tuple[int, float] | None:
        """When the two largest windowed dtau (mean (m,) N) are twins at this pose: of the two, the one whose dtau rose
        at least twin_lead s before the other's (identification.rise_lead over the ring), with how much earlier (s);
        None when they rose closer together than that (or the ring is not full yet): the configured identifier and
        the pair rule decide then, and when the smaller rose first but the larger is twin_lead_within times it or
        more."""
        a, b = (int(i) for i in np.argsort(mean)[::-1][:2])
        if int(twins(inp.w)[a]) != b:
            return None
        n = len(self._rise)
        k = self._rise_rows
        history = np.roll(self._rise, -(k % n), axis=0) if k >= n else self._rise[:k]
        lead = rise_lead(history, a, b, self.rate_hz)
        if lead is None or abs(lead) < self.cfg.twin_lead * self.rate_hz - 1e-9:
            return None
        if lead < 0:
            return a, -lead / self.rate_hz
        if mean[a] >= self.cfg.twin_lead_within * mean[b]:
            return None
        return b, lead / self.rate_hz

    def _resume(self, inp: SafetyInputs, mean: np.ndarray, loaded: int) -> None:
        """A recovering cable (`loaded`) is loaded again: the hand is still (or again) on it. Back to managing the
        collision's cables, from the action as it stands."""
        c = self.collision
        self._event(inp.t, "detected", loaded, dtau_max=float(inp.tau_m[loaded] - inp.tau_d[loaded]),
                    during="recovery")
        self._event(inp.t, "identified", c.cable, identifier="recovering cable", margin=0.0)
        self._manage_again(inp, mean, "loaded_again")

    def _picks(self, inp: SafetyInputs, mean: np.ndarray) -> dict[str, tuple[int, float]]:
        """Every identifier on the same windowed dtau (for the reports): {name: (cable, margin)}."""
        return {name: identify(name, inp.u, inp.w, inp.lever, mean, inp.tau_m, inp.tau_d) for name in IDENTIFIERS}

    def _identified(self, inp: SafetyInputs, mean: np.ndarray, picks: dict[str, tuple[int, float]], cable: int,
                    margin: float, identifier: str | None = None, **detail: str) -> None:
        self._event(inp.t, "identified", cable, identifier=identifier or self.cfg.identifier, margin=margin,
                    all={name: c + 1 for name, (c, _) in picks.items()}, ranking=composite_ranking(inp.u, mean),
                    **detail)

    def _classified(self, inp: SafetyInputs, mean: np.ndarray, cable: int, cables: list[int]) -> str:
        """|f_eq| of eq. (17) without `cables`: the severity, said in a `classified` event of `cable`."""
        f_eq = float(np.linalg.norm(equivalent_force(inp.u, mean, cables)))
        sev = severity(f_eq, self.cfg.severe_force)
        self._event(inp.t, "classified", cable, severity=sev, f_eq=f_eq)
        return sev

    def _keep_quiet(self, inp: SafetyInputs, mean: np.ndarray) -> None:
        """While monitoring: every QUIET_EVERY ticks the window's mean dtau (m,) N is kept, the last two of them, and
        the length residuals (m,) m of the same tick (NaN without inp.length)."""
        self._before_ticks += 1
        if self._before_ticks >= QUIET_EVERY:
            self._before_ticks = 0
            self._before[0] = self._before[1]
            self._before[1] = mean
            self._before_length[0] = self._before_length[1]
            self._before_length[1] = self._length_residual(inp, mean)

    @staticmethod
    def _length_residual(inp: SafetyInputs, mean: np.ndarray) -> np.ndarray:
        """(m,) m: safety.closure.length_residual on the windowed tensions; NaN without inp.length."""
        if inp.length is None:
            return np.full(len(mean), np.nan)
        return length_residual(inp.l_u, inp.tau_d + mean, inp.stiffness, inp.length)

    def _bent(self, inp: SafetyInputs, mean: np.ndarray) -> dict[int, float]:
        """{cable: path excess, m} of the collision's taut cables (windowed tension over slack_tension), released
        ones left to the probe, whose length does not close by closure_threshold: a hand bends it (safety.closure).
        Empty without end_closure, without inp.length or a residual from before the detection."""
        c, cfg = self.collision, self.cfg
        if not cfg.end_closure or inp.length is None or c.length_before is None:
            return {}
        taut = inp.tau_d + mean > cfg.slack_tension
        e = self._length_residual(inp, mean)
        released = {m.cable for m in self._released(inp)}
        excess = {i: path_excess(inp.w, e, c.length_before, taut, i) for i in c.cables if i not in released}
        return {i: p for i, p in excess.items() if p > cfg.closure_threshold}

    def _hand_bends(self, inp: SafetyInputs, mean: np.ndarray) -> bool:
        """Before an end: whether a managed cable is bent by a hand still on it (event `hand_felt`, by its length);
        then the end waits end_hold more, and a release is paid out again."""
        bent = self._bent(inp, mean)
        if not bent:
            return False
        i = max(bent, key=bent.get)
        c = self.collision
        self._event(inp.t, "hand_felt", i, path_excess_mm=1e3 * bent[i], by="length",
                    detail="the cable's length does not close: bent by a hand still on it; the end waits")
        c.probing_since, c.quiet_since = None, inp.t
        return True

    def _phase(self, t: float) -> str:
        """The phase now (safety.state.PHASES): the state, managing split into the ramp (of the latest cable to
        join), a probe winding a release back, and armed (neither)."""
        if self._state != SafetyState.MANAGING:
            return str(self._state)
        c = self.collision
        if c.probing_since is not None:
            return "probing"
        return "ramp" if t - c.t_last_start < self.cfg.management_duration else "armed"

    def _management_limit(self, t: float) -> float | None:
        """N: the excess over which a cable outside a managed collision is pressed now, each phase its own (ramp:
        ramp_excess, probing: probe_excess, armed: managing_excess), None where that phase is not watched (and
        without detect_in_management)."""
        cfg = self.cfg
        if not cfg.detect_in_management:
            return None
        phase = self._phase(t)
        if phase == "ramp":
            return cfg.ramp_excess
        return cfg.probe_excess if phase == "probing" else cfg.managing_excess

    def _pressed_elsewhere(self, inp: SafetyInputs, mean: np.ndarray, limit: float | None) -> list[int]:
        """The cables outside the collision pressed this tick: windowed dtau (m,) N over what they should carry
        (safety.others: the collision's cables and any cable under slack_tension taken as they are) by `limit` N (the
        phase's: T_h while recovering, _management_limit while managing), for others_hold. limit None (the phase not
        watched): none, and the hold restarts."""
        res = self.residual
        if limit is None:
            self._over[:] = 0
            res[:] = np.nan
            return []
        c, cfg = self.collision, self.cfg
        sources = self._managed_mask(c) | (inp.tau_m < cfg.slack_tension)
        stiffness = inp.stiffness / inp.l_u
        key = (sources.tobytes(), inp.w.tobytes())
        if key != self._pinv_key:
            # (kept per sources while the pose stands: a cable near slack_tension flickers in and out of them)
            cached = self._by_sources.get(key)
            if cached is None:
                visible = (np.nan_to_num(visibility(inp.w, stiffness, sources)) > VISIBLE_SHARE if cfg.visible_only
                           else self._visible)
                cached = (outside_pinv(inp.w, stiffness, sources), visible)
                if len(self._by_sources) >= SOURCES_KEPT:
                    self._by_sources.clear()
                self._by_sources[key] = cached
            (self._pinv, self._visible), self._pinv_key = cached, key
        # (the pseudo-inverse kept while the pose and the sources stand: the stiffness it was made with moves by
        # the drums' few mm over metres of cable, under 0.1 %, while the trajectory is held)
        drum = inp.drum_error if inp.drum_error is not None else np.zeros_like(mean)
        np.subtract(mean, expected_errors(inp.w, stiffness, mean, sources, c.model_error, drum, self._pinv), out=res)
        if cfg.visible_only:
            # a cable a press cannot show on (safety.others.visibility) carries no press of its own: its excess is
            # the model's, largest where the sources leave the others nearly no redundancy
            res[~self._visible] = np.nan
        over = np.nan_to_num(res, nan=-np.inf) > limit
        self._over[:] = np.where(over, self._over + 1, 0)
        return [int(i) for i in np.flatnonzero(self._over >= self._hold_ticks)]

    def _join(self, inp: SafetyInputs, mean: np.ndarray, raised: list[int], during: str) -> None:
        """Cables outside the collision (`raised`: those pressed, _pressed_elsewhere) are pressed: a detection of
        its own, `during` the collision's management or recovery. The cable most over what it should carry is
        named (the identifiers' picks on the whole dtau reported beside it: the managed cables' errors are not a
        press's); it joins the collision's managed cables, classified on its own, and the whole collision is
        managed again, its cables from their action as it stands."""
        c, cfg, t = self.collision, self.cfg, inp.t
        res = np.nan_to_num(self.residual, nan=-np.inf)
        cable = max(raised, key=lambda i: res[i])
        excess = float(res[cable])
        self._event(t, "detected", cable, dtau_max=float(mean[cable]), excess=excess, during=during,
                    phase=self._phase(t))
        picks = self._picks(inp, mean)
        self._event(t, "identified", cable, identifier="excess", margin=excess - cfg.threshold,
                    all={name: k + 1 for name, (k, _) in picks.items()}, ranking=composite_ranking(inp.u, mean),
                    detail="a cable outside the collision carries more than the managed cables make it: it joins "
                           "the managed cables")
        cables = [cable]
        # (the sources' NaN as 0: pair_partner takes finite values, and a source is never the partner)
        within = cfg.both_within if cfg.join_both_within is None else cfg.join_both_within
        partner = pair_partner(np.nan_to_num(self.residual, nan=0.0), inp.w, cable, within)
        if partner is not None and partner not in c.cables:
            cables.append(partner)
            self._event(t, "managing_both", cable, cables=[cable + 1, partner + 1],
                        ratio=float(max(res[cable], res[partner]) / min(res[cable], res[partner])),
                        detail=f"the two largest excesses are twins within {within:g} times: which one is "
                               "touched is not told apart, both join")
        sev = self._classified(inp, mean, cable, [*c.cables, *cables])
        if during == JOINED_DURING[0]:
            # A managed collision goes on as it was: the joined cables begin their own ramps, the others keep theirs;
            # the end waits (a probe under way stops: a new hand is on the robot).
            joined = [Managed(i, float(min(inp.tau_d[i], self._cable_action(i).tau_max)), t_start=t) for i in cables]
            if c.probing_since is not None:
                self._event(t, "probe_stopped", c.cable, detail="a press joined: the releases paid out again")
            c.probing_since = c.quiet_since = c.loaded_since = None
        else:
            joined = [Managed(i, 0.0) for i in cables]   # their v_col: set by _manage_again, as the others'
        c.managed.extend(joined)
        c.cables = tuple(m.cable for m in c.managed)
        self._over[:] = 0
        if sev == "severe" and cfg.strategy == "auto":
            c.strategy, c.severity = "2", "severe"
        if during == JOINED_DURING[0]:
            for m in joined:
                self._event(t, "strategy_started", m.cable, strategy=c.strategy, v_col=m.v_col)
            self._enter(SafetyState.MANAGING, "joined")
        else:
            self._manage_again(inp, mean, "joined")
        if c.strategy == "2":
            for m in joined:
                self._begin_release(inp, m)
        if during == JOINED_DURING[0]:
            self._apply(inp, mean)

    def _manage_again(self, inp: SafetyInputs, mean: np.ndarray, trigger: str) -> None:
        """Back to managing the collision's cables from the action as it stands (after a join, or a recovering cable
        loaded again: `trigger`, the edge's)."""
        c = self.collision
        c.quiet_since, c.loaded_since, c.t_strategy = None, None, inp.t
        for m in c.managed:
            m.t_start = None
            now = self._cable_action(m.cable)
            m.v_col = float(min(inp.tau_d[m.cable], now.tau_max))
            if c.strategy == "2":
                m.offset = now.q_offset
                m.release_m = -now.q_offset * float(inp.drum_radius[m.cable])
            self._event(inp.t, "strategy_started", m.cable, strategy=c.strategy, v_col=m.v_col)
        self._enter(SafetyState.MANAGING, trigger)
        self.recovery_start = None
        self._apply(inp, mean)

    def _begin_release(self, inp: SafetyInputs, m: Managed) -> None:
        i = m.cable
        m.release_m = release_length(self.cfg.release_alpha, float(inp.tau_m[i]), float(inp.l_u[i]),
                                     float(inp.stiffness[i]))
        m.t_release = inp.t
        self._event(inp.t, "release_started", i, length_m=m.release_m, tau_m=float(inp.tau_m[i]))

    def _follow_release(self, inp: SafetyInputs, mean: np.ndarray, m: Managed) -> tuple[float, float]:
        """Strategy 2's drum offset and rate on one managed cable: toward -l_c / r_d (see management.next_release,
        on the windowed tension), no faster than release_speed; while probing, toward 0 at probe_speed times its
        release over the longest (all wound back together)."""
        cfg = self.cfg
        i = m.cable
        r_d = float(inp.drum_radius[i])
        tau_c = float(inp.tau_d[i] + mean[i])
        before = m.release_m
        least = inp.least_tension if cfg.release_until == "pose_floor" else {}
        floor = release_floor(least, i, float(inp.tau_d[i]))
        if cfg.release_ratchet:
            m.release_m = next_release(m.release_m, -m.offset * r_d, tau_c, floor + cfg.threshold,
                                       cfg.release_alpha, float(inp.l_u[i]), float(inp.stiffness[i]), cfg.release_max)
        if m.release_m > before:
            self._event(inp.t, "release_extended", i, length_m=m.release_m, tau_m=tau_c)
        c = self.collision
        probing = c.probing_since is not None
        target = 0.0 if probing else -m.release_m / r_d
        # probing: every release wound back in proportion, the longest at probe_speed, so that all are wound back
        # together (one wound back while another still hangs out would take the platform's weight alone)
        speed = (cfg.probe_speed * c.probe_scale.get(i, 1.0) if probing else cfg.release_speed) / r_d
        step = float(np.clip(target - m.offset, -speed * self.dt, speed * self.dt))
        m.offset += step
        return m.offset, step / self.dt

    def _manage(self, inp: SafetyInputs, mean: np.ndarray) -> None:
        c, cfg, t = self.collision, self.cfg, inp.t
        f_eq = self.signals.f_eq
        if cfg.escalate and c.severity == "minor" and f_eq > cfg.severe_force:
            c.severity = "severe"
            self._event(t, "escalated", c.cable, severity="severe", f_eq=f_eq)
            if cfg.strategy == "auto" and c.strategy == "1":
                self._release_all(inp)
        elif self._unrelieved(t, f_eq):
            self._event(t, "unrelieved", c.cable, f_eq=f_eq, held_s=t - c.loaded_since,
                        detail=f"|f_eq| over {cfg.end_force:g} N for {cfg.release_after:g} s under Strategy 1: "
                               "the locked drum does not relieve the hand, the cable is released")
            self._release_all(inp)
        if inp.tension_floor and not c.floor_reported:
            c.floor_reported = True
            for cable, value in inp.tension_floor.items():
                self._event(t, "infeasible", cable, tau_max_floor=value,
                            detail="pose cannot be held with the cable at tau_min: its bound is kept at the least "
                                   "tension the other cables allow")
        armed = cfg.end_rule == "paper" or t - c.t_last_start >= cfg.management_duration
        if c.probing_since is not None:
            if f_eq >= cfg.severe_force:
                c.probing_since = c.quiet_since = None
                self._event(t, "probe_stopped", c.cable, f_eq=f_eq, detail="|f_eq| over severe_force while "
                            "probing: a load elsewhere, the releases paid out again")
            else:
                self._probe(inp, mean, f_eq < cfg.end_force)
        elif armed and f_eq < cfg.end_force:
            c.quiet_since = t if c.quiet_since is None else c.quiet_since
            if t - c.quiet_since >= cfg.end_hold:
                self._quiet(inp, mean)
        else:
            c.quiet_since = None
        self._apply(inp, mean)

    def _unrelieved(self, t: float, f_eq: float) -> bool:
        """Whether a Strategy 1 collision of strategy `auto` has held |f_eq| at or over end_force for
        release_after s (False with release_after None); keeps the hold's start in the collision."""
        c, cfg = self.collision, self.cfg
        if cfg.release_after is None or cfg.strategy != "auto" or c.strategy != "1":
            return False
        c.loaded_since = (t if c.loaded_since is None else c.loaded_since) if f_eq >= cfg.end_force else None
        return c.loaded_since is not None and t - c.loaded_since >= cfg.release_after

    def _release_all(self, inp: SafetyInputs) -> None:
        """Strategy 1 -> 2 for every managed cable: each begins its eq. (19) release now."""
        c = self.collision
        c.strategy = "2"
        for m in c.managed:
            self._begin_release(inp, m)
            self._event(inp.t, "strategy_started", m.cable, strategy="2", v_col=m.v_col)

    def _released(self, inp: SafetyInputs) -> list[Managed]:
        return [m for m in self.collision.managed if -m.offset * float(inp.drum_radius[m.cable]) > PROBED_M]

    def _quiet(self, inp: SafetyInputs, mean: np.ndarray) -> None:
        """|f_eq| has been quiet for end_hold: the end, or (end_probe) first the probe of the released cables."""
        c, t = self.collision, inp.t
        released = self._released(inp)
        if self.cfg.end_probe and released:
            c.probing_since = t
            c.probe_past, c.probed = [(t, mean.copy())], tuple(m.cable for m in released)
            lengths = {m.cable: -m.offset * float(inp.drum_radius[m.cable]) for m in released}
            c.probe_scale = {i: v / max(lengths.values()) for i, v in lengths.items()}
            self._event(t, "probe_started", c.cable, cables=[i + 1 for i in lengths],
                        released_m=[round(v, 4) for v in lengths.values()])
        elif not self._hand_bends(inp, mean):
            self._end(inp, mean)

    def _probe(self, inp: SafetyInputs, mean: np.ndarray, quiet: bool) -> None:
        """One tick of the probe (the releases wound back at probe_speed by _follow_release): a released cable loaded
        probe_threshold over its desired tension, and over what it carried PROBE_LOOKBACK_S before if it was taut
        then (a cable the pose needs takes the platform's weight back slowly as it is wound: 2 N over 23 mm; a hand
        makes it taut at once), is the hand, paid out again and probed end_hold later; every
        release wound back with |f_eq| quiet is the end (the probe's own transient may lift |f_eq| a while: it
        stops the probe only over severe_force)."""
        c, cfg, t = self.collision, self.cfg, inp.t
        if t - c.probe_past[-1][0] >= PROBE_SAMPLE_S - 1e-9:
            c.probe_past.append((t, mean.copy()))
            while len(c.probe_past) > 1 and t - c.probe_past[1][0] >= PROBE_LOOKBACK_S - 1e-9:
                c.probe_past.pop(0)
        past = c.probe_past[0][1]
        felt = [i for i in c.probed if mean[i] > cfg.probe_threshold + max(0.0, float(past[i]))]
        if felt:
            i = max(felt, key=lambda k: mean[k])
            self._event(t, "hand_felt", i, dtau=float(mean[i]),
                        released_m=float(-self._managed(i).offset * float(inp.drum_radius[i])),
                        detail="the cable is loaded before its release is wound back: the hand is still on it; "
                               "paid out again")
            c.probing_since, c.quiet_since = None, t
        elif quiet and not self._released(inp) and not self._hand_bends(inp, mean):
            self._end(inp, mean)

    def _end(self, inp: SafetyInputs, mean: np.ndarray) -> None:
        c, t = self.collision, inp.t
        self._event(t, "end_detected", c.cable, quiet_since=c.quiet_since, probed=c.probing_since is not None)
        c.probing_since = None
        c.end_tension = {i: float(inp.tau_d[i] + mean[i]) for i in c.cables}
        self._enter(SafetyState.RECOVERING, "end_detected")
        self.recovery_start = (t, {i: self._effective_action(inp, i) for i in c.cables})

    def _managed(self, cable: int) -> Managed:
        return next(m for m in self.collision.managed if m.cable == cable)

    def _recover(self, inp: SafetyInputs) -> None:
        t0, start = self.recovery_start
        c = self.collision
        elapsed = inp.t - t0
        self._set({i: recovery_action(elapsed, act, float(self.tau_max[i]), self.cfg.recovery_duration)
                   for i, act in start.items()})
        if elapsed >= self.cfg.recovery_duration:
            self._event(inp.t, "recovered", c.cable)
            self._enter(SafetyState.MONITORING, "recovered")
            self.collision, self.recovery_start = None, None
            self.action = Action.nominal(self.tau_max)

    # -- the action -------------------------------------------------------------------

    def _cable_action(self, cable: int) -> CableAction:
        a = self.action
        return CableAction(float(a.tau_max[cable]), float(a.gamma_c_scale[cable]), float(a.q_offset[cable]),
                           float(a.q_offset_rate[cable]))

    def _effective_action(self, inp: SafetyInputs, cable: int) -> CableAction:
        """The action as the controller applied it: a bound under the pose's floor acted as the floor,
        and the recovery raises it from there (docs/decisions.md, points 4 and 11)."""
        act = self._cable_action(cable)
        floor = inp.tension_floor.get(cable)
        if floor is not None and floor > act.tau_max:
            act = replace(act, tau_max=floor)
        return act

    def _apply(self, inp: SafetyInputs, mean: np.ndarray) -> None:
        c, cfg = self.collision, self.cfg
        if c.strategy == "none":
            return
        acts = {}
        for m in c.managed:
            since = inp.t - (c.t_strategy if m.t_start is None else m.t_start)
            act = strategy1_action(since, m.v_col, float(self.tau_min[m.cable]), cfg.management_duration)
            if m.t_release is not None:
                # Strategy 2 keeps the joint loop at full scale and adds the release to the tension ramp.
                offset, rate = self._follow_release(inp, mean, m)
                act = CableAction(act.tau_max, 1.0, offset, rate)
            acts[m.cable] = act
        self._set(acts)

    def _set(self, acts: dict[int, CableAction]) -> None:
        """The action: nominal but for the given cables' actions."""
        tau_max = self.tau_max.copy()
        scale = np.ones_like(tau_max)
        offset, rate = np.zeros_like(tau_max), np.zeros_like(tau_max)
        for cable, act in acts.items():
            tau_max[cable] = min(act.tau_max, self.tau_max[cable])
            scale[cable], offset[cable], rate[cable] = act.gamma_scale, act.q_offset, act.q_offset_rate
        self.action = Action(tau_max=tau_max, gamma_c_scale=scale, q_offset=offset, q_offset_rate=rate,
                             time_scale=0.0 if self.cfg.pause else 1.0)


def pair_partner(dtau: np.ndarray, w: np.ndarray, pick: int, within: float) -> int | None:
    """The other cable of the pair to manage beside `pick`, or None: when the two largest dtau (N, (m,)) are twins
    at this pose (w (6, m), identification.twins), `pick` is one of them, and the larger is under `within` times
    the smaller (both positive): at that ratio the touched one of a twin pair is not told apart. None as well for
    within <= 1 (never) and for non-finite inputs."""
    if within <= 1.0 or not (np.all(np.isfinite(w)) and np.all(np.isfinite(dtau))):
        return None
    a, b = (int(i) for i in np.argsort(dtau)[::-1][:2])
    if pick not in (a, b) or dtau[b] <= 0.0 or dtau[a] >= within * dtau[b]:
        return None
    if int(twins(w)[a]) != b:
        return None
    return b if pick == a else a
