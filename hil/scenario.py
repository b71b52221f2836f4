"""Scenario files (docs/decisions.md, contracts): a YAML list of scenarios, each with name,
seed, duration, an optional trajectory, and the collisions the emulated hand makes."""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Annotated, Literal, get_args

from pydantic import Field, TypeAdapter, ValidationError, ValidationInfo, field_validator, model_validator

from hil.config import (
    NonNegFloat,
    Pose,
    PositiveFloat,
    Strict,
    Trajectory,
    Vec3,
    read_yaml,
    validation_error,
)


def _robot_cable(cable: int, info: ValidationInfo) -> int:
    """A cable number 1..m, m the robot's cable count given as the validation context's n_cables."""
    m = (info.context or {}).get("n_cables")
    if m is not None and cable > m:
        raise ValueError(f"cable {cable}: the robot has cables 1..{m}")
    return cable


class Collision(Strict):
    cable: Annotated[int, Field(ge=1)]
    start: NonNegFloat                          # s, contact onset (simulated time)
    position: Annotated[float, Field(ge=0.05, le=0.95)]   # fraction of the free length from the pulley exit
    depth: PositiveFloat                        # m, hand indentation at full press
    ramp: PositiveFloat                         # s, press
    hold: NonNegFloat                           # s, held at full depth
    release: PositiveFloat                      # s, withdraw
    direction: Vec3 | Literal["auto"] = "auto"  # push direction; auto: horizontal, across the cable
    # deg: with direction auto, the push turned about the cable from horizontal-across; +90 up, -90 down (in the
    # cable's vertical plane), 180 across the other way
    around: Annotated[float, Field(ge=-180.0, le=180.0, allow_inf_nan=False)] = 0.0
    max_force: PositiveFloat | None = None      # N: the person gives way beyond this (default: the config's)

    _cable = field_validator("cable")(_robot_cable)

    @property
    def end(self) -> float:
        return self.start + self.ramp + self.hold + self.release

    @model_validator(mode="after")
    def _direction(self) -> Collision:
        if self.direction != "auto" and sum(x * x for x in self.direction) < 1e-12:
            raise ValueError("direction must not be zero")
        if self.direction != "auto" and self.around:
            raise ValueError("around turns the auto direction: give one or the other")
        return self


class Fault(Strict):
    """A fault the emulated plant injects (hil.plant.faults). sensor: what is faulty; for
    `crash` (the plant stops publishing and listening, for good) sensor and cable are moot."""

    kind: Literal["drop", "delay", "stuck", "noise", "crash", "foreign_talker", "estop", "emcy"]
    # estop: the safety controller's ESTOP_STATUS; kind estop is its button pressed, drop its frames missing, stuck
    # its heartbeat counter frozen. drive (CiA 402 drives, drives.profile cia402): kind emcy, the cable's drive
    # faults (an EMCY with `code`, then the Fault state); drop, its heartbeat stops (its PDOs go on)
    sensor: Literal["encoder", "dynamometer", "motor", "estop", "drive"] = "dynamometer"
    cable: Annotated[int, Field(ge=1)] = 1
    start: NonNegFloat
    duration: PositiveFloat | None = None        # s; none: to the end of the run
    magnitude: PositiveFloat | None = None       # delay: s (0.02); noise: std, N / rad / N m (20 / 0.01 / 1)
    code: Annotated[int, Field(ge=0, le=0xFFFF)] = 0x8611   # emcy: the EMCY error code (0x8611: following error)

    _cable = field_validator("cable")(_robot_cable)

    def active(self, t: float) -> bool:
        return t >= self.start and (self.duration is None or t < self.start + self.duration)

    @model_validator(mode="after")
    def _estop(self) -> Fault:
        if self.kind == "estop" and self.sensor != "estop":
            raise ValueError("an estop fault (the button pressed) is on sensor estop")
        if self.sensor == "estop" and self.kind not in ("estop", "drop", "stuck"):
            raise ValueError(f"sensor estop takes kind estop, drop or stuck, not {self.kind}")
        if (self.kind == "emcy") != (self.sensor == "drive" and self.kind != "drop"):
            raise ValueError(f"sensor drive takes kind emcy or drop, and emcy is on sensor drive (not {self.kind} "
                             f"on {self.sensor})")
        return self


class Expect(Strict):
    """How a fault scenario must end: the supervisor's mode, and an event (kind, reason text)."""

    mode: Literal["running", "protective_stop", "fault"]
    event: str | None = None
    reason: str | None = None                    # a part of that event's reason


PaperFigure = Literal["fig4", "fig5", "fig7", "fig8", "fig9", "fig11", "fig12", "table1"]   # a Scenario's figures
PAPER_FIGURES: tuple[str, ...] = get_args(PaperFigure)


class Scenario(Strict):
    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")]    # a file name, never a path
    seed: Annotated[int, Field(ge=0)]
    duration: PositiveFloat
    trajectory: Trajectory | None = None
    collisions: list[Collision] = Field(default_factory=list)
    faults: list[Fault] = Field(default_factory=list)
    expect: Expect | None = None
    note: str = ""
    strategy: Literal["auto", "1", "2", "none"] | None = None     # overrides the config's safety.strategy
    identifier: Literal["largest", "gx", "composite", "wrench"] | None = None
    plant_start: Pose | None = None      # the emulated platform's true start pose (default: the config's initial pose)
    trajectory_file: str | None = None   # a trajectory CSV (hil.trajectory_file), instead of `trajectory`
    # rad, cables 1..m: what the emulated encoders read over the true drum angles (an incremental encoder's zero)
    encoder_offsets: list[Annotated[float, Field(ge=-1e4, le=1e4, allow_inf_nan=False)]] | None = None
    # the paper's figures this run stands for: with `hil evaluate --plots DIR`, DIR/<figure>.png each
    # (hil.evaluation.plots.paper_figure_of), and DIR/table1.md for Table I
    figures: list[PaperFigure] = Field(default_factory=list)

    @field_validator("strategy", mode="before")
    @classmethod
    def _str(cls, v: object) -> object:
        return str(v) if isinstance(v, int) else v

    @field_validator("encoder_offsets")
    @classmethod
    def _offsets(cls, v: list[float] | None, info: ValidationInfo) -> list[float] | None:
        m = (info.context or {}).get("n_cables")
        if v is not None and m is not None and len(v) != m:
            raise ValueError(f"must give {m} values (cables 1..{m}), not {len(v)}")
        return v

    @model_validator(mode="after")
    def _ordered(self) -> Scenario:
        late = [f"{kind} at {x.start:g} s" for kind, xs in (("a collision", self.collisions), ("a fault", self.faults))
                for x in xs if x.start >= self.duration]
        if late:
            raise ValueError(f"{late[0]} starts after the run's end (duration {self.duration:g} s)")
        if self.trajectory is not None and self.trajectory_file is not None:
            raise ValueError("give trajectory or trajectory_file, not both")
        for cable in {c.cable for c in self.collisions}:
            spans = sorted((c.start, c.end) for c in self.collisions if c.cable == cable)
            for (_, end), (start, _) in itertools.pairwise(spans):
                if start < end:
                    raise ValueError(f"two hands on cable {cable} at once ({start:g} s, before the one before "
                                     f"leaves at {end:g} s): one hand a cable at a time")
        return self


_SCENARIOS = TypeAdapter(list[Scenario])


def load_scenarios(path: str | Path, n_cables: int) -> list[Scenario]:
    """The scenarios of a file for a robot of n_cables cables (1..m); ConfigError (one line) otherwise."""
    data = read_yaml(path)
    try:
        return _SCENARIOS.validate_python(data, context={"n_cables": n_cables})
    except ValidationError as e:
        raise validation_error(path, e) from None


def for_robot(scenario: Scenario, n_cables: int) -> Scenario:
    """The scenario checked against a robot of n_cables cables (its cable numbers, its encoder offsets); ConfigError
    (`scenario NAME: key: reason`) when it does not fit."""
    try:
        return Scenario.model_validate(scenario.model_dump(), context={"n_cables": n_cables})
    except ValidationError as e:
        raise validation_error(f"scenario {scenario.name}", e) from None


def default_scenario(duration: float, seed: int = 0) -> Scenario:
    return Scenario(name="no-collision", seed=seed, duration=duration)
