"""The model against independent computations: finite differences, the point-pulley
limit, the paper's W tau = -w_ext, and Newton-Euler by finite differences."""

import numpy as np
import pytest

from hil.runtime.model import (
    build_robot,
    drum_angle,
    igem,
    inverse_dynamics,
    unstretched_from_angle,
    unstretched_length,
)
from hil.runtime.pose import angles_of, angular_velocity_acceleration, rate_matrix, rotate_by, rotation, skew


def random_pose(rng):
    p = np.array([rng.uniform(1.0, 2.6), rng.uniform(1.2, 3.2), rng.uniform(0.5, 1.6)])
    return p, np.radians(rng.uniform(-10, 10, 3))


def test_exit_points_at_the_initial_pose_are_the_public_ones(cfg, robot):
    p0 = np.array(cfg.robot.initial_pose.position)
    geo = igem(robot, p0, rotation(np.radians(cfg.robot.initial_pose.orientation_deg)))
    public = np.array([cfg.robot.exit_points[i] for i in range(1, 9)])
    assert np.abs(geo.exits - public).max() < 1e-9
    assert np.abs(robot.swivel_points - public).max() > 1e-3      # the pulley does move the exit point


def test_wrench_matrix_is_the_length_jacobian(robot):
    """W^T = d(lengths)/d[p; theta]: central differences of the IGEM lengths, with small
    base-frame rotations for the angular part."""
    rng = np.random.default_rng(0)
    h = 1e-6
    for _ in range(20):
        p, a = random_pose(rng)
        r = rotation(a)
        w = igem(robot, p, r).w
        fd = np.zeros((6, 8))
        for j in range(3):
            e = np.zeros(3)
            e[j] = h
            fd[j] = (igem(robot, p + e, r).length - igem(robot, p - e, r).length) / (2 * h)
            fd[3 + j] = (igem(robot, p, rotate_by(r, e)).length - igem(robot, p, rotate_by(r, -e)).length) / (2 * h)
        assert np.abs(fd - w).max() < 1e-6


def test_pulley_model_tends_to_the_point_model(cfg):
    rng = np.random.default_rng(1)
    point = build_robot(cfg, pulley_radius=0.0)
    exits = np.array([cfg.robot.exit_points[i] for i in range(1, 9)])
    errors = []
    for radius in (0.04, 0.004, 0.0004):
        rob = build_robot(cfg, pulley_radius=radius)
        worst = 0.0
        for _ in range(10):
            p, a = random_pose(rng)
            r = rotation(a)
            g, g0 = igem(rob, p, r), igem(point, p, r)
            # Point model: straight from A_i, with the post length.
            straight = np.linalg.norm(p + point.anchors @ r.T - exits, axis=1) + point.post_length
            assert np.allclose(g0.length, straight)
            worst = max(worst, np.abs(g.length - g0.length).max(), np.abs(g.u - g0.u).max())
        errors.append(worst)
    # Linear convergence in the radius: each tenfold smaller radius, about tenfold smaller error.
    assert errors[2] < 1e-3
    assert errors[0] / errors[1] > 7 and errors[1] / errors[2] > 7


def test_rotation_convention_and_rate_matrix():
    rng = np.random.default_rng(2)
    for _ in range(20):
        a, da, dda = rng.uniform(-0.5, 0.5, 3), rng.normal(size=3), rng.normal(size=3)
        r = rotation(a)
        assert np.allclose(r @ r.T, np.eye(3)) and np.isclose(np.linalg.det(r), 1.0)
        assert np.allclose(angles_of(r), a)
        h = 1e-6
        dr = (rotation(a + h * da) - rotation(a - h * da)) / (2 * h)
        omega_skew = dr @ r.T
        assert np.allclose(omega_skew, skew(rate_matrix(a) @ da), atol=1e-8)
        # d(omega)/dt by differentiating omega(t) along a(t) = a + t da + t^2/2 dda.
        def omega_at(t, a=a, da=da, dda=dda):
            return angular_velocity_acceleration(a + t * da + 0.5 * t * t * dda, da + t * dda, dda)[0]
        _, omega_dot = angular_velocity_acceleration(a, da, dda)
        assert np.allclose((omega_at(h) - omega_at(-h)) / (2 * h), omega_dot, atol=1e-6)


def test_inverse_dynamics_static_is_the_weight(robot):
    r = rotation(np.radians([3, -2, 5]))
    w = inverse_dynamics(robot, r, np.zeros(3), np.zeros(3), np.zeros(3))
    assert np.allclose(w, [0, 0, robot.mass * robot.gravity, 0, 0, 0])


def test_inverse_dynamics_matches_the_rate_of_momentum(robot):
    """Newton-Euler: the moment part is d(I omega)/dt (finite difference of the angular momentum)."""
    rng = np.random.default_rng(3)
    a, da, dda = rng.uniform(-0.3, 0.3, 3), rng.normal(size=3), rng.normal(size=3)
    h = 1e-6

    def momentum(t):
        at = a + t * da + 0.5 * t * t * dda
        rt = rotation(at)
        om, _ = angular_velocity_acceleration(at, da + t * dda, dda)
        return rt @ robot.inertia_body @ rt.T @ om

    om, om_dot = angular_velocity_acceleration(a, da, dda)
    w = inverse_dynamics(robot, rotation(a), np.zeros(3), om, om_dot)
    assert np.allclose(w[3:], (momentum(h) - momentum(-h)) / (2 * h), atol=1e-7)


def test_elastic_and_drum_inverses(robot):
    length = np.linspace(4.0, 6.0, 8)
    tau = np.linspace(1.0, 100.0, 8)
    l_u = unstretched_length(length, tau, robot.stiffness)
    assert np.allclose(robot.stiffness * (length - l_u) / l_u, tau)     # tau = ES strain
    q = drum_angle(robot, l_u)
    assert np.allclose(unstretched_from_angle(robot, q), l_u)


@pytest.mark.parametrize("t", np.linspace(0.0, 60.0, 61))
def test_desired_tensions_balance_the_wrench(robot, trajectory, t):
    from hil.runtime.tension import TensionDistributor

    des = trajectory(float(t))
    geo = igem(robot, des.position, des.rot)
    w_ext = inverse_dynamics(robot, des.rot, des.accel, des.omega, des.omega_dot)
    res = TensionDistributor(8).solve(geo.w, w_ext, robot.tau_min, robot.tau_max)
    assert res.ok
    assert np.abs(geo.w @ res.tau + w_ext).max() < 1e-8


def test_compiled_igem_equals_the_numpy_reference(robot):
    from hil.runtime.model import igem_reference

    rng = np.random.default_rng(7)
    for _ in range(50):
        p, a = random_pose(rng)
        r = rotation(a)
        g, ref = igem(robot, p, r), igem_reference(robot, p, r)
        for name in ("anchors", "exits", "u", "free", "length", "w"):
            assert np.allclose(getattr(g, name), getattr(ref, name), rtol=0, atol=1e-12), name
