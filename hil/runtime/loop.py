"""The fixed-rate loop and its two clocks.

lockstep: simulated time; the emulated plant (a `Peer`) is advanced exactly one period per tick,
right after the supervisor wrote its torques; as fast as the CPU allows and deterministic for a seed.
realtime: wall clock with absolute deadlines t0 + k * period; every tick's wake-up jitter and compute
time are measured, and a tick that ends after the start of the next period is a missed deadline. A tick
that wakes after its period is over ticks in the period then under way; one whose read outlasts its period
reads again in the period then under way; the lost periods are counted as skipped. An emulated plant in
the loop's process lives every period, skipped or not: after a stall it is advanced through the lost ones
with the torques last written (a rig's drives hold theirs), before the next read and before a late tick's
write, so that it never lags the loop's clock.

Each tick: read, update, write (each timed), the peer's step, then `on_tick` with what the tick
returned (the caller records it), then the idle part of the period (the CAN log is written there).
"""

from __future__ import annotations

import gc
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from hil.runtime.clock import clock_for
from hil.runtime.jit_watch import compiles_watched
from hil.runtime.supervisor import Measurement, Supervisor, TickOutput

STAGES = ("read", "update", "write", "plant")
GIL_SLICE_S = 1e-4


class Peer(Protocol):
    """Another party on the bus advanced by the loop (the emulated plant in lock-step)."""

    def publish(self, now: float) -> None: ...

    def step(self, now: float, periods: int = 1) -> None: ...


OnTick = Callable[[int, float, float, Measurement, TickOutput, list[float], float, bool], None]


@dataclass
class LoopResult:
    ticks: int                  # ticks run (rows recorded)
    wall_s: float
    deadline_misses: int        # ticks whose command went out after their period's deadline
    stopped_by: str | None = None
    skipped_periods: int = 0    # periods with no tick at all: lost to a stall, not caught up (real time)
    compiled: tuple[str, ...] = ()   # the functions numba compiled (or loaded) inside the loop, each once, in order


def run_loop(sup: Supervisor, peer: Peer | None, n_ticks: int, clock: str, on_tick: OnTick,
             should_stop: Callable[[], str | None] = lambda: None) -> LoopResult:
    """Run the periods 0..n_ticks-1; `peer` None means the plant is elsewhere (another process, the rig).

    on_tick(row, t, stamp, measurement, tick_output, stage_seconds, jitter_s, late) is called after
    every tick; `should_stop` returning a reason ends the loop after the tick. In real time, a tick
    that wakes after its period is over does not burst through the periods it lost: the loop goes on
    at the current period and counts the lost ones as skipped (docs/realtime.md)."""
    if peer is not None:
        peer.publish(0.0)
    # No cyclic garbage is made per tick: keep the collector's pauses out of the loop, and what
    # exists now out of any later collection. Background threads get the GIL in short slices.
    gc.collect()
    gc.freeze()
    gc.disable()
    switch = sys.getswitchinterval()
    sys.setswitchinterval(GIL_SLICE_S)
    try:
        clk = clock_for(clock, sup.cfg.period, sup.cfg.realtime.spin_us * 1e-6)
        with compiles_watched() as compiled:
            result = _ticks(sup, peer, n_ticks, clk, on_tick, should_stop)
        result.compiled = tuple(compiled)
        return result
    finally:
        sys.setswitchinterval(switch)
        gc.enable()
        gc.unfreeze()


def _ticks(sup: Supervisor, peer: Peer | None, n_ticks: int, clk, on_tick: OnTick,
           should_stop: Callable[[], str | None]) -> LoopResult:
    perf = time.perf_counter
    misses = skipped = row = 0
    stopped = None
    wall0 = perf()
    clk.start()
    k = lived = 0                                    # lived: the periods the peer's physics has advanced
    while k < n_ticks:
        tick_time = clk.wait(k)
        c0 = perf()
        if (later := clk.overtaken(tick_time)) is not None:
            # Woke after the period was over: tick in the one under way, whose measurements are of its time.
            if later.k >= n_ticks:
                skipped += n_ticks - k
                break
            skipped += later.k - k
            k, tick_time = later.k, later
        t, stamp, jitter = tick_time.t, tick_time.stamp, tick_time.jitter
        lived = _live_until(peer, lived, k, stamp)
        meas = sup.read(stamp)
        if (later := clk.overtaken(tick_time)) is not None:
            # A stall during the read: what was read may be of a later period than k. Tick in the
            # period now under way, on a second read (the frames that came meanwhile), so that the
            # reference and the measurement are of one time.
            if later.k >= n_ticks:
                skipped += n_ticks - k                   # this period and the rest of the run: none will tick
                break
            skipped += later.k - k
            k, tick_time = later.k, later
            t, stamp = later.t, later.stamp
            lived = _live_until(peer, lived, k, stamp)
            meas = sup.read(stamp)
        c1 = perf()
        tick = sup.update(t, meas)
        c2 = perf()
        if peer is not None and (under_way := clk.overtaken(tick_time)) is not None:
            lived = _live_until(peer, lived, under_way.k - 1, under_way.stamp)   # the stall, old torques
        sup.write(stamp, tick.command)
        c3 = perf()
        if peer is not None:
            peer.step(stamp)
            lived += 1
        c4 = perf()
        late = clk.late(tick_time, c0, c3)
        misses += late
        on_tick(row, t, stamp, meas, tick, [c1 - c0, c2 - c1, c3 - c2, c4 - c3], jitter, late)
        row += 1
        sup.idle()                                   # the idle part of the period
        nxt = clk.next_period(k)
        lost = min(nxt, n_ticks) - k - 1             # periods past the run's end are not the run's
        skipped += lost
        sup.deadlines(t, late and clk.realtime, lost)     # in lock-step a slow tick is only counted
        if (stopped := should_stop()) is not None:
            break
        k = nxt
    return LoopResult(row, perf() - wall0, misses, stopped, skipped)


def _live_until(peer: Peer | None, lived: int, period: int, stamp: float) -> int:
    """Advance the peer from period `lived` to `period` with the torques it last heard (none if it is there
    or past it, or there is no peer); returns the periods it has now lived."""
    if peer is None or period <= lived:
        return lived
    peer.step(stamp, period - lived)
    return period
