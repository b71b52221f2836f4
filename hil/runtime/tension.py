"""Tension distribution of eqs. (5)-(6): the QP solved exactly in its 2-D null space (compiled), or with osqp.

tau = tau_p + N lambda, tau_p = -W^+ w_ext, N an orthonormal basis of ker W.
Since N^T tau_p = 0, ||tau||^2 = ||tau_p||^2 + ||lambda||^2: the QP in lambda
has the constant Hessian P = 2 I and q = 0; only A = N and the bounds
tau_min - tau_p <= N lambda <= tau_max - tau_p change from tick to tick. The
problem is set up once; every tick updates A and the bounds, and osqp starts
from the previous solution (the basis is rotated to stay aligned with the
previous one, so that lambda varies smoothly). When tau_p itself lies within
the bounds, lambda = 0 is the exact optimum and osqp is not called (its polish
step would only print that no constraint is active).

With 8 cables and 6 DOF lambda is 2-D and the feasible set a convex polygon: `solver="exact"` (the default)
enumerates its candidates in hil.runtime.control_kernel.min_norm_2d, exact and about 50 times cheaper per tick
than osqp's Python interface (docs/performance.md); with 7 cables lambda is 1-D and the feasible set an interval
(min_norm_1d); `solver="osqp"` keeps the library, which any other cable count uses. tests/test_tension.py holds
them to hil.runtime.exact_tension, the uncompiled reference, and to osqp.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hil.runtime import control_kernel as kernel

EXACT_TOL_N = 1e-9        # N: a candidate of the exact solver may exceed a bound by this (rounding)


@dataclass(slots=True)
class TensionResult:
    ok: bool                  # a solution within the bounds was found
    infeasible: bool          # osqp proved that no tension meets the bounds
    status: str               # osqp's status text ("solved", "primal infeasible", ...)
    tau: np.ndarray | None    # (n,) tensions when ok, None otherwise: never a clipped guess
    particular: np.ndarray    # tau_p = -W^+ w_ext
    null_basis: np.ndarray | None   # N (n, n - 6); None when the model was not finite


def interval_1d(n: np.ndarray, lo: np.ndarray, hi: np.ndarray, tol: float = EXACT_TOL_N) -> tuple[float, float] | None:
    """The lambdas with lo <= n lambda <= hi (n, lo, hi (m,); lo may be -inf, hi +inf), as (low, high); None when
    no lambda is (within tol, N)."""
    low, high = -np.inf, np.inf
    for ni, a, b in zip(n, lo, hi, strict=True):
        if abs(ni) < 1e-12:
            if a > tol or b < -tol:
                return None
            continue
        x, y = (a / ni, b / ni) if ni > 0 else (b / ni, a / ni)
        low, high = max(low, x), min(high, y)
    slack = tol / max(float(np.max(np.abs(n))), 1e-12)
    return (low, high) if low <= high + slack else None


def min_norm_1d(n: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float | None:
    """argmin |lambda| s.t. lo <= n lambda <= hi: the QP of eqs. (5)-(6) for 7 cables, exactly; None if infeasible."""
    span = interval_1d(n, lo, hi)
    return None if span is None else float(min(max(0.0, span[0]), span[1]) if span[0] <= span[1] else span[0])


def null_space_split(w: np.ndarray, w_ext: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """tau_p = -W^+ w_ext and an orthonormal basis N of ker W (from one SVD)."""
    u, s, vt = np.linalg.svd(w)
    m = w.shape[0]
    if s[-1] < 1e-9 * s[0]:
        raise np.linalg.LinAlgError("wrench matrix is rank deficient")
    tau_p = -(vt[:m].T @ ((u.T @ w_ext) / s))
    return tau_p, vt[m:].T


class TensionDistributor:
    """One osqp problem, set up once and updated every tick."""

    def __init__(self, n_cables: int, dof: int = 6, eps: float = 1e-6, compiled: bool = True,
                 solver: str = "exact"):
        """compiled: the null-space split and its alignment in hil.runtime.control_kernel; False: numpy's.
        solver: "exact" (a 1-D or 2-D null space: 7 or 8 cables; osqp otherwise) or "osqp"; ValueError for
        another."""
        if solver not in ("exact", "osqp"):
            raise ValueError(f"unknown tension solver {solver!r}: exact or osqp")
        self.dim = n_cables - dof
        self.compiled = compiled
        self.exact = solver == "exact" and self.dim == 2
        self.exact_1d = solver == "exact" and self.dim == 1
        self._lam = np.empty(2)
        self._no_basis = np.zeros((n_cables, self.dim))    # what the kernel is given before a first basis exists
        self._prev_basis: np.ndarray | None = None
        # osqp (and scipy) only where it solves: the exact paths never call it, and importing it costs a process
        # 0.15 s at its start.
        self._osqp = None if self.exact or self.exact_1d else _osqp_problem(n_cables, self.dim, eps)

    def _aligned(self, basis: np.ndarray) -> np.ndarray:
        if self._prev_basis is not None:
            # Orthogonal Procrustes: the rotation of the new basis closest to the previous one.
            a, _, bt = np.linalg.svd(basis.T @ self._prev_basis)
            basis = basis @ (a @ bt)
        self._prev_basis = basis
        return basis

    def solve(
        self, w: np.ndarray, w_ext: np.ndarray, tau_min: np.ndarray, tau_max: np.ndarray, force_qp: bool = False
    ) -> TensionResult:
        # A bound ramped down to tau_min can land a rounding error under it: osqp refuses l > u
        # (and keeps its old bounds), so hold such a cable at tau_min exactly.
        tau_max = np.maximum(tau_max, tau_min)
        if self.compiled:
            prev = self._prev_basis if self._prev_basis is not None else self._no_basis
            tau_p, basis = np.empty(w.shape[1]), np.empty((w.shape[1], self.dim))
            code = kernel.tension_split(w, w_ext, tau_min, tau_max, prev, self._prev_basis is not None, tau_p, basis)
            if code == -1:
                return TensionResult(False, False, "non-finite model", None, np.full(w.shape[1], np.nan), None)
            if code == -2:
                raise np.linalg.LinAlgError("wrench matrix is rank deficient")
            if self.dim != 2:                   # the kernel aligns a 2-D null space only
                basis = self._aligned(basis)
            self._prev_basis = basis
            inside = code == 1
        else:
            if not (np.all(np.isfinite(w)) and np.all(np.isfinite(w_ext))):
                return TensionResult(False, False, "non-finite model", None, np.full(w.shape[1], np.nan), None)
            tau_p, basis = null_space_split(w, w_ext)
            basis = self._aligned(basis)
            inside = bool(np.all(tau_p >= tau_min) and np.all(tau_p <= tau_max))
        if not force_qp and inside:
            return TensionResult(True, False, "unconstrained", tau_p, tau_p, basis)
        if self.exact_1d:
            lam = min_norm_1d(basis[:, 0], tau_min - tau_p, tau_max - tau_p)
            if lam is None:
                return TensionResult(False, True, "primal infeasible", None, tau_p, basis)
            tau = tau_p + basis[:, 0] * lam
            if np.all(tau >= tau_min - 1e-4) and np.all(tau <= tau_max + 1e-4):
                return TensionResult(True, False, "solved", tau, tau_p, basis)
            return TensionResult(False, False, "solved out of bounds", None, tau_p, basis)
        if self.exact:
            if not kernel.min_norm_2d(basis, tau_min - tau_p, tau_max - tau_p, EXACT_TOL_N, self._lam):
                return TensionResult(False, True, "primal infeasible", None, tau_p, basis)
            tau = tau_p + basis @ self._lam
            if np.all(tau >= tau_min - 1e-4) and np.all(tau <= tau_max + 1e-4):
                return TensionResult(True, False, "solved", tau, tau_p, basis)
            return TensionResult(False, False, "solved out of bounds", None, tau_p, basis)
        solver, statuses = self._osqp
        solver.update(Ax=basis.ravel(order="F"), l=tau_min - tau_p, u=tau_max - tau_p)
        res = solver.solve(raise_error=False)
        status = statuses(res.info.status_val)
        if status == statuses.OSQP_SOLVED:
            tau = tau_p + basis @ res.x
            if np.all(tau >= tau_min - 1e-4) and np.all(tau <= tau_max + 1e-4):
                return TensionResult(True, False, res.info.status, tau, tau_p, basis)
            return TensionResult(False, False, "solved out of bounds", None, tau_p, basis)
        infeasible = status in (statuses.OSQP_PRIMAL_INFEASIBLE, statuses.OSQP_PRIMAL_INFEASIBLE_INACCURATE)
        return TensionResult(False, infeasible, res.info.status, None, tau_p, basis)


def min_feasible_tension(tau_p: np.ndarray, basis: np.ndarray, tau_min: np.ndarray, tau_max: np.ndarray,
                         cable: int) -> float | None:
    """The smallest tension of `cable` that the other cables' bounds allow (docs/decisions.md, point 4):
    `least_tensions` for that one cable. None when even an unbounded cable cannot make the pose feasible."""
    least = least_tensions(tau_p, basis, tau_min, tau_max, (cable,))
    return None if least is None else least[cable]


def least_tensions(tau_p: np.ndarray, basis: np.ndarray, tau_min: np.ndarray, tau_max: np.ndarray,
                   cables: tuple[int, ...]) -> dict[int, float] | None:
    """The least tensions (N) of the lowered `cables` that the other cables' bounds allow, together: their sum
    minimised over {tau_min <= tau <= tau_max, the lowered cables' upper bounds lifted}, an LP in the null space
    (tau = tau_p + basis lam; basis (m, d)). With d = 2 (8 cables) solved exactly at its vertices (compiled:
    control_kernel.least_vertex_2d; least_tensions_reference is the same in numpy); otherwise by scipy's HiGHS
    (least_tensions_lp). {cable: N}; None when the LP is infeasible."""
    if basis.shape[1] == 1:
        return least_tensions_1d(tau_p, basis, tau_min, tau_max, cables)
    if basis.shape[1] != 2:
        return least_tensions_lp(tau_p, basis, tau_min, tau_max, cables)
    lowered = np.zeros(len(tau_p), np.bool_)
    idx = list(cables)
    lowered[idx] = True
    lam = np.empty(2)
    if not kernel.least_vertex_2d(basis, tau_p, tau_min, tau_max, lowered, EXACT_TOL_N, lam):
        return None
    values = tau_p[idx] + basis[idx] @ lam
    return {c: float(v) for c, v in zip(idx, values, strict=True)}


def least_tensions_1d(tau_p: np.ndarray, basis: np.ndarray, tau_min: np.ndarray, tau_max: np.ndarray,
                      cables: tuple[int, ...]) -> dict[int, float] | None:
    """least_tensions for a 1-D null space (7 cables, basis (m, 1)), exactly: the objective is linear in lambda, so
    the optimum is an end of the feasible interval (the one the lowered cables' sum falls towards)."""
    idx = list(cables)
    hi = tau_max.copy()
    hi[idx] = np.inf
    n = basis[:, 0]
    span = interval_1d(n, tau_min - tau_p, hi - tau_p)
    if span is None:
        return None
    slope = float(n[idx].sum())
    lam = span[0] if slope > 0 else span[1] if slope < 0 else min(max(0.0, span[0]), span[1])
    if not np.isfinite(lam):
        return None                       # unbounded below: no least tension (not on a robot whose cables all pull)
    values = tau_p[idx] + n[idx] * lam
    return {c: float(v) for c, v in zip(idx, values, strict=True)}


def least_tensions_lp(tau_p: np.ndarray, basis: np.ndarray, tau_min: np.ndarray, tau_max: np.ndarray,
                      cables: tuple[int, ...]) -> dict[int, float] | None:
    """least_tensions for a null space of any dimension d (basis (m, d)), by scipy.optimize.linprog (HiGHS)."""
    from scipy.optimize import linprog

    idx = list(cables)
    hi = tau_max.copy()
    hi[idx] = np.inf
    rows = np.isfinite(hi)
    a_ub = np.vstack((basis[rows], -basis))
    b_ub = np.concatenate((hi[rows] - tau_p[rows], tau_p - tau_min))
    res = linprog(basis[idx].sum(axis=0), A_ub=a_ub, b_ub=b_ub, bounds=(None, None), method="highs")
    if res.status != 0:
        return None
    values = tau_p[idx] + basis[idx] @ res.x
    return {c: float(v) for c, v in zip(idx, values, strict=True)}


def least_tensions_reference(tau_p: np.ndarray, basis: np.ndarray, tau_min: np.ndarray, tau_max: np.ndarray,
                             cables: tuple[int, ...]) -> dict[int, float] | None:
    """least_tensions in numpy, vectorised over the vertices (about 105 candidates): the tests' reference."""
    hi = tau_max.copy()
    idx = list(cables)
    hi[idx] = np.inf
    normals = np.vstack((basis, -basis))
    offsets = np.concatenate((hi - tau_p, -(tau_min - tau_p)))
    keep = np.isfinite(offsets)
    normals, offsets = normals[keep], offsets[keep]
    i, j = np.triu_indices(len(offsets), 1)
    a, b = normals[i], normals[j]
    det = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    ok = np.abs(det) > 1e-12
    a, b, det, oi, oj = a[ok], b[ok], det[ok], offsets[i[ok]], offsets[j[ok]]
    lam = np.stack(((oi * b[:, 1] - oj * a[:, 1]) / det, (a[:, 0] * oj - b[:, 0] * oi) / det), axis=1)
    feasible = np.all(lam @ normals.T <= offsets + 1e-9, axis=1)
    if not feasible.any():
        return None
    values = tau_p[idx] + lam[feasible] @ basis[idx].T          # (vertices, len(cables))
    best = values[int(np.argmin(values.sum(axis=1)))]
    return {c: float(v) for c, v in zip(idx, best, strict=True)}


def _osqp_problem(n_cables: int, dim: int, eps: float):
    """The osqp problem of a dim-D null space over n_cables (set up once, updated every tick), and osqp's
    SolverStatus."""
    import osqp
    from scipy import sparse

    solver = osqp.OSQP()
    solver.setup(sparse.csc_matrix(2.0 * np.eye(dim)), np.zeros(dim), sparse.csc_matrix(np.ones((n_cables, dim))),
                 -np.ones(n_cables), np.ones(n_cables), verbose=False, eps_abs=eps, eps_rel=eps, polishing=True,
                 warm_starting=True, max_iter=20000)
    return solver, osqp.SolverStatus
