"""What the safety pipeline asks of the controller for the next tick (docs/decisions.md, point 5)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Action:
    """Per-cable arrays of shape (m,), 0-based; taken by the controller on the tick after the one that made it."""

    tau_max: np.ndarray                                   # per-cable upper bound of the QP (N)
    gamma_c_scale: np.ndarray                             # per-cable factor on Gamma_c (0..1)
    q_offset: np.ndarray                                  # added to q_d (rad), release
    q_offset_rate: np.ndarray                             # its time derivative (rad/s)
    time_scale: float = 1.0                               # target rate of the trajectory's time (0: hold)

    @classmethod
    def nominal(cls, tau_max: np.ndarray) -> Action:
        """No safety action: the bounds tau_max (m,) N, the corrector at full scale, no offset."""
        return cls(tau_max=tau_max.copy(), gamma_c_scale=np.ones_like(tau_max), q_offset=np.zeros_like(tau_max),
                   q_offset_rate=np.zeros_like(tau_max))
