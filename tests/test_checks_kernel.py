"""The supervisor's compiled per-tick checks (hil.runtime.checks_kernel) against the numpy expressions they stand
for."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from hil.runtime import checks_kernel as checks

values = arrays(np.float64, 8, elements=st.one_of(st.floats(-1e3, 1e3), st.just(np.nan), st.just(np.inf)))


@settings(max_examples=200, deadline=None)
@given(a=values, b=values)
def test_nan_and_oldest_equal_numpy(a, b):
    assert checks.any_nan(a, b) == bool(np.isnan(a).any() or np.isnan(b).any())
    top = checks.oldest(a, b)
    expected = max(a.max(), b.max()) if not checks.any_nan(a, b) else np.nan
    assert (np.isnan(top) and np.isnan(expected)) or top == expected


@settings(max_examples=200, deadline=None)
@given(ref=values, q=arrays(np.float64, 8, elements=st.floats(-1e3, 1e3)),
       saturated=arrays(np.bool_, 8), counts=arrays(np.int64, 8, elements=st.integers(0, 50)))
def test_the_joint_check_equals_numpy(ref, q, saturated, counts):
    err = np.abs(ref - q)
    expected_counts = np.where(saturated, counts + 1, 0)
    i, j = int(np.argmax(err)), int(np.argmax(expected_counts))
    got_i, got_err, got_j, got_count = checks.joint_check_into(ref, q, saturated, counts)
    np.testing.assert_array_equal(counts, expected_counts)
    assert (got_i, got_j, got_count) == (i, j, expected_counts[j])
    assert (np.isnan(got_err) and np.isnan(err[i])) or got_err == err[i]


@settings(max_examples=200, deadline=None)
@given(values=values, limits=arrays(np.float64, 8, elements=st.floats(-1e3, 1e3)))
def test_largest_over_equals_numpy(values, limits):
    over = values - limits
    i = int(np.argmax(over))
    got_i, got = checks.largest_over(values, limits)
    assert got_i == i and ((np.isnan(got) and np.isnan(over[i])) or got == over[i])


def test_the_safety_geometry_equals_numpy():
    rng = np.random.default_rng(3)
    anchors, position, l_ref, radius, q, q_ref = (rng.normal(size=(8, 3)), rng.normal(size=3), rng.uniform(1, 4, 8),
                                                  rng.uniform(0.02, 0.1, 8), rng.normal(size=8), rng.normal(size=8))
    lever, l_u, drum_error = np.empty((8, 3)), np.empty(8), np.empty(8)
    checks.safety_geometry_into(anchors, position, l_ref, radius, q, q_ref, lever, l_u, drum_error)
    np.testing.assert_array_equal(lever, anchors - position)
    np.testing.assert_array_equal(l_u, l_ref - radius * q)
    np.testing.assert_allclose(drum_error, l_u - (l_ref - radius * q_ref), rtol=0, atol=1e-12)   # l_u - l_u,ref


@settings(max_examples=200, deadline=None)
@given(a=values)
def test_largest_equals_numpy(a):
    top = checks.largest(a)
    assert (np.isnan(top) and np.isnan(a).any()) or top == a.max()


@settings(max_examples=200, deadline=None)
@given(stamp=arrays(np.float64, 8, elements=st.one_of(st.floats(0.0, 10.0), st.just(-np.inf))),
       now=st.floats(0.0, 10.0), timeout=st.floats(0.0, 1.0))
def test_silent_equals_numpy(stamp, now, timeout):
    expected = np.isfinite(stamp) & (now - stamp > timeout)
    silent = np.zeros(8, np.bool_)
    assert checks.silent_into(stamp, now, timeout, silent) == bool(expected.any())
    np.testing.assert_array_equal(silent, expected)
