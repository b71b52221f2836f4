"""The run's record: every tick's row (what the tick returned, and the plant's truth beside it) in preallocated arrays.

Rows are 0-based ticks; per-cable columns are (n, m) with m = 8 cables, 0-based. With `shared`, the
arrays live in one block of shared memory (the row count first), so that the telemetry process
reads them as they are written.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from hil.runtime.loop import STAGES
from hil.runtime.pose import angles_of
from hil.runtime.supervisor import Measurement, TickOutput


@dataclass
class Recorder:
    """Preallocated arrays of n ticks' rows (SHAPES: per-row shape of each column; NaN until written)."""

    n: int
    shared: bool = False
    attach_to: str | None = None
    arrays: dict[str, np.ndarray] = field(default_factory=dict)

    SHAPES: ClassVar[dict[str, tuple[int, ...]]] = {
        "t": (), "q": (8,), "tau_m": (8,), "tau_d": (8,), "q_d": (8,), "gamma_c": (8,), "torque": (8,),
        "p_des": (3,), "angles_des": (3,), "p_true": (3,), "angles_true": (3,), "tension_true": (8,),
        "contact_force": (), "contact_cable": (), "qp_ok": (), "stage_s": (len(STAGES),), "jitter_s": (),
        "tau_max": (8,), "gamma_scale": (8,), "meas_age": (),
        "g": (8,), "f_eq": (), "safety_state": (), "q_offset": (8,), "traj_t": (),
        "collided": (), "late": (), "stamp": (), "contact_point": (3,), "contact_dir": (3,),
        "encoder_age": (), "tension_age": (),
    }

    def __post_init__(self) -> None:
        sizes = {k: self.n * int(np.prod(s, dtype=int)) for k, s in self.SHAPES.items()}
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
        for k, s in self.SHAPES.items():
            self.arrays[k] = flat[pos:pos + sizes[k]].reshape((self.n, *s))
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

    def __getitem__(self, key: str) -> np.ndarray:
        return self.arrays[key][: self.count]

    def record_truth(self, k: int, state, truth) -> None:
        """Row k's ground truth: the emulated plant's state and contact after tick k (never seen by the supervisor)."""
        a = self.arrays
        a["p_true"][k], a["angles_true"][k] = state.position, angles_of(state.rot)
        a["tension_true"][k], a["contact_force"][k], a["contact_cable"][k] = (
            truth.tension, truth.contact_force, truth.contact_cable)
        if truth.contact_point is not None:
            a["contact_point"][k], a["contact_dir"][k] = truth.contact_point, truth.contact_dir

    def record(self, k: int, t: float, stamp: float, meas: Measurement, tick: TickOutput, stages: list[float],
               jitter: float, late: bool) -> None:
        """Row k from what tick k measured and returned (t: loop time, stamp: the frames' time, s); then count it."""
        a = self.arrays
        a["t"][k], a["stamp"][k], a["late"][k] = t, stamp, late
        a["q"][k], a["tau_m"][k] = meas.q, meas.tau
        out = tick.control
        if out is not None:
            a["tau_d"][k], a["q_d"][k], a["gamma_c"][k] = out.tau_d, out.reference.q, out.gamma_c
            a["p_des"][k], a["angles_des"][k], a["qp_ok"][k] = out.desired.position, out.desired.angles, out.qp.ok
            a["traj_t"][k] = out.traj_time
        else:
            a["traj_t"][k] = a["traj_t"][k - 1] if k else 0.0     # the trajectory's clock stood still
        a["torque"][k] = tick.command
        # The action as computed this tick (it acts on the next one).
        act = tick.action
        a["tau_max"][k], a["gamma_scale"][k], a["q_offset"][k] = act.tau_max, act.gamma_c_scale, act.q_offset
        sig = tick.signals
        a["g"][k], a["f_eq"][k], a["safety_state"][k], a["collided"][k] = sig.g, sig.f_eq, sig.state.code, sig.collided
        a["stage_s"][k], a["jitter_s"][k] = stages, jitter
        enc, ten = meas.encoder_age.max(), meas.tension_age.max()
        a["meas_age"][k], a["encoder_age"][k], a["tension_age"][k] = max(enc, ten), enc, ten
        self.count = k + 1
