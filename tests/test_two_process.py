"""The plant and the supervisor in two processes: over python-can-remote on 127.0.0.1
here, over vcan where the kernel has it."""

import socket
from pathlib import Path

import pytest

from tools.two_process import ROOT, config_at_rate, two_process_run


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
    (200 ms at 250 Hz) so that the hub's own latency spikes do not stop it first."""
    import json
    import re

    import can

    cfg = config_at_rate(ROOT / "config" / "two-process.yaml", 250.0, tmp_path, grace_ticks=50)
    rep = two_process_run(10.0, cfg, tmp_path / "run", kill_plant_after=7.0)
    s = rep["summary"]
    assert rep["plant_returncode"] == -9
    stops = [e for e in s["events"] if e["kind"] == "protective_stop"]
    assert stops and s["supervisor_mode"] == "fault"
    reason = stops[-1]["reason"]
    # Every frame stops with the plant; the frames of different sensors were last received at slightly
    # different times, so the first stale set is any part of them.
    assert re.fullmatch(r"stale (encoder|dynamometer) of cables \[[\d, ]+\]( and dynamometer of cables \[[\d, ]+\])? "
                        r"\([\d.]+ ms > [\d.]+ ms grace\)", reason), reason
    age_ms, grace_ms = (float(x) for x in re.search(r"\(([\d.]+) ms > ([\d.]+) ms grace\)", reason).groups())
    # Noticed at the first tick past the grace; a real-time tick on this 2-core VM, loaded by the other
    # tests, may start late (stalls of up to 60 ms are measured: docs/performance.md).
    assert age_ms <= grace_ms + 60.0
    assert s["ticks"] == 2500                                      # the run went on, stopped, to its end
    with can.LogReader(str(tmp_path / "run" / "can.log")) as reader:
        assert sum(1 for _ in reader) == s["can"]["frames_logged"]
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["supervisor_mode"] == "fault"
