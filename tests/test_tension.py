"""The tension distribution (osqp, and the compiled exact solver) against the exact polygon solver of
hil/runtime/exact_tension.py."""

import numpy as np
import pytest

from hil.runtime.exact_tension import exact_min_norm
from hil.runtime.feasibility import check_trajectory
from hil.runtime.model import igem, inverse_dynamics
from hil.runtime.pose import rotation
from hil.runtime.tension import TensionDistributor


def random_problem(rng, robot):
    p = np.array([rng.uniform(0.9, 2.7), rng.uniform(1.0, 3.4), rng.uniform(0.4, 1.8)])
    r = rotation(np.radians(rng.uniform(-8, 8, 3)))
    geo = igem(robot, p, r)
    w_ext = inverse_dynamics(robot, r, rng.normal(0, 0.5, 3), rng.normal(0, 0.3, 3), rng.normal(0, 0.5, 3))
    tau_max = robot.tau_max.copy()
    if rng.random() < 0.6:                       # the safety pipeline lowers one bound
        tau_max[rng.integers(8)] = robot.tau_min[0]
    return geo, w_ext, tau_max


@pytest.mark.parametrize("solver", ["osqp", "exact"])
def test_the_solver_agrees_with_the_exact_reference_on_1000_feasible_poses(robot, solver):
    rng = np.random.default_rng(42)
    qp = TensionDistributor(8, solver=solver)
    feasible = infeasible = constrained = 0
    worst = 0.0
    while feasible < 1000:
        geo, w_ext, tau_max = random_problem(rng, robot)
        res = qp.solve(geo.w, w_ext, robot.tau_min, tau_max, force_qp=True)
        lam = exact_min_norm(res.null_basis, robot.tau_min - res.particular, tau_max - res.particular)
        if lam is None:
            infeasible += 1
            assert not res.ok and res.infeasible, res.status
            continue
        assert res.ok, res.status
        exact = res.particular + res.null_basis @ lam
        worst = max(worst, np.abs(res.tau - exact).max())
        constrained += bool(np.abs(lam).max() > 0)
        feasible += 1
    assert worst < (1e-3 if solver == "osqp" else 1e-9)
    assert constrained > 300 and infeasible > 50       # both kinds of case were exercised
    print(f"max |osqp - exact| = {worst:.2e} N over {feasible} poses ({constrained} with active bounds); "
          f"{infeasible} infeasible detected")


def test_the_compiled_exact_solver_is_the_reference_on_degenerate_polygons():
    """Random 2-D problems, with equal bounds (a segment), parallel lines and empty sets among them: the compiled
    enumeration finds what the reference finds, infeasible included."""
    from hil.runtime.control_kernel import min_norm_2d

    rng = np.random.default_rng(7)
    lam = np.empty(2)
    kinds = {"empty": 0, "origin": 0, "boundary": 0}
    for _ in range(3000):
        basis = rng.normal(size=(8, 2))
        if rng.random() < 0.3:
            basis[1] = 2.0 * basis[0]                                # parallel constraint lines
        kind = rng.integers(3)           # bounds around a feasible point far off, near the origin, or at random
        if kind < 2:
            inner = basis @ rng.normal(0, 2.0 if kind == 0 else 0.05, 2)
            lo, hi = inner - rng.uniform(0, 3, 8), inner + rng.uniform(0, 3, 8)
        else:
            lo = rng.uniform(-5, 2, 8)
            hi = lo + rng.uniform(0, 6, 8)
        if rng.random() < 0.2:
            hi[3] = lo[3] = (lo[3] + hi[3]) / 2                      # a cable held at one tension
        ref = exact_min_norm(basis, lo, hi)
        found = min_norm_2d(basis, lo, hi, 1e-9, lam)
        assert found == (ref is not None)
        if ref is None:
            kinds["empty"] += 1
            continue
        assert np.abs(lam - ref).max() < 1e-9 * (1 + np.abs(ref).max())
        kinds["origin" if not ref.any() else "boundary"] += 1
    assert min(kinds.values()) > 100, kinds


def test_the_unconstrained_shortcut_is_the_qp_optimum(robot, trajectory):
    qp = TensionDistributor(8)
    for t in np.linspace(0, 60, 31):
        des = trajectory(float(t))
        geo = igem(robot, des.position, des.rot)
        w_ext = inverse_dynamics(robot, des.rot, des.accel, des.omega, des.omega_dot)
        a = qp.solve(geo.w, w_ext, robot.tau_min, robot.tau_max)
        b = qp.solve(geo.w, w_ext, robot.tau_min, robot.tau_max, force_qp=True)
        assert a.status == "unconstrained" and np.abs(a.tau - b.tau).max() < 1e-6


def test_infeasible_is_reported_never_clipped(robot):
    geo = igem(robot, np.array([1.78, 2.23, 0.87]), np.eye(3))
    w_ext = inverse_dynamics(robot, np.eye(3), np.zeros(3), np.zeros(3), np.zeros(3))
    res = TensionDistributor(8).solve(geo.w, w_ext, robot.tau_min, np.full(8, 5.0))   # 8 x 5 N cannot hold 98 N
    assert not res.ok and res.infeasible and res.tau is None


def test_per_cable_upper_bound_is_honoured(robot):
    geo = igem(robot, np.array([1.5, 2.0, 0.9]), np.eye(3))
    w_ext = inverse_dynamics(robot, np.eye(3), np.zeros(3), np.zeros(3), np.zeros(3))
    qp = TensionDistributor(8)
    solved = 0
    for c in range(8):
        tau_max = robot.tau_max.copy()
        tau_max[c] = 3.0
        res = qp.solve(geo.w, w_ext, robot.tau_min, tau_max)
        if res.ok:
            solved += 1
            assert res.tau[c] <= 3.0 + 1e-6 and np.abs(geo.w @ res.tau + w_ext).max() < 1e-6
        else:
            assert res.infeasible, res.status     # a bound the pose cannot allow, said so
    assert solved >= 4


@pytest.fixture(scope="module")
def check(cfg, robot, trajectory):
    return check_trajectory(cfg, robot, trajectory, step=0.05)


def test_trajectory_tensions_within_bounds_with_margin(check):
    assert check.feasible.all() and check.within_margin
    assert np.nanmin(check.tau) >= check.tau_min + check.margin


def test_strategy_1_workspace_covers_the_papers_collision_times(check):
    """Fig. 4/8: cable 8 near 31.9 s; Fig. 5: cable 8 near 10 s, 4 near 30 s, 7 near 50 s."""
    def held(cable, t):
        return bool(check.held_feasible[np.argmin(np.abs(check.times - t)), cable - 1])

    assert held(8, 10.0) and held(4, 30.0) and held(7, 50.0) and held(8, 31.9) and held(8, 32.6)


def test_min_feasible_tension_against_the_exact_solver(robot):
    """The least tension of one cable that the others allow: lifting its bound to that value
    (plus a hair) makes the QP feasible, and a little under it stays infeasible."""
    from hil.runtime.tension import min_feasible_tension

    rng = np.random.default_rng(5)
    checked = 0
    for _ in range(300):
        geo, w_ext, _ = random_problem(rng, robot)
        res = TensionDistributor(8).solve(geo.w, w_ext, robot.tau_min, robot.tau_max, force_qp=True)
        c = int(rng.integers(8))
        least = min_feasible_tension(res.particular, res.null_basis, robot.tau_min, robot.tau_max, c)
        if least is None or least < robot.tau_min[c] + 0.1:
            continue
        for bound, feasible in ((least + 1e-3, True), (least - 1e-2, False)):
            tau_max = robot.tau_max.copy()
            tau_max[c] = bound
            lam = exact_min_norm(res.null_basis, robot.tau_min - res.particular, tau_max - res.particular, tol=1e-7)
            assert (lam is not None) == feasible
        checked += 1
    assert checked > 50


def test_the_compiled_least_tensions_are_the_numpy_reference(robot):
    """One lowered cable and the pairs Strategy 2 lowers together: the compiled vertex search gives the numpy
    enumeration's vertex (the same least tensions), and says infeasible where it does."""
    from hil.runtime.tension import least_tensions, least_tensions_reference

    rng = np.random.default_rng(11)
    found = none = 0
    for _ in range(400):
        geo, w_ext, _ = random_problem(rng, robot)
        res = TensionDistributor(8).solve(geo.w, w_ext, robot.tau_min, robot.tau_max, force_qp=True)
        c = int(rng.integers(8))
        for cables in ((c,), (c % 4, c % 4 + 4)):
            ref = least_tensions_reference(res.particular, res.null_basis, robot.tau_min, robot.tau_max, cables)
            got = least_tensions(res.particular, res.null_basis, robot.tau_min, robot.tau_max, cables)
            assert (got is None) == (ref is None)
            if ref is None:
                none += 1
                continue
            assert got.keys() == ref.keys()
            assert abs(sum(got.values()) - sum(ref.values())) < 1e-9
            assert all(abs(got[k] - ref[k]) < 1e-6 for k in ref), (got, ref)
            found += 1
    assert found > 300


def test_a_bound_a_rounding_error_under_tau_min_holds_the_cable_at_tau_min(robot, capfd):
    """The ramp of Strategy 1 ends at tau_min up to rounding; osqp rejects l > u and would keep
    its previous bounds. The cable is held at tau_min instead, and osqp says nothing."""
    geo = igem(robot, np.array([1.5, 2.0, 0.9]), np.eye(3))
    w_ext = inverse_dynamics(robot, np.eye(3), np.zeros(3), np.zeros(3), np.zeros(3))
    qp = TensionDistributor(8)
    solved = 0
    for c in range(8):
        tau_max = robot.tau_max.copy()
        tau_max[c] = robot.tau_min[c] * (1.0 - 1e-15) - 1e-14
        res = qp.solve(geo.w, w_ext, robot.tau_min, tau_max, force_qp=True)
        if res.ok:
            solved += 1
            assert res.tau[c] == pytest.approx(robot.tau_min[c], abs=1e-4)
            assert np.abs(geo.w @ res.tau + w_ext).max() < 1e-5
    assert solved >= 1
    assert "Problem data validation" not in capfd.readouterr().out
    res = qp.solve(np.full((6, 8), np.nan), w_ext, robot.tau_min, robot.tau_max)
    assert not res.ok and res.status == "non-finite model"


def test_least_tensions_of_two_lowered_cables_against_linprog(robot):
    """Two cables lowered together (a twin pair managed both): the least sum of their tensions the other cables'
    bounds allow, from the vertex enumeration, equals scipy's LP over the whole tension vector (W tau = -w_ext,
    the others within [tau_min, tau_max], the two above tau_min only), and one cable alone is min_feasible_tension."""
    from scipy.optimize import linprog

    from hil.runtime.tension import least_tensions, min_feasible_tension

    rng = np.random.default_rng(11)
    checked = 0
    for _ in range(200):
        geo, w_ext, _ = random_problem(rng, robot)
        res = TensionDistributor(8).solve(geo.w, w_ext, robot.tau_min, robot.tau_max, force_qp=True)
        a = int(rng.integers(8))
        pair = (a, (a + 4) % 8)
        got = least_tensions(res.particular, res.null_basis, robot.tau_min, robot.tau_max, pair)
        cost = np.zeros(8)
        cost[list(pair)] = 1.0
        bounds = [(robot.tau_min[i], None if i in pair else robot.tau_max[i]) for i in range(8)]
        lp = linprog(cost, A_eq=geo.w, b_eq=-w_ext, bounds=bounds, method="highs")
        assert (got is not None) == lp.success
        if got is None:
            continue
        assert sum(got.values()) == pytest.approx(lp.fun, abs=1e-6)
        one = least_tensions(res.particular, res.null_basis, robot.tau_min, robot.tau_max, (a,))
        assert one == {a: min_feasible_tension(res.particular, res.null_basis, robot.tau_min, robot.tau_max, a)}
        checked += 1
    assert checked > 100
