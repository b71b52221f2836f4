"""The collision pipeline's types: its states and their transition table (the diagram), its configuration, one
tick's inputs, the collision being handled and the tick's signals."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np


class SafetyState(StrEnum):
    """The pipeline's state; `code` is its number in records (the order below, fixed)."""

    MONITORING = "monitoring"
    MANAGING = "managing"
    RECOVERING = "recovering"
    IDENTIFYING = "identifying"

    @property
    def code(self) -> int:
        return STATE_CODES[self]


# The states' numbers in records (safety_state columns, exports): fixed here, once; never renumber (old records).
STATE_CODES = {SafetyState.MONITORING: 0, SafetyState.MANAGING: 1, SafetyState.RECOVERING: 2,
               SafetyState.IDENTIFYING: 3}
STATE_NAMES = {code: str(state) for state, code in STATE_CODES.items()}


# The phases a collision is handled in (the machine's `phase`), numbered in records (safety_phase columns): the
# states, with managing split by what the management is doing (its ramps, a probe winding a release back, armed:
# neither). Each phase watches the cables outside the collision with a limit of its own. Never renumber.
PHASES = ("monitoring", "identifying", "ramp", "armed", "probing", "recovering")
PHASE_CODES = {name: code for code, name in enumerate(PHASES)}


@dataclass(frozen=True)
class Transition:
    """One edge of the machine's diagram: from a state to a state, on a trigger (the event that says it)."""

    source: SafetyState
    target: SafetyState
    trigger: str


# The machine's diagram: every state change CollisionSupervisor makes is one of these (CollisionSupervisor._enter
# refuses any other); docs/safety.md and the machine's docstring show it as `diagram()` writes it.
TRANSITIONS = (
    Transition(SafetyState.MONITORING, SafetyState.IDENTIFYING, "detected"),
    Transition(SafetyState.IDENTIFYING, SafetyState.MANAGING, "strategy_started"),
    Transition(SafetyState.MANAGING, SafetyState.MANAGING, "joined"),
    Transition(SafetyState.MANAGING, SafetyState.RECOVERING, "end_detected"),
    Transition(SafetyState.RECOVERING, SafetyState.MANAGING, "loaded_again"),
    Transition(SafetyState.RECOVERING, SafetyState.MANAGING, "joined"),
    Transition(SafetyState.RECOVERING, SafetyState.MONITORING, "recovered"),
)


def diagram(transitions: tuple[Transition, ...] = TRANSITIONS) -> list[str]:
    """The transition table as text lines, one edge a line: `source --trigger--> target`."""
    width = max(len(t.source) for t in transitions)
    return [f"{t.source:<{width}} --{t.trigger}--> {t.target}" for t in transitions]


@dataclass(frozen=True)
class SafetyConfig:
    threshold: float
    severe_force: float
    end_force: float
    end_hold: float
    management_duration: float
    release_alpha: float
    release_speed: float
    release_max: float
    recovery_duration: float
    strategy: str
    identifier: str
    identify_window: float
    identify_delay: float
    pause: bool
    release_until: str = "pose_floor"    # or "desired" (safety.management.release_floor)
    both_within: float = 1.0             # manage both twins when the larger dtau is under this times the other
    join_both_within: float | None = None    # the same for a press that joins, on the excess (None: both_within)
    twin_lead: float = 0.0               # s: of two twins, the one whose dtau rose this much earlier (0: off)
    twin_lead_within: float = float("inf")  # ... over the larger dtau only when that is under this times its own
    escalate: bool = True                # a minor collision whose |f_eq| passes severe_force becomes severe
    release_ratchet: bool = True         # Strategy 2 releases again while the cable stays loaded (point 9)
    end_rule: str = "ours"               # "ours" (points 10: shortfall counted, after the ramp) or "paper"
    end_probe: bool = True               # a released cable wound back slowly before the end is declared
    probe_speed: float = 0.01            # m/s
    probe_threshold: float = 2.0         # N of windowed dtau over the desired tension: the hand felt
    detect_in_recovery: bool = True      # a press on a cable outside a recovering collision detected (point 12)
    detect_in_management: bool = True    # ... and outside a managed one, once its ramp is over, not while probing
    others_hold: float = 0.1             # s over T_h beyond what the others should carry (safety.others)
    managing_excess: float = 7.5         # N: the excess that is a press while managing (T_h while recovering)
    ramp_excess: float | None = None     # N: ... during the management's ramp (None: the ramp not watched)
    probe_excess: float | None = None    # N: ... while a probe winds a release back (None: probes not watched)
    visible_only: bool = False           # only the cables a press can show on may join (safety.others.visibility)
    slack_tension: float = 2.0           # N: a cable under this carries no stiffness (a source, safety.others)
    end_closure: bool = True             # the end waits while a managed taut cable's length does not close
    closure_threshold: float = 0.0025    # m of path excess (safety.closure) that is a hand's bend
    release_after: float | None = None   # s of |f_eq| at or over end_force that releases a Strategy 1 collision

    @classmethod
    def from_config(cls, s) -> SafetyConfig:
        return cls(**{k: getattr(s, k) for k in cls.__dataclass_fields__})


@dataclass(slots=True)
class SafetyInputs:
    """One tick's view: measured and desired tensions, the desired geometry, and the
    collided cable's unstretched length (from its encoder) for eq. (19)."""

    t: float
    tau_m: np.ndarray
    tau_d: np.ndarray
    u: np.ndarray            # U_d^T (m, 3)
    w: np.ndarray            # W_d (6, m)
    lever: np.ndarray        # anchors relative to the platform origin (m, 3)
    l_u: np.ndarray          # unstretched lengths (m,)
    stiffness: np.ndarray    # ES (m,)
    drum_radius: np.ndarray  # (m,)
    tension_floor: dict[int, float] = field(default_factory=dict)   # {cable: N} lowered bounds the pose lifted
    least_tension: dict[int, float] = field(default_factory=dict)   # {cable: N} the least the pose allows the
    #                                                                 lowered cables
    drum_error: np.ndarray | None = None     # (m,) m: each drum's unstretched length over the controller's (None: 0)
    length: np.ndarray | None = None         # (m,) m: the cables' straight lengths at the desired pose (None: the
    #                                          length closure is not judged)


@dataclass
class Managed:
    """One cable under management (0-based): its bound at the start and Strategy 2's release."""

    cable: int
    v_col: float
    t_release: float | None = None
    release_m: float = 0.0           # the release target l_c (ratchet)
    offset: float = 0.0              # the drum offset applied (rad, <= 0), following -l_c / r_d
    t_start: float | None = None     # s: its ramp's start when it joined a managed collision (None: the collision's)


@dataclass
class Collision:
    """The collision being handled: the managed cables, the identified one first (events say 1..m)."""

    managed: list[Managed]
    severity: str
    strategy: str
    t_strategy: float
    quiet_since: float | None = None
    loaded_since: float | None = None    # |f_eq| at or over end_force under Strategy 1 since (release_after)
    probing_since: float | None = None   # the probe winding the releases back (end_probe), since when
    # The probed cables' windowed dtau (N, (m,)) every PROBE_SAMPLE_S since the probe began, newest last: a hand is a
    # rise within PROBE_LOOKBACK_S, not the slow one of a cable the pose needs taking the platform's weight back.
    probe_past: list[tuple[float, np.ndarray]] = field(default_factory=list)
    probed: tuple[int, ...] = ()
    probe_scale: dict[int, float] = field(default_factory=dict)   # {cable: its release over the largest} at the start
    floor_reported: bool = False
    end_tension: dict[int, float] = field(default_factory=dict)   # {cable: N} windowed, when the end was declared
    model_error: np.ndarray = field(default_factory=lambda: np.zeros(6))   # W dtau before the detection (N, N m)
    length_before: np.ndarray | None = None   # (m,) m: the length residuals before the detection (safety.closure)
    cables: tuple[int, ...] = field(init=False)

    @property
    def cable(self) -> int:
        return self.managed[0].cable

    @property
    def t_last_start(self) -> float:
        """s: when the latest of its cables' ramps began (a cable that joined begins its own)."""
        return max([self.t_strategy, *(m.t_start for m in self.managed if m.t_start is not None)])

    def __post_init__(self) -> None:
        self.cables = tuple(m.cable for m in self.managed)      # fixed for the collision: read every tick


@dataclass
class TickSignals:
    """What the tick computed, for telemetry: dtau, |g|, |f_eq| (without the collided cable, its
    shortfall under its desired tension counted back: classification.end_force)."""

    dtau: np.ndarray           # (m,) N
    g: np.ndarray              # (m,) N
    f_eq: float = 0.0
    state: SafetyState = SafetyState.MONITORING
    collided: int = 0          # the cable being handled, 1..m; 0: none
    phase: str = "monitoring"  # PHASES: the state, managing split into ramp, armed and probing
