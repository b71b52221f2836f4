"""The sensor watchdog: a plant that falls silent brings the supervisor to a protective
stop within the grace, then to a fault; leaving needs an explicit reset."""

from contextlib import contextmanager

import numpy as np

from hil.config import load_config
from hil.drivers.bus import open_buses
from hil.drivers.endpoints import PlantEndpoint, SupervisorEndpoint
from hil.evaluation.records import Recorder
from hil.plant.emulated import EmulatedPlant
from hil.plant.physics import Plant
from hil.run import layout_of
from hil.runtime.loop import run_loop
from hil.runtime.supervisor import Supervisor
from hil.safety.machine import SafetyState
from hil.scenario import Scenario


class SilentAfter(EmulatedPlant):
    """The plant goes on moving but stops publishing between t0 and t1."""

    def __init__(self, plant, endpoint, t0, t1):
        super().__init__(plant, endpoint)
        self.t0, self.t1 = t0, t1

    def publish(self, now):
        if not self.t0 < now <= self.t1:
            super().publish(now)


@contextmanager
def silent_run(cfg, t0, t1, ticks):
    """A supervisor against a plant silent between t0 and t1, run for `ticks`."""
    layout = layout_of(cfg)
    sup_buses, plant_buses = open_buses(cfg.can.channels), open_buses(cfg.can.channels)
    try:
        sup = Supervisor(cfg, SupervisorEndpoint(layout, sup_buses))
        plant = SilentAfter(Plant(cfg, Scenario(name="w", seed=1, duration=3)), PlantEndpoint(layout, plant_buses),
                            t0, t1)
        rec = Recorder(ticks, 8)
        run_loop(sup, plant, ticks, "lockstep", rec.record)
        yield sup, plant, rec
    finally:
        for b in (*sup_buses.values(), *plant_buses.values()):
            b.shutdown()


def test_silent_plant_protective_stop_then_fault_then_reset(cfg):
    with silent_run(cfg, 1.0, 1.2, 2000) as (sup, _, rec):
        pass
    ev = {e["kind"]: e for e in sup.events}
    grace, dt = cfg.can.sensor_grace_ticks * cfg.period, cfg.period
    # The last frames are stamped 1.0 s; stale once older than the grace.
    assert 1.0 + grace < ev["protective_stop"]["t"] <= 1.0 + grace + 2 * dt
    assert "stale encoder of cables [1, 2, 3, 4, 5, 6, 7, 8] and dynamometer" in ev["protective_stop"]["reason"]
    assert ev["fault"]["t"] == np.round(ev["protective_stop"]["t"] + cfg.can.fault_after_ticks * dt, 4)
    torque = rec["torque"]
    t = rec["t"]
    assert np.all(np.isfinite(torque))
    assert np.all(torque[t > ev["fault"]["t"] + dt] == 0.0)        # fault: drums held at zero torque
    # The sensors came back at 1.2 s, but a fault is left only by an explicit reset.
    assert sup.mode == "fault"
    sup.reset(2.0)
    assert sup.mode == "running" and sup.events[-1]["reason"] == "reset from fault"


def test_the_operator_reset_is_taken_at_the_next_tick():
    # A short grace: the drums must not wander while the plant obeys commands made on stale values
    # (what a reset does after a long stop is the reliability issue's).
    cfg = load_config(overrides={"can": {"sensor_grace_ticks": 5}})
    with silent_run(cfg, 0.5, 0.6, 800) as (sup, plant, _):
        assert sup.mode == "fault"
        sup.request_reset()
        assert sup.mode == "fault"                      # not before the next tick
        run_loop(sup, plant, 1, "lockstep", Recorder(1, 8).record)
    assert sup.mode == "running" and sup.events[-1]["reason"] == "reset from fault"


def test_a_plant_never_heard_faults_after_the_startup_timeout(cfg):
    """No frame at all: the supervisor says so, at the timeout, and commands nothing."""
    timeout = cfg.can.startup_timeout_s
    ticks = round((timeout + 0.5) * cfg.control.rate_hz)
    with silent_run(cfg, -1.0, 1e9, ticks) as (sup, _, _):
        pass
    assert [e["kind"] for e in sup.events] == ["fault"]
    fault = sup.events[0]
    assert timeout <= fault["t"] <= timeout + 2 * cfg.period
    assert fault["reason"].startswith("no frame from encoder of cables [1, 2, 3, 4, 5, 6, 7, 8] and dynamometer of "
                                      "cables [1, 2, 3, 4, 5, 6, 7, 8] within")
    assert sup.missing_measurements == ticks
    assert np.all(sup.torque == 0.0)


def test_a_plant_that_comes_up_within_the_startup_timeout_is_not_a_fault(cfg):
    timeout = cfg.can.startup_timeout_s
    with silent_run(cfg, -1.0, 0.5 * timeout, round(1.5 * timeout * cfg.control.rate_hz)) as (sup, _, _):
        pass
    assert [e["kind"] for e in sup.events] == ["start_pose"] and sup.mode == "running"
    assert 0 < sup.missing_measurements <= 0.5 * timeout * cfg.control.rate_hz + 1


class MutedHeartbeat(EmulatedPlant):
    """A plant whose status frame stops at t0 while its sensors go on (a gateway whose software hung)."""

    def __init__(self, *a, t0: float):
        super().__init__(*a)
        self.t0 = t0

    def publish(self, now):
        if now > self.t0:
            self.endpoint._status = None
        super().publish(now)


def test_a_silent_heartbeat_with_live_sensors_is_a_protective_stop(cfg):
    layout = layout_of(cfg)
    sup_buses, plant_buses = open_buses(cfg.can.channels), open_buses(cfg.can.channels)
    try:
        sup = Supervisor(cfg, SupervisorEndpoint(layout, sup_buses))
        plant = MutedHeartbeat(Plant(cfg, Scenario(name="hb", seed=1, duration=2)), PlantEndpoint(layout, plant_buses),
                               t0=0.5)
        run_loop(sup, plant, 1000, "lockstep", Recorder(1000, 8).record)
    finally:
        for b in (*sup_buses.values(), *plant_buses.values()):
            b.shutdown()
    (stop,) = [e for e in sup.events if e["kind"] == "protective_stop"]
    limit = round(cfg.can.heartbeat_timeout_s * cfg.control.rate_hz)
    assert stop["reason"] == f"plant heartbeat silent for {limit + 1} ticks of sensor frames (> {limit})"
    # The last status frame went out at the last multiple of its cycle before 0.5 s.
    assert 0.5 < stop["t"] <= 0.5 + cfg.can.heartbeat_timeout_s + 0.012


def test_a_reset_starts_softly_from_the_measured_state_and_arms_the_pipeline_once_quiet(cfg):
    """Out of a fault after a long silence (the drums moved meanwhile): no jolt, no false collision, no new
    stop; the pipeline is armed again once dtau has settled after the soft start."""
    with silent_run(cfg, 0.5, 0.7, 900) as (sup, plant, _):
        assert sup.mode == "fault"
        sup.request_reset()
        plant.t0 = plant.t1 = -1.0                        # the second loop's clock starts at 0 again: no silence
        rec = Recorder(2500, 8)
        run_loop(sup, plant, 2500, "lockstep", rec.record)
    after = [e for e in sup.events if e["t"] >= 0.0 and e.get("reason", "").startswith("reset from")]
    assert after, sup.events
    later = sup.events[sup.events.index(after[-1]) + 1:]
    assert [e["kind"] for e in later] == ["armed"], later
    assert sup.safety.events == [] and sup.mode == "running"
    t = rec["t"]
    armed_at = later[0]["t"]
    assert cfg.control.soft_start_s + cfg.safety.arm_settle_s - 0.01 <= armed_at < 2.5
    # No jolt: every command within its limit, the drums near their references, dtau small once armed.
    assert np.abs(rec["torque"]).max() < 0.9 * cfg.winch.torque_max
    assert np.abs(rec["q"] - rec["q_d"]).max() < 0.05
    assert np.abs(rec["tau_m"] - rec["tau_d"])[t > armed_at].max() < cfg.safety.threshold


def _gap_run(cfg, t0, t1):
    with silent_run(cfg, t0, t1, 1500) as (sup, _, rec):
        return sup, {k: rec[k].copy() for k in ("t", "torque", "tau_m", "tau_d")}


def test_a_sensor_gap_within_the_grace_holds_the_tracking_error(cfg, monkeypatch):
    """30 ms without a frame (under the 50 ms grace) while the platform moves: the joint loop holds the error
    it last saw, so the torques stay those of the same run without the gap and no collision is seen.
    Reading the stale drums as stopped instead (held_sample the identity) drives the torques to their limit
    and raises a false collision: the hold is what this test measures."""
    from hil.runtime.control import Controller

    _, base = _gap_run(cfg, -1.0, -1.0)
    sup, gap = _gap_run(cfg, 1.0, 1.03)
    around = (base["t"] > 0.99) & (base["t"] < 1.3)
    assert [e["kind"] for e in sup.events] == ["start_pose"] and sup.safety.events == []
    assert np.abs(gap["torque"] - base["torque"])[around].max() < 0.1 * cfg.winch.torque_max
    dtau = np.abs(gap["tau_m"] - gap["tau_d"])[around].max()
    assert dtau < np.abs(base["tau_m"] - base["tau_d"])[around].max() + 0.5 < cfg.safety.threshold

    monkeypatch.setattr(Controller, "held_sample", lambda self, q, age, periods=1: q)
    sup, stopped = _gap_run(cfg, 1.0, 1.03)
    assert np.abs(stopped["torque"] - base["torque"])[around].max() > 0.5 * cfg.winch.torque_max
    assert sup.safety.events, "without the hold the gap raises a false collision"


def test_drives_whose_supervisor_goes_silent_hold_at_zero_torque_and_say_so(cfg):
    """The supervisor runs 1 s, then dies (no frame at all); the plant goes on 0.5 s. After plant.drive_timeout_s
    its drives apply zero torque and PLANT_FLAGS says so; the drums coast to rest within 0.15 s and the
    non-backdrivable winches hold them there; the platform stays within a few mm of where it was. With a timeout
    longer than the silence, the drives keep the last torque (as before the timeout existed)."""
    from hil.drivers.endpoints import DRIVES_TIMED_OUT

    layout = layout_of(cfg)
    outcome = {}
    for timeout in (cfg.plant.drive_timeout_s, 5.0):
        c = cfg.model_copy(update={"plant": cfg.plant.model_copy(update={"drive_timeout_s": timeout})})
        sup_buses, plant_buses = open_buses(c.can.channels), open_buses(c.can.channels)
        try:
            sup = Supervisor(c, SupervisorEndpoint(layout, sup_buses))
            plant = EmulatedPlant(Plant(c, Scenario(name="d", seed=1, duration=3)), PlantEndpoint(layout, plant_buses))
            run_loop(sup, plant, 1000, "lockstep", Recorder(1000, 8).record)
            last = plant.applied.copy()
            q0, p0 = plant.plant.state.q.copy(), plant.plant.state.position.copy()
            trace = []
            for k in range(1000, 1500):
                plant.step(k * c.period)
                trace.append((k * c.period, plant.flags, plant.applied.copy(), plant.plant.state.q.copy()))
        finally:
            for b in (*sup_buses.values(), *plant_buses.values()):
                b.shutdown()
        outcome[timeout] = (last, q0, p0, trace, plant)
    last, q0, p0, trace, plant = outcome[cfg.plant.drive_timeout_s]
    assert np.abs(last).max() > 0.1                                      # it was driving
    off = [t for t, flags, applied, _ in trace if flags & DRIVES_TIMED_OUT]
    assert off and 1.0 + cfg.plant.drive_timeout_s - 0.002 <= off[0] <= 1.0 + cfg.plant.drive_timeout_s + 0.002
    assert all(np.all(applied == 0.0) for t, _, applied, _ in trace if t >= off[0])
    # The drums coast to rest on their friction (they were turning at up to 0.95 rad/s), then hold.
    q_after = np.array([q for t, _, _, q in trace if t >= off[0] + 0.15])
    assert np.abs(q_after - q_after[0]).max() < 1e-9
    assert np.linalg.norm(plant.plant.state.position - p0) < 5e-3
    assert plant.timed_out_ticks == sum(t >= off[0] for t, *_ in trace)
    last, _, _, trace, _ = outcome[5.0]
    assert not any(flags for _, flags, _, _ in trace) and np.allclose(trace[-1][2], last)


class MutedTorques(Supervisor):
    """A supervisor whose torque frames stop reaching the drives at t0 (its status frames still go out)."""

    t0 = 0.5

    def write(self, now, command):
        if now < self.t0:
            super().write(now, command)
        else:
            self.endpoint._send(self.endpoint._status, np.array([self.ticks, self.mode.code], float), now)
            self.ticks += 1


def test_a_supervisor_told_by_the_drives_they_hear_nothing_stops(cfg):
    """Its torque frames lost from 0.5 s (a broken transmitter, a filter on the bus): the drives time out after
    plant.drive_timeout_s and their status frame says so; the supervisor goes to a protective stop with the reason
    within a status cycle more."""
    layout = layout_of(cfg)
    sup_buses, plant_buses = open_buses(cfg.can.channels), open_buses(cfg.can.channels)
    try:
        sup = MutedTorques(cfg, SupervisorEndpoint(layout, sup_buses))
        plant = EmulatedPlant(Plant(cfg, Scenario(name="m", seed=1, duration=2)), PlantEndpoint(layout, plant_buses))
        run_loop(sup, plant, 1000, "lockstep", Recorder(1000, 8).record)
    finally:
        for b in (*sup_buses.values(), *plant_buses.values()):
            b.shutdown()
    (stop,) = [e for e in sup.events if e["kind"] == "protective_stop"]
    assert "the drives report no torque frame" in stop["reason"]
    assert 0.5 + cfg.plant.drive_timeout_s - 0.002 <= stop["t"] <= 0.5 + cfg.plant.drive_timeout_s + 0.015


def test_the_real_time_warm_up_walks_a_scratch_collision_and_leaves_the_supervisor_as_it_was(cfg):
    """The first managed tick of a real-time run paid 6-10 ms of first calls before the warm-up pressed a cable."""
    sup_buses = open_buses(cfg.can.channels)
    try:
        sup = Supervisor(cfg, SupervisorEndpoint(layout_of(cfg), sup_buses))
        assert sup.warm_up() == []                         # collision-free: the pipeline never leaves monitoring
        kinds = sup.warm_up(collision=True)
        for kind in ("detected", "identified", "classified", "strategy_started", "escalated", "release_started",
                     "end_detected", "recovered"):
            assert kind in kinds, (kind, kinds)
        assert kinds.index("detected") < kinds.index("release_started") < kinds.index("end_detected") \
            < kinds.index("recovered")
        assert sup.safety.events == [] and sup.safety.state == SafetyState.MONITORING and sup.events == []
        assert sup.controller.traj_time == 0.0 and sup.ticks == 0
    finally:
        for b in sup_buses.values():
            b.shutdown()


def test_a_plant_catching_up_on_its_stall_lives_the_lost_periods_on_the_torques_from_before_it(cfg):
    """A plant process stalled 5 periods, then reads a new torque (sent on the measurements its stall froze): the four
    lost periods are lived on the torque it had, the new one only in the period now, as a twin stepped one period at a
    time shows to the last bit; the drums then differ from a twin that took the new torque for all five."""
    layout = layout_of(cfg)
    sup_buses, plant_buses = open_buses(cfg.can.channels), open_buses(cfg.can.channels)
    scenario = Scenario(name="s", seed=1, duration=1)
    old, new = np.full(8, 0.9), np.full(8, 4.0)
    try:
        sup = SupervisorEndpoint(layout, sup_buses)
        plant = EmulatedPlant(Plant(cfg, scenario), PlantEndpoint(layout, plant_buses))
        twin, eager = Plant(cfg, scenario), Plant(cfg, scenario)
        sup.write(old, 0.0, 0, 0)
        plant.step(0.0)
        twin.advance(old)
        eager.advance(old)
        sup.write(new, 0.001, 1, 0)
        plant.step(0.006, periods=5)
        for torque in (old, old, old, old, new):
            twin.advance(torque)
        for _ in range(5):
            eager.advance(new)
    finally:
        for b in (*sup_buses.values(), *plant_buses.values()):
            b.shutdown()
    np.testing.assert_array_equal(plant.applied, new)
    np.testing.assert_array_equal(plant.plant.state.q, twin.state.q)
    assert np.abs(plant.plant.state.q - eager.state.q).max() > 1e-7
