"""The measured pose's Gauss-Newton compiled with numba (every tick): hil.runtime.forward.solve_pose_reference as
scalar loops, on the compiled IGEM. Held to the numpy one by tests/test_forward.py."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hil.runtime.control_kernel import rotation_into
from hil.runtime.igem_kernel import igem_into


@njit(cache=True)
def _cholesky_solve(a, b, x):
    """x = a^-1 b for a symmetric positive definite 6 x 6 (in place on a's lower triangle); False if it is not."""
    n = a.shape[0]
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= a[j, k] * a[j, k]
        if s <= 1e-18:
            return False
        a[j, j] = math.sqrt(s)
        for i in range(j + 1, n):
            t = a[i, j]
            for k in range(j):
                t -= a[i, k] * a[j, k]
            a[i, j] = t / a[j, j]
    for i in range(n):                      # L y = b
        t = b[i]
        for k in range(i):
            t -= a[i, k] * x[k]
        x[i] = t / a[i, i]
    for i in range(n - 1, -1, -1):          # L^T x = y
        t = x[i]
        for k in range(i + 1, n):
            t -= a[k, i] * x[k]
        x[i] = t / a[i, i]
    return True


@njit(cache=True)
def gauss_newton_into(sw, ax, rad, post, anc_b, lengths, use, straight_m, iterations, tol_m, pose, residual):
    """Up to `iterations` Gauss-Newton steps on pose (6,: p m, roll-pitch-yaw rad; in place) fitting the IGEM
    lengths to `lengths` (m,) over the cables `use` (bool (m,), in place: with straight_m > 0 the cables longer
    than the IGEM's at the start by more than it are cleared, unless fewer than 6 would be left); `residual` (m,)
    gets lengths - IGEM lengths - J step at the last step (NaN for an unused cable). Returns the steps taken (-1
    for fewer than 6 cables or a singular set: pose untouched then) and the used cables' RMS residual (mm; NaN
    with none)."""
    m = anc_b.shape[0]
    rot = np.empty((3, 3))
    anchors, exits, u = np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 3))
    free, length, w = np.empty(m), np.empty(m), np.empty((6, m))
    jac = np.empty((m, 6))
    a, g, step = np.empty((6, 6)), np.empty(6), np.empty(6)
    steps = 0
    while steps < iterations:
        rotation_into(pose[3], pose[4], pose[5], rot)
        igem_into(sw, ax, rad, post, anc_b, pose[:3], rot, anchors, exits, u, free, length, w)
        if steps == 0 and straight_m > 0.0:
            kept = 0
            for i in range(m):
                kept += use[i] and lengths[i] - length[i] <= straight_m
            if kept >= 6:
                for i in range(m):
                    use[i] = use[i] and lengths[i] - length[i] <= straight_m
        used = 0
        for i in range(m):
            used += use[i]
        if used < 6:
            return -1, np.nan
        b, c = pose[4], pose[5]
        cb, sb, cc, sc = math.cos(b), math.sin(b), math.cos(c), math.sin(c)
        e = ((cb * cc, -sc, 0.0), (cb * sc, cc, 0.0), (-sb, 0.0, 1.0))      # hil.runtime.pose.rate_matrix
        for i in range(m):
            jac[i, 0], jac[i, 1], jac[i, 2] = w[0, i], w[1, i], w[2, i]
            for k in range(3):
                jac[i, 3 + k] = w[3, i] * e[0][k] + w[4, i] * e[1][k] + w[5, i] * e[2][k]
        for r in range(6):
            g[r] = 0.0
            for k in range(6):
                a[r, k] = 0.0
        for i in range(m):
            if use[i]:
                err = lengths[i] - length[i]
                for r in range(6):
                    g[r] += jac[i, r] * err
                    for k in range(r + 1):
                        a[r, k] += jac[i, r] * jac[i, k]
        for r in range(6):
            for k in range(r + 1, 6):
                a[r, k] = a[k, r]
        if not _cholesky_solve(a, g, step):
            return -1, np.nan
        norm = 0.0
        for k in range(6):
            pose[k] += step[k]
            norm += step[k] * step[k]
        for i in range(m):
            lin = 0.0
            for k in range(6):
                lin += jac[i, k] * step[k]
            residual[i] = lengths[i] - length[i] - lin if use[i] else np.nan
        steps += 1
        if math.sqrt(norm) < tol_m:
            break
    return steps, _rms_mm(residual, use)


@njit(cache=True)
def _rms_mm(residual, use):
    total, n = 0.0, 0
    for i in range(residual.shape[0]):
        if use[i]:
            total += residual[i] * residual[i]
            n += 1
    return 1e3 * math.sqrt(total / n) if n else np.nan


@njit(cache=True)
def track_into(sw, ax, rad, post, anc_b, l_ref, drum_radius, stiffness, q, tau, min_tension, straight_m, pose,
               lengths, use, residual):
    """One tick of the tracker: the measured lengths l_u (1 + tau / ES) of drum angles q and (filtered) tensions
    tau into `lengths`, the cables reading at least min_tension into `use`, then one gauss_newton_into step on
    pose (in place). Returns what gauss_newton_into returns."""
    for i in range(q.shape[0]):
        lengths[i] = (l_ref[i] - drum_radius[i] * q[i]) * (1.0 + max(tau[i], 0.0) / stiffness[i])
        use[i] = tau[i] >= min_tension and math.isfinite(lengths[i])
        if not use[i]:
            lengths[i] = 0.0
    return gauss_newton_into(sw, ax, rad, post, anc_b, lengths, use, straight_m, 1, 1e-10, pose, residual)
