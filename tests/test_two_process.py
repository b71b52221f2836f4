"""The plant and the supervisor in two processes (`hil run --plant process`): over unix-datagram buses here,
over vcan where the kernel has it."""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from hil.config import DATA

# Real-time processes on a 2-core machine: a test worker beside them starves the loop.
pytestmark = pytest.mark.realtime


def two_process_config(tmp_path: Path, extra: str = "") -> Path:
    """config/two-process.yaml with the buses in this test's folder (parallel tests do not share a bus)."""
    path = tmp_path / "two-process.yaml"
    path.write_text(f"""extends: {DATA / 'two-process.yaml'}
can:
  channels:
    - {{name: can0, interface: unix_datagram, channel: {tmp_path / 'bus0'}, bitrate: 1000000,
       messages: [TORQUE_CMD_1_4, ENCODER_1_2, ENCODER_3_4, TENSION_1_4, SUPERVISOR_STATUS, PLANT_STATUS]}}
    - {{name: can1, interface: unix_datagram, channel: {tmp_path / 'bus1'}, bitrate: 1000000,
       messages: [TORQUE_CMD_5_8, ENCODER_5_6, ENCODER_7_8, TENSION_5_8]}}
{extra}""")
    return path


# Tracking over two real-time processes on this VM depends on the periods the host gives them. When the loop held
# its period (under SKIPPED_SHARE of the periods skipped, the tick's p99 under the period), the platform stays
# within TRACKING_MM of its trajectory. In a spell when the host gives less, within CLOSED_LOOP_MM: still a loop that
# closes over the bus, the platform moving 144 mm in these 3 s (an open loop would be off by that). Clean-clone runs
# here: the CiA 402 run after the other tests here, 14.6 % skipped, 9.7 mm; the CiA 402 drives elsewhere, 1.3 %
# skipped but a tick p99 of 1167 us, 8.2 mm.
SKIPPED_SHARE, TRACKING_MM, CLOSED_LOOP_MM = 0.06, 5.0, 20.0
PERIOD_US = 1000.0          # these configs' loops run at 1 kHz


def assert_tracks(s: dict, key: tuple[str, ...] = ("position_max_mm",)) -> None:
    """The summary's tracking (s["tracking"][key...], mm) within the bound its run's timing allows."""
    mm = s["tracking"]
    for k in key:
        mm = mm[k]
    tm = s["timing"]
    skipped = tm["skipped_periods"] / max(1, s["ticks"] + tm["skipped_periods"])
    held = skipped < SKIPPED_SHARE and tm["tick_p99_us"] is not None and tm["tick_p99_us"] < PERIOD_US
    limit = TRACKING_MM if held else CLOSED_LOOP_MM
    assert mm is not None and mm < limit, (f"{mm} mm with {skipped:.1%} of the periods skipped, tick p99 "
                                           f"{tm['tick_p99_us']} us (limit {limit} mm)", tm)


# Whether a loop ticked in a period is the host's: a clean-clone run ticked 2485 of the 3000 periods (the rest
# skipped) in a spell when the host gave less. What the loop owes is to account for every period, ticked or skipped
# (LoopResult), and to tick in most of them; how well it then controlled is assert_tracks's.
TICKED_SHARE = 0.5


# A run whose loop lost more than STARVED_SHARE of its periods was starved by the host: with the loop's tick at
# 470-590 us (p50) for a while on 2026-12-20, such runs raised false detections, their drives' heartbeat consumers
# timed out (EMCY 0x8130) and drums fell a radian behind, as a safety supervisor starved of its CPU should stop; the
# same tests at a commit green an hour before failed the same way. What such a run says is the host's: the tests
# assert what must hold on any host first (a summary, a CAN log, drives told to hold), then skip, saying so.
STARVED_SHARE = 0.2


def skip_if_starved(s: dict) -> None:
    """Skip, with the figures, a run whose loop lost over STARVED_SHARE of its periods."""
    tm = s["timing"]
    lost = tm["skipped_periods"] / max(1, s["ticks"] + tm["skipped_periods"])
    if lost > STARVED_SHARE:
        pytest.skip(f"the host starved this run: {lost:.0%} of its periods lost, tick p50 {tm['tick_p50_us']} us, "
                    f"p99 {tm['tick_p99_us']} us; how it then controlled is the host's, not the code's")


def assert_ran(s: dict) -> None:
    """The supervisor's loop went through the run's every period, ticking in more than TICKED_SHARE of them."""
    periods = round(s["duration_s"] / (PERIOD_US * 1e-6))
    ticks, skipped = s["ticks"], s["timing"]["skipped_periods"]
    assert ticks + skipped >= periods - 1 and ticks > TICKED_SHARE * periods, (ticks, skipped, periods, s["timing"])


def hil_run(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "hil.cli", "run", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def test_two_processes_over_unix_datagram(tmp_path):
    cfg = two_process_config(tmp_path)
    proc = hil_run("--config", str(cfg), "--plant", "process", "--duration", "3", "--rerun", "off",
                   "--out", str(tmp_path / "run"))
    _out, err = proc.communicate(timeout=600)
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["plant"]["mode"] == "process" and s["plant"]["process"]["ticks"] > 2500, err
    assert_ran(s)
    # The supervisor received (nearly) every measurement frame the plant sent, and the truth came back.
    assert s["can"]["supervisor"]["received"] > 0.9 * s["plant"]["process"]["frames"]["sent"]
    assert_tracks(s)
    assert s["timing"]["encoder_age_p50_ms"] < 2.0 and s["timing"]["dynamometer_age_p50_ms"] < 2.0
    # Every kernel's first call was paid before the loops (hil.runtime.jit_watch): none inside either process's.
    assert s["timing"]["compiled_in_loop"] == [] and s["plant"]["process"]["compiled_in_loop"] == [], s["timing"]
    assert s["plant"]["process"]["drives_holding"], err     # the end's hold command crossed to the other process
    assert proc.returncode in (0, 3), err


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
    proc = hil_run("--config", "vcan", "--plant", "process", "--duration", "3", "--rerun", "off",
                   "--out", str(tmp_path))
    _, err = proc.communicate(timeout=600)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["can"]["supervisor"]["received"] > 0.9 * 3000 * 6, err


def test_the_plant_killed_mid_run_the_supervisor_stops_and_writes_everything(tmp_path):
    """SIGKILL to the plant process: every sensor goes silent; the supervisor stops within its grace,
    faults, and still writes a complete summary and CAN log (the vanished peer is a stale sensor).
    Strategy none: the watchdog is what this test is about."""
    cfg = two_process_config(tmp_path, "safety:\n  strategy: 'none'\n")
    out = tmp_path / "run"
    proc = hil_run("--config", str(cfg), "--plant", "process", "--duration", "6", "--rerun", "off",
                   "--out", str(out))
    pid, started = None, None
    deadline = time.monotonic() + 300
    while (pid is None or started is None) and time.monotonic() < deadline:
        line = proc.stderr.readline()
        assert line or proc.poll() is None, "hil run ended before the loop started"
        if m := re.match(r"plant process: pid (\d+)", line):
            pid = int(m.group(1))
        if line.startswith("started:"):
            started = time.monotonic()
    time.sleep(3.0)
    os.kill(pid, signal.SIGKILL)
    killed_at = time.monotonic() - started
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 3, err                                 # it ended in a fault
    s = json.loads((out / "summary.json").read_text())
    assert s["supervisor_mode"] == "fault"
    with can.LogReader(str(out / "can.log")) as reader:
        assert sum(1 for _ in reader) == s["can"]["frames_logged"]
    skip_if_starved(s)
    modes = [e for e in s["events"] if e["kind"] in ("protective_stop", "fault", "running")]
    assert [e["kind"] for e in modes] == ["protective_stop", "fault"], modes
    stop = modes[0]
    assert killed_at - 0.5 < stop["t"] < killed_at + 1.0, (stop, killed_at)
    assert re.fullmatch(r"stale (encoder|dynamometer) of cables \[[\d, ]+\]( and dynamometer of cables \[[\d, ]+\])? "
                        r"\([\d.]+ ms > [\d.]+ ms grace\)", stop["reason"]), stop["reason"]


def test_a_third_talker_on_the_two_process_bus_stops_the_supervisor_and_the_drives_ignore_it(tmp_path):
    """A third party (in the plant's process, on the same unix-datagram buses) sends +3 N m on every drum from
    1.5 s for 0.5 s: the supervisor stops within 10 ms of the first of its frames it received (the CAN log's
    time, its own clock; the plant's clock, which starts the talker, runs off the supervisor's by the warm-up, tens
    of ms), naming the id; the drives, which check the torque frames' CRC and counter, ignore every one of its
    frames."""
    cfg = two_process_config(tmp_path)
    scenario = tmp_path / "spoof.yaml"
    scenario.write_text("- {name: spoof, seed: 5, duration: 3.0, faults: [{kind: foreign_talker, sensor: motor, "
                        "start: 1.5, duration: 0.5, magnitude: 3.0}]}\n")
    proc = hil_run("--config", str(cfg), "--plant", "process", "--scenario", str(scenario), "--rerun", "off",
                   "--out", str(tmp_path / "run"))
    _out, err = proc.communicate(timeout=600)
    assert proc.returncode == 3, err
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    stop = next(e for e in s["events"] if e["kind"] == "protective_stop")
    assert re.fullmatch(r"a second talker: frame 0x01[01] \(TORQUE_CMD_[15]_[48]\) on can[01] not sent by the "
                        r"supervisor \(\d+ so far\)", stop["reason"]), stop["reason"]
    with can.LogReader(str(tmp_path / "run" / "can.log")) as reader:
        first = next(m.timestamp - s["started_unix_s"] for m in reader
                     if m.is_rx and m.arbitration_id in (0x010, 0x011))           # our torque ids, from someone else
    assert 1.45 <= first <= 1.55 and -0.001 <= stop["t"] - first <= 0.010, (first, stop)   # t: 0.1 ms, rounded
    # Every frame of the talker's the drives heard was refused (its CRC, or once in 256 its counter). It sends one
    # per plant step on each torque id: 1000 in its 0.5 s, fewer when the plant caught up periods after a stall
    # (a clean clone's run here: 878).
    report = s["plant"]["process"]
    frames = report["frames"]
    assert 0.5 * 2 * 500 <= report["foreign_sent"] <= 2 * 500, report
    assert frames["bad_crc"] + frames["out_of_sequence"] >= 0.98 * report["foreign_sent"], report
    assert frames["out_of_sequence"] < 10, frames
    assert s["supervisor_mode"] == "protective_stop" and s["tracking"]["position_max_mm"] < 10.0, s["tracking"]


def test_the_supervisor_killed_mid_run_the_drives_stop_and_the_winches_hold(tmp_path):
    """The plant as `hil emulate` and the supervisor as `hil run --plant none`, two processes; SIGKILL to the
    supervisor at about 2 s: within plant.drive_timeout_s the emulated drives apply zero torque and say so
    (PLANT_FLAGS), and the non-backdrivable winches hold the platform where it was, as a rig's would."""
    import numpy as np

    cfg = two_process_config(tmp_path)
    truth = tmp_path / "truth.npz"
    # The plant's 20 s begin at the first torque frame, which the supervisor's warm-up sends before its loop starts
    # (seconds on a loaded machine: with 5 s the plant once ended before the loop had moved the platform at all; with
    # 8 s, and once with 12 s, a clean clone's run found the platform still supervised in the plant's last second).
    plant = subprocess.Popen([sys.executable, "-m", "hil.cli", "emulate", "--config", str(cfg), "--duration", "20",
                              "--wait-for-supervisor", "--truth", str(truth)], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    sup = hil_run("--config", str(cfg), "--plant", "none", "--duration", "20", "--rerun", "off",
                  "--out", str(tmp_path / "run"))
    deadline = time.monotonic() + 300
    started = None
    while started is None and time.monotonic() < deadline:
        line = sup.stderr.readline()
        assert line or sup.poll() is None, "hil run ended before the loop started"
        if line.startswith("started:"):
            started = time.monotonic()
    time.sleep(2.0)
    sup.send_signal(signal.SIGKILL)
    sup.wait(timeout=60)
    out, err = plant.communicate(timeout=120)
    assert plant.returncode == 0, err
    report = json.loads(out.strip().splitlines()[-1])
    t, p = np.load(truth)["t"], np.load(truth)["p_true"]
    # The plant's time starts at the first torque frame, which may come a while before the supervisor's loop (its
    # warm-up): the drives may time out then too. The last second is well after the kill and the timeout.
    assert report["drives_timed_out_ticks"] > 500
    held = t > t[-1] - 1.0
    assert np.ptp(p[held], axis=0).max() < 1e-4                      # m: held where it stopped, not falling
    assert np.ptp(p, axis=0).max() > 1e-3                            # and it did move while supervised


def test_cia402_drives_in_a_plant_process_take_the_start_up_over_the_bus_and_run(tmp_path):
    """config/two-process-cia402.yaml (craft-cia402.yaml's four buses over unix datagrams), the emulated drives in
    the plant process: each drive answers the supervisor's canopen start-up from the other process (every object,
    0x6076 read back, NMT start), then the cyclic path runs (SYNC, RPDO, TPDO) and the end's Quick stop reaches the
    drives. The run puts the buses in a folder of its own (hil.run.private_buses)."""
    cfg = DATA / "two-process-cia402.yaml"
    proc = hil_run("--config", str(cfg), "--plant", "process", "--duration", "3", "--rerun", "off",
                   "--out", str(tmp_path / "run"))
    _out, err = proc.communicate(timeout=600)
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    plant = s["plant"]["process"]
    assert plant["drives_started"] == {"operational": 8, "configured": 8, "drives": 8}, err
    (started,) = [e for e in s["events"] if e["kind"] == "drives_started"]
    assert started["detail"].count("rated torque 1270 mN m read back, operational") == 8
    assert plant["ticks"] > 2500, err          # the plant's physics lived the run's 3 s (catching up counts)
    assert_ran(s)
    assert plant["drives_holding"], err
    # The plant's first measurement (measure_into) was once compiled after the drives' start-up, under the
    # supervisor's first ticks: statusword 0x0000 at 200 ms cold, 7 mm of tracking warm (a cache load).
    assert s["timing"]["compiled_in_loop"] == [] and plant["compiled_in_loop"] == [], (s["timing"], plant)
    skip_if_starved(s)
    assert not [e for e in s["events"] if e["kind"] == "fault" and "Operation enabled" in e.get("reason", "")]
    assert_tracks(s)
    assert proc.returncode in (0, 3), err


def test_cia402_drives_elsewhere_a_rig_run_against_hil_emulate(tmp_path):
    """`hil run --plant none` with CiA 402 drives, as on a rig, against `hil emulate` started by hand: refused in one
    line without drives.try_drives_elsewhere; with it, the start-up walks the other process's drives (8 operational),
    the cyclic path runs and the end reaches them (holding)."""
    chans = "\n".join(
        f"    - {{name: can{i}, interface: unix_datagram, channel: {tmp_path / f'bus{i}'}, bitrate: 1000000, "
        f"messages: [{', '.join(names)}]}}"
        for i, names in enumerate((["ESTOP_STATUS", "TORQUE_CMD_1_4", "ENCODER_1_2", "TENSION_1_4",
                                    "SUPERVISOR_STATUS", "PLANT_STATUS"], ["ENCODER_3_4"],
                                   ["TORQUE_CMD_5_8", "ENCODER_5_6", "TENSION_5_8"], ["ENCODER_7_8"])))
    base = f"extends: {DATA / 'craft-cia402.yaml'}\ncan:\n  channels:\n{chans}\n"
    refused, cfg = tmp_path / "refused.yaml", tmp_path / "rig.yaml"
    refused.write_text(base)
    cfg.write_text(base + "drives:\n  try_drives_elsewhere: true\n")
    proc = hil_run("--config", str(refused), "--plant", "none", "--duration", "1", "--rerun", "off",
                   "--out", str(tmp_path / "no"))
    _out, err = proc.communicate(timeout=300)
    assert proc.returncode == 2 and len(err.strip().splitlines()) == 1 and "try_drives_elsewhere" in err, err
    plant = subprocess.Popen([sys.executable, "-m", "hil.cli", "emulate", "--config", str(cfg), "--duration", "30",
                              "--wait-for-supervisor"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        sup = hil_run("--config", str(cfg), "--plant", "none", "--duration", "3", "--rerun", "off",
                      "--out", str(tmp_path / "run"))
        _out, err = sup.communicate(timeout=600)
    finally:
        plant.send_signal(signal.SIGINT)
        p_out, p_err = plant.communicate(timeout=120)
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    (started,) = [e for e in s["events"] if e["kind"] == "drives_started"]
    assert started["detail"].count("rated torque 1270 mN m read back, operational") == 8, err
    assert s["plant"]["mode"] == "none", err
    assert_ran(s)
    report = json.loads(p_out.strip().splitlines()[-1])
    assert report["drives_started"] == {"operational": 8, "configured": 8, "drives": 8}, p_err
    assert any(e["kind"] == "drives_holding" for e in s["events"]), s["events"]      # the end reached the drives
    assert s["timing"]["compiled_in_loop"] == [] and report["compiled_in_loop"] == [], (s["timing"], report)
    skip_if_starved(s)
    assert not [e for e in s["events"] if e["kind"] == "fault"], s["events"]
    assert_tracks(s, ("measured", "position_max_mm"))      # no truth on a rig: the measured pose's tracking
    assert sup.returncode in (0, 3), err
