"""The measured pose (hil.runtime.forward), `hil home` and the start-up check, against finite differences, exact
lengths and the emulated plant's truth."""

import json
import subprocess
import sys

import numpy as np
import pytest

from hil.config import Pose
from hil.home import home
from hil.runtime.forward import PoseTracker, length_jacobian, measured_lengths, solve_pose, solve_pose_reference
from hil.runtime.model import drum_angle, igem, unstretched_length
from hil.runtime.pose import rotation
from hil.scenario import Scenario


def random_pose(rng):
    return np.array([rng.uniform(1.3, 2.3), rng.uniform(1.6, 2.8), rng.uniform(0.7, 1.3)]), np.radians(
        rng.uniform(-5, 5, 3))


@pytest.mark.parametrize("seed", range(4))
def test_the_length_jacobian_is_the_finite_difference_of_the_igem(robot, seed):
    p, a = random_pose(np.random.default_rng(seed))
    _, jac = length_jacobian(robot, p, a)
    x, h = np.concatenate((p, a)), 1e-6
    fd = np.empty_like(jac)
    for k in range(6):
        up, down = x.copy(), x.copy()
        up[k] += h
        down[k] -= h
        fd[:, k] = (length_jacobian(robot, up[:3], up[3:])[0] - length_jacobian(robot, down[:3], down[3:])[0]) / (2 * h)
    assert np.abs(jac - fd).max() < 1e-7


@pytest.mark.parametrize("seed", range(4))
def test_gauss_newton_finds_a_pose_from_its_exact_lengths(robot, seed):
    """From 3 cm and 3 degrees off, the pose whose IGEM gave the lengths, to 1e-9 m; with one cable left out too."""
    rng = np.random.default_rng(seed)
    p, a = random_pose(rng)
    lengths = igem(robot, p, rotation(a)).length
    start_p, start_a = p + rng.normal(0, 0.03 / np.sqrt(3), 3), a + np.radians(rng.normal(0, 3 / np.sqrt(3), 3))
    est = solve_pose(robot, lengths, start_p, start_a, iterations=20)
    assert np.abs(est.position - p).max() < 1e-9 and np.abs(est.angles - a).max() < 1e-9
    assert est.residual_mm < 1e-6 and est.used.all()
    use = np.ones(8, bool)
    use[seed] = False
    bent = lengths.copy()
    bent[seed] += 0.02                       # a cable 2 cm longer (bent by a hand): left out, it does not matter
    est = solve_pose(robot, bent, start_p, start_a, use, iterations=20)
    assert np.abs(est.position - p).max() < 1e-9 and np.isnan(est.residual[seed])


@pytest.mark.parametrize("seed", range(3))
def test_the_compiled_gauss_newton_is_the_numpy_one(robot, seed):
    """hil.runtime.forward_kernel against solve_pose_reference (numpy lstsq-free normal equations, the same
    Jacobian): noisy lengths, a cable 1 cm long (bent) now and then, one step and twenty, with and without the
    straightness test: the same pose, residuals and cables used to 1e-12."""
    rng = np.random.default_rng(seed)
    for k in range(12):
        p, a = random_pose(rng)
        lengths = igem(robot, p, rotation(a)).length + rng.normal(0, 1e-4, 8)
        lengths[k % 8] += 0.01 if k % 3 == 0 else 0.0
        start_p, start_a = p + rng.normal(0, 0.01, 3), a + np.radians(rng.normal(0, 1, 3))
        for iterations, straight in ((1, None), (20, None), (1, 2e-3)):
            c = solve_pose(robot, lengths, start_p, start_a, iterations=iterations, straight_m=straight)
            r = solve_pose_reference(robot, lengths, start_p, start_a, iterations=iterations, straight_m=straight)
            assert np.allclose(c.position, r.position, atol=1e-12) and np.allclose(c.angles, r.angles, atol=1e-12)
            assert np.array_equal(c.used, r.used) and c.iterations == r.iterations
            assert np.allclose(c.residual, r.residual, atol=1e-12, equal_nan=True)


def test_too_few_cables_or_a_broken_input_give_the_start_back_and_say_so(robot):
    p, a = random_pose(np.random.default_rng(7))
    lengths = igem(robot, p, rotation(a)).length
    use = np.zeros(8, bool)
    use[:5] = True
    est = solve_pose(robot, lengths, p + 0.01, a, use)
    assert np.array_equal(est.position, p + 0.01) and not est.used.any() and np.isnan(est.residual_mm)
    lengths[2] = np.nan
    assert solve_pose(robot, lengths, p, a).used.sum() == 7


def test_the_tracker_follows_a_moving_pose_from_stretched_lengths(robot, trajectory):
    """The trajectory's first 3 s at 1 kHz, lengths from drum angles and the tensions that stretch them (as the
    sensors give them, without noise), tensions moving at up to 5 N/s: one step a tick follows the pose within a few
    times the stretch the tension filter's 10 ms lag leaves (0.05 N on 3 m of ES 20 kN: 7.5 um); with the filter
    off, within 1 um (the solver alone)."""
    lag = 5.0 * 0.01 * 3.0 / 20000.0
    for filter_s, bound in ((0.01, 3 * lag), (1e-12, 1e-6)):
        tracker = PoseTracker(robot, 1e-3, filter_s)
        worst = 0.0
        for k in range(0, 3000):
            des = trajectory(k * 1e-3)
            geo = igem(robot, des.position, des.rot)
            tau = np.full(8, 20.0) + 5.0 * np.sin(np.arange(8) + k * 1e-3)     # tensions that move, slowly
            q = drum_angle(robot, unstretched_length(geo.length, tau, robot.stiffness))
            est = tracker.start(q, tau, des.position, des.angles) if k == 0 else tracker.update(q, tau)
            worst = max(worst, float(np.linalg.norm(est.position - des.position)))
        assert worst < bound
    assert np.allclose(measured_lengths(robot, q, tau), geo.length)


def test_the_tracker_s_compiled_tick_is_measured_pose_on_the_filtered_tensions(robot):
    """PoseTracker.update (one compiled call) against measured_pose on the tensions its filter gives: noisy
    tensions and drums, cable 8 going slack (under MIN_TENSION_N) and then paid out 15 mm (longer than straight):
    the same pose, residuals, cables used and RMS, tick by tick."""
    from hil.runtime.forward import STRAIGHT_M, measured_pose

    rng = np.random.default_rng(3)
    p, a = random_pose(rng)
    geo = igem(robot, p, rotation(a))
    tau = np.full(8, 20.0)
    q = drum_angle(robot, unstretched_length(geo.length, tau, robot.stiffness))
    tracker = PoseTracker(robot, 1e-3)
    tracker.start(q, tau, p + 0.001, a)
    left_out = set()
    for k in range(400):
        tau_k, q_k = tau + rng.normal(0, 0.6, 8), q + rng.normal(0, 1e-5, 8)
        if k > 150:
            tau_k[7] = 0.1
        if k > 250:
            tau_k[7], q_k[7] = 20.0, q_k[7] - 0.5                            # 15 mm paid out, read taut
        before = tracker.estimate
        filtered = tracker.tau + tracker.alpha * (tau_k - tracker.tau)
        want = measured_pose(robot, q_k, filtered, before.position, before.angles, straight_m=STRAIGHT_M)
        got = tracker.update(q_k, tau_k)
        assert np.allclose(got.position, want.position, atol=1e-13) and np.allclose(got.angles, want.angles, atol=1e-13)
        assert np.array_equal(got.used, want.used) and got.residual_mm == pytest.approx(want.residual_mm, abs=1e-9)
        assert np.allclose(got.residual, want.residual, atol=1e-13, equal_nan=True)
        left_out |= {int(i) for i in np.flatnonzero(~got.used)}
    assert left_out == {7}                                                   # the slack and the paid-out cable


def scenario_at(position, orientation_deg, name="at"):
    return Scenario(name=name, seed=3, duration=2.0, plant_start=Pose(position=position,
                                                                        orientation_deg=orientation_deg))


def test_home_finds_a_start_3_mm_and_a_degree_off(cfg):
    """The must-show: the emulated platform starts 3 mm and 1 degree off the configured pose; `hil home` says where,
    within 0.5 mm and 0.1 degree, from 0.2 s of noisy readings (with the plant's 1 % stiffness error)."""
    p0 = np.array(cfg.robot.initial_pose.position)
    a0 = np.array(cfg.robot.initial_pose.orientation_deg)
    true_p = p0 + np.array([0.003, -0.002, 0.0]) * (3 / np.sqrt(13))
    true_a = a0 + np.array([0.0, 1.0, 0.0])
    h = home(cfg, scenario_at(list(true_p), list(true_a)))
    assert np.linalg.norm(np.array(h["position"]) - true_p) < 0.5e-3
    assert np.abs(np.array(h["orientation_deg"]) - true_a).max() < 0.1
    assert 2.5 < h["off_mm"] < 3.5 and 0.9 < h["off_deg"] < 1.1
    assert h["cables_used"] == 8 and h["residual_mm"] < 0.1
    assert all(abs(r) < 0.1 for r in h["cable_residual_mm"].values())


def test_home_and_a_refused_run_from_the_command_line(cfg, tmp_path):
    """50 mm off: `hil run` refuses before anything moves, in one line, exit 4, and its summary says what it saw;
    `hil home --json` gives the pose with its residual."""
    p = [float(x) for x in np.array(cfg.robot.initial_pose.position) + np.array([0.05, 0.0, 0.0])]
    sc = tmp_path / "off.yaml"
    sc.write_text(json.dumps([{"name": "off-50mm", "seed": 1, "duration": 3.0,
                               "plant_start": {"position": p, "orientation_deg": [0.0, 0.0, 0.0]}}]))
    proc = subprocess.run([sys.executable, "-m", "hil.cli", "home", "--scenario", str(sc), "--json"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    h = json.loads(proc.stdout)
    assert set(h) >= {"position", "orientation_deg", "residual_mm"}
    assert np.linalg.norm(np.array(h["position"]) - p) < 0.5e-3
    proc = subprocess.run([sys.executable, "-m", "hil.cli", "run", "--scenario", str(sc), "--rerun", "off", "--out",
                           str(tmp_path / "run")], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 4
    errors = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and errors[0].startswith("error: refused: the platform is measured ")
    assert abs(float(errors[0].split("measured ")[1].split(" mm")[0]) - 50.0) < 0.5
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["ticks"] == 1 and s["stopped_by"].startswith("refused:")
    (start,) = [e for e in s["events"] if e["kind"] == "start_pose"]
    assert start["ok"] is False and 49.5 < start["off_mm"] < 50.5
    assert np.abs(np.array(start["position"]) - p).max() < 0.5e-3


def test_encoder_offsets_show_in_the_residuals_and_a_calibration_at_the_homing_pose_finds_them(cfg):
    """Incremental encoders with unknown zeros (the scenario's encoder_offsets, up to 0.3 rad: 9 mm of cable): the
    residuals say something is wrong (RMS over 1 mm); `hil home --calibrate` at the homing pose finds each offset
    to 3e-3 rad (0.1 mm of cable: the plant's 1 % stiffness error, which the model's stretch does not know); with
    them in the config the pose is found again within 0.5 mm and 0.1 degree, the residuals small."""
    offsets = [0.01, -0.02, 0.0, 0.005, 0.3, -0.1, 0.0, 0.002]
    sc = Scenario(name="enc", seed=4, duration=2.0, encoder_offsets=offsets)
    h = home(cfg, sc)
    assert h["residual_mm"] > 1.0
    cal = home(cfg, sc, calibrate=True)
    assert np.abs(np.array(cal["encoder_offsets_rad"]) - offsets).max() < 3e-3
    winch = cfg.winch.model_copy(update={"encoder_offsets": cal["encoder_offsets_rad"]})
    fixed = cfg.model_copy(update={"winch": winch})
    again = home(fixed, sc)
    assert again["residual_mm"] < 0.1
    assert np.linalg.norm(np.array(again["position"]) - np.array(cfg.robot.initial_pose.position)) < 0.5e-3
    assert np.abs(np.array(again["orientation_deg"]) - np.array(cfg.robot.initial_pose.orientation_deg)).max() < 0.1


def test_a_run_with_the_calibrated_offsets_tracks_as_without_offsets(cfg, tmp_path):
    """The supervisor takes the config's encoder offsets off every reading: a run on offset encoders with them
    configured tracks within 0.1 mm of one on true encoders; without them the start check says so (1 degree off, a
    residual over 1 mm), and refuses a drum 60 mm off."""
    from hil.run import run

    offsets = [0.01, -0.02, 0.0, 0.005, 0.3, -0.1, 0.0, 0.002]
    fixed = cfg.model_copy(update={"winch": cfg.winch.model_copy(update={"encoder_offsets": offsets})})
    def summary(c, name, **extra):
        run(c, Scenario(name=name, seed=4, duration=2.0, **extra), tmp_path / name, rerun_mode="off")
        return json.loads((tmp_path / name / "summary.json").read_text())

    base = summary(cfg, "b")
    same = summary(fixed, "o", encoder_offsets=offsets)
    assert abs(same["tracking"]["position_max_mm"] - base["tracking"]["position_max_mm"]) < 0.1
    start = next(e for e in summary(cfg, "r", encoder_offsets=offsets)["events"] if e["kind"] == "start_pose")
    assert start["residual_mm"] > 1.0 and start["off_deg"] > 0.5          # said, though within the tolerance
    slipped = [0.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0]                     # 60 mm of cable 5
    assert summary(cfg, "s", encoder_offsets=slipped)["stopped_by"].startswith("refused:")


def test_the_first_soft_start_brings_the_tensions_over_before_the_trajectory_moves(cfg, tmp_path):
    """startup.soft_start (a rig's config): the start pose accepted, the tensions go from the measured to the desired
    over control.soft_start_s with the trajectory held, then the collision pipeline arms and the trajectory runs;
    each step an event. Without it (the emulated CRAFT's default) the same start 2 mm off is pulled onto the path at
    once, and the tension transient is a false collision 0.12 s in."""
    from hil.config import Pose
    from hil.run import run
    from hil.scenario import Scenario

    first = cfg.robot.initial_pose
    start = Pose(position=[first.position[0] + 0.002, *first.position[1:]], orientation_deg=first.orientation_deg)
    sc = Scenario(name="soft", seed=2, duration=2.5, plant_start=start)
    soft_cfg = cfg.model_copy(update={"startup": cfg.startup.model_copy(update={"soft_start": True})})
    out = run(soft_cfg, sc, tmp_path / "soft", rerun_mode="off")
    ev = {e["kind"]: e for e in out.summary["events"]}
    assert ev["start_pose"]["ok"] and ev["soft_start"]["t"] == ev["start_pose"]["t"] < 0.01
    t, traj_t = out.recorder["t"], out.recorder["traj_t"]
    held = t < cfg.control.soft_start_s
    assert np.all(traj_t[held] == 0.0) and traj_t[-1] > 0.5           # held through the ramp, then moving
    assert cfg.control.soft_start_s <= ev["armed"]["t"] < cfg.control.soft_start_s + 1.0
    assert out.summary["false_alarms"] == 0 and out.summary["supervisor_mode"] == "running"
    assert out.summary["tracking"]["position_max_mm"] < 5.0
    plain = run(cfg, sc, tmp_path / "plain", rerun_mode="off")
    assert "soft_start" not in {e["kind"] for e in plain.summary["events"]}
    assert plain.recorder["traj_t"][round(0.1 / cfg.period)] > 0.09             # moving from the first tick
    detected = [e["t"] for e in plain.summary["events"] if e["kind"] == "detected"]
    assert plain.summary["false_alarms"] == 1 and detected[0] < 0.2


def test_with_shutdown_rest_a_run_cut_mid_trajectory_ends_at_rest(cfg, tmp_path):
    """shutdown.rest (a rig's): a 6 s run of the 60 s trajectory is brought to rest pause_duration + hold_s before
    its end and held (events bringing_to_rest, at_rest); without it the platform is still moving at the last tick."""
    from hil.run import run
    from hil.scenario import Scenario

    sc = Scenario(name="cut", seed=2, duration=6.0)
    rest_cfg = cfg.model_copy(update={"shutdown": cfg.shutdown.model_copy(update={"rest": True})})
    out = run(rest_cfg, sc, tmp_path / "rest", rerun_mode="off")
    ev = {e["kind"]: e["t"] for e in out.summary["events"]}
    begin = 6.0 - cfg.safety.pause_duration - cfg.shutdown.hold_s
    assert begin <= ev["bringing_to_rest"] < begin + 0.002
    assert ev["at_rest"] <= 6.0 - cfg.shutdown.hold_s + 0.002
    t, p = out.recorder["t"], out.recorder["p_true"]
    held = t >= ev["at_rest"] + 0.2
    assert np.ptp(p[held], axis=0).max() < 2e-4                      # m: still, not moving on
    assert out.summary["false_alarms"] == 0 and out.summary["tracking"]["position_max_mm"] < 2.0
    plain = run(cfg, sc, tmp_path / "plain", rerun_mode="off")
    p2, t2 = plain.recorder["p_true"], plain.recorder["t"]
    assert np.ptp(p2[t2 >= t2[-1] - 0.3], axis=0).max() > 1e-3      # still moving at the end without it
