"""Whether a taut cable's length closes: the path excess a hand's bend adds to it, from its encoder and its tension.

A taut cable's path is its unstretched length stretched by its tension, l_u (1 + tau / ES); the straight line from
its pulley to the platform at the desired pose is L. Their difference e (m,) m is a pose error dx, which lengthens
the cables by W^T dx (to first order), plus a bend: a hand on cable c lengthens its path by p over the straight
line. Over the taut cables, N (an orthonormal basis of the null space of W) is orthogonal to every W^T dx, so
N^T e sees the bend alone: N^T e = p N[c]. Against N^T e0, e0 from before the collision (the model's own
calibration errors), p = N[c] . N^T (e - e0) / |N[c]|^2. The twin of c has nearly the same row of N: a bend on
either reads alike (which one is the identification's business, not this one's).
"""

from __future__ import annotations

import numpy as np

NULL_RCOND = 1e-9      # singular values of W under this (relative) are its null space
ROW_MIN = 0.05         # |N[c]|^2 under this: the cable lies outside the redundancy, its bend cannot be read


def length_residual(l_u: np.ndarray, tau: np.ndarray, stiffness: np.ndarray, length: np.ndarray) -> np.ndarray:
    """e (m,) m: each cable's path, l_u (1 + tau / ES), over its straight length L. l_u, length (m,) m; tau (m,) N;
    stiffness (m,) N (ES)."""
    return l_u * (1.0 + tau / stiffness) - length


def null_basis(w: np.ndarray) -> np.ndarray:
    """(k, n) an orthonormal basis of the null space of w (6, k) as columns (n = k - rank; n may be 0)."""
    _, s, vt = np.linalg.svd(w)
    rank = int(np.sum(s > NULL_RCOND * max(s[0], 1e-300)))
    return vt[rank:].T


def path_excess(w: np.ndarray, e: np.ndarray, e0: np.ndarray, taut: np.ndarray, cable: int) -> float:
    """p (m): cable's path over its straight line, beyond what it was when e0 (m,) was taken, read from the length
    residuals e (m,) of the taut cables (taut (m,) bool) at the pose of w (6, m). NaN when the cable is not taut
    or lies outside the taut cables' redundancy (|N[c]|^2 < ROW_MIN: a pose error could explain any bend of it)."""
    if not taut[cable] or not (np.all(np.isfinite(e)) and np.all(np.isfinite(e0))):
        return float("nan")
    idx = np.flatnonzero(taut)
    n = null_basis(w[:, idx])
    row = n[int(np.searchsorted(idx, cable))]
    norm = float(row @ row)
    if norm < ROW_MIN:                       # no null space left at all reads 0 here too
        return float("nan")
    return float(row @ (n.T @ (e[idx] - e0[idx])) / norm)
