"""An exact solver of the tension distribution, independent of osqp, for tests and
benchmarks: with 8 cables and 6 DOF the feasible set {lambda : lo <= N lambda <= hi}
is a convex polygon in the plane. The minimum-norm point is the origin if it is
feasible, else the closest point of an edge (projection of the origin on a
constraint line) or a vertex (intersection of two lines). Enumerate, keep the
feasible candidates, take the smallest norm; none feasible means infeasible."""

from __future__ import annotations

import itertools

import numpy as np


def exact_min_norm(basis: np.ndarray, lo: np.ndarray, hi: np.ndarray, tol: float = 1e-9) -> np.ndarray | None:
    """argmin ||lambda|| s.t. lo <= basis @ lambda <= hi, basis (n, 2); None if infeasible."""
    normals = np.vstack((basis, -basis))
    offsets = np.concatenate((hi, -lo))            # normals @ lam <= offsets

    def feasible(lam: np.ndarray) -> bool:
        return bool(np.all(normals @ lam <= offsets + tol))

    origin = np.zeros(2)
    if feasible(origin):
        return origin
    best: np.ndarray | None = None
    for a, b in zip(normals, offsets, strict=True):
        nn = a @ a
        if nn < 1e-14:
            continue
        cand = a * (b / nn)                         # projection of the origin on the line a.x = b
        if feasible(cand) and (best is None or cand @ cand < best @ best):
            best = cand
    for i, j in itertools.combinations(range(len(normals)), 2):
        m = np.vstack((normals[i], normals[j]))
        if abs(np.linalg.det(m)) < 1e-12:
            continue
        cand = np.linalg.solve(m, offsets[[i, j]])
        if feasible(cand) and (best is None or cand @ cand < best @ best):
            best = cand
    return best
