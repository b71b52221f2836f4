"""hil.safety.classification: |f_eq| of eq. (17) and the end force, on cases built from the model."""


import numpy as np
import pytest

from hil.safety.classification import end_force, equivalent_force, severity
from tests.safety_rigs import (
    bent,
    consistent_dtau,
    pose_geometry,
    slack_dtau,
)


def test_equivalent_force_and_severity(robot):
    geo, _ = pose_geometry(robot)
    dtau = np.arange(8.0)
    assert np.allclose(equivalent_force(geo.u, dtau), geo.u.T @ dtau)
    assert np.allclose(equivalent_force(geo.u, dtau, 3), geo.u.T @ dtau - geo.u[3] * 3.0)
    assert severity(10.5, 10.0) == "severe" and severity(9.9, 10.0) == "minor"


@pytest.mark.parametrize("c", [0, 3, 7])
def test_end_force_counts_a_released_cable_s_shortfall_back(robot, c):
    """A slack collided cable at a pose that needs 8.5 N of it: eq. (17) reads the missing
    tension as an 8.5 N force on the platform, the end force as none. A loaded (bent) cable:
    both are eq. (17)."""
    rng = np.random.default_rng(20 + c)
    geo, _ = pose_geometry(robot, c)
    slack = slack_dtau(geo, robot, c, 8.5)
    assert np.linalg.norm(equivalent_force(geo.u, slack, c)) == pytest.approx(8.5, rel=1e-9)
    assert np.linalg.norm(end_force(geo.u, slack, c)) < 1e-9
    loaded = consistent_dtau(geo.u, c, bent(geo.u[c], rng, 15), 12.0)
    assert np.allclose(end_force(geo.u, loaded, c), equivalent_force(geo.u, loaded, c))
    assert np.linalg.norm(end_force(geo.u, loaded, c)) > 1.0


def test_equivalent_and_end_force_without_several_cables(robot):
    geo, _ = pose_geometry(robot, 3)
    dtau = np.random.default_rng(3).normal(0, 5, 8)
    both = equivalent_force(geo.u, dtau, [1, 5])
    assert np.allclose(both, sum(geo.u[i] * dtau[i] for i in range(8) if i not in (1, 5)))
    assert np.allclose(equivalent_force(geo.u, dtau, [2]), equivalent_force(geo.u, dtau, 2))
    short = dtau.copy()
    short[[1, 5]] = [-4.0, 3.0]
    assert np.allclose(end_force(geo.u, short, [1, 5]), equivalent_force(geo.u, short, [1, 5]) - 4.0 * geo.u[1])
