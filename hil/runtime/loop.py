"""The fixed-rate loop and its two clocks.

lockstep: simulated time; the emulated plant (a `Peer`) is advanced exactly one period per tick,
right after the supervisor wrote its torques; as fast as the CPU allows and deterministic for a seed.
realtime: wall clock with absolute deadlines t0 + k * period; every tick's wake-up jitter and compute
time are measured, and a tick that ends after the start of the next period is a missed deadline.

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
from hil.runtime.supervisor import Measurement, Supervisor, TickOutput

STAGES = ("read", "update", "write", "plant")
GIL_SLICE_S = 1e-4


class Peer(Protocol):
    """Another party on the bus advanced by the loop (the emulated plant in lock-step)."""

    def publish(self, now: float) -> None: ...

    def step(self, now: float) -> None: ...


OnTick = Callable[[int, float, float, Measurement, TickOutput, list[float], float, bool], None]


@dataclass
class LoopResult:
    ticks: int
    wall_s: float
    deadline_misses: int
    stopped_by: str | None = None


def run_loop(sup: Supervisor, peer: Peer | None, n_ticks: int, clock: str, on_tick: OnTick,
             should_stop: Callable[[], str | None] = lambda: None) -> LoopResult:
    """Run up to n_ticks; `peer` None means the plant is elsewhere (another process, the rig).

    on_tick(k, t, stamp, measurement, tick_output, stage_seconds, jitter_s, late) is called after
    every tick; `should_stop` returning a reason ends the loop after the tick."""
    if peer is not None:
        peer.publish(0.0)
    # No cyclic garbage is made per tick: keep the collector's pauses out of the loop. Any
    # background thread gets the GIL in short slices, not 5 ms ones.
    gc.collect()
    gc.disable()
    switch = sys.getswitchinterval()
    sys.setswitchinterval(GIL_SLICE_S)
    try:
        return _ticks(sup, peer, n_ticks, clock, on_tick, should_stop)
    finally:
        sys.setswitchinterval(switch)
        gc.enable()


def _ticks(sup: Supervisor, peer: Peer | None, n_ticks: int, clock: str, on_tick: OnTick,
           should_stop: Callable[[], str | None]) -> LoopResult:
    perf = time.perf_counter
    clk = clock_for(clock, sup.cfg.period)
    misses = 0
    done = 0
    stopped = None
    wall0 = perf()
    clk.start()
    for k in range(n_ticks):
        tick_time = clk.wait(k)
        t, stamp, jitter = tick_time.t, tick_time.stamp, tick_time.jitter
        c0 = perf()
        meas = sup.read(stamp)
        c1 = perf()
        tick = sup.update(t, meas)
        c2 = perf()
        sup.write(stamp, tick.command)
        c3 = perf()
        if peer is not None:
            peer.step(stamp)
        c4 = perf()
        late = clk.late(tick_time, c0, c4 if clk.realtime else c3)
        misses += late
        on_tick(k, t, stamp, meas, tick, [c1 - c0, c2 - c1, c3 - c2, c4 - c3], jitter, late)
        done = k + 1
        sup.idle()                                   # the idle part of the period
        if (stopped := should_stop()) is not None:
            break
    return LoopResult(done, perf() - wall0, misses, stopped)
