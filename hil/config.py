"""Configuration: YAML files validated into frozen pydantic models.

A bad file never produces a traceback for the user: `load_config` raises
`ConfigError`, whose text names the file, the key and the reason, and the CLI
prints that one line and exits non-zero.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from hil.drivers.config import Channel, Checks, Drives
from hil.errors import ConfigError

MIN_CABLES = 7       # a 6-DoF robot fully constrained by cables needs at least m = 7 (n + 1)
MAX_CABLES = 32

PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
Vec3 = Annotated[list[FiniteFloat], Field(min_length=3, max_length=3)]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _cable_map(value: dict) -> dict:
    """A mapping of cable number 1..m (MIN_CABLES <= m <= MAX_CABLES) to [x, y, z]; ValueError otherwise."""
    if not isinstance(value, dict):
        raise ValueError("must be a mapping of cable number 1..m to [x, y, z]")
    try:
        keys = sorted(int(k) for k in value)
    except (TypeError, ValueError):
        raise ValueError(f"cable numbers must be integers, got {sorted(map(str, value))}") from None
    if keys != list(range(1, len(keys) + 1)):
        raise ValueError(f"must name cables 1..m once each, got {keys}")
    if not MIN_CABLES <= len(keys) <= MAX_CABLES:
        raise ValueError(f"a 6-DoF robot needs {MIN_CABLES} to {MAX_CABLES} cables, got {len(keys)}")
    return {int(k): v for k, v in value.items()}


class Pose(Strict):
    position: Vec3
    orientation_deg: Vec3


class Box(Strict):
    min: Vec3
    max: Vec3

    @model_validator(mode="after")
    def _ordered(self) -> Box:
        if any(lo >= hi for lo, hi in zip(self.min, self.max, strict=True)):
            raise ValueError("min must be below max on every axis")
        return self


class Robot(Strict):
    name: str
    gravity: PositiveFloat
    exit_points: dict[int, Vec3]
    platform_anchors: dict[int, Vec3]
    platform_box: Annotated[list[PositiveFloat], Field(min_length=3, max_length=3)]
    frame_box: Box
    initial_pose: Pose
    payload_mass: PositiveFloat
    platform_inertia_diag: Annotated[list[PositiveFloat], Field(min_length=3, max_length=3)]

    _cables = field_validator("exit_points", "platform_anchors", mode="before")(_cable_map)

    @model_validator(mode="after")
    def _same_cables(self) -> Robot:
        if sorted(self.exit_points) != sorted(self.platform_anchors):
            raise ValueError(f"exit_points name cables 1..{len(self.exit_points)}, platform_anchors "
                             f"1..{len(self.platform_anchors)}: give both for every cable")
        return self

    @property
    def n_cables(self) -> int:
        """m, the cable count: cables are 1..m in configs, scenarios, events and logs, 0..m-1 in arrays."""
        return len(self.exit_points)

    @field_validator("exit_points")
    @classmethod
    def _distinct(cls, v: dict[int, list[float]]) -> dict[int, list[float]]:
        pts = np.array([v[i] for i in sorted(v)])
        gaps = np.linalg.norm(pts[:, None] - pts[None], axis=-1) + np.eye(len(pts))
        if gaps.min() < 1e-3:
            i, j = np.unravel_index(np.argmin(gaps), gaps.shape)
            raise ValueError(f"exit points of cables {i + 1} and {j + 1} coincide")
        return v


class Pulleys(Strict):
    radius: NonNegFloat
    swivel_axis: Vec3
    post_length: NonNegFloat

    @field_validator("swivel_axis")
    @classmethod
    def _unit(cls, v: list[float]) -> list[float]:
        n = float(np.linalg.norm(v))
        if n < 1e-9:
            raise ValueError("swivel axis must not be zero")
        return [x / n for x in v]


class Winch(Strict):
    drum_radius: PositiveFloat
    inertia: PositiveFloat
    friction_coulomb: NonNegFloat
    friction_viscous: NonNegFloat
    torque_max: PositiveFloat
    # rad, cables 1..m: what each encoder reads over the drum angle of the model (its zero; `hil home --calibrate`
    # finds them at a known pose); subtracted from every reading
    encoder_offsets: list[Annotated[float, Field(ge=-1e4, le=1e4, allow_inf_nan=False)]] | None = None


class Cable(Strict):
    axial_stiffness: PositiveFloat


class Tension(Strict):
    min: PositiveFloat
    max: PositiveFloat
    margin: NonNegFloat

    @model_validator(mode="after")
    def _ordered(self) -> Tension:
        if self.min >= self.max:
            raise ValueError(f"min ({self.min}) must be below max ({self.max})")
        if 2 * self.margin >= self.max - self.min:
            raise ValueError("margin leaves no room between min and max")
        return self


class Control(Strict):
    rate_hz: PositiveFloat
    pid_bandwidth: PositiveFloat
    velocity_filter_hz: PositiveFloat
    integral_limit: PositiveFloat
    qp_failures_to_stop: Annotated[int, Field(ge=1, le=10000)] = 20   # in a row, outside management: protective stop
    soft_start_s: Annotated[float, Field(gt=0, le=30.0, allow_inf_nan=False)] = 1.0   # after a reset: measured -> own
    # The QP of eqs. (5)-(6): exact (the 2-D null space of 8 cables and 6 DOF, compiled, or the 1-D one of 7; osqp
    # for another cable count) or osqp (hil.runtime.tension)
    tension_solver: Literal["exact", "osqp"] = "exact"

    @model_validator(mode="after")
    def _sampled(self) -> Control:
        if self.pid_bandwidth * 10 > 2 * np.pi * self.rate_hz:
            raise ValueError("pid_bandwidth must stay a decade under the loop rate")
        if self.velocity_filter_hz >= self.rate_hz / 2:
            raise ValueError("velocity_filter_hz must be under the Nyquist rate")
        return self


class TrajectoryLimits(Strict):
    """What a trajectory from a file may ask (hil.trajectory_file): sampling and the platform's motion."""

    sample_step_max_s: Annotated[float, Field(gt=0, le=10.0, allow_inf_nan=False)] = 0.1
    speed_max: Annotated[float, Field(gt=0, le=10.0, allow_inf_nan=False)] = 0.5             # m/s
    accel_max: Annotated[float, Field(gt=0, le=100.0, allow_inf_nan=False)] = 1.0            # m/s^2
    angular_speed_max_deg: Annotated[float, Field(gt=0, le=3600.0, allow_inf_nan=False)] = 30.0   # deg/s
    angular_accel_max_deg: Annotated[float, Field(gt=0, le=36000.0, allow_inf_nan=False)] = 60.0  # deg/s^2


class Trajectory(Strict):
    waypoints: list[Pose]
    durations: list[PositiveFloat]
    limits: TrajectoryLimits = Field(default_factory=TrajectoryLimits)

    @model_validator(mode="after")
    def _shapes(self) -> Trajectory:
        if len(self.waypoints) != len(self.durations) + 1:
            raise ValueError(
                f"{len(self.durations)} durations need {len(self.durations) + 1} waypoints, "
                f"got {len(self.waypoints)}"
            )
        return self


class Safety(Strict):
    threshold: PositiveFloat
    severe_force: PositiveFloat
    end_force: PositiveFloat
    end_hold: PositiveFloat
    management_duration: PositiveFloat
    release_alpha: PositiveFloat
    release_speed: PositiveFloat
    release_max: PositiveFloat
    release_until: Literal["pose_floor", "desired"] = "pose_floor"
    recovery_duration: PositiveFloat
    strategy: Literal["auto", "1", "2", "none"]
    identifier: Literal["largest", "gx", "composite", "wrench"]
    both_within: Annotated[float, Field(ge=1.0, le=10.0, allow_inf_nan=False)] = 1.0   # 1: never both
    join_both_within: Annotated[float, Field(ge=1.0, le=10.0, allow_inf_nan=False)] | None = None  # None: both_within
    twin_lead: Annotated[float, Field(ge=0.0, le=0.3, allow_inf_nan=False)] = 0.0   # s; 0: off
    twin_lead_within: Annotated[float, Field(ge=1.0)] = float("inf")   # the smaller first: larger under this times it
    escalate: bool = True
    release_ratchet: bool = True
    end_rule: Literal["ours", "paper"] = "ours"
    end_probe: bool = True
    probe_speed: Annotated[float, Field(gt=0, le=1.0, allow_inf_nan=False)] = 0.01       # m/s
    probe_threshold: Annotated[float, Field(gt=0, le=100.0, allow_inf_nan=False)] = 2.0  # N over the desired
    detect_in_recovery: bool = True      # a press outside a recovering collision (docs/decisions.md, point 12)
    detect_in_management: bool = True    # ... outside a managed one, once its ramp is over
    others_hold: Annotated[float, Field(gt=0, le=1.0, allow_inf_nan=False)] = 0.1        # s
    managing_excess: Annotated[float, Field(gt=0, le=100.0, allow_inf_nan=False)] = 7.5  # N
    ramp_excess: Annotated[float, Field(gt=0, le=100.0, allow_inf_nan=False)] | None = None   # N; None: not watched
    probe_excess: Annotated[float, Field(gt=0, le=100.0, allow_inf_nan=False)] | None = None  # N; None: not watched
    visible_only: bool = False
    slack_tension: Annotated[float, Field(ge=0, le=100.0, allow_inf_nan=False)] = 2.0    # N
    end_closure: bool = True             # the end waits while a managed cable's length does not close
    closure_threshold: Annotated[float, Field(gt=0, le=0.1, allow_inf_nan=False)] = 0.0025   # m of path excess
    release_after: Annotated[float, Field(gt=0, le=10.0, allow_inf_nan=False)] | None = None   # s; None: never
    identify_window: PositiveFloat = 0.02
    identify_delay: NonNegFloat = 0.0
    pause: bool = True
    pause_duration: PositiveFloat = 0.5
    arm_settle_s: Annotated[float, Field(gt=0, le=10.0, allow_inf_nan=False)] = 0.2   # after a reset: dtau quiet

    @field_validator("strategy", mode="before")
    @classmethod
    def _str(cls, v: object) -> object:
        return str(v) if isinstance(v, int) else v


class CommCable(Strict):
    mass_per_length: NonNegFloat
    hang_point: Vec3


class Hand(Strict):
    stiffness: PositiveFloat
    damping: NonNegFloat
    max_force: PositiveFloat


class Plant(Strict):
    substeps: Annotated[int, Field(ge=1, le=100)]
    mass_factor: PositiveFloat
    stiffness_factor: PositiveFloat
    friction_factor: PositiveFloat
    gear_efficiency: Annotated[float, Field(gt=0, le=1)]
    non_backdrivable: bool
    cable_damping: NonNegFloat
    comm_cable: CommCable
    tension_noise: NonNegFloat
    tension_range: PositiveFloat
    encoder_counts_per_rev: Annotated[int, Field(ge=16)]
    hand: Hand
    # s without a torque frame: the emulated drives apply 0 torque. As long as the supervisor's own overrun stop
    # (realtime.missed_deadlines_to_stop periods, 100 ms): a stall the supervisor rides out, the drives ride out too
    # (at 50 ms, a 53 ms VM stall stopped a two-process run the supervisor would have carried on).
    drive_timeout_s: Annotated[float, Field(gt=0, le=10.0, allow_inf_nan=False)] = 0.1


class Can(Strict):
    dbc: str
    channels: Annotated[list[Channel], Field(min_length=1)]
    # Bounded: a grace or timeout that large switches its check off.
    sensor_grace_ticks: Annotated[int, Field(ge=1, le=1000)]
    fault_after_ticks: Annotated[int, Field(ge=1, le=10000)] = 50
    startup_timeout_s: Annotated[float, Field(gt=0, le=60.0, allow_inf_nan=False)] = 2.0
    heartbeat_timeout_s: Annotated[float, Field(gt=0, le=10.0, allow_inf_nan=False)] = 0.1   # the status frame
    # s: the safety controller's ESTOP_STATUS heartbeat missing this long is a protective stop (with the overrun
    # stop's 100 ms: a stall of the supervisor is not a silent controller; a PREEMPT_RT rig can take 30 ms)
    estop_timeout_s: Annotated[float, Field(gt=0, le=10.0, allow_inf_nan=False)] = 0.1
    checks: Checks = Field(default_factory=Checks)
    # The CAN log in files of at most log_max_mb (then can-001.log, can-002.log, ...), the newest log_keep of them kept.
    log_max_mb: Annotated[float, Field(ge=0.001, le=1e6, allow_inf_nan=False)] = 200.0
    log_keep: Annotated[int, Field(ge=1, le=100000)] = 20

    @field_validator("channels")
    @classmethod
    def _names(cls, v: list[Channel]) -> list[Channel]:
        names = [c.name for c in v]
        if len(set(names)) != len(names):
            raise ValueError(f"channel names must be distinct, got {names}")
        carried = [m for c in v for m in c.messages]
        if len(set(carried)) != len(carried):
            raise ValueError("a message is assigned to two channels")
        return v


class Realtime(Strict):
    """The real-time mode (`--rt`, hil.runtime.realtime) and the overrun supervision of the real-time clock."""

    priority: Annotated[int, Field(ge=1, le=99)] = 80
    cpu: Annotated[int, Field(ge=0)] | None = 1          # the loop's CPU (None or absent: the last allowed one)
    plant_cpu: Annotated[int, Field(ge=0)] | None = 0    # `--plant process`: the emulated plant's CPU
    lock_memory: bool = True
    best_effort: bool = False
    rt_time_limit_s: Annotated[float, Field(gt=0.01, le=10.0)] = 0.5
    missed_deadlines_to_stop: Annotated[int, Field(ge=2, le=1000)] = 100   # in a row: protective stop
    spin_us: Annotated[float, Field(ge=0.0, le=500.0)] = 200.0   # the real-time clock spins this long before a tick
    # us: the loop CPU's wake-up latency asked of the kernel while `--rt` holds (its PM QoS in sysfs; else
    # /dev/cpu_dma_latency): 0 keeps it polling when idle rather than halting, so a loop that sleeps between ticks
    # comes back fast; None: not asked
    idle_latency_us: Annotated[int, Field(ge=0, le=100000)] | None = 0


class Record(Strict):
    """The run's record (hil.evaluation.records, hil.evaluation.chunks): a ring of the last ring_s in memory, written to
    DIR/record in Parquet parts of chunk_s as it fills; and the Rerun recording's rotation."""

    ring_s: Annotated[float, Field(ge=1.0, le=600.0, allow_inf_nan=False)] = 30.0
    chunk_s: Annotated[float, Field(ge=0.1, le=300.0, allow_inf_nan=False)] = 10.0
    # recording.rrd (--rerun save) in files of at most rrd_max_mb (then recording-001.rrd, ...), rrd_keep kept
    rrd_max_mb: Annotated[float, Field(ge=0.1, le=1e6, allow_inf_nan=False)] = 100.0
    rrd_keep: Annotated[int, Field(ge=1, le=100000)] = 100
    # each recording file compacted by `rerun rrd optimize` once closed (off the loop's CPU, after it or at rotation):
    # a chunk per entity and time range instead of one per batch (15 975 -> 189 chunks for the demo, 15 % smaller)
    rrd_optimize: bool = True

    @model_validator(mode="after")
    def _fits(self) -> Record:
        if self.chunk_s > self.ring_s / 2:
            raise ValueError(f"chunk_s ({self.chunk_s:g}) must be at most half of ring_s ({self.ring_s:g}): "
                             "the writer takes a chunk while the ring fills the next")
        return self


class Startup(Strict):
    """What the run checks before anything moves: the measured start pose against the trajectory's first one."""

    pose_tolerance_mm: Annotated[float, Field(gt=0, le=1000.0, allow_inf_nan=False)] = 10.0
    pose_tolerance_deg: Annotated[float, Field(gt=0, le=90.0, allow_inf_nan=False)] = 2.0
    home_s: Annotated[float, Field(gt=0, le=10.0, allow_inf_nan=False)] = 0.2     # `hil home`: readings averaged
    # The start pose accepted: the tensions brought from the measured ones to the desired over control.soft_start_s,
    # the trajectory held meanwhile (a rig's, at power-on, are what the brakes left). Off for the emulated CRAFT,
    # which starts in equilibrium: the scenarios' times are the trajectory's.
    soft_start: bool = False


class Shutdown(Strict):
    """How a run ends: with `rest`, the trajectory brought to rest (the pause ramp, safety.pause_duration) so that the
    platform is at rest hold_s before the run's end, and held there (a rig's; off for the emulated CRAFT, whose
    scenarios end where their durations say). With `hold_drives`, after the last tick: zero torque frames and the
    status frame's HOLD_STATE, the drives to their holding state (hil.drivers.endpoints)."""

    rest: bool = False
    hold_s: Annotated[float, Field(ge=0, le=60.0, allow_inf_nan=False)] = 0.5
    hold_drives: bool = True


class Config(Strict):
    robot: Robot
    pulleys: Pulleys
    winch: Winch
    cable: Cable
    tension: Tension
    control: Control
    trajectory: Trajectory
    safety: Safety
    plant: Plant
    can: Can
    realtime: Realtime = Field(default_factory=Realtime)
    record: Record = Field(default_factory=Record)
    startup: Startup = Field(default_factory=Startup)
    shutdown: Shutdown = Field(default_factory=Shutdown)
    drives: Drives = Field(default_factory=Drives)
    source: str = ""      # the file this came from, for messages and relative paths

    @model_validator(mode="after")
    def _cross(self) -> Config:
        offsets, m = self.winch.encoder_offsets, self.n_cables
        if offsets is not None and len(offsets) != m:
            raise ValueError(f"winch.encoder_offsets must give {m} values (cables 1..{m}), not {len(offsets)}")
        d = self.drives
        if d.profile == "cia402":
            if len(d.node_ids) != m:
                raise ValueError(f"drives.node_ids must give {m} node ids (cables 1..{m}), not {len(d.node_ids)}")
            names = {c.name for c in self.can.channels}
            unknown = sorted(set(d.buses) - names)
            if unknown:
                raise ValueError(f"drives.buses names {', '.join(unknown)}: not among can.channels "
                                 f"({', '.join(sorted(names))})")
        if self.winch.torque_max <= self.winch.drum_radius * self.tension.max:
            raise ValueError(
                "winch.torque_max must exceed drum_radius * tension.max, or tau_max cannot be held"
            )
        return self

    @property
    def period(self) -> float:
        return 1.0 / self.control.rate_hz

    @property
    def n_cables(self) -> int:
        """m, the robot's cable count (robot.exit_points)."""
        return self.robot.n_cables

    def resolve(self, relative: str) -> Path:
        """A path named in the config, relative to the config file."""
        return (Path(self.source).parent / relative).resolve()


DATA = Path(str(resources.files("hil.data")))     # the packaged configs, DBC and scenarios (config/ in a checkout)
DEFAULT_CONFIG = DATA / "craft.yaml"


def _key(loc: tuple) -> str:
    return ".".join(str(p) for p in loc) or "(top level)"


MAX_YAML_BYTES = 4 << 20      # a config or scenario file larger than this is refused before it is read


class _UniqueKeyLoader(yaml.SafeLoader):
    """PyYAML's safe loader, refusing a key given twice in one mapping (PyYAML keeps the last silently)."""


def _unique_mapping(loader: _UniqueKeyLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    seen: set = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(None, None, f"key {key!r} given twice", key_node.start_mark)
        seen.add(key)
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _unique_mapping)


def read_yaml(path: str | Path) -> object:
    """The YAML document of a file; ConfigError (one line) for a missing, non-regular, too large, non-UTF-8 or
    invalid file, and for a key given twice."""
    path = Path(path)
    try:
        if not path.is_file():
            raise ConfigError(path, "(file)", "no such file" if not path.exists() else "not a regular file")
        size = path.stat().st_size
        if size > MAX_YAML_BYTES:
            raise ConfigError(path, "(file)", f"{size} bytes: larger than {MAX_YAML_BYTES} bytes, refused unread")
        text = path.read_bytes().decode("utf-8")
    except OSError as e:
        raise ConfigError(path, "(file)", e.strerror or str(e)) from None
    except UnicodeDecodeError as e:
        raise ConfigError(path, "(file)", f"not UTF-8 text (byte {e.start})") from None
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)     # a SafeLoader that refuses duplicate keys
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark else "(file)"
        raise ConfigError(path, where, f"not valid YAML: {getattr(e, 'problem', e)}") from None


def validation_error(path: str | Path, err: ValidationError) -> ConfigError:
    first = err.errors()[0]
    loc = tuple(p for p in first["loc"] if p not in ("function-after", "function-before"))
    return ConfigError(path, _key(loc), first["msg"].removeprefix("Value error, "))


NAMED_FILES = (("can", "dbc"), ("drives", "eds"))     # (section, key) of the files a config names, relative to it


def read_config_data(path: str | Path, depth: int = 0) -> dict:
    """The YAML of a config with its `extends:` chain merged (a variant names its base file;
    the base's relative paths stay relative to the base)."""
    data = read_yaml(path)
    if not isinstance(data, dict):
        raise ConfigError(path, "(top level)", "must be a mapping of sections")
    if "extends" not in data:
        return data
    if depth > 8:
        raise ConfigError(path, "extends", "more than 8 levels: a cycle?")
    base_path = Path(path).parent / str(data.pop("extends"))
    base = read_config_data(base_path, depth + 1)
    for section, key in NAMED_FILES:                                   # the files a base names
        part = base.get(section)
        if isinstance(part, dict) and isinstance(part.get(key), str):
            part[key] = str((base_path.parent / part[key]).resolve())
    return _merge(base, data)


def load_config(path: str | Path = DEFAULT_CONFIG, overrides: dict | None = None) -> Config:
    """Read and validate a config file; `overrides` is merged key by key (tests, CLI)."""
    data = read_config_data(path)
    if overrides:
        data = _merge(data, overrides)
    try:
        return Config(**data, source=str(Path(path).resolve()))
    except ValidationError as e:
        raise validation_error(path, e) from None
    except TypeError as e:
        raise ConfigError(path, "(top level)", str(e)) from None


WHOLE_MAPS = ("exit_points", "platform_anchors")   # per-cable maps a variant replaces whole (its own cable count)


def _merge(base: dict, extra: dict) -> dict:
    """`extra` over `base`, mapping by mapping; lists, scalars and the WHOLE_MAPS replace what they meet."""
    out = dict(base)
    for k, v in extra.items():
        nested = isinstance(v, dict) and isinstance(out.get(k), dict) and k not in WHOLE_MAPS
        out[k] = _merge(out[k], v) if nested else v
    return out
