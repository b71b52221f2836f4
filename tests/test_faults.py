"""Fail safe: the value checks, the fault injector, the fault scenarios end to end, and
nothing lost when a run is stopped by a signal or an exception."""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.drivers.endpoints import (
    Rejections,
    SensorChecks,
    check_encoder,
    check_tension,
)
from hil.drivers.sensor_kernel import encoders_kept, tensions_kept
from hil.evaluation.sweep import evaluate
from hil.plant.faults import FaultInjector
from hil.run import run
from hil.scenario import Collision, Fault, Scenario
from hil.telemetry.readback import read_recording

ROOT = Path(__file__).resolve().parent.parent
CHECKS = SensorChecks(tension_min=-10.0, tension_max=500.0, frozen_ticks=3, drum_speed_max=60.0)


def near(values: st.SearchStrategy, edges: list[float]) -> st.SearchStrategy:
    """Floats of `values`, and often exactly at a check's edges."""
    return st.one_of(values, st.sampled_from(edges))


@settings(max_examples=300, deadline=None)
@given(st.data())
def test_the_whole_tick_checks_say_what_the_per_cable_checks_say(data):
    m = data.draw(st.integers(1, 9))
    tension = near(st.floats(-20.0, 520.0), [-10.0, 500.0, 20.0])
    values = data.draw(st.lists(tension, min_size=m, max_size=m))
    previous = data.draw(st.lists(st.one_of(tension, st.just(float("nan"))), min_size=m, max_size=m))
    same = data.draw(st.lists(st.integers(0, 4), min_size=m, max_size=m))
    counts = np.array(same)
    bad, _ = check_tension(np.array(values), np.array(previous), counts, CHECKS)
    c = CHECKS
    last, held, latest, stamps_t = np.array(previous), np.array(same, np.int64), np.full(m, 7.0), np.full(m, 0.5)
    kept = tensions_kept(np.array(values), last, held, c.tension_min, c.tension_max, c.frozen_ticks, latest, stamps_t,
                         2.0)
    assert kept == (not bad.any())
    if kept:                     # everything moved on, as the per-cable path would have it
        assert held.tolist() == counts.tolist() and last.tolist() == values and latest.tolist() == values
        assert (stamps_t == 2.0).all()
    else:                        # nothing changed
        assert held.tolist() == same and np.array_equal(last, np.array(previous), equal_nan=True)
        assert (latest == 7.0).all() and (stamps_t == 0.5).all()

    now, min_dt = 1.0, 1e-3
    stamps = data.draw(st.lists(near(st.floats(0.9, 1.0), [-np.inf, 1.0, 1.0 - 1e-3]), min_size=m, max_size=m))
    prev = data.draw(st.lists(st.one_of(st.floats(-5.0, 5.0), st.just(float("nan"))), min_size=m, max_size=m))
    step = data.draw(st.lists(near(st.floats(-8.0, 8.0), [0.0, 0.0601, -0.0601]), min_size=m, max_size=m))
    angles = [p + d if np.isfinite(p) else d for p, d in zip(prev, step, strict=True)]
    since = np.maximum(now - np.array(stamps), min_dt)
    bad, _ = check_encoder(np.array(angles), np.array(prev), since, CHECKS)
    latest, stamps_e = np.array(prev), np.array(stamps)
    kept = encoders_kept(np.array(angles), latest, stamps_e, now, min_dt, c.drum_speed_max, c.encoder_step_slack)
    assert kept == (not bad.any())
    if kept:
        assert latest.tolist() == angles and (stamps_e == now).all()
    else:
        assert np.array_equal(latest, np.array(prev), equal_nan=True) and stamps_e.tolist() == stamps


def test_tension_checks_range_and_frozen():
    same = np.zeros(3, int)
    prev = np.array([np.nan, 20.0, 20.0])
    bad, why = check_tension(np.array([600.0, 20.0, 21.0]), prev, same, CHECKS)
    assert bad.tolist() == [True, False, False] and "out of range: 600.00 N" in why[0]
    assert same.tolist() == [0, 1, 0]
    for _ in range(2):
        bad, why = check_tension(np.array([10.0, 20.0, 21.5]), np.array([10.0, 20.0, 21.0]), same, CHECKS)
    assert bad.tolist() == [False, True, False] and why[1] == "frozen at 20.00 N for 3 frames"
    bad, _ = check_tension(np.array([-10.5, -9.5, 0.0]), np.full(3, np.nan), np.zeros(3, int), CHECKS)
    assert bad.tolist() == [True, False, False]


def test_encoder_check_is_the_drum_speed_bound():
    since = np.full(3, 1e-3)
    limit = 60.0 * 1e-3 + CHECKS.encoder_step_slack
    bad, why = check_encoder(np.array([limit * 0.99, limit * 1.01, 5.0]), np.array([0.0, 0.0, np.nan]), since, CHECKS)
    assert bad.tolist() == [False, True, False]               # the first value of a sensor is not a step
    assert why[1].startswith("jump of 0.0607 rad in 1.0 ms")
    # A longer gap since the last accepted value allows a longer step.
    bad, _ = check_encoder(np.array([0.5]), np.array([0.0]), np.array([0.01]), CHECKS)
    assert not bad[0]


def test_rejections_count_runs_per_sensor():
    r = Rejections.none(8)
    idx = np.array([0, 1, 2, 3])
    for k in range(3):
        r.mark("dynamometer", idx, np.array([k < 2, True, False, False]), ["a", "b", "", ""])
    assert r.count["dynamometer"][:4].tolist() == [2, 3, 0, 0]
    assert r.run["dynamometer"][:4].tolist() == [0, 3, 0, 0]
    assert r.longest_run() == ("dynamometer", 1, 3) and r.reason["dynamometer"][1] == "b"


def test_fault_injector_kinds():
    dt = 1e-3
    faults = [Fault(kind="drop", sensor="encoder", cable=1, start=0.01, duration=0.005),
              Fault(kind="stuck", sensor="dynamometer", cable=2, start=0.01),
              Fault(kind="delay", sensor="dynamometer", cable=3, start=0.0, magnitude=0.004),
              Fault(kind="noise", sensor="dynamometer", cable=4, start=0.0, magnitude=2.0),
              Fault(kind="drop", sensor="motor", cable=5, start=0.01)]
    inj = FaultInjector(faults, dt, seed=1)
    noise = []
    for k in range(400):
        t = k * dt
        q = np.full(8, float(k))
        tau = np.full(8, 10.0 + k)
        q_out, tau_out = inj.sensors(t, q, tau)
        assert np.isnan(q_out[0]) == (0.01 <= t < 0.015)
        assert tau_out[1] == (10.0 + k if t < 0.01 else 20.0)                 # stuck at its value at 10 ms
        assert tau_out[2] == 10.0 + max(0, k - 4)                            # 4 ticks late
        noise.append(tau_out[3] - tau[3])
        torque = inj.torque(t, np.full(8, float(k)), np.full(8, -1.0))
        assert torque[4] == (float(k) if t < 0.01 else -1.0)                # a lost command: the last applied
        assert np.all(q_out[1:] == q[1:]) and torque[0] == float(k)
    assert abs(np.std(noise) - 2.0) < 0.2
    assert not inj.crashed(100.0)
    assert FaultInjector([Fault(kind="crash", start=1.0)], dt, 1).crashed(1.0)


@pytest.mark.slow
def test_every_fault_scenario_ends_as_expected_with_nothing_lost():
    rep = evaluate(ROOT / "config" / "craft.yaml", ROOT / "config" / "scenarios" / "faults.yaml", jobs=2,
                   progress=False)
    f = rep["faults"]
    kinds = {(x["kind"], x.get("sensor")) for s in _fault_scenarios() for x in s["faults"]}
    assert {k for k, _ in kinds} == {"drop", "delay", "stuck", "noise", "crash", "foreign_talker", "estop"}
    assert {s for _, s in kinds} - {None} == {"encoder", "dynamometer", "motor", "estop"}
    bad = {n: c["why"] + c["lost"] for n, c in f["runs"].items() if not (c["as_expected"] and c["nothing_lost"])}
    assert not bad, bad
    assert f["survived"] == f["scenarios"] == 16 and not rep["errors"]


def test_a_second_talker_on_the_torque_ids_stops_the_supervisor_at_once(cfg, tmp_path):
    """A third party sends +3 N m on every drum from 2 s: the supervisor, which never hears its own frames,
    sees frames on its own ids and stops at the next tick, naming the id; the emulated drives ignore them (no
    valid CRC: the torque frames' E2E protection), so the platform does not move off its path."""
    sc = Scenario(name="spoof", seed=2, duration=2.5,
                  faults=[Fault(kind="foreign_talker", sensor="motor", start=2.0, duration=0.4, magnitude=3.0)])
    out = run(cfg, sc, tmp_path, rerun_mode="off")
    s = out.summary
    stop = next(e for e in s["events"] if e["kind"] == "protective_stop")
    assert 2.0 < stop["t"] <= 2.0 + 0.010                            # within 10 ms of the first foreign frame
    assert re.fullmatch(r"a second talker: frame 0x01[01] \(TORQUE_CMD_[15]_[48]\) on can[01] not sent by the "
                        r"supervisor \(\d+ so far\)", stop["reason"]), stop["reason"]
    assert s["can"]["supervisor"]["foreign_own_id"] >= 2 * 400 - 2   # every foreign frame counted
    plant = s["can"]["plant"]
    assert plant["bad_crc"] == s["can"]["supervisor"]["foreign_own_id"] and plant["out_of_sequence"] == 0
    # Obeyed, +3 N m on every drum for 0.4 s turns drum 1 by about 9 rad (0.3 m of cable): the platform would be
    # metres off; ignored, it is where the stop brought it.
    assert s["tracking"]["position_max_mm"] < 10.0, s["tracking"]
    with can.LogReader(str(tmp_path / "can.log")) as reader:
        assert sum(1 for _ in reader) == s["can"]["frames_logged"]


def _fault_scenarios():
    import yaml

    return yaml.safe_load((ROOT / "config" / "scenarios" / "faults.yaml").read_text())


def test_a_fault_holds_the_drums_at_zero_torque(cfg, tmp_path):
    """Dynamometers 1-4 silent from 1 s: stop, fault; the zero torques reach the winches, whose
    self-locking gears hold the platform."""
    sc = Scenario(name="silent", seed=1, duration=1.5, faults=[Fault(kind="drop", sensor="dynamometer", cable=1,
                                                                       start=1.0)])
    out = run(cfg, sc, tmp_path, rerun_mode="off")
    rec, s = out.recorder, out.summary
    assert s["supervisor_mode"] == "fault"
    fault_t = next(e["t"] for e in s["events"] if e["kind"] == "fault")
    assert np.all(np.isfinite(rec["torque"]))
    assert np.all(rec["torque"][rec["t"] > fault_t + cfg.period] == 0.0)
    # The non-backdrivable winches hold the platform: it stays within 2 mm of where it was.
    at_fault = rec["p_true"][np.searchsorted(rec["t"], fault_t)]
    assert np.linalg.norm(rec["p_true"][-1] - at_fault) < 2e-3


def _outputs_complete(out: Path, summary: dict) -> None:
    with can.LogReader(str(out / "can.log")) as reader:
        frames = sum(1 for _ in reader)
    assert frames == summary["can"]["frames_logged"] > 0
    tab = read_recording(out / "recording.rrd", ["/signals/dtau/cable_1"])
    assert tab.num_rows == summary["ticks"]


def a_run_well_under_way(out: Path, log_bytes: int) -> subprocess.Popen:
    """`hil run` of the 60 s trajectory with its recording, returned once its CAN log holds log_bytes."""
    proc = subprocess.Popen([sys.executable, "-m", "hil.cli", "run", "--duration", "60", "--rerun", "save",
                             "--out", str(out)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while not (out / "can.log").exists() or (out / "can.log").stat().st_size < log_bytes:
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() < deadline
        time.sleep(0.2)
    return proc


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_the_run_and_everything_is_written(tmp_path, sig):
    out = tmp_path / "run"
    proc = a_run_well_under_way(out, 2_000_000)
    os.kill(proc.pid, sig)
    assert proc.wait(timeout=60) == 128 + sig                       # 130 SIGINT, 143 SIGTERM
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stopped_by"] == signal.Signals(sig).name
    assert 0 < summary["ticks"] < 60000
    _outputs_complete(out, summary)


@pytest.mark.slow
def test_more_signals_while_finishing_hurry_it_never_kill_it(tmp_path):
    """SIGINT, then four more while the run is writing its files: still exit 130 and everything written."""
    out = tmp_path / "run"
    proc = a_run_well_under_way(out, 1_000_000)
    os.kill(proc.pid, signal.SIGINT)
    for _ in range(4):
        time.sleep(0.05)
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGINT)
    assert proc.wait(timeout=60) == 130, proc.stderr.read().decode()[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stopped_by"] == "SIGINT"
    _outputs_complete(out, summary)


def test_sigusr1_before_the_loop_is_ignored_with_a_line(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "hil.entry", "run", "--duration", "0.5", "--rerun", "off",
                             "--out", str(tmp_path / "run")], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    time.sleep(0.3)                       # importing: hil.entry's handler is in place, the loop is far off
    os.kill(proc.pid, signal.SIGUSR1)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert "SIGUSR1 while no loop runs: ignored" in err


def test_an_exception_in_the_plant_still_writes_everything(cfg, tmp_path, monkeypatch):
    from hil.plant.emulated import EmulatedPlant

    real = EmulatedPlant.step

    def crash_at_half_a_second(self, now):
        if now >= 0.5:
            raise RuntimeError("plant crashed")
        real(self, now)

    monkeypatch.setattr(EmulatedPlant, "step", crash_at_half_a_second)
    with pytest.raises(RuntimeError, match="plant crashed"):
        run(cfg, Scenario(name="boom", seed=1, duration=2.0), tmp_path, rerun_mode="save")
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["stopped_by"] == "exception: RuntimeError: plant crashed"
    assert summary["ticks"] == 500
    assert summary["plant"]["hold_error"] == "RuntimeError: plant crashed"     # the hold was sent, not taken
    assert [e for e in summary["events"] if e["kind"] == "drives_holding"]
    _outputs_complete(tmp_path, summary)


def test_an_unreachable_trajectory_is_refused_before_anything_moves(tmp_path, capsys):
    """Through the exit points' plane: no tension distribution can hold it; hil run says so in one line."""
    from hil.cli import main
    from hil.config import DATA

    sc = yaml.safe_load((DATA / "scenarios" / "demo.yaml").read_text())[0]
    sc.update(name="unreachable", collisions=[], duration=4.0,
              trajectory={"waypoints": [{"position": [1.78395, 2.22966, 0.86889], "orientation_deg": [0, 0, 0]},
                                        {"position": [1.78, 2.23, 2.9], "orientation_deg": [0, 0, 0]}],
                          "durations": [3.0]})
    path = tmp_path / "unreachable.yaml"
    path.write_text(yaml.safe_dump([sc]))
    code = main(["run", "--scenario", str(path), "--rerun", "off", "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert re.fullmatch(r"error: scenario unreachable: trajectory: no tension distribution within \[1, 100\] N holds "
                        r"the platform at t = [\d.]+ s \(hil check-trajectory tells more\)", err[0]), err
    assert not (tmp_path / "run").exists()                           # nothing written, nothing moved


def test_qp_failures_in_a_row_are_a_protective_stop(cfg, tmp_path, monkeypatch):
    from hil.runtime.tension import TensionDistributor, TensionResult

    real = TensionDistributor.solve
    calls = {"n": 0}

    def failing_after_one_second(self, w, w_ext, tau_min, tau_max, force_qp=False):
        calls["n"] += 1
        res = real(self, w, w_ext, tau_min, tau_max, force_qp)
        if calls["n"] > 1000:                # after the first second
            return TensionResult(False, True, "primal infeasible", None, res.particular, res.null_basis)
        return res

    monkeypatch.setattr(TensionDistributor, "solve", failing_after_one_second)
    monkeypatch.setattr("hil.run.first_infeasible", lambda robot, traj: None)   # the check before the run
    out = run(cfg, Scenario(name="qp", seed=1, duration=1.5), tmp_path, rerun_mode="off")
    stop = next(e for e in out.summary["events"] if e["kind"] == "protective_stop")
    assert stop["reason"] == ("no tension distribution for 20 ticks in a row (primal infeasible): the pose cannot be "
                              "held within the bounds")
    assert out.summary["tension"]["qp_failures"] >= 20


def test_a_stop_for_another_cause_keeps_watching_for_people(cfg, tmp_path):
    """A second talker stops the supervisor at 1 s; a person presses cable 8 at 2 s: the stop does not suspend
    the pipeline (the tensions are still good), so the press is detected and relieved."""
    sc = Scenario(name="stop-and-press", seed=3, duration=6.0,
                  faults=[Fault(kind="foreign_talker", sensor="motor", start=1.0, duration=0.02, magnitude=0.5)],
                  collisions=[Collision(cable=8, start=2.0, position=0.5, depth=0.12, ramp=0.3, hold=2.0,
                                        release=0.3)])
    out = run(cfg, sc, tmp_path, rerun_mode="off")
    s = out.summary
    kinds = [(e["kind"], e["t"]) for e in s["events"]]
    stop_t = next(t for k, t in kinds if k == "protective_stop")
    assert 1.0 < stop_t < 1.01 and s["supervisor_mode"] == "protective_stop", kinds
    (col,) = s["collisions"]
    assert col["t_detected"] is not None and col["t_detected"] > stop_t and col["strategy"] is not None, col
