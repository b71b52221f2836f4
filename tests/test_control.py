"""Joint control and the joint reference."""

import numpy as np

from hil.runtime.control import Controller
from hil.runtime.joint import JointState, PidGains, motor_command, pid_step
from hil.safety.action import Action


def test_triple_pole_gains_make_eq1_stable():
    g = PidGains.triple_pole(40.0)
    roots = np.roots([1.0, g.kd, g.kp, g.ki])          # e''' + Kd e'' + Kp e' + Ki e = 0
    assert np.allclose(roots.real, -40.0, atol=1e-2) and np.all(roots.real < 0)


def test_pid_drives_an_inertia_to_its_reference():
    """A frictionless drum I q'' = Gamma_c: the stable sign of eq. (2) brings q to q_d; the
    printed sign (feedback on q - q_d) would diverge."""
    inertia, dt = np.full(8, 0.02), 1e-3
    gains = PidGains.triple_pole(40.0)
    for sign, converges in ((1.0, True), (-1.0, False)):
        q, qd, state = np.zeros(8), np.zeros(8), JointState.zeros(8)
        target = np.linspace(0.1, 0.8, 8)
        for _ in range(1500):
            g = gains if sign > 0 else PidGains(-gains.kp, -gains.ki, -gains.kd)
            gamma, state = pid_step(state, g, inertia, np.zeros(8), np.zeros(8), target, np.zeros(8),
                                    np.zeros(8), q, dt, 1.0, 10.0)
            qd = qd + dt * gamma / inertia
            q = q + dt * qd
        assert (np.abs(q - target).max() < 1e-3) == converges


def test_friction_compensation_follows_the_desired_velocity():
    state = JointState.zeros(8)
    gamma, _ = pid_step(state, PidGains(0, 0, 0), np.ones(8), np.full(8, 0.2), np.full(8, 0.1), np.zeros(8),
                        np.linspace(-1, 1, 8), np.zeros(8), np.zeros(8), 1e-3, 1.0, 1.0)
    qd_d = np.linspace(-1, 1, 8)
    assert np.allclose(gamma, 0.2 * np.sign(qd_d) + 0.1 * qd_d)


def test_saturation_and_scale():
    out, sat = motor_command(np.full(8, 0.03), np.full(8, 50.0), np.linspace(-20, 20, 8), np.linspace(0, 1, 8),
                             np.full(8, 8.0))
    assert np.all(np.abs(out) <= 8.0) and sat[-1] and not sat[0]
    assert np.isclose(out[0], 1.5)                      # scale 0: only r_d tau_d remains


def test_joint_reference_derivatives_are_consistent(cfg, robot, trajectory):
    """q_d' and q_d'' against finite differences of the q_d sequence along the trajectory."""
    ctl = Controller(cfg, robot, trajectory)
    act = Action.nominal(robot.tau_max)
    qs, qds, qdds = [], [], []
    q = np.zeros(8)
    for _k in range(4000, 9000):
        out = ctl.step(q, act)
        q = out.reference.q
        qs.append(out.reference.q)
        qds.append(out.reference.qd)
        qdds.append(out.reference.qdd)
    # The backward differences need two ticks of history: skip the first few.
    qs, qds, qdds = np.array(qs)[5:], np.array(qds)[5:], np.array(qdds)[5:]
    fd = (qs[2:] - qs[:-2]) / 2e-3
    assert np.abs(fd - qds[1:-1]).max() < 2e-3 * np.abs(qds).max() + 1e-4
    fdd = (qds[2:] - qds[:-2]) / 2e-3
    # Away from the phase boundaries (where the quintic's jerk, hence tau_d', jumps).
    t = (np.arange(4005, 9000) * 1e-3)[1:-1]
    away = np.min(np.abs(t[:, None] - trajectory.starts[None]), axis=1) > 3e-3
    assert np.abs(fdd - qdds[1:-1])[away].max() < 0.02 * np.abs(qdds).max()


def test_a_command_that_is_not_a_number_becomes_zero():
    out, _ = motor_command(np.full(8, 0.03), np.array([np.nan, 1, 1, 1, 1, 1, 1, np.inf]), np.zeros(8),
                           np.ones(8), np.full(8, 8.0))
    assert out[0] == 0.0 and out[-1] == 8.0 and np.all(np.isfinite(out))


def test_the_least_tension_of_the_one_lowered_cable_is_reported(cfg, robot, trajectory):
    """Each cable in turn held at tau_min along the trajectory (feasible at some poses, not at
    others: hil check-trajectory): the controller reports the least tension the pose allows it,
    which is its floor whenever the QP had to lift the bound, and a bound a little under it is
    infeasible (osqp, independently). Nominal bounds: nothing reported."""
    from dataclasses import replace

    from hil.runtime.control import FLOOR_MARGIN
    from hil.runtime.tension import TensionDistributor

    ctl = Controller(cfg, robot, trajectory)
    assert ctl.step(np.zeros(8), Action.nominal(robot.tau_max)).least_tension == {}
    floored = free = 0
    for c in range(8):
        tau_max = robot.tau_max.copy()
        tau_max[c] = robot.tau_min[c]
        act = replace(Action.nominal(robot.tau_max), tau_max=tau_max)
        for t in np.arange(0.0, 60.0, 1.5):
            ctl = Controller(cfg, robot, trajectory)
            ctl.traj_time = float(t)
            out = ctl.step(np.zeros(8), act)
            ((cable, least),) = out.least_tension.items()
            assert cable == c and least >= robot.tau_min[c]
            if out.tension_floor:
                floored += 1
                assert out.tension_floor == out.least_tension and abs(out.tau_d[c] - least) < 1e-3
                under = tau_max.copy()
                under[c] = least - FLOOR_MARGIN - 0.05
                res = TensionDistributor(8).solve(out.geometry.w, out.w_ext, robot.tau_min, under, force_qp=True)
                assert res.infeasible
            else:                                   # held at tau_min: the least is at most that + the margin
                free += 1
                assert abs(out.tau_d[c] - robot.tau_min[c]) < 1e-3
                assert least <= robot.tau_min[c] + FLOOR_MARGIN + 1e-9
    assert floored > 20 and free > 20


def test_the_least_tension_kept_for_a_standing_pose_is_recomputed_when_it_moves(cfg, robot, trajectory):
    """One controller along the trajectory, cable 4 lowered: its report at every tick equals
    that of a fresh controller at the same time (the cache never serves a stale pose)."""
    from dataclasses import replace

    tau_max = robot.tau_max.copy()
    tau_max[3] = robot.tau_min[3]
    act = replace(Action.nominal(robot.tau_max), tau_max=tau_max)
    ctl = Controller(cfg, robot, trajectory)
    values = set()
    for _k in range(20000, 20400):
        out = ctl.step(np.zeros(8), act)
        fresh = Controller(cfg, robot, trajectory)
        fresh.traj_time = out.traj_time
        other = fresh.step(np.zeros(8), act).least_tension
        assert out.least_tension.keys() == other.keys() == {3} and abs(out.least_tension[3] - other[3]) < 1e-9
        values.add(out.least_tension[3])
    assert len(values) > 100                          # the pose moved: the value with it
