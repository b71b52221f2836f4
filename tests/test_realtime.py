"""Real-time mode: SCHED_FIFO with a CPU pin and a CPU-time bound, the refusal without the privilege, the
overrun stop, the skipped periods, and rt-check's figures."""

from __future__ import annotations

import os
import resource
import time

import numpy as np
import pytest

from hil.cli import main
from hil.errors import RealtimeError
from hil.runtime import realtime, rtcheck
from hil.scenario import Scenario


def _fifo_allowed() -> str | None:
    try:
        before = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        os.sched_setscheduler(0, before[0], before[1])
    except PermissionError:
        return "SCHED_FIFO not permitted here (no CAP_SYS_NICE, RLIMIT_RTPRIO 0)"
    return None


needs_fifo = pytest.mark.skipif(_fifo_allowed() is not None, reason=str(_fifo_allowed()))


@needs_fifo
def test_enter_pins_schedules_and_bounds_and_leave_restores(cfg):
    before = os.sched_getscheduler(0), os.sched_getaffinity(0), resource.getrlimit(resource.RLIMIT_RTTIME)
    state = realtime.enter(cfg.realtime.model_copy(update={"lock_memory": False, "cpu": 0}))
    try:
        assert os.sched_getscheduler(0) & ~realtime.SCHED_RESET_ON_FORK == os.SCHED_FIFO
        assert os.sched_getscheduler(0) & realtime.SCHED_RESET_ON_FORK           # helpers do not inherit it
        assert os.sched_getparam(0).sched_priority == cfg.realtime.priority
        assert os.sched_getaffinity(0) == {0}
        assert resource.getrlimit(resource.RLIMIT_RTTIME)[0] == int(cfg.realtime.rt_time_limit_s * 1e6)
    finally:
        realtime.leave(state)
    assert os.sched_getscheduler(0) == before[0] and os.sched_getaffinity(0) == before[1]


def test_refused_without_the_privilege_in_one_line(cfg, monkeypatch, capsys):
    def refuse(*_a):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    affinity = os.sched_getaffinity(0)
    with pytest.raises(RealtimeError, match=r"SCHED_FIFO at priority 80 not permitted: RLIMIT_RTPRIO is \d+ "
                                            r"and the process (has|lacks) CAP_SYS_NICE"):
        realtime.enter(cfg.realtime.model_copy(update={"lock_memory": False}))
    state = realtime.enter(cfg.realtime.model_copy(update={"lock_memory": False, "best_effort": True,
                                                           "idle_latency_us": None}))
    cpu = realtime.pick_cpu(cfg.realtime.cpu)
    assert any("not permitted" in w for w in state.warnings) and state.applied == [f"pinned to CPU {cpu}"]
    os.sched_setaffinity(0, affinity)
    # The command line: one line, exit 2.
    assert main(["run", "--rt", "--duration", "0.1", "--rerun", "off", "--plant", "none"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: SCHED_FIFO at priority 80 not permitted")
    os.sched_setaffinity(0, affinity)


@pytest.mark.realtime
def test_a_stalled_loop_skips_the_lost_periods_and_stops_after_n_missed(cfg, tmp_path, monkeypatch):
    """A 150 ms stall at 1 kHz: the loop does not burst through 150 periods; it counts them as skipped,
    and 100 missed in a row (config: realtime.missed_deadlines_to_stop) is a protective stop with its reason."""
    from hil.plant.emulated import EmulatedPlant
    from hil.run import run

    real = EmulatedPlant.step
    stalled = []

    def stall_once(self, now, periods=1, after_each=None):
        if now >= 0.5 and not stalled:
            stalled.append(now)
            time.sleep(0.150)
        real(self, now, periods, after_each)

    monkeypatch.setattr(EmulatedPlant, "step", stall_once)
    # The stall also ages the measurements by 150 ms: a grace past it keeps the stale-sensor stop, which a loaded
    # machine's extra delay could bring first, out of what this test looks at.
    patient = cfg.model_copy(update={"can": cfg.can.model_copy(update={"sensor_grace_ticks": 400,
                                                                       "fault_after_ticks": 400})})
    out = run(patient, Scenario(name="stall", seed=1, duration=1.5), tmp_path, clock="realtime", rerun_mode="off")
    s = out.summary
    stops = [e for e in s["events"] if e["kind"] == "protective_stop"]
    assert stops and "deadlines missed in a row" in stops[0]["reason"], s["events"]
    assert 0.5 <= stops[0]["t"] <= 0.7
    assert s["timing"]["skipped_periods"] >= 140                 # the stall's periods, not caught up
    assert s["ticks"] + s["timing"]["skipped_periods"] == 1500   # every period either ran or was skipped
    t = out.recorder["t"]
    assert np.diff(t).max() >= 0.14                               # the loop's time jumped over the stall


@pytest.mark.realtime
def test_the_inline_plant_lives_through_a_stall_of_the_loop(cfg, tmp_path, monkeypatch):
    """A 30 ms stall inside one tick's update, the emulated plant in the loop's process: the plant's physics is
    advanced through every period the loop lost (as a rig's drives hold their torque and the robot moves on), so
    the platform does not fall behind the reference. It used to advance one period per tick: 3 mm behind after a
    38 ms stall, the joint loop saturated, and a false collision (a 60 s `hil run --rt`)."""
    from hil.plant.emulated import EmulatedPlant
    from hil.run import run
    from hil.runtime.supervisor import Supervisor

    real_update, real_step = Supervisor.update, EmulatedPlant.step
    lived, stalled = [], []

    def stall_once(self, t, meas):
        if t >= 1.5 and not stalled:
            stalled.append(t)
            time.sleep(0.030)
        return real_update(self, t, meas)

    def count(self, now, periods=1, after_each=None):
        lived.append(periods)
        real_step(self, now, periods, after_each)

    monkeypatch.setattr(Supervisor, "update", stall_once)
    monkeypatch.setattr(EmulatedPlant, "step", count)
    out = run(cfg, Scenario(name="update-stall", seed=1, duration=2.5), tmp_path, clock="realtime", rerun_mode="off")
    t = out.recorder["t"]
    assert stalled and np.diff(t).max() >= 0.025                       # the loop's time jumped over the stall
    assert max(lived) >= 25                                           # the lost periods lived at once
    # Every period up to the last tick's, once, and one more: the drives taking the end's hold command.
    assert sum(lived) == round(t[-1] / cfg.period) + 1 + cfg.shutdown.hold_drives
    err = np.linalg.norm(out.recorder["p_des"] - out.recorder["p_true"], axis=1)
    after = (t > stalled[0]) & (t < stalled[0] + 0.3)
    assert err[after].max() < 1.5e-3, err[after].max()               # mm, not 3 mm behind
    assert out.summary["false_alarms"] == 0


def test_a_busy_real_time_loop_still_blocks_now_and_then(monkeypatch):
    """Ticks that leave no time to sleep: the clock still blocks BLOCK_S once every BLOCK_EVERY_S, so that
    RLIMIT_RTTIME (a hung FIFO loop) is not tripped by a busy one (it was: SIGXCPU after 3.4 s of `hil run --rt`)."""
    from hil.runtime import clock as clock_mod

    slept = []
    real_sleep = time.sleep
    monkeypatch.setattr(clock_mod.time, "sleep", lambda s: (slept.append(s), real_sleep(s)))
    clk = clock_mod.RealtimeClock(1e-3)
    clk.start()
    began = time.perf_counter()
    while time.perf_counter() - began < 0.26:
        clk.wait(0)                          # period 0 is long over: nothing to sleep for
        busy_until = time.perf_counter() + 0.002
        while time.perf_counter() < busy_until:
            pass
    blocks = [s for s in slept if s == clock_mod.BLOCK_S]
    assert 4 <= len(blocks) <= 6 and len(blocks) == len(slept), slept     # one every 50 ms, nothing else


def test_hold_idle_latency_writes_the_request_and_keeps_it_open(tmp_path):
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    fd = realtime.hold_idle_latency(0, str(device))
    try:
        assert device.read_bytes() == (0).to_bytes(4, "little", signed=True)
        os.fstat(fd)                                          # still open: the request stands
    finally:
        os.close(fd)
    with pytest.raises(OSError):
        realtime.hold_idle_latency(0, str(tmp_path / "missing"))


def test_the_loop_cpu_idle_latency_is_asked_and_given_back(tmp_path):
    """A CPU's pm_qos_resume_latency_us: n/a for 0 (no idle state but polling), a number otherwise; leave puts back
    what it was."""
    qos = tmp_path / "pm_qos_resume_latency_us"
    qos.write_text("0\n")
    assert realtime.hold_cpu_idle_latency(0, str(qos)) == "0" and qos.read_text() == "n/a"
    state = realtime.RealtimeState(os.sched_getscheduler(0), os.sched_getparam(0).sched_priority,
                                   os.sched_getaffinity(0), qos_restore=(str(qos), "0"))
    realtime.leave(state)
    assert qos.read_text() == "0" and state.qos_restore is None
    assert realtime.hold_cpu_idle_latency(20, str(qos)) == "0" and qos.read_text() == "20"
    with pytest.raises(OSError):
        realtime.hold_cpu_idle_latency(0, str(tmp_path / "missing"))


def test_latency_figures_on_a_known_sample():
    period = 1e-3
    late = np.full(1000, 10e-6)
    late[500:505] = 3e-3                                           # one stall: five overruns in a row
    late[900] = 2e-3
    fig = rtcheck.latency_figures(late, period)
    assert fig["wakeups"] == 1000 and fig["p50_us"] == 10.0 and fig["max_us"] == 3000.0
    assert fig["overruns"] == 6 and fig["longest_overrun_run"] == 5
    assert rtcheck.verdict(fig, period, 20) == "fits"
    assert rtcheck.verdict({**fig, "p99_us": 400.0}, period, 20) == "marginal"
    assert rtcheck.verdict({**fig, "max_us": 30000.0}, period, 20) == "does not fit"


def test_measure_wakes_once_a_period():
    late = rtcheck.measure(500.0, 0.2)
    assert late.size == 100 and np.all(late >= 0)
    findings = {f.what: f for f in rtcheck.machine()}
    assert "kernel preemption" in findings and "SCHED_FIFO permission" in findings


@pytest.mark.realtime
def test_a_read_that_outlasts_its_period_ticks_in_the_period_under_way(cfg, tmp_path, monkeypatch):
    """A 6 ms stall inside the read: the tick is done in the period then under way (its reference and its
    measurement of one time), on a second read, and the lost periods are counted as skipped."""
    from hil.run import run
    from hil.runtime.supervisor import Supervisor

    real = Supervisor.read
    calls = []

    def stall_in_read(self, now):
        meas = real(self, now)
        calls.append(now)
        if len(calls) == 300:
            time.sleep(0.006)
        return meas

    monkeypatch.setattr(Supervisor, "read", stall_in_read)
    out = run(cfg, Scenario(name="read-stall", seed=1, duration=0.6), tmp_path, clock="realtime", rerun_mode="off")
    t = out.recorder["t"]
    stalled_at = calls[299]                           # the stamp of the stalled read's tick, never recorded
    jumps = np.flatnonzero(np.diff(t) >= 0.006 - 1e-9)
    assert any(abs(t[j] + cfg.period - stalled_at) < 2e-3 for j in jumps), (stalled_at, t[jumps])
    assert len(calls) >= out.summary["ticks"] + 1        # the stalled tick read twice
    assert out.summary["timing"]["skipped_periods"] >= 5
    assert out.summary["ticks"] + out.summary["timing"]["skipped_periods"] == 600


def test_a_stalled_plant_catches_up_its_physics_and_publishes_every_period(cfg, monkeypatch):
    """The emulated plant in real time, stalled 30 ms once: the lost periods are advanced at the next wake-up
    (its tick count is the wall clock's), each published stamped with its own period's end, as a device on a bus
    publishes every period: a reader draining them sees each frame one period after the one before it (one
    publication for 30 periods read as a 30-period jump 'in one period': test_a_stall_inside_the_plant_step_...)."""
    from hil.plant.emulated import EmulatedPlant, emulate
    from hil.plant.physics import Plant
    from hil.run import emulated_plant, layout_of

    real = Plant.advance
    calls = []

    def stall_once(self, torque):
        calls.append(1)
        if len(calls) == 100:
            time.sleep(0.030)
        real(self, torque)

    monkeypatch.setattr(Plant, "advance", stall_once)
    published = []
    real_publish = EmulatedPlant.publish
    monkeypatch.setattr(EmulatedPlant, "publish", lambda self, now: (published.append(now), real_publish(self, now)))
    plant, buses = emulated_plant(cfg, Scenario(name="plant-stall", seed=1, duration=0.3), layout_of(cfg))
    try:
        report = emulate(plant, cfg.period, 300)
    finally:
        for b in buses:
            b.shutdown()
    assert report["ticks"] == 300 == len(calls)          # every period advanced, none dropped
    assert report["caught_up"] >= 25                       # ~30 of them at one wake-up
    assert len(published) == 1 + 300                      # the first state, then one per period
    steps = np.diff(published)
    assert np.all(steps > 0) and steps.max() < 0.010       # the 30 ms stall is not one gap: its periods each came


class ScriptedClock:
    """A real-time clock whose stalls are scripted: after tick k the period under way is `after[k]` (default k + 1),
    and during tick k's read it is `during[k]` (default: no stall)."""

    realtime = True

    def __init__(self, after: dict[int, int], during: dict[int, int]):
        self.period, self.after, self.during = 1e-3, after, during

    def start(self) -> None:
        pass

    def wait(self, k: int):
        from hil.runtime.clock import Tick

        return Tick(k, k * self.period, k * self.period, 0.0)

    def overtaken(self, tick):
        from hil.runtime.clock import Tick

        k = self.during.get(tick.k)
        return None if k is None else Tick(k, k * self.period, k * self.period, 0.0)

    def late(self, tick, began: float, ended: float) -> bool:
        return tick.k in self.after

    def next_period(self, k: int) -> int:
        return self.after.get(k, k + 1)


class NullSupervisor:
    def read(self, now):
        return None

    def update(self, t, meas):
        from types import SimpleNamespace

        return SimpleNamespace(command=None)

    def write(self, now, command):
        pass

    def idle(self):
        pass

    def deadlines(self, t, late, lost):
        pass


@pytest.mark.parametrize(("after", "during", "ticks"), [
    ({9: 12}, {}, 10),          # the last tick overran two periods past the run's end
    ({}, {8: 13}, 8),           # the read of tick 8 stalled past the end: 8 ticks, the last two periods lost
    ({3: 6}, {}, 8),            # a stall within the run: periods 4 and 5 skipped
])
def test_every_period_of_a_run_either_ticks_or_is_skipped_and_none_past_its_end(after, during, ticks):
    """ticks + skipped == the run's periods, whatever the stalls, also when one reaches past the run's end (a CI
    run once counted 1501 of 1500)."""
    from hil.runtime.loop import _ticks

    res = _ticks(NullSupervisor(), None, 10, ScriptedClock(after, during), lambda *a: None, lambda: None)
    assert res.ticks == ticks and res.ticks + res.skipped_periods == 10


def test_a_tick_that_wakes_after_its_period_reads_once_in_the_period_under_way():
    """Woken 5 periods late for period 3: one read, stamped with period 8's time, and periods 3..7 skipped (a read
    of period 3's measurements first, then a catch-up, had the encoder check reject a 5-period step as 60 rad/s)."""
    from hil.runtime.clock import Tick
    from hil.runtime.loop import _ticks

    class LateWake(ScriptedClock):
        def overtaken(self, tick):
            return Tick(8, 8e-3, 8e-3, 0.0) if tick.k == 3 else None

    class Reads(NullSupervisor):
        def __init__(self):
            self.stamps = []

        def read(self, now):
            self.stamps.append(now)

    sup = Reads()
    res = _ticks(sup, None, 10, LateWake({}, {}), lambda *a: None, lambda: None)
    assert np.allclose(sup.stamps, [0.0, 1e-3, 2e-3, 8e-3, 9e-3], rtol=0, atol=1e-12)
    assert res.ticks == 5 and res.skipped_periods == 5


@pytest.mark.realtime
def test_a_stall_inside_the_plant_step_is_no_encoder_jump(cfg, tmp_path, monkeypatch):
    """A 20 ms stall inside the inline plant's own step (the GIL held elsewhere): the next read drains the frames
    the plant published before and after its catch-up. A plant that lives several periods at once publishes each
    of them, as a device on a bus does every period, so that each encoder frame is one period after the one before
    it: not a jump of 20 periods' travel 'in one period' (it was: three encoder values rejected in a row and a
    protective stop, tools/live_latency.py's first run)."""
    from hil.plant.emulated import EmulatedPlant
    from hil.run import run

    real_step, stalled = EmulatedPlant.step, []

    def stall_once(self, now, periods=1, after_each=None):
        real_step(self, now, periods, after_each)
        if now >= 3.75 and not stalled:            # mid-phase: the drums at their fastest (about 5 rad/s)
            stalled.append(now)
            time.sleep(0.020)

    monkeypatch.setattr(EmulatedPlant, "step", stall_once)
    out = run(cfg, Scenario(name="plant-stall", seed=1, duration=4.5), tmp_path, clock="realtime", rerun_mode="off")
    s = out.summary
    assert stalled and s["stopped_by"] is None, s["stopped_by"]
    assert sum(s["can"]["rejected"]["encoder"]) == 0, s["can"]["rejected"]
    assert s["supervisor_mode"] == "running" and s["false_alarms"] == 0
