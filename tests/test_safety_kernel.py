"""The compiled per-tick signals of the collision pipeline (hil.safety.signals_kernel) against the pure functions they
stand for: tension_error, detect, g_values, equivalent_force, end_force and the window's mean of its newest rows."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.safety.classification import end_force, equivalent_force
from hil.safety.detection import detect, tension_error
from hil.safety.identification import g_values
from hil.safety.signals_kernel import signals_into

M = 8


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 12), ticks=st.integers(1, 20),
       cables=st.sets(st.integers(0, M - 1), max_size=3), shortfall=st.booleans(),
       threshold=st.floats(-5.0, 10.0), scale=st.sampled_from([1e-3, 1.0, 30.0]))
def test_the_compiled_signals_equal_the_pure_functions(seed, n, ticks, cables, shortfall, threshold, scale):
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(M, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    managed = np.zeros(M, np.bool_)
    managed[list(cables)] = True
    window, rows, history = np.zeros((n, M)), 0, []
    for _ in range(ticks):
        tau_d = rng.uniform(2.0, 40.0, M)
        tau_m = tau_d + scale * rng.normal(size=M)
        rows = min(rows + 1, n)
        dtau, g, mean = np.empty(M), np.empty(M), np.empty(M)
        f_eq, over = signals_into(u, tau_m, tau_d, window, rows, managed, shortfall, threshold, dtau, g, mean)

        ref_dtau = tension_error(tau_m, tau_d)
        history.append(ref_dtau)
        ref_mean = np.mean(history[-rows:], axis=0)
        if not cables:
            force = equivalent_force(u, ref_mean)
        elif shortfall:
            force = end_force(u, ref_mean, sorted(cables))
        else:
            force = equivalent_force(u, ref_mean, sorted(cables))
        tol = 1e-12 * max(1.0, scale) * 40
        np.testing.assert_array_equal(dtau, ref_dtau)
        np.testing.assert_allclose(mean, ref_mean, rtol=0, atol=tol)
        np.testing.assert_allclose(g, np.abs(g_values(u, ref_dtau)), rtol=0, atol=tol)
        assert abs(f_eq - np.linalg.norm(force)) <= tol
        assert over == detect(ref_dtau, threshold)
        np.testing.assert_array_equal(window[n - rows:], np.array(history[-rows:]))


def test_the_window_keeps_its_newest_rows_oldest_first():
    """Five ticks through a window of three: its rows are the last three dtau, the mean theirs; a constant dtau's g
    and f_eq by hand (all cables along x: g = (m - 2) |dtau|, |f_eq| = m dtau)."""
    u = np.tile([1.0, 0.0, 0.0], (M, 1))
    window = np.zeros((3, M))
    none = np.zeros(M, np.bool_)
    for k in range(5):
        dtau, g, mean = np.empty(M), np.empty(M), np.empty(M)
        f_eq, over = signals_into(u, np.full(M, 10.0 + k), np.full(M, 10.0), window, min(k + 1, 3), none, False, 3.5,
                                  dtau, g, mean)
    np.testing.assert_array_equal(window[:, 0], [2.0, 3.0, 4.0])
    np.testing.assert_array_equal(mean, np.full(M, 3.0))
    np.testing.assert_allclose(g, np.full(M, (M - 2) * 4.0))
    assert f_eq == M * 3.0 and over
