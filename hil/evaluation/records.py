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

from hil.evaluation.row_kernel import put_row
from hil.evaluation.row_kernel import warm as warm_rows
from hil.runtime.checks_kernel import largest
from hil.runtime.loop import STAGES
from hil.runtime.pose import angle_values
from hil.runtime.supervisor import Measurement, TickOutput
from hil.safety.state import PHASE_CODES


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
        "contact_forces": c, "encoder_age": (), "tension_age": (), "p_meas": (3,), "angles_meas": (3,),
        "pose_residual_mm": (), "safety_phase": (),
    }


# What `record` and `record_truth` write, in the order they pass it to row_kernel.put_row: scalar columns (a vector
# column's elements, in order, where one is named), then vector columns.
RECORD_SCALARS = ("t", "stamp", "late", "traj_t", "qp_ok", "f_eq", "safety_state", "collided", "stage_s", "jitter_s",
                  "meas_age", "encoder_age", "tension_age", "pose_residual_mm", "safety_phase")
RECORD_VECTORS = ("q", "tau_m", "tau_d", "q_d", "gamma_c", "p_des", "angles_des", "torque", "p_meas", "angles_meas",
                  "tau_max", "gamma_scale", "q_offset", "g")
TRUTH_SCALARS = ("angles_true", "contact_force", "contact_cable")
TRUTH_VECTORS = ("p_true", "tension_true", "contact_point", "contact_dir", "contact_forces")


def _elements(keys: Sequence[str], shape_of: dict[str, tuple[int, ...]]) -> list[tuple[str, int]]:
    """(column, element) for each scalar put_row is given: a scalar column once, a vector column per element."""
    return [(k, e) for k in keys for e in range(shape_of[k][0] if shape_of[k] else 1)]


def _slots(at: dict[str, int], width: dict[str, int], shape_of: dict[str, tuple[int, ...]], scalars: Sequence[str],
           vectors: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """put_row's base and stride (int64) for these columns of a block whose column k starts at flat[at[k]], width[k]
    floats a row."""
    elements = _elements(scalars, shape_of)
    base = [at[k] + e for k, e in elements] + [at[k] for k in vectors]
    stride = [width[k] for k, _ in elements] + [width[k] for k in vectors]
    return np.array(base, np.int64), np.array(stride, np.int64)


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
        width = {k: int(np.prod(s, dtype=int)) for k, s in self.shapes.items()}     # floats a row
        sizes = {k: self.capacity * n for k, n in width.items()}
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
        self._flat = flat
        self.arrays, pos, at = {}, 1, {}
        for k, s in self.shapes.items():
            self.arrays[k] = flat[pos:pos + sizes[k]].reshape((self.capacity, *s))
            at[k] = pos
            pos += sizes[k]
        self._record_at = _slots(at, width, self.shapes, RECORD_SCALARS, RECORD_VECTORS)
        self._truth_at = _slots(at, width, self.shapes, TRUTH_SCALARS, TRUTH_VECTORS)
        nan = np.full(max(self.m, 3), np.nan)
        self._nan_m, self._nan_3 = nan[: self.m], nan[:3]
        if not self.attach_to:                # a writer: put_row compiled for both of its rows now
            for scalars, vectors in ((RECORD_SCALARS, RECORD_VECTORS), (TRUTH_SCALARS, TRUTH_VECTORS)):
                warm_rows(len(_elements(scalars, self.shapes)), tuple(width[k] for k in vectors))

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
        """Row k's ground truth: the emulated plant's state and contact after tick k (never seen by the supervisor),
        in one compiled call (TRUTH_SCALARS, TRUTH_VECTORS)."""
        a0, a1, a2 = angle_values(state.rot)
        point, nan3 = truth.contact_point, self._nan_3
        put_row(self._flat, *self._truth_at, k % self.capacity,
                (a0, a1, a2, float(truth.contact_force), float(truth.contact_cable)),
                (state.position, truth.tension, nan3 if point is None else point,
                 nan3 if point is None else truth.contact_dir,
                 self._nan_m if truth.contact_forces is None else truth.contact_forces))

    def record(self, k: int, t: float, stamp: float, meas: Measurement, tick: TickOutput, stages: list[float],
               jitter: float, late: bool) -> None:
        """Row k from what tick k measured and returned (t: loop time, stamp: the frames' time, s), in one compiled
        call (RECORD_SCALARS, RECORD_VECTORS); then count it."""
        slot = k % self.capacity
        self.late_ticks += late
        out, pose, act, sig = tick.control, tick.pose, tick.action, tick.signals
        enc, ten = largest(meas.encoder_age), largest(meas.tension_age)
        if out is not None:
            des, ok, traj_t = out.desired, float(out.qp.ok), out.traj_time
            control = (out.tau_d, out.reference.q, out.gamma_c, des.position, des.angles)
        else:                # nothing computed (a slot of the ring holds an older row: cleared)
            nan_m, nan_3 = self._nan_m, self._nan_3
            ok, control = np.nan, (nan_m, nan_m, nan_m, nan_3, nan_3)
            traj_t = self.arrays["traj_t"][slot - 1] if self._count[0] else 0.0     # the trajectory's clock stood still
        if pose is not None:
            residual, position, angles = pose.residual_mm, pose.position, pose.angles
        else:
            residual, position, angles = np.nan, self._nan_3, self._nan_3
        s0, s1, s2, s3 = stages
        put_row(self._flat, *self._record_at, slot,
                (float(t), float(stamp), float(late), float(traj_t), float(ok), float(sig.f_eq), float(sig.state.code),
                 float(sig.collided), float(s0), float(s1), float(s2), float(s3), float(jitter), float(max(enc, ten)),
                 float(enc), float(ten), float(residual), float(PHASE_CODES[sig.phase])),
                (meas.q, meas.tau, *control, tick.command, position, angles,
                 act.tau_max, act.gamma_c_scale, act.q_offset,            # the action computed now (for the next tick)
                 sig.g))
        self._count[0] += 1
