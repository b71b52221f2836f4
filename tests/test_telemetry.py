"""The Rerun recording of a run, read back with the pinned rerun-sdk's own API, against
the run's summary.json and its recorded arrays."""

import json
import os
import subprocess

import numpy as np
import pyarrow.compute as pc
import pytest
from scipy.spatial.transform import Rotation

from hil.run import run
from hil.runtime.pose import quaternions_xyzw, rotation
from hil.scenario import Collision, Scenario
from hil.telemetry.layout import CABLE_COLOURS, cable_states
from hil.telemetry.readback import read_recording
from hil.telemetry.server import rerun_executable


def _seconds(col) -> np.ndarray:
    return pc.cast(col, "int64").to_numpy() * 1e-9


def _values(col) -> np.ndarray:
    return np.array([np.nan if v is None else v[0] for v in col.to_pylist()])


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, cfg):
    out = tmp_path_factory.mktemp("rrd")
    col = Collision(cable=8, start=5.0, position=0.5, depth=0.10, ramp=0.5, hold=2.0, release=0.5)
    result = run(cfg, Scenario(name="rrd-c8", seed=3, duration=7.0, collisions=[col]), out, rerun_mode="save")
    return result, json.loads((out / "summary.json").read_text()), out / "recording.rrd"


def test_recording_has_the_entities_of_the_contract(recorded):
    _, _, rrd = recorded
    tab = read_recording(rrd, ["/**"])
    entities = {name.split(":")[0] for name in tab.column_names if name.startswith("/")}
    for i in range(1, 9):
        for base in ("/signals/dtau", "/signals/g", "/signals/tension/measured", "/signals/tension/desired",
                     "/signals/corrector", "/signals/motor_torque", "/world/cables"):
            assert f"{base}/cable_{i}" in entities
    for e in ("/signals/dtau/threshold", "/signals/f_eq/value", "/collided/measured", "/world/platform",
              "/world/platform_desired", "/world/platform_measured", "/tracking/measured_error_mm", "/world/hand",
              "/timing/tick_us", "/timing/deadline_miss",
              "/events/detected", "/events/identified", "/world/pulleys", "/world/frame"):
        assert e in entities, e


def test_dtau_in_the_recording_crosses_the_threshold_at_the_reported_detection(recorded, cfg):
    result, summary, rrd = recorded
    (c,) = summary["collisions"]
    tab = read_recording(rrd, ["/signals/dtau/**"])
    t = _seconds(tab.column("sim_time"))
    dtau = np.stack([_values(tab.column(f"/signals/dtau/cable_{i}:Scalars:scalars")) for i in range(1, 9)], axis=1)
    assert t.size == result.recorder.count                   # nothing lost: every tick is there
    np.testing.assert_allclose(dtau, result.recorder["tau_m"] - result.recorder["tau_d"], atol=1e-9)
    over = np.flatnonzero(np.nanmax(dtau, axis=1) > cfg.safety.threshold)
    assert t[over[0]] == pytest.approx(c["t_detected"], abs=1e-6)
    detected = next(e for e in summary["events"] if e["kind"] == "detected")
    assert int(np.nanargmax(dtau[over[0]])) + 1 == detected["cable"]
    ev = read_recording(rrd, ["/events/detected"])
    assert _seconds(ev.column("sim_time"))[0] == pytest.approx(c["t_detected"], abs=1e-6)
    assert "cable 8" in ev.column("/events/detected:TextLog:text").to_pylist()[0][0]


def test_platform_pose_in_the_recording_is_the_plant_truth(recorded):
    result, _, rrd = recorded
    tab = read_recording(rrd, ["/world/platform"])
    t = _seconds(tab.column("sim_time"))
    trans = np.array([v[0] for v in tab.column("/world/platform:Transform3D:translation").to_pylist()])
    rec = result.recorder
    k = np.searchsorted(rec["t"], t - 1e-9)
    np.testing.assert_allclose(trans, rec["p_true"][k], atol=1e-6)
    assert 0.5 * rec.count / 40 < t.size <= rec.count / 40 + 1       # decimated 3D


def test_quaternions_match_the_rotation_convention():
    a = np.random.default_rng(1).uniform(-1.0, 1.0, (50, 3))
    r = Rotation.from_quat(quaternions_xyzw(a)).as_matrix()
    for i in range(50):
        np.testing.assert_allclose(r[i], rotation(a[i]), atol=1e-12)


def test_cable_states_colour_collided_released_and_slack():
    sl = {"tau_m": np.full((3, 8), 20.0), "collided": np.array([0, 8, 8]), "q_offset": np.zeros((3, 8))}
    sl["q_offset"][2, 7] = -0.1
    sl["tau_m"][:, 2] = 0.1
    st = cable_states(sl)
    names = list(CABLE_COLOURS)
    assert [names[s] for s in st[:, 7]] == ["normal", "collided", "released"]
    assert all(names[s] == "slack" for s in st[:, 2])
    assert (st[:, [0, 1, 3, 4, 5, 6]] == 0).all()


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _listeners(port: int) -> set[str]:
    """Local addresses listening on `port` (IPv4 and IPv6), from /proc/net/tcp*."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as f:
            for line in f.readlines()[1:]:
                local, state = line.split()[1], line.split()[3]
                addr, p = local.split(":")
                if state == "0A" and int(p, 16) == port:
                    found.add(addr)
    return found


def test_serve_mode_listens_on_loopback_only_and_stops_with_the_run(tmp_path):
    from hil.telemetry.server import start_server, stop_server

    grpc, web = _free_port(), _free_port()
    cpus = os.sched_getaffinity(0)
    loop_cpu = max(cpus) if len(cpus) > 1 else None              # a real-time loop's CPU: the server keeps off it
    proc = start_server(grpc, web, avoid_cpu=loop_cpu)
    try:
        assert _listeners(grpc) == {"0100007F"} and _listeners(web) == {"0100007F"}    # 127.0.0.1
        if loop_cpu is not None:
            assert os.sched_getaffinity(proc.pid) == cpus - {loop_cpu}
    finally:
        stop_server(proc)
    assert proc.poll() is not None
    assert _listeners(grpc) == set() and _listeners(web) == set()


def test_the_recording_rotates_past_its_size_and_every_file_reads_back(tmp_path, cfg):
    """rrd_max_mb 0.1 for a 16 s run (recording.rrd grows about 1.4 MB a second of simulated time; a file is
    begun at the first batch past the limit, a batch a second of wall time, so the count follows the run's wall
    time: at least 4 even at 4x real time): several files, the oldest beyond rrd_keep deleted, each one readable on
    its own with the static scene, the kept ones covering the run's end."""
    small = cfg.model_copy(update={"record": cfg.record.model_copy(update={"rrd_max_mb": 0.1, "rrd_keep": 2})})
    out = tmp_path / "run"
    result = run(small, Scenario(name="rot", seed=1, duration=16.0), out, rerun_mode="save")
    files = sorted(out.glob("recording*.rrd"))
    told = result.summary["telemetry"]
    assert told["error"] is None and told["recording_files"] > 2 and len(files) == 2
    assert not (out / "recording.rrd").exists()                      # the oldest went first
    ends = []
    for f in files:
        tab = read_recording(f, ["/signals/dtau/cable_1", "/world/pulleys"])
        assert "/world/pulleys:Points3D:positions" in tab.column_names, f      # each file stands alone
        ends.append(_seconds(tab.column("sim_time")).max())
    assert ends == sorted(ends) and ends[-1] == pytest.approx(result.recorder["t"][-1], abs=1e-6)


def test_a_telemetry_process_that_dies_is_an_event_a_stop_and_a_failed_exit(tmp_path):
    """The telemetry process killed during a 20 s run: the loop goes on, says so, stops the robot, exits 3."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "hil.cli", "run", "--duration", "20", "--rerun", "save",
                             "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    child = None
    while child is None and time.monotonic() < deadline:
        time.sleep(0.2)
        kids = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout.split()
        for pid in kids:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
            if b"spawn_main" in cmd and (out / "recording.rrd").exists():      # not the resource tracker
                child = int(pid)
    assert child is not None, "no telemetry process seen"
    os.kill(child, signal.SIGKILL)
    try:
        _, err = proc.communicate(timeout=300)
    finally:
        proc.kill()
    assert proc.returncode == 3, err
    s = json.loads((out / "summary.json").read_text())
    assert s["telemetry"]["error"] == "the telemetry process exited with -9"
    (failed,) = [e for e in s["events"] if e["kind"] == "record_failed"]
    assert failed["what"] == "telemetry"
    (stop,) = [e for e in s["events"] if e["kind"] == "protective_stop"]
    assert stop["reason"] == ("telemetry not written (the telemetry process exited with -9): "
                              "the run's record is incomplete")
    assert stop["t"] < 20.0 and s["ticks"] == 20000 and s["record"]["rows_lost"] == 0
    assert "warning: the run's record is incomplete: the telemetry process exited with -9" in err


def test_serve_streams_and_saves_at_once_and_keeps_serving_when_asked(tmp_path, cfg, monkeypatch):
    """--rerun serve: the web viewer's server gets the run and DIR/recording.rrd holds the same run, read back
    whole; with keep_serving the server is still up after the run until a signal, then stopped."""
    import socket

    import hil.run as run_module

    grpc, web = _free_port(), _free_port()
    monkeypatch.setattr(run_module, "SERVE_GRPC_PORT", grpc)
    monkeypatch.setattr(run_module, "SERVE_WEB_PORT", web)
    up_after_the_run = []

    def wait(self, poll_s=0.2):
        with socket.socket() as s:
            up_after_the_run.append(s.connect_ex(("127.0.0.1", grpc)) == 0)
        return "SIGINT"

    monkeypatch.setattr(run_module._Signals, "wait", wait)
    out = run(cfg, Scenario(name="serve", seed=1, duration=1.5), tmp_path, rerun_mode="serve", keep_serving=True)
    assert up_after_the_run == [True]                               # served on after the run, until the signal
    assert _listeners(grpc) == set()                                # then stopped
    assert out.summary["telemetry"]["recording_files"] == 1 and out.summary["telemetry"]["error"] is None
    tab = read_recording(tmp_path / "recording.rrd", ["/signals/dtau/cable_8"])
    t = _seconds(tab.column("sim_time"))
    assert len(t) == out.summary["ticks"] and t.max() == pytest.approx(1.5 - cfg.period, abs=1e-9)


def test_every_cable_has_its_own_colour_the_same_in_rerun_and_the_pngs(recorded):
    """Eight distinct colours, colour-blind safe (hil.palette), named 'cable i' in the per-cable views; the PNG
    figures take the same ones; the collided state is a highlight no cable has."""
    from hil.evaluation.plots import cable_colour
    from hil.palette import CABLE_RGB, HIGHLIGHT_RGB, cable_rgb

    _, _, rrd = recorded
    seen = []
    for i in range(1, 9):
        tab = read_recording(rrd, [f"/signals/dtau/cable_{i}"])
        colour = tab.column(f"/signals/dtau/cable_{i}:SeriesLines:colors").to_pylist()
        name = tab.column(f"/signals/dtau/cable_{i}:SeriesLines:names").to_pylist()
        rgba = next(c for c in colour if c)[0]
        seen.append(((rgba >> 24) & 255, (rgba >> 16) & 255, (rgba >> 8) & 255))
        assert next(n for n in name if n)[0] == f"cable {i}"
    assert seen == [cable_rgb(i) for i in range(8)] and len(set(seen)) == 8
    assert [tuple(round(255 * x) for x in cable_colour(i)) for i in range(8)] == list(CABLE_RGB)
    assert min(sum(abs(a - b) for a, b in zip(c, HIGHLIGHT_RGB, strict=True)) for c in CABLE_RGB) > 150


def test_the_recording_is_compacted_once_closed_and_reads_back_whole(recorded):
    """`rerun rrd optimize` on the closed file: rerun's own stats find it at its lower bound of chunks (a chunk per
    batch and entity before: about 80 times that), and every tick is still in it."""
    _, summary, rrd = recorded
    assert summary["telemetry"]["files_optimized"] == 1 and summary["telemetry"]["optimize_failures"] == 0
    stats = subprocess.run([rerun_executable(), "rrd", "stats", str(rrd)], capture_output=True, text=True, check=True)
    text = stats.stdout + stats.stderr
    effective = int(text.split("effective:")[1].split("chunks")[0].replace(" ", "").replace("\u202f", ""))
    bound = int(text.split("lower bound:")[1].split("chunks")[0].replace(" ", "").replace("\u202f", ""))
    assert effective <= 2 * bound, text[-600:]
    tab = read_recording(rrd, ["/timing/tick_us"])
    assert tab.num_rows == summary["ticks"]


def _gone(pid: int) -> bool:
    """Whether no process (not even a zombie) has this pid."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            state = f.read().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return True
    return state == "X"


@pytest.mark.parametrize("moment", ["start-up", "streaming", "closing"])
def test_a_telemetry_process_killed_at_any_moment_never_blocks_its_run(tmp_path, cfg, moment):
    """The run's side shares no lock with the telemetry child: SIGKILL while it imports, while it streams, or while
    it is told to stop, and `close` returns at once with the error said, the child reaped (its pid gone). Before,
    a child killed inside `Event.wait` left its lock held and the run's `Event.set` waited for ever."""
    import signal
    import threading
    import time

    from hil.evaluation.records import Recorder
    from hil.telemetry.flusher import TelemetryProcess

    rec = Recorder(2000, cfg.n_cables, shared=True)
    tel = TelemetryProcess(rec, cfg, "save", tmp_path, "kill", [[]], realtime=False).start()
    pid = tel.proc.pid
    try:
        if moment != "start-up":
            deadline = time.monotonic() + 60
            while not tel.alive.value and time.monotonic() < deadline:    # its first batch: it streams
                time.sleep(0.05)
            assert tel.alive.value, "the telemetry process never streamed"
        closing = None
        if moment == "closing":
            closing = threading.Thread(target=tel.close, kwargs={"timeout": 60.0})
            closing.start()
            time.sleep(0.01)
        os.kill(pid, signal.SIGKILL)
        t0 = time.monotonic()
        if closing is None:
            tel.close(timeout=60.0)
        else:
            closing.join(30.0)
            assert not closing.is_alive(), "close blocked on a dead child"
        assert time.monotonic() - t0 < 5.0
    finally:
        if tel.proc.is_alive():
            tel.proc.kill()
        rec.release()
    assert _gone(pid)
    assert tel.as_dict()["error"] in ("the telemetry process exited with -9", None) if moment == "closing" else \
        tel.as_dict()["error"] == "the telemetry process exited with -9"


def test_a_stuck_telemetry_process_is_an_error_and_is_killed_not_waited_for(tmp_path, cfg, monkeypatch):
    """A child that stops sending batches (SIGSTOP: as one blocked on a viewer or server gone) is an error after
    STALLED_S, and `close` terminates, then kills and reaps it instead of waiting out its timeout."""
    import signal
    import time

    import hil.telemetry.flusher as flusher
    from hil.evaluation.records import Recorder

    monkeypatch.setattr(flusher, "STALLED_S", 1.0)
    rec = Recorder(2000, cfg.n_cables, shared=True)
    tel = flusher.TelemetryProcess(rec, cfg, "save", tmp_path, "stuck", [[]], realtime=False).start()
    try:
        deadline = time.monotonic() + 60
        while not tel.alive.value and time.monotonic() < deadline:
            time.sleep(0.05)
        os.kill(tel.proc.pid, signal.SIGSTOP)
        time.sleep(1.6)
        assert tel.error is not None and "sent no batch for 1 s" in tel.error
        t0 = time.monotonic()
        tel.close(timeout=60.0)
        assert time.monotonic() - t0 < 1.0 + flusher.KILL_GRACE_S + 2.0
    finally:
        if tel.proc.is_alive():
            tel.proc.kill()
        rec.release()
    assert _gone(tel.proc.pid)
