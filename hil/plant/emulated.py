"""The emulated plant as a party on the bus: the physics of hil.plant behind the
plant-side endpoint. One `step` = read the torque frames, advance one tick,
publish the encoders and dynamometers stamped with the new time. Faults of the
scenario (hil.faults) are applied to what is published and to the torques applied.
A drive that has heard no torque frame for plant.drive_timeout_s (after a first one) applies zero torque (the
non-backdrivable winch holds its drum) and says so in the status frame's PLANT_FLAGS (DRIVES_TIMED_OUT), as a
rig's drives stop when their supervisor goes silent. Told HOLD_STATE by the supervisor's status frame (the end of a
run), the drives go to their holding state: zero torque whatever the torque frames say, PLANT_FLAGS DRIVES_HOLDING,
until a status frame says running (0) again."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from hil.drivers.endpoints import (
    DRIVES_HOLDING,
    DRIVES_TIMED_OUT,
    HOLD_STATE,
    RUNNING_STATE,
    Endpoint,
    PlantEndpoint,
)
from hil.plant.faults import FaultInjector
from hil.plant.physics import Plant
from hil.runtime.checks_kernel import silent_into
from hil.runtime.checks_kernel import warm as checks_warm
from hil.runtime.clock import RealtimeClock
from hil.runtime.jit_watch import compiles_watched
from hil.runtime.pose import angles_of


class EmulatedPlant:
    """The plant behind its endpoint; `publish(now)` sends its measurements, `step(now)` advances one tick."""

    def __init__(self, plant: Plant, endpoint: PlantEndpoint, faults: FaultInjector | None = None,
                 intruder: Endpoint | None = None):
        """intruder: a third party on the buses, for the foreign_talker fault (it sends the torque frames)."""
        self.plant, self.endpoint, self.faults, self.intruder = plant, endpoint, faults, intruder
        self.tick = 0
        self.applied = np.zeros(plant.cfg.n_cables)
        self._silent = np.zeros(plant.cfg.n_cables, np.bool_)     # the drives whose torque frames stopped coming
        self._foreign = endpoint.layout.of_kind("TORQUE")
        self.drive_timeout = plant.cfg.plant.drive_timeout_s
        self.flags = 0
        self.timed_out_ticks = 0          # ticks some drive spent timed out (the report's)
        self.holding = False              # the drives in their holding state (the supervisor's HOLD_STATE)
        checks_warm()                     # silent_into's first call, not in the loop

    def publish(self, now: float) -> None:
        q, tau = self.plant.measure()
        pressed, sent, moving = False, True, True
        if self.faults is not None:
            if self.faults.crashed(now):
                return
            q, tau = self.faults.sensors(now, q, tau)
            pressed, sent, moving = self.faults.estop(now)
            self.endpoint.drive_faults(*self.faults.drives(now))
        self.endpoint.write(q, tau, now, self.tick, self.flags)
        if sent:
            self.endpoint.write_estop(pressed, now, self.tick, moving)

    def step(self, now: float, periods: int = 1, after_each: Callable[[], None] | None = None) -> None:
        """Read the torques, advance `periods` ticks with them (after_each() after every one), publishing each.

        periods > 1 is a real-time plant catching up on periods it lost to a stall of its own process:
        physical time does not stop. Each period's measurements are published, stamped with that period's end (a
        device on a bus publishes every period whatever its receiver is doing): a reader that drains them after the
        stall sees each frame one period after the one before it, and the newest is the state now. The lost periods
        are lived with the torques applied before the stall, the torques read now only in the last one: what was
        read now was sent on measurements the stall had frozen (on a VM the whole machine stops, the supervisor too,
        which then answers the frozen drums with a correction meant for one period, not for the stall)."""
        before = self.applied.copy()          # self.applied may be the endpoint's own array, which the read rewrites
        spoof = None if self.faults is None or self.intruder is None else self.faults.foreign_torque(now)
        if self.intruder is not None:
            for _ in self.intruder._drain(now):      # it hears the bus too: keep its queue empty
                pass
        if spoof is not None:
            for codec in self._foreign:
                # A node that does not know the torque frames' E2E protection (the drives ignore it).
                self.intruder._send(codec, np.full(len(codec.cables), spoof), now, protect=False)
        if self.faults is None or not self.faults.crashed(now):
            self.endpoint.read(now)
            received = self.endpoint.torque.value
            self.applied = received if self.faults is None else self.faults.torque(now, received, self.applied)
            silent = self._silent
            self.flags = DRIVES_TIMED_OUT if silent_into(self.endpoint.torque.stamp, now, self.drive_timeout,
                                                         silent) else 0
            if self.flags:
                self.applied = np.where(silent, 0.0, self.applied)
                self.timed_out_ticks += periods
            state = self.endpoint.supervisor_state
            self.holding = state == HOLD_STATE or (self.holding and state != RUNNING_STATE)  # until told running again
            if self.holding:                  # zero torque: CRAFT's non-backdrivable winches hold their drums
                self.applied = np.zeros_like(self.applied)
                self.flags |= DRIVES_HOLDING
        dt = self.plant.dt
        for j in range(periods):              # each period published at its own time, as a device does
            self.plant.advance(before if j < periods - 1 else self.applied)
            self.tick += 1
            if after_each is not None:
                after_each()
            self.publish(now + dt - (periods - 1 - j) * dt)


WAITING_PUBLISH_S = 0.05      # s: how often a plant waiting for its supervisor publishes


class TruthLog:
    """The plant's truth per tick in a process of its own, saved for the supervisor's summary (npz).

    Columns: t (s, the plant's time), p_true (n, 3), angles_true (n, 3), tension_true (n, m) N,
    contact_force N, contact_cable (1..m, 0: none), contact_point (n, 3), contact_dir (n, 3) (the strongest hand's),
    contact_forces (n, m) N (every cable's hand while it touches, NaN where none does)."""

    def __init__(self, n: int, m: int):
        self.n, self.count = n, 0
        self.arrays = {"t": np.full(n, np.nan), "p_true": np.full((n, 3), np.nan),
                       "angles_true": np.full((n, 3), np.nan), "tension_true": np.full((n, m), np.nan),
                       "contact_force": np.full(n, np.nan), "contact_cable": np.full(n, np.nan),
                       "contact_point": np.full((n, 3), np.nan), "contact_dir": np.full((n, 3), np.nan),
                       "contact_forces": np.full((n, m), np.nan)}

    def add(self, t: float, plant: Plant) -> None:
        """The row of the plant's state after a tick ending at time t; rows past n are not kept."""
        if self.count >= self.n:
            return
        k, a, s, tr = self.count, self.arrays, plant.state, plant.truth
        a["t"][k], a["p_true"][k], a["angles_true"][k] = t, s.position, angles_of(s.rot)
        a["tension_true"][k], a["contact_force"][k], a["contact_cable"][k] = tr.tension, tr.contact_force, \
            tr.contact_cable
        a["contact_forces"][k] = tr.contact_forces
        if tr.contact_point is not None:
            a["contact_point"][k], a["contact_dir"][k] = tr.contact_point, tr.contact_dir
        self.count += 1

    def save(self, path: Path) -> None:
        np.savez(path, **{k: v[: self.count] for k, v in self.arrays.items()})


def emulate(plant: EmulatedPlant, period: float, n_ticks: int, wait_for_supervisor: bool = False,
            truth: TruthLog | None = None, should_stop: Callable[[], bool] = lambda: False,
            spin: float = 2e-4) -> dict:
    """The plant in real time on its own: n_ticks periods (s each) of read torques, advance, publish.

    With `wait_for_supervisor`, time 0 is the first torque frame heard: until then the plant only
    publishes its measurements every WAITING_PUBLISH_S (a supervisor still starting up is not flooded),
    so that its scenario's times are the supervisor's.
    A period lost to a stall is caught up at the next wake-up (the physics advanced with the torques last
    heard, then one publication of the state at the current time), not replayed frame by frame.
    Returns its report: ticks, wall_s, late_ticks (a step that ended after its next deadline),
    caught_up (periods advanced without a publication of their own), compiled_in_loop (the functions numba compiled
    from the first publication on: each a stall), frames, and with a foreign_talker fault the frames its third party
    sent (foreign_sent)."""
    with compiles_watched() as compiled:          # from the first publication on
        clock = RealtimeClock(period, spin)
        clock.start()
        plant.publish(0.0)
        k = late = 0
        if wait_for_supervisor:
            every = max(1, round(WAITING_PUBLISH_S / period))
            while not should_stop() and not np.all(np.isfinite(plant.endpoint.torque.stamp)):
                k += 1
                clock.wait(k)
                plant.endpoint.read(0.0)
                if k % every == 0:
                    plant.publish(0.0)
            clock.start()
        t0 = time.perf_counter()
        caught_up = 0
        record_truth = None if truth is None else (lambda: truth.add(plant.tick * period, plant.plant))
        j = 0
        while j < n_ticks and not should_stop():
            tick = clock.wait(j + 1)
            periods = min(clock.next_period(j) - j, n_ticks - j)
            plant.step(tick.stamp, periods, record_truth)
            caught_up += periods - 1
            late += clock.late(tick, 0.0, time.perf_counter())
            j += periods
    return {"ticks": plant.tick, "wall_s": round(time.perf_counter() - t0, 3), "late_ticks": int(late),
            "caught_up": caught_up, "compiled_in_loop": list(compiled),
            "frames": plant.endpoint.counters.as_dict(),
            "drives_timed_out_ticks": plant.timed_out_ticks, "drives_holding": plant.holding,
            **({"foreign_sent": plant.intruder.counters.sent} if plant.intruder is not None else {})}
