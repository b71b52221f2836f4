"""The plant and the supervisor in two processes: over python-can-remote on 127.0.0.1
here, over vcan where the kernel has it."""

import socket
from pathlib import Path

import pytest

from tools.two_process import ROOT, config_at_rate, two_process_run

# Three real-time processes on a 2-core machine: a test worker beside them starves the loop
# (at 250 Hz over the hub, CPU-bound neighbours bring deadline misses and false detections).
pytestmark = pytest.mark.realtime


def test_two_processes_over_python_can_remote(tmp_path):
    # 250 Hz: the rate this 2-core machine sustains over the websocket hub (docs/performance.md).
    cfg = config_at_rate(ROOT / "config" / "two-process.yaml", 250.0, tmp_path)
    rep = two_process_run(3.0, cfg, tmp_path / "run")
    assert rep["plant_ticks"] > 700 and rep["torque_frames_received_by_plant"] > 0.8 * 2 * 3.0 * 250
    # The supervisor received (nearly) every measurement frame the plant sent.
    assert rep["measurement_frames_per_s"] > 0.9 * rep["plant_frames_per_s"]
    assert rep["missing_measurement_ticks"] < 50


def _vcan_available() -> str | None:
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no AF_CAN sockets"
    if not (Path("/sys/class/net/vcan0").exists() and Path("/sys/class/net/vcan1").exists()):
        return "no vcan0/vcan1 (this kernel has no SocketCAN: modprobe vcan; ip link add dev vcan0 type vcan)"
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
        s.close()
    except OSError as e:
        return f"AF_CAN sockets cannot be opened: {e}"
    return None


@pytest.mark.skipif(_vcan_available() is not None, reason=str(_vcan_available()))
def test_two_processes_over_vcan(tmp_path):
    """The same two processes over SocketCAN's vcan0 / vcan1: only the config changes."""
    import json
    import subprocess
    import sys

    cfg = ROOT / "config" / "vcan.yaml"
    plant = subprocess.Popen([sys.executable, "-m", "hil.cli", "emulate", "--config", str(cfg), "--duration", "4"],
                             cwd=ROOT, stdout=subprocess.PIPE, text=True)
    sup = subprocess.run([sys.executable, "-m", "hil.cli", "run", "--config", str(cfg), "--no-plant", "--clock",
                          "realtime", "--duration", "3", "--rerun", "off", "--out", str(tmp_path)],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    plant.communicate(timeout=60)
    assert sup.returncode == 0, sup.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["can"]["supervisor"]["received"] > 0.9 * 3000 * 6


def test_the_plant_killed_mid_run_the_supervisor_stops_and_writes_everything(tmp_path):
    """SIGKILL to the plant process: every sensor goes silent; the supervisor stops within its
    grace, faults, and still writes a complete summary and CAN log. The grace is 50 ticks
    (200 ms at 250 Hz) so that the hub's own latency spikes do not stop it first, and the
    collision strategy none: over this link |dtau| crosses T_h now and then (stale tensions,
    docs/performance.md), and a release begun on such a false alarm can end in a fault before
    the kill. The watchdog is what this test is about."""
    import json
    import re

    import can

    cfg = config_at_rate(ROOT / "config" / "two-process.yaml", 250.0, tmp_path, grace_ticks=50,
                         strategy="none")
    # A stall of this VM can stop or fault the supervisor before the kill (a 150 ms one faulted
    # it at 0.5 s: a drum 1.3 rad behind). That is the supervisor failing safe on a bad link, and
    # says nothing of the kill: such a run is reported and run again, at most three times.
    for attempt in range(3):
        out = tmp_path / f"run{attempt}"
        rep = two_process_run(10.0, cfg, out, kill_plant_after=7.0)
        s = rep["summary"]
        modes = [e for e in s["events"] if e["kind"] in ("protective_stop", "fault", "running")]
        if not (modes and modes[0]["t"] < 6.5):
            break
        print(f"attempt {attempt}: the link stopped the supervisor before the kill: {modes[0]}")
    assert rep["plant_returncode"] == -9
    assert [e["kind"] for e in modes] == ["protective_stop", "fault"], modes
    stop = modes[0]
    # The plant was killed 7 s (wall) after the loop was announced: stale 200 ms later; the loop's
    # own clock may trail the wall by a stall it is catching up on.
    assert 6.5 < stop["t"] < 8.5, stop
    assert s["supervisor_mode"] == "fault"
    reason = stop["reason"]
    # Every frame stops with the plant; the frames of different sensors were last received at slightly
    # different times, so the first stale set is any part of them.
    assert re.fullmatch(r"stale (encoder|dynamometer) of cables \[[\d, ]+\]( and dynamometer of cables \[[\d, ]+\])? "
                        r"\([\d.]+ ms > [\d.]+ ms grace\)", reason), reason
    age_ms, grace_ms = (float(x) for x in re.search(r"\(([\d.]+) ms > ([\d.]+) ms grace\)", reason).groups())
    # Noticed at the first tick past the grace; a real-time tick on this 2-core VM, loaded by the other
    # tests, may start late (stalls of up to 60 ms are measured: docs/performance.md).
    assert age_ms <= grace_ms + 60.0
    assert s["ticks"] == 2500                                      # the run went on, stopped, to its end
    with can.LogReader(str(out / "can.log")) as reader:
        assert sum(1 for _ in reader) == s["can"]["frames_logged"]
    assert json.loads((out / "summary.json").read_text())["supervisor_mode"] == "fault"
