"""Trajectories from a CSV file (hil.trajectory_file): the spline against the analytic trajectory it samples, bad
files rejected with their row, and the 60 s trajectory run back from its samples."""

import json
import subprocess
import sys

import numpy as np
import pytest

import hil.trajectory_file as tf
from hil.errors import ConfigError
from hil.run import run
from hil.runtime.trajectory import QuinticTrajectory
from hil.scenario import Scenario
from hil.trajectory_file import load_trajectory, write_samples


@pytest.fixture(scope="module")
def sampled(cfg, tmp_path_factory):
    path = tmp_path_factory.mktemp("traj") / "craft-100hz.csv"
    write_samples(path, QuinticTrajectory.from_config(cfg.trajectory), 0.01)
    return path


def test_the_spline_through_100_hz_samples_is_the_quintic_trajectory(cfg, sampled):
    """Against the analytic quintic phases it samples, every 0.7 ms over 60 s: position within 1e-8 m, velocity
    within 1e-6 m/s, acceleration within 1e-3 m/s^2 (a cubic spline's curvature lags where a quintic phase begins:
    its jerk jumps there), the angles alike; at rest at both ends."""
    quintic = QuinticTrajectory.from_config(cfg.trajectory)
    traj = load_trajectory(sampled, cfg.trajectory.limits)
    assert traj.duration == pytest.approx(quintic.duration)
    samples = np.array([quintic.coordinates(t)[0] for t in traj.times])
    assert all(v < 1e-4 for pair in tf.end_rates(traj.times, samples) for v in pair)       # at rest at both ends
    worst = np.zeros(3)
    for t in np.arange(0.0, quintic.duration, 7e-4):
        for k, (a, b) in enumerate(zip(quintic.coordinates(t), traj.coordinates(t), strict=True)):
            worst[k] = max(worst[k], float(np.abs(a - b).max()))
    assert worst[0] < 1e-8 and worst[1] < 1e-6 and worst[2] < 1e-3
    for t in (0.0, traj.duration):
        _, dx, _ = traj.coordinates(t)
        assert np.all(dx == 0.0)
    des = traj(12.3)
    ref = quintic(12.3, compiled=False)
    assert np.allclose(des.omega, ref.omega, atol=1e-6) and np.allclose(des.rot, ref.rot, atol=1e-8)


HEADER = "t,x,y,z,roll,pitch,yaw\n"
START = "0,1.78395,2.22966,0.86889,-0.025,-0.05,0.032\n"


@pytest.mark.parametrize(("body", "row", "says"), [
    (START + "0.01,1.78395,2.22966,abc,0,0,0\n", "row 3", "not a number"),
    (START + "0.01,1.78395,2.22966,0.86889,0,0,0\n0.01,1.78395,2.22966,0.86889,0,0,0\n", "row 4", "does not follow"),
    (START + "0.05,1.78395,2.22966,0.86889,-0.025,-0.05,0.032\n0.1,1.9,2.22966,0.86889,-0.025,-0.05,0.032\n"
     "0.15,1.9,2.22966,0.86889,-0.025,-0.05,0.032\n", "row 4", "the speed reaches"),
    (START + "0.5,1.78395,2.22966,0.86889,-0.025,-0.05,0.032\n", "row 3", "at most 0.1 s apart"),
    (START + "0.01,1.78395,2.22966,0.86889,0,0\n", "row 3", "6 values, 7 expected"),
    ("t,x,y,z\n" + START, "row 1", "the header must be"),
    (START.replace("0,", "0.5,", 1) + START.replace("0,", "0.55,", 1), "row 2", "must be at t = 0"),
    ("".join(f"{0.05 * k:g},{1.78395 + 0.01 * k:.5f},2.22966,0.86889,-0.025,-0.05,0.032\n" for k in range(6)),
     "row 3", "at rest at the first sample"),                                 # 0.2 m/s from the start
])
def test_a_bad_trajectory_file_is_one_line_naming_its_row(cfg, tmp_path, body, row, says):
    path = tmp_path / "bad.csv"
    path.write_text(body if body.startswith("t,x,y,z\n") else HEADER + body)
    with pytest.raises(ConfigError) as err:
        load_trajectory(path, cfg.trajectory.limits)
    assert err.value.key == row and says in err.value.reason
    proc = subprocess.run([sys.executable, "-m", "hil.cli", "run", "--trajectory", str(path), "--rerun", "off",
                           "--out", str(tmp_path / "run")], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and proc.stderr.strip() == f"error: {path}: {row}: {err.value.reason}"
    assert not (tmp_path / "run").exists()                                 # refused before anything was written


@pytest.mark.slow
def test_the_60_s_trajectory_run_back_from_its_samples_tracks_the_same(cfg, sampled, tmp_path):
    """The must-show: the 60 s trajectory sampled at 100 Hz, written out and run back; the tracking figures within
    0.2 mm of the analytic trajectory's, on the same seed."""
    got = {}
    for name, extra in (("quintic", {}), ("csv", {"trajectory_file": str(sampled)})):
        run(cfg, Scenario(name=name, seed=1, duration=60.0, **extra), tmp_path / name, rerun_mode="off")
        got[name] = json.loads((tmp_path / name / "summary.json").read_text())["tracking"]
    for key in ("position_rms_mm", "position_max_mm"):
        assert abs(got["csv"][key] - got["quintic"][key]) < 0.2, (key, got)
    assert abs(got["csv"]["measured"]["position_max_mm"] - got["quintic"]["measured"]["position_max_mm"]) < 0.2
    print("60 s from its 100 Hz samples:", got["csv"]["position_max_mm"], "mm max against",
          got["quintic"]["position_max_mm"])
