"""A robot of another cable count end to end: CRAFT with one cable removed (config/craft-7.yaml, seven cables) runs
the trajectory and a collision through the same code as CRAFT's eight, and what names cables 1..m follows m: the
config, the DBC, the scenarios, the record, the summary, the export. The least-tension LP of any null-space
dimension is checked against the exact vertex solution of the 2-D one."""

from __future__ import annotations

import numpy as np
import pytest

from hil.config import DATA, ConfigError, load_config
from hil.drivers.errors import LayoutError
from hil.evaluation.chunks import FOLDER, RunRecord, cables_of
from hil.run import layout_of, run
from hil.runtime.tension import least_tensions_lp, least_tensions_reference
from hil.scenario import Collision, Scenario, load_scenarios

SEVEN = DATA / "craft-7.yaml"


@pytest.fixture(scope="module")
def cfg7():
    return load_config(SEVEN)


def test_the_cable_count_comes_from_the_geometry(cfg7):
    assert cfg7.n_cables == 7 and load_config().n_cables == 8
    assert layout_of(cfg7).n_cables == 7
    assert cfg7.robot.exit_points[7] == load_config().robot.exit_points[8]       # CRAFT's cable 8, renumbered


def test_what_does_not_fit_the_robot_is_refused_in_one_line(cfg7, tmp_path):
    with pytest.raises(ConfigError, match=r"0\.collisions\.0\.cable: cable 8: the robot has cables 1\.\.7"):
        load_scenarios(DATA / "scenarios" / "demo.yaml", 7)
    seven_can = {"dbc": str(DATA / "craft-7.dbc"), "channels": [ch.model_dump() for ch in cfg7.can.channels]}
    with pytest.raises(LayoutError, match=r"for cables \[1, 2, 3, 4, 5, 6, 7\], need 1\.\.8 once each"):
        layout_of(load_config(overrides={"can": seven_can}))                 # CRAFT's eight, the seven-cable DBC
    with pytest.raises(ConfigError, match="encoder_offsets must give 7 values"):
        load_config(SEVEN, {"winch": {"encoder_offsets": [0.0] * 8}})
    with pytest.raises(ConfigError, match="scenario s: encoder_offsets: must give 7 values"):
        run(cfg7, Scenario(name="s", seed=0, duration=1.0, encoder_offsets=[0.0] * 8), tmp_path, rerun_mode="off")


def test_seven_cables_run_the_trajectory_and_a_collision_end_to_end(cfg7, tmp_path):
    press = Collision(cable=7, start=3.0, position=0.5, depth=0.15, ramp=0.5, hold=2.0, release=0.5)
    out = run(cfg7, Scenario(name="seven", seed=3, duration=7.0, collisions=[press]), tmp_path, rerun_mode="save")
    s, rec = out.summary, out.recorder
    assert s["cables"] == 7 and s["tension"]["qp_failures"] == 0 and s["false_alarms"] == 0
    (c,) = s["collisions"]
    assert c["t_detected"] is not None and c["t_detected"] - c["t_onset"] < 0.5
    assert c["cable_identified"] == 7
    assert c["time_to_relief_s"] is not None and c["time_to_relief_s"] < 1.5
    # Before the press it tracks as CRAFT does (README: 0.8 mm max over the 60 s trajectory).
    before = rec["t"] < press.start
    err_mm = 1e3 * np.linalg.norm(rec["p_true"][before] - rec["p_des"][before], axis=1)
    assert err_mm.max() < 2.0
    assert rec["tau_d"].shape[1] == 7 and np.nanmin(rec["tau_d"]) >= cfg7.tension.min - 1e-6
    # On disk: seven of every per-cable column, and what reads the record back learns it.
    part = next((tmp_path / FOLDER).glob("part-*.parquet"))
    assert cables_of(part) == 7 and RunRecord(tmp_path / FOLDER)["tau_m"].shape[1] == 7
    assert (tmp_path / "recording.rrd").stat().st_size > 100_000


def test_the_least_tensions_lp_is_the_exact_vertex_solution():
    """8 cables (a 2-D null space): the LP (HiGHS) against the vertex enumeration, on random polygons, lowered sets
    of one and two cables, infeasible ones included."""
    rng = np.random.default_rng(7)
    agreed = infeasible = 0
    for _ in range(300):
        basis, _ = np.linalg.qr(rng.standard_normal((8, 2)))
        tau_p = rng.uniform(-5.0, 40.0, 8)
        lo, hi = np.full(8, 1.0), np.full(8, rng.uniform(20.0, 100.0))
        cables = tuple(int(i) for i in rng.choice(8, size=rng.integers(1, 3), replace=False))
        exact = least_tensions_reference(tau_p, basis, lo, hi, cables)
        lp = least_tensions_lp(tau_p, basis, lo, hi, cables)
        assert (exact is None) == (lp is None)
        if exact is None:
            infeasible += 1
            continue
        assert sum(lp.values()) == pytest.approx(sum(exact.values()), abs=1e-6)      # the optimum (vertices may tie)
        agreed += 1
    assert agreed > 100 and infeasible > 10


def test_the_exact_solvers_of_seven_cables_are_osqp_and_the_lp(cfg7):
    """A 1-D null space: the QP's interval solution against osqp along the 60 s trajectory (and with one cable held
    at tau_min, infeasible poses included), the least-tension interval end against HiGHS on random cases."""
    from hil.runtime.model import build_robot, igem, inverse_dynamics
    from hil.runtime.tension import TensionDistributor, least_tensions
    from hil.runtime.trajectory import QuinticTrajectory

    robot, traj = build_robot(cfg7), QuinticTrajectory.from_config(cfg7.trajectory)
    exact, lib = TensionDistributor(7), TensionDistributor(7, solver="osqp")
    assert exact.exact_1d and not lib.exact_1d
    solved = refused = 0
    for k, t in enumerate(np.arange(0.0, traj.duration, 0.25)):
        d = traj(float(t))
        geo = igem(robot, d.position, d.rot)
        w_ext = inverse_dynamics(robot, d.rot, d.accel, d.omega, d.omega_dot)
        hi = robot.tau_max.copy()
        hi[k % 7] = robot.tau_min[k % 7] if k % 2 else hi[k % 7]
        a = exact.solve(geo.w, w_ext, robot.tau_min, hi, force_qp=True)
        b = lib.solve(geo.w, w_ext, robot.tau_min, hi, force_qp=True)
        assert a.ok == b.ok, t
        if a.ok:
            np.testing.assert_allclose(a.tau, b.tau, atol=2e-3)
            solved += 1
        else:
            refused += 1
    assert solved > 100 and refused > 10
    rng = np.random.default_rng(11)
    for _ in range(300):
        basis = rng.standard_normal((7, 1))
        basis /= np.linalg.norm(basis)
        tau_p = rng.uniform(-5.0, 40.0, 7)
        cables = tuple(int(i) for i in rng.choice(7, size=rng.integers(1, 3), replace=False))
        lo, hi = np.full(7, 1.0), np.full(7, 60.0)
        got, want = least_tensions(tau_p, basis, lo, hi, cables), least_tensions_lp(tau_p, basis, lo, hi, cables)
        assert (got is None) == (want is None)
        if got is not None:
            assert sum(got.values()) == pytest.approx(sum(want.values()), abs=1e-6)
