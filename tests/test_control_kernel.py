"""The compiled control tick (hil.runtime.control_kernel) against the numpy functions it stands for."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from hil.runtime import control_kernel as kernel
from hil.runtime.control import Controller
from hil.safety.action import Action


def actions(robot):
    """Nominal; cable 8 held low (Strategy 1: the QP active); a pause with a release offset on cable 4."""
    nominal = Action.nominal(robot.tau_max)
    low = robot.tau_max.copy()
    low[7] = 3.0
    scale = np.ones(8)
    scale[7] = 0.3
    offset = np.zeros(8)
    offset[3], rate = -0.2, np.zeros(8)
    rate[3] = -0.05
    return {"nominal": nominal, "strategy1": replace(nominal, tau_max=low, gamma_c_scale=scale),
            "paused-release": replace(nominal, time_scale=0.0, q_offset=offset, q_offset_rate=rate)}


@pytest.mark.parametrize("which", ["nominal", "strategy1", "paused-release"])
def test_the_compiled_tick_equals_the_numpy_one(cfg, robot, trajectory, which):
    act = actions(robot)[which]
    fast, ref = Controller(cfg, robot, trajectory), Controller(cfg, robot, trajectory, compiled=False)
    rng = np.random.default_rng(4)
    q = np.zeros(8)
    worst = {}
    for k in range(3000):
        if k == 500:                                           # somewhere along the trajectory
            fast.traj_time = ref.traj_time = 17.3
        a, b = fast.step(q, act), ref.step(q, act)
        for name, x, y in (("tau_d", a.tau_d, b.tau_d), ("q_d", a.reference.q, b.reference.q),
                           ("qd_d", a.reference.qd, b.reference.qd), ("qdd_d", a.reference.qdd, b.reference.qdd),
                           ("gamma_c", a.gamma_c, b.gamma_c), ("torque", a.torque, b.torque),
                           ("w_ext", a.w_ext, b.w_ext), ("omega_dot", a.desired.omega_dot, b.desired.omega_dot),
                           ("rot", a.desired.rot, b.desired.rot)):
            worst[name] = max(worst.get(name, 0.0), float(np.max(np.abs(x - y))))
        assert np.array_equal(a.saturated, b.saturated) and a.qp.ok == b.qp.ok
        q = b.reference.q + rng.normal(0, 1e-4, 8)             # a drum near its reference, with noise
    assert worst["tau_d"] < 1e-6, worst                        # osqp's own tolerance when it is active
    assert all(v < 1e-6 for v in worst.values()), worst
    if which != "strategy1":
        assert worst["tau_d"] < 1e-9 and worst["torque"] < 1e-9, worst


def test_the_polar_factor_is_the_nearest_orthogonal_matrix():
    rng = np.random.default_rng(1)
    for _ in range(200):
        m = rng.normal(size=(2, 2))
        a, _, bt = np.linalg.svd(m)
        assert np.allclose(kernel.polar_2x2(m), a @ bt, atol=1e-12)


def random_rotation(rng) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def test_the_scalar_small_products_equal_numpy_s():
    """rotated (R B R^T x), inverse_dynamics_into and _align_2 (raw polar(raw^T prev)) in scalars against the
    matrix products numpy makes of them, over random rotations, full (not diagonal) body matrices and bases."""
    rng = np.random.default_rng(7)
    for _ in range(300):
        rot, body, x = random_rotation(rng), rng.normal(size=(3, 3)), rng.normal(size=3)
        assert np.allclose(kernel.rotated(rot, body, *x), rot @ body @ rot.T @ x, rtol=0, atol=1e-12)
        accel, omega, omega_dot = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        inertia = rot @ body @ rot.T
        expected = np.concatenate((3.0 * accel + [0.0, 0.0, 3.0 * 9.81],
                                   inertia @ omega_dot + np.cross(omega, inertia @ omega)))
        w = np.empty(6)
        kernel.inverse_dynamics_into(3.0, 9.81, body, rot, accel, omega, omega_dot, w)
        assert np.allclose(w, expected, rtol=0, atol=1e-11)
        raw, prev = np.linalg.qr(rng.normal(size=(8, 2)))[0], np.linalg.qr(rng.normal(size=(8, 2)))[0]
        expected = raw @ kernel.polar_2x2(raw.T @ prev)
        kernel._align_2(raw, prev)
        assert np.allclose(raw, expected, rtol=0, atol=1e-14)
        assert np.allclose(raw.T @ raw, np.eye(2), atol=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_the_compiled_held_sample_equals_numpy(seed):
    """held_into against held_sample's numpy form, over ticks with stale and fresh samples mixed, and count_below
    against a numpy count."""
    rng = np.random.default_rng(seed)
    dt, error_c, error_n = 1e-3, np.zeros(8), np.zeros(8)
    for _ in range(50):
        q, q_d, qd_d = rng.normal(size=8), rng.normal(size=8), rng.normal(size=8)
        age = rng.choice([0.0, 0.4 * dt, 0.6 * dt, 5 * dt], 8)
        periods = int(rng.integers(1, 4))
        predicted = q_d + qd_d * periods * dt
        fresh = age <= 0.5 * dt
        np.subtract(predicted, q, out=error_n, where=fresh)
        expected = np.where(fresh, q, predicted - error_n)
        out = np.empty(8)
        assert kernel.held_into(q, age, q_d, qd_d, periods * dt, 0.5 * dt, error_c, out) == bool(fresh.all())
        np.testing.assert_allclose(out, expected, rtol=0, atol=1e-15)
        np.testing.assert_allclose(error_c, error_n, rtol=0, atol=1e-15)
        a, b = rng.normal(size=8), rng.normal(size=8)
        assert kernel.count_below(a, b) == int(np.count_nonzero(a < b))
