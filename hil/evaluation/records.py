"""The run's recent record: every tick's row (what the tick returned, and the plant's truth beside it) in a ring of
preallocated arrays, which the record writer (hil.evaluation.chunks) empties to disk as it fills.

Rows are 0-based ticks counted over the whole run; row k lives in slot k % capacity, so the ring holds the last
`capacity` rows. Per-cable columns are (n, m) for the robot's m cables, 0-based. With `shared`, the arrays live in one
block of shared memory (the row count first), so that the telemetry process reads them as they are written.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

from hil.runtime.checks_kernel import largest
from hil.runtime.loop import STAGES
from hil.runtime.pose import angles_of
from hil.runtime.supervisor import Measurement, TickOutput


class Rows(dict):
    """Some of a record's rows, in order: column name -> array with the rows first; `count` rows."""

    @property
    def count(self) -> int:
        return len(self["t"]) if "t" in self else len(next(iter(self.values()), ()))


PER_CABLE = ("q", "tau_m", "tau_d", "q_d", "gamma_c", "torque", "tension_true", "tau_max", "gamma_scale", "g",
             "q_offset")
CONTROL_KEYS = ("tau_d", "q_d", "gamma_c", "p_des", "angles_des", "qp_ok")


def shapes(m: int) -> dict[str, tuple[int, ...]]:
    """Each record column's per-row shape for a robot of m cables (the PER_CABLE columns (m,)), in record order."""
    c = (m,)
    return {
        "t": (), "q": c, "tau_m": c, "tau_d": c, "q_d": c, "gamma_c": c, "torque": c,
        "p_des": (3,), "angles_des": (3,), "p_true": (3,), "angles_true": (3,), "tension_true": c,
        "contact_force": (), "contact_cable": (), "qp_ok": (), "stage_s": (len(STAGES),), "jitter_s": (),
        "tau_max": c, "gamma_scale": c, "meas_age": (),
        "g": c, "f_eq": (), "safety_state": (), "q_offset": c, "traj_t": (),
        "collided": (), "late": (), "stamp": (), "contact_point": (3,), "contact_dir": (3,),
        "encoder_age": (), "tension_age": (), "p_meas": (3,), "angles_meas": (3,), "pose_residual_mm": (),
    }


@dataclass
class Recorder:
    """A ring of `capacity` ticks' rows of a robot of m cables (`shapes`: per-row shape of each column; NaN until
    written)."""

    capacity: int
    m: int
    shared: bool = False
    attach_to: str | None = None
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    late_ticks: int = 0               # rows recorded with a missed deadline (this process's count)

    def __post_init__(self) -> None:
        self.shapes = shapes(self.m)
        sizes = {k: self.capacity * int(np.prod(s, dtype=int)) for k, s in self.shapes.items()}
        total = 1 + sum(sizes.values())
        self._shm = None
        if self.shared or self.attach_to:
            from multiprocessing import shared_memory

            if self.attach_to:
                self._shm = shared_memory.SharedMemory(name=self.attach_to)
            else:
                self._shm = shared_memory.SharedMemory(create=True, size=8 * total)
            flat = np.ndarray((total,), np.float64, buffer=self._shm.buf)
        else:
            flat = np.empty(total)
        if not self.attach_to:
            flat[0] = 0.0
            flat[1:] = np.nan
        self._count = flat[:1]
        self.arrays, pos = {}, 1
        for k, s in self.shapes.items():
            self.arrays[k] = flat[pos:pos + sizes[k]].reshape((self.capacity, *s))
            pos += sizes[k]

    @property
    def count(self) -> int:
        return int(self._count[0])

    @count.setter
    def count(self, value: int) -> None:
        self._count[0] = value

    @property
    def shared_name(self) -> str | None:
        return None if self._shm is None else self._shm.name

    def release(self) -> None:
        """Give the shared block's name back (the arrays stay valid in this process)."""
        if self._shm is not None and not self.attach_to:
            import contextlib

            with contextlib.suppress(FileNotFoundError):
                self._shm.unlink()

    @property
    def oldest(self) -> int:
        """The first row the ring still holds."""
        return max(0, self.count - self.capacity)

    def rows(self, k0: int, k1: int, keys: Sequence[str] | None = None) -> Rows:
        """Copies of rows k0..k1-1 (of `keys`, default all); ValueError if the ring does not hold them."""
        if not self.oldest <= k0 <= k1 <= self.count:
            raise ValueError(f"rows {k0}..{k1} are not in the ring (it holds {self.oldest}..{self.count})")
        s0, s1 = k0 % self.capacity, k0 % self.capacity + (k1 - k0)
        out = Rows()
        for key in keys or self.shapes:
            a = self.arrays[key]
            out[key] = a[s0:s1].copy() if s1 <= self.capacity else np.concatenate((a[s0:], a[: s1 - self.capacity]))
        return out

    @property
    def t_end(self) -> float:
        """The last row's t (NaN with no rows)."""
        return float(self.arrays["t"][(self.count - 1) % self.capacity]) if self.count else np.nan

    def __getitem__(self, key: str) -> np.ndarray:
        """The rows the ring holds of column `key`, oldest first (every row of a run no longer than the ring)."""
        return self.rows(self.oldest, self.count, (key,))[key]

    def parts(self, keys: Sequence[str]) -> Iterator[Rows]:
        """The rows held, as one part (the interface of hil.evaluation.chunks.RunRecord)."""
        yield self.rows(self.oldest, self.count, keys)

    def window(self, t0: float, t1: float, keys: Sequence[str]) -> Rows:
        """The rows held with t0 <= t <= t1."""
        rows = self.rows(self.oldest, self.count, ("t", *keys))
        keep = (rows["t"] >= t0) & (rows["t"] <= t1)
        return Rows({k: v[keep] for k, v in rows.items()})

    def record_truth(self, k: int, state, truth) -> None:
        """Row k's ground truth: the emulated plant's state and contact after tick k (never seen by the supervisor)."""
        a, k = self.arrays, k % self.capacity
        a["p_true"][k], a["angles_true"][k] = state.position, angles_of(state.rot)
        a["tension_true"][k], a["contact_force"][k], a["contact_cable"][k] = (
            truth.tension, truth.contact_force, truth.contact_cable)
        if truth.contact_point is not None:
            a["contact_point"][k], a["contact_dir"][k] = truth.contact_point, truth.contact_dir
        else:
            a["contact_point"][k] = a["contact_dir"][k] = np.nan

    def record(self, k: int, t: float, stamp: float, meas: Measurement, tick: TickOutput, stages: list[float],
               jitter: float, late: bool) -> None:
        """Row k from what tick k measured and returned (t: loop time, stamp: the frames' time, s); then count it."""
        a, k = self.arrays, k % self.capacity
        self.late_ticks += late
        a["t"][k], a["stamp"][k], a["late"][k] = t, stamp, late
        a["q"][k], a["tau_m"][k] = meas.q, meas.tau
        out = tick.control
        if out is not None:
            a["tau_d"][k], a["q_d"][k], a["gamma_c"][k] = out.tau_d, out.reference.q, out.gamma_c
            a["p_des"][k], a["angles_des"][k], a["qp_ok"][k] = out.desired.position, out.desired.angles, out.qp.ok
            a["traj_t"][k] = out.traj_time
        else:                # nothing computed (a slot of the ring holds an older row: cleared)
            for key in CONTROL_KEYS:
                a[key][k] = np.nan
            a["traj_t"][k] = a["traj_t"][k - 1] if self.count else 0.0     # the trajectory's clock stood still
        a["torque"][k] = tick.command
        pose = tick.pose
        if pose is not None:
            a["p_meas"][k], a["angles_meas"][k], a["pose_residual_mm"][k] = pose.position, pose.angles, pose.residual_mm
        else:
            a["p_meas"][k], a["angles_meas"][k], a["pose_residual_mm"][k] = np.nan, np.nan, np.nan
        # The action as computed this tick (it acts on the next one).
        act = tick.action
        a["tau_max"][k], a["gamma_scale"][k], a["q_offset"][k] = act.tau_max, act.gamma_c_scale, act.q_offset
        sig = tick.signals
        a["g"][k], a["f_eq"][k], a["safety_state"][k], a["collided"][k] = sig.g, sig.f_eq, sig.state.code, sig.collided
        a["stage_s"][k], a["jitter_s"][k] = stages, jitter
        enc, ten = largest(meas.encoder_age), largest(meas.tension_age)
        a["meas_age"][k], a["encoder_age"][k], a["tension_age"][k] = max(enc, ten), enc, ten
        self.count += 1
