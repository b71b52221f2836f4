import numpy as np

from hil.runtime.trajectory import quintic


def test_quintic_boundary_values():
    assert quintic(0.0) == (0.0, 0.0, 0.0)
    s, ds, dds = quintic(1.0)
    assert (s, ds, dds) == (1.0, 0.0, 0.0)


def test_eight_phases_of_sixty_seconds(trajectory):
    assert len(trajectory.starts) == 9 and np.isclose(trajectory.duration, 60.0)


def test_continuity_and_rest_at_every_phase_boundary(trajectory):
    eps = 1e-7
    for tb in trajectory.starts[1:-1]:
        before, after = trajectory.coordinates(tb - eps), trajectory.coordinates(tb + eps)
        for k, (x0, x1) in enumerate(zip(before, after, strict=True)):
            assert np.abs(x0 - x1).max() < 1e-5, (tb, k)
        _, dx, ddx = trajectory.coordinates(float(tb))
        assert np.abs(dx).max() < 1e-9 and np.abs(ddx).max() < 1e-9


def test_derivatives_are_the_finite_differences(trajectory):
    h = 1e-5
    for t in np.linspace(0.3, 59.7, 200):
        _x, dx, ddx = trajectory.coordinates(t)
        xp, dxp, _ = trajectory.coordinates(t + h)
        xm, dxm, _ = trajectory.coordinates(t - h)
        assert np.allclose((xp - xm) / (2 * h), dx, atol=1e-7)
        assert np.allclose((dxp - dxm) / (2 * h), ddx, atol=1e-6)


def test_the_trajectory_stays_in_the_frame(cfg, trajectory):
    lo, hi = np.array(cfg.robot.frame_box.min), np.array(cfg.robot.frame_box.max)
    for t in np.linspace(0, 60, 601):
        p = trajectory(t).position
        assert np.all(p > lo + 0.5) and np.all(p < hi - 1.0)
