"""The supervisor's per-tick checks compiled with numba (a measurement complete, sensors stale, a drum off its
reference or saturated), each one call instead of a few numpy reductions on 8-element arrays.

Checked against the numpy expressions they stand for in tests/test_checks_kernel.py.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def any_nan(a, b):
    """Whether a or b (1-D) holds a NaN."""
    for x in a:
        if x != x:
            return True
    for x in b:  # noqa: SIM110 (numba compiles this loop, not any() of a generator)
        if x != x:
            return True
    return False


@njit(cache=True)
def largest(a):
    """The largest value of a (1-D, not empty), NaN if it holds one (as ndarray.max)."""
    top = a[0]
    for x in a:
        if x != x:
            return x
        top = max(top, x)
    return top


@njit(cache=True)
def oldest(a, b):
    """The largest value of a and b together (1-D, not empty), NaN if either holds one (as ndarray.max)."""
    top_a, top_b = largest(a), largest(b)
    return top_a if top_a != top_a else (top_b if top_b != top_b else max(top_a, top_b))


@njit(cache=True)
def joint_check_into(ref_q, q, saturated, counts):
    """Drums against their references: counts (m,) becomes counts + 1 where saturated (m,) bool, 0 elsewhere.
    Returns (i, |ref_q[i] - q[i]| rad, j, counts[j]): the drum farthest from its reference (the first on ties, as
    np.argmax; NaN wins) and the one saturated longest."""
    i, err_i = 0, -1.0
    j, count_j = 0, -1
    for k in range(q.shape[0]):
        e = abs(ref_q[k] - q[k])
        if e != e:
            if err_i == err_i:
                i, err_i = k, e
        elif err_i == err_i and e > err_i:
            i, err_i = k, e
        counts[k] = counts[k] + 1 if saturated[k] else 0
        if counts[k] > count_j:
            j, count_j = k, counts[k]
    return i, err_i, j, count_j


@njit(cache=True)
def largest_over(values, limits):
    """(i, values[i] - limits[i]) for the i where values (m,) passes limits (m,) by the most (the first on ties, as
    np.argmax of the difference; a NaN wins)."""
    i, top = 0, values[0] - limits[0]
    for k in range(1, values.shape[0]):
        d = values[k] - limits[k]
        if top == top and (d != d or d > top):
            i, top = k, d
    return i, top


@njit(cache=True)
def safety_geometry_into(anchors, position, l_ref, drum_radius, q, q_ref, lever, l_u, drum_error):
    """What the collision pipeline needs of the pose: lever (m, 3) = anchors (m, 3) - position (3,) m, the
    unstretched lengths l_u (m,) = l_ref - drum_radius q (m, rad), and each drum's unstretched length over its
    reference's, drum_error (m,) = drum_radius (q_ref - q) m."""
    for i in range(anchors.shape[0]):
        for k in range(3):
            lever[i, k] = anchors[i, k] - position[k]
        l_u[i] = l_ref[i] - drum_radius[i] * q[i]
        drum_error[i] = drum_radius[i] * (q_ref[i] - q[i])


@njit(cache=True)
def silent_into(stamp, now, timeout, silent):
    """silent (m,) bool: heard (a finite stamp, s) but not within timeout s of now. Returns whether any is."""
    some = False
    for i in range(stamp.shape[0]):
        silent[i] = math.isfinite(stamp[i]) and now - stamp[i] > timeout
        some = some or silent[i]
    return some


def warm() -> None:
    """Each check called once on the argument types the supervisor and the plant pass (float64 and bool arrays,
    int64 counts): numba compiles, or loads its cache, here rather than at a real-time loop's first use."""
    f8, b1, i8 = np.zeros(1), np.zeros(1, np.bool_), np.zeros(1, np.int64)
    any_nan(f8, f8)
    largest(f8)
    oldest(f8, f8)
    joint_check_into(f8, f8, b1, i8)
    largest_over(f8, f8)
    safety_geometry_into(np.zeros((1, 3)), np.zeros(3), f8, f8, f8, f8, np.zeros((1, 3)), np.zeros(1), np.zeros(1))
    silent_into(f8, 0.0, 1.0, b1)
