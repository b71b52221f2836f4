"""The collision pipeline's per-tick signals compiled with numba: dtau, the identification window and its mean, |g(x)|,
|f_eq| and the detection test in one call, so that a tick of monitoring costs about a microsecond instead of a dozen
numpy calls on 8-element arrays.

Checked against the pure functions it stands for (tests/test_safety_kernel.py): detection.tension_error and detect,
identification.g_values, classification.equivalent_force and end_force, and the window's mean of rows oldest first.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def signals_into(u, tau_m, tau_d, window, rows, managed, shortfall, threshold, dtau, g, mean):
    """One tick's signals. u (m, 3) desired unit vectors; tau_m, tau_d (m,) N; window (n, m) the last n dtau, oldest
    row first (shifted by one row here, this tick's dtau last); rows: how many of its rows are real (1..n, this tick's
    included); managed (m,) bool: the cables left out of f_eq (eq. 17; none outside a collision); shortfall: their
    shortfall under the desired tension counted back (classification.end_force) instead of eq. (17) alone.
    Writes dtau = tau_m - tau_d, g = |g(x)| (eq. 16) and mean (the window's mean over its real rows), all (m,) N.
    Returns (|f_eq| N of the window's mean, whether some dtau exceeds threshold N (eq. 10))."""
    m = tau_m.shape[0]
    n = window.shape[0]
    over = False
    for i in range(m):
        dtau[i] = tau_m[i] - tau_d[i]
        over = over or dtau[i] > threshold
    for r in range(n - 1):
        for i in range(m):
            window[r, i] = window[r + 1, i]
    for i in range(m):
        window[n - 1, i] = dtau[i]
    for i in range(m):
        s = 0.0
        for r in range(n - rows, n):
            s += window[r, i]
        mean[i] = s / rows
    t0 = t1 = t2 = 0.0
    for i in range(m):
        t0 += u[i, 0] * dtau[i]
        t1 += u[i, 1] * dtau[i]
        t2 += u[i, 2] * dtau[i]
    for x in range(m):
        a, b, c = t0 - u[x, 0] * dtau[x], t1 - u[x, 1] * dtau[x], t2 - u[x, 2] * dtau[x]
        g[x] = abs(math.sqrt(a * a + b * b + c * c) - abs(dtau[x]))
    f0 = f1 = f2 = 0.0
    for i in range(m):
        v = mean[i]
        if managed[i] and (not shortfall or v >= 0.0):
            continue
        f0 += u[i, 0] * v
        f1 += u[i, 1] * v
        f2 += u[i, 2] * v
    return math.sqrt(f0 * f0 + f1 * f1 + f2 * f2), over
