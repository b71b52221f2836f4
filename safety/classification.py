"""Collision classification, eq. (17): the equivalent force on the platform without the
collided cable's terms; severe above a level (10 N), minor below. And the force the end of a
collision is judged on (Section VI)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def equivalent_force(u: np.ndarray, dtau: np.ndarray, cable: int | Sequence[int] | None = None) -> np.ndarray:
    """f_eq = U_d dtau (N, (3,)), or sum_{j not in C} u_jd dtau_j when the cables C (one index or several) collided
    or are managed; u (m, 3), dtau (m,) N."""
    f = u.T @ dtau
    if cable is None:
        return f
    idx = [cable] if isinstance(cable, int | np.integer) else list(cable)
    return f - u[idx].T @ dtau[idx]


def end_force(u: np.ndarray, dtau: np.ndarray, cable: int | Sequence[int]) -> np.ndarray:
    """The force the end of a collision is judged on: eq. (17), plus the collided cable's own
    shortfall under its desired tension. A hand can only add tension to the cable it bends;
    a cable carrying less than desired has been released (Strategy 2) or slackened, and
    eq. (17) alone would read that missing tension as a force on the platform: at a pose
    that needs the cable (a floor of 8.5 N, say), |f_eq| would never fall under 5 N."""
    idx = [cable] if isinstance(cable, int | np.integer) else list(cable)
    return equivalent_force(u, dtau, idx) + u[idx].T @ np.minimum(dtau[idx], 0.0)


def severity(f_eq_norm: float, severe_force: float) -> str:
    return "severe" if f_eq_norm > severe_force else "minor"
