"""Collision detection, eqs. (8)-(10): dtau = tau_m - tau_d; a collision when some
dtau_i exceeds the threshold T_h (5 N). No filtering (the paper's choice at 1 kHz)."""

from __future__ import annotations

import numpy as np


def tension_error(tau_m: np.ndarray, tau_d: np.ndarray) -> np.ndarray:
    """Eq. (8): dtau = tau_m - tau_d, (m,) N."""
    return tau_m - tau_d


def detect(dtau: np.ndarray, threshold: float) -> bool:
    """Eqs. (9)-(10): True when some dtau_i (N) exceeds the threshold T_h (N)."""
    return bool(np.any(dtau > threshold))
