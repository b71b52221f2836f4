"""The e-stop input: ESTOP_STATUS from a safety controller (the DBC's SAFETY node, emulated by the plant), its
button and its heartbeat. Pressed, or silent for can.estop_timeout_s, is a protective stop that holds the platform
and refuses the operator's reset until the button is released and the heartbeat heard again."""

from __future__ import annotations

import numpy as np
import pytest

from hil.run import run
from hil.runtime.supervisor import Supervisor
from hil.scenario import Fault, Scenario


def _run(cfg, tmp_path, faults, resets=(), duration=4.0):
    """A lock-step run with the faults; the operator's reset requested at each time in `resets`."""
    real = Supervisor.update
    pending = sorted(resets)

    def update(self, t, meas):
        while pending and t >= pending[0]:
            pending.pop(0)
            self.request_reset()
        return real(self, t, meas)

    Supervisor.update = update
    try:
        return run(cfg, Scenario(name="estop", seed=1, duration=duration, faults=faults), tmp_path,
                   rerun_mode="off")
    finally:
        Supervisor.update = real


def _modes(out):
    return [(e["t"], e["kind"], e.get("reason", "")) for e in out.summary["events"]
            if e["kind"] in ("protective_stop", "running", "reset_refused", "fault")]


def test_the_e_stop_pressed_stops_and_holds_until_released_and_reset(cfg, tmp_path):
    out = _run(cfg, tmp_path, [Fault(kind="estop", sensor="estop", start=1.0, duration=1.5)], resets=(2.0, 3.0))
    modes = _modes(out)
    stop = next(m for m in modes if m[1] == "protective_stop")
    assert 1.0 <= stop[0] <= 1.0 + 0.012 and "e-stop pressed" in stop[2]          # within a cycle (10 ms)
    refused = [m for m in modes if m[1] == "reset_refused"]
    assert refused and refused[0][0] == pytest.approx(2.0, abs=2e-3) and "e-stop pressed" in refused[0][2]
    back = [m for m in modes if m[1] == "running"]
    assert back and back[0][0] == pytest.approx(3.0, abs=2e-3)        # released at 2.5 s, reset at 3 s: taken
    assert out.summary["supervisor_mode"] == "running"
    # Held: the trajectory brought to rest while stopped (the platform did not go on along it).
    t, traj_t = out.recorder["t"], out.recorder["traj_t"]
    stopped = (t > 1.6) & (t < 2.9)
    assert np.ptp(traj_t[stopped]) < 1e-6


def test_a_silent_safety_controller_is_a_protective_stop(cfg, tmp_path):
    out = _run(cfg, tmp_path, [Fault(kind="drop", sensor="estop", start=1.0, duration=1.0)], resets=(1.5, 3.0))
    modes = _modes(out)
    stop = next(m for m in modes if m[1] == "protective_stop")
    timeout = cfg.can.estop_timeout_s
    # The last frame came at most a cycle (10 ms) before 1 s: the stop comes the timeout after it.
    assert 1.0 - 0.010 + timeout <= stop[0] <= 1.0 + timeout + 0.002 and "e-stop controller silent" in stop[2]
    refused = [m for m in modes if m[1] == "reset_refused"]
    assert refused and "silent" in refused[0][2]
    assert next(m for m in modes if m[1] == "running")[0] == pytest.approx(3.0, abs=2e-3)


def test_a_stuck_heartbeat_counter_is_silence(cfg, tmp_path):
    out = _run(cfg, tmp_path, [Fault(kind="stuck", sensor="estop", start=1.0)], duration=2.0)
    stop = next(m for m in _modes(out) if m[1] == "protective_stop")
    assert "e-stop controller silent" in stop[2] and 1.0 - 0.010 + cfg.can.estop_timeout_s <= stop[0] <= 1.0 + \
        cfg.can.estop_timeout_s + 0.002


def test_without_estop_status_in_the_layout_nothing_is_asked(cfg, tmp_path):
    channels = [c.model_copy(update={"messages": [m for m in c.messages if m != "ESTOP_STATUS"]})
                for c in cfg.can.channels]
    bare = cfg.model_copy(update={"can": cfg.can.model_copy(update={"channels": channels})})
    out = _run(bare, tmp_path, [Fault(kind="estop", sensor="estop", start=1.0)], duration=2.0)
    assert out.summary["supervisor_mode"] == "running" and not _modes(out)


def test_an_estop_fault_names_the_estop_sensor():
    with pytest.raises(ValueError, match="estop"):
        Fault(kind="estop", sensor="dynamometer", start=1.0)
