"""The loop's two clocks, one implementation for `hil run` and `hil emulate`.

lockstep: simulated time, tick k at k * period, as fast as the CPU allows.
realtime: the wall clock, absolute deadlines t0 + k * period (no drift): sleep until shortly before,
then spin the last SPIN_S, so the wake-up is late by the scheduler's latency only. A loop whose ticks
leave less than that to sleep still blocks once every BLOCK_EVERY_S: RLIMIT_RTTIME (docs/realtime.md)
counts the CPU time a FIFO thread runs without blocking, and is meant for a hung loop, not a busy one.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

SPIN_S = 2e-4           # s: spun, not slept, before a deadline
SLEEP_FROM_S = 3e-4     # s: sleep only when the deadline is further than this
BLOCK_EVERY_S = 0.05    # s: a loop that has not slept for this long sleeps BLOCK_S at its next wait
BLOCK_S = 1e-4          # s: long enough that the kernel blocks (2e-5 did not always), short enough not to matter


@dataclass(frozen=True)
class Tick:
    k: int            # the period's index
    t: float          # s: the loop's time of the period, k * period
    stamp: float      # s: the time the tick's frames carry (t in lock-step, the wall clock since start in real time)
    jitter: float     # s: how late the wake-up was (0 in lock-step)


class LockstepClock:
    """Simulated time: every tick is on time; `late` says a tick computed for longer than a period."""

    realtime = False

    def __init__(self, period: float):
        self.period = period

    def start(self) -> None:
        """Start the clock (nothing to do in simulated time)."""

    def wait(self, k: int) -> Tick:
        return Tick(k, k * self.period, k * self.period, 0.0)

    def late(self, tick: Tick, began: float, ended: float) -> bool:
        """began, ended: perf_counter() around the supervisor's read, update and write (s)."""
        return ended - began > self.period

    def next_period(self, k: int) -> int:
        """The period after k: always k + 1 in simulated time."""
        return k + 1

    def overtaken(self, tick: Tick) -> Tick | None:
        """Never: simulated time does not pass during a tick."""
        return None


class RealtimeClock:
    """The wall clock: `wait(k)` returns at t0 + k * period (or at once if that has passed), sleeping until
    `spin` s before and spinning the rest (spin 0: sleep all the way, the wake-up as late as the scheduler)."""

    realtime = True

    def __init__(self, period: float, spin: float = SPIN_S):
        self.period = period
        self.spin = spin
        self.wall0 = self.slept = time.perf_counter()

    def start(self) -> None:
        """t0 := now."""
        self.wall0 = self.slept = time.perf_counter()

    def wait(self, k: int) -> Tick:
        perf = time.perf_counter
        deadline = self.wall0 + k * self.period
        spin = self.spin
        if perf() - self.slept > BLOCK_EVERY_S:
            time.sleep(BLOCK_S)
            self.slept = perf()
        while (now := perf()) < deadline:
            if spin <= 0.0:
                time.sleep(deadline - now)
                self.slept = deadline
            elif deadline - now > spin + SLEEP_FROM_S - SPIN_S:
                time.sleep(deadline - now - spin)
                self.slept = deadline
        woke = perf()
        return Tick(k, k * self.period, woke - self.wall0, woke - deadline)

    def late(self, tick: Tick, began: float, ended: float) -> bool:
        """The tick's command went out (ended: perf_counter() after the write, s) after its period's deadline,
        the start of the next period: a missed deadline."""
        return ended - self.wall0 > tick.t + self.period

    def next_period(self, k: int) -> int:
        """The period to run after k: k + 1, or the current one if k + 1 is already over (the lost ones skipped)."""
        return max(k + 1, self._current()[0])

    def overtaken(self, tick: Tick) -> Tick | None:
        """The period now under way if `tick`'s own is already over (a stall within the tick), else None."""
        current, now = self._current()
        return Tick(current, current * self.period, now, tick.jitter) if current > tick.k else None

    def _current(self) -> tuple[int, float]:
        """The period under way and the time since t0 (s)."""
        now = time.perf_counter() - self.wall0
        return int(now / self.period), now


def clock_for(name: str, period: float, spin: float = SPIN_S) -> LockstepClock | RealtimeClock:
    """'lockstep' or 'realtime' (spin: see RealtimeClock); ValueError for another name."""
    if name == "lockstep":
        return LockstepClock(period)
    if name == "realtime":
        return RealtimeClock(period, spin)
    raise ValueError(f"unknown clock {name!r}: lockstep or realtime")
