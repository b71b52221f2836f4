"""hil.safety.closure: a hand's bend read from the cables' lengths."""


import numpy as np
import pytest

from tests.safety_rigs import (
    pose_geometry,
)


@pytest.mark.parametrize("seed", range(3))
def test_a_bend_is_read_whatever_the_pose_error_and_a_slack_cable_is_left_out(robot, seed):
    """safety.closure.path_excess on synthetic residuals: a pose error (any twist, W^T dx) and the model's own
    calibration errors (in e0) read no bend; 6 mm more path on one cable reads 6 mm, to first order exactly; with
    another cable slack (its residual garbage) the bend is still read from the seven taut ones; a slack cable's own
    bend is not read (NaN)."""
    from hil.safety.closure import path_excess

    geo, _ = pose_geometry(robot, seed)
    rng = np.random.default_rng(seed)
    calibration = rng.normal(0.0, 2e-3, 8)
    e0 = geo.w.T @ rng.normal(0.0, 3e-3, 6) + calibration
    pose_error = geo.w.T @ rng.normal(0.0, 5e-3, 6)
    taut = np.ones(8, bool)
    assert abs(path_excess(geo.w, pose_error + calibration, e0, taut, 2)) < 1e-12
    bend = np.zeros(8)
    bend[2] = 6e-3
    e = pose_error + calibration + bend
    assert path_excess(geo.w, e, e0, taut, 2) == pytest.approx(6e-3, rel=1e-9)
    assert path_excess(geo.w, e, e0, taut, 6) == pytest.approx(6e-3, rel=0.3)       # the twin reads it nearly alike
    e[5] += 0.05                                                                      # cable 6 slack: garbage
    taut[5] = False
    assert path_excess(geo.w, e, e0, taut, 2) == pytest.approx(6e-3, rel=1e-9)
    assert np.isnan(path_excess(geo.w, e, e0, taut, 5))
