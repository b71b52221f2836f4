"""Collision classification, eq. (17): the equivalent force on the platform without the
collided cable's terms; severe above a level (10 N), minor below."""

from __future__ import annotations

import numpy as np


def equivalent_force(u: np.ndarray, dtau: np.ndarray, cable: int | None = None) -> np.ndarray:
    """f_eq = U_d dtau, or sum_{j != c} u_jd dtau_j when cable c collided; u (8, 3)."""
    f = u.T @ dtau
    return f if cable is None else f - u[cable] * dtau[cable]


def severity(f_eq_norm: float, severe_force: float) -> str:
    return "severe" if f_eq_norm > severe_force else "minor"
