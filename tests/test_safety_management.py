"""hil.safety.management: Strategy 1's ramp, eq. (19)'s release and its ratchet, the recovery."""


import numpy as np

from hil.safety.management import (
    CableAction,
    next_release,
    recovery_action,
    release_floor,
    release_length,
    s_curve,
    strategy1_action,
)


def test_s_curve():
    assert s_curve(-1.0, 5.0) == (1.0, 0.0) and s_curve(6.0, 5.0) == (0.0, 0.0)
    ts = np.linspace(0, 5, 501)
    s = np.array([s_curve(t, 5.0)[0] for t in ts])
    ds = np.array([s_curve(t, 5.0)[1] for t in ts])
    assert np.all(np.diff(s) <= 1e-15) and abs(ds[0]) < 1e-12 and abs(ds[-1]) < 1e-12
    assert np.allclose(np.gradient(s, ts)[1:-1], ds[1:-1], atol=2e-3)


def test_strategy_1_endpoints():
    a0, a5 = strategy1_action(0.0, 21.0, 1.0, 5.0), strategy1_action(5.0, 21.0, 1.0, 5.0)
    assert (a0.tau_max, a0.gamma_scale) == (21.0, 1.0)
    assert (a5.tau_max, a5.gamma_scale) == (1.0, 0.0)


def test_release_of_eq_19_and_its_ratchet():
    assert np.isclose(release_length(1.5, 30.0, 5.0, 20000.0), 1.5 * 30.0 * 5.0 / 20000.0)
    first = release_length(1.5, 30.0, 5.0, 20000.0)
    # Not applied yet: the target stands. Applied, still loaded: eq. (19) again on top. Relieved: stands.
    assert next_release(first, 0.5 * first, 20.0, 6.0, 1.5, 5.0, 20000.0, 0.15) == first
    assert np.isclose(next_release(first, first, 20.0, 6.0, 1.5, 5.0, 20000.0, 0.15),
                      first + release_length(1.5, 20.0, 5.0, 20000.0))
    assert next_release(first, first, 4.0, 6.0, 1.5, 5.0, 20000.0, 0.15) == first
    assert next_release(0.149, 0.149, 90.0, 6.0, 1.5, 5.0, 20000.0, 0.15) == 0.15


def test_recovery_winds_the_release_back_before_the_bounds_return():
    start = CableAction(1.0, 0.0, -0.5, 0.0)
    mid = recovery_action(1.5, start, 100.0, 3.0)
    assert abs(mid.q_offset) < 1e-12 and mid.tau_max == 1.0 and mid.gamma_scale == 0.0
    end = recovery_action(3.0, start, 100.0, 3.0)
    assert (end.tau_max, end.gamma_scale, end.q_offset) == (100.0, 1.0, 0.0)


def test_release_floor_is_the_least_tension_of_the_pose_once_known():
    assert release_floor({5: 8.5}, 5, 20.0) == 8.5
    assert release_floor({2: 8.5}, 5, 20.0) == 20.0        # another cable's: not this one's
    assert release_floor({2: 8.5, 5: 9.0}, 5, 20.0) == 9.0  # two lowered: this one's
    assert release_floor({}, 5, 20.0) == 20.0               # not reported yet: the desired tension
