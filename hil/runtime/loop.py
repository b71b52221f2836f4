"""The fixed-rate loop and its two clocks.

lockstep: simulated time; the emulated plant is advanced exactly one period per
tick, right after the supervisor wrote its torques; as fast as the CPU allows and
deterministic for a seed.
realtime: wall clock with absolute deadlines t0 + k * period; every tick's wake-up
jitter and compute time are recorded, and every tick that ends after the start of
the next period is a missed deadline.

Each tick's record goes into preallocated arrays (no allocation of the record on the
hot path beyond numpy's small temporaries); the summary and the telemetry read them.
"""

from __future__ import annotations

import gc
import sys
import time
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from hil.plant.emulated import EmulatedPlant
from hil.runtime.pose import angles_of
from hil.runtime.supervisor import Supervisor

STAGES = ("read", "update", "write", "plant")
GIL_SLICE_S = 1e-4
SAFETY_STATES = ("monitoring", "managing", "recovering", "identifying")


@dataclass
class Recorder:
    """Preallocated arrays of every tick's record. With `shared`, they live in one block of
    shared memory (the row count first), so that the telemetry process reads them as they
    are written, without the loop's process doing anything for it."""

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


@dataclass
class LoopResult:
    ticks: int
    wall_s: float
    deadline_misses: int
    stopped_by: str | None = None


def _record(rec: Recorder, k: int, t: float, sup: Supervisor, plant: EmulatedPlant | None,
            stages: list[float], jitter: float, meas, out, stamp: float, late: bool) -> None:
    a = rec.arrays
    a["t"][k], a["stamp"][k], a["late"][k] = t, stamp, late
    meas_q, meas_tau = sup.endpoint.encoder.value, sup.endpoint.tension.value
    a["q"][k], a["tau_m"][k] = meas_q, meas_tau
    if out is not None:
        a["tau_d"][k], a["q_d"][k], a["gamma_c"][k] = out.tau_d, out.reference.q, out.gamma_c
        a["p_des"][k], a["angles_des"][k], a["qp_ok"][k] = out.desired.position, out.desired.angles, out.qp.ok
    a["torque"][k] = sup.torque
    # The action as computed this tick (it acts on the next one).
    a["tau_max"][k], a["gamma_scale"][k], a["q_offset"][k] = (
        sup.action.tau_max, sup.action.gamma_c_scale, sup.action.q_offset)
    a["traj_t"][k] = sup.controller.tick_traj_time
    sig = sup.safety.signals
    a["g"][k], a["f_eq"][k], a["safety_state"][k] = sig.g, sig.f_eq, SAFETY_STATES.index(sig.state)
    col = sup.safety.collision
    a["collided"][k] = 0 if col is None else col.cable + 1
    a["stage_s"][k], a["jitter_s"][k] = stages, jitter
    a["meas_age"][k] = meas.age
    if plant is not None:
        # Ground truth, for the harness only: the plant's state after this tick.
        st, truth = plant.plant.state, plant.plant.truth
        a["p_true"][k], a["angles_true"][k] = st.position, angles_of(st.rot)
        a["tension_true"][k], a["contact_force"][k], a["contact_cable"][k] = (
            truth.tension, truth.contact_force, truth.contact_cable)
        if truth.contact_point is not None:
            a["contact_point"][k], a["contact_dir"][k] = truth.contact_point, truth.contact_dir
    rec.count = k + 1


def run_loop(sup: Supervisor, plant: EmulatedPlant | None, n_ticks: int, clock: str, rec: Recorder,
             should_stop=lambda: None) -> LoopResult:
    """Run n_ticks; `plant` None means the plant is elsewhere (another process, the rig)."""
    if plant is not None:
        plant.publish(0.0)
    # No cyclic garbage is made per tick: keep the collector's pauses out of the loop. Any
    # background thread (telemetry) gets the GIL in short slices, not 5 ms ones.
    gc.collect()
    gc.disable()
    switch = sys.getswitchinterval()
    sys.setswitchinterval(GIL_SLICE_S)
    try:
        return _ticks(sup, plant, n_ticks, clock, rec, should_stop)
    finally:
        sys.setswitchinterval(switch)
        gc.enable()


def _ticks(sup: Supervisor, plant: EmulatedPlant | None, n_ticks: int, clock: str, rec: Recorder,
           should_stop) -> LoopResult:
    dt = sup.cfg.period
    perf = time.perf_counter
    misses = 0
    stopped = None
    wall0 = perf()
    for k in range(n_ticks):
        t = k * dt
        jitter = 0.0
        if clock == "realtime":
            deadline = wall0 + t
            while (now := perf()) < deadline:
                if deadline - now > 3e-4:
                    time.sleep(deadline - now - 2e-4)
            jitter = perf() - deadline
            stamp = perf() - wall0
        else:
            stamp = t
        c0 = perf()
        meas = sup.read(stamp)
        c1 = perf()
        out = sup.update(t, meas)
        c2 = perf()
        sup.write(stamp, k)
        c3 = perf()
        if plant is not None:
            plant.step(stamp)
        c4 = perf()
        late = c4 - wall0 > t + dt if clock == "realtime" else c3 - c0 > dt
        misses += late
        _record(rec, k, t, sup, plant, [c1 - c0, c2 - c1, c3 - c2, c4 - c3], jitter, meas, out, stamp, late)
        if sup.endpoint.log is not None:
            sup.endpoint.log.write_pending()      # the idle part of the period
        if (stopped := should_stop()) is not None:
            break
    return LoopResult(rec.count, perf() - wall0, misses, stopped)
