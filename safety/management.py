"""Collision management (Section V) and recovery (Section VI) as pure functions of time since the strategy started.

Times in s, tensions in N, lengths in m, drum offsets in rad (<= 0: cable paid out), cables 0-based.
s(t): a smooth (quintic) fall from 1 to 0 over a duration, zero slope at both ends.

Strategy 1: tau_max_c = tau_min + (v_col - tau_min) s(t) over the management duration (v_col: the
desired tension at detection, docs/decisions.md point 8), and Gamma_c scaled by s(t) to zero.
Strategy 2: Strategy 1's tension reduction, plus the release of eq. (19), l_c = alpha tau_m,c l_u / ES,
as a drum offset -l_c / r_d paid out no faster than release_speed, the cable's joint loop kept
(point 3), applied again while the cable still carries more than its gate + T_h, up to release_max
(the ratchet, point 9; the gate: `release_floor`).
Recovery: the released length wound back first, then tau_max and the Gamma_c scale (point 11).
"""

from __future__ import annotations

from dataclasses import dataclass


def quintic(s: float) -> tuple[float, float, float]:
    """10s^3 - 15s^4 + 6s^5 and its first two derivatives in s, for s in [0, 1] (the ramps' shape)."""
    s2 = s * s
    return s2 * s * (10 - 15 * s + 6 * s2), 30 * s2 * (1 - s) ** 2, 60 * s * (1 - s) * (1 - 2 * s)



def s_curve(t: float, duration: float) -> tuple[float, float]:
    """s(t) from 1 to 0 over [0, duration] and its time derivative."""
    if t <= 0.0:
        return 1.0, 0.0
    if t >= duration:
        return 0.0, 0.0
    q, dq, _ = quintic(t / duration)
    return 1.0 - q, -dq / duration


def release_length(alpha: float, tau_m_c: float, l_u: float, es: float) -> float:
    """Eq. (19)."""
    return alpha * max(tau_m_c, 0.0) * l_u / es


@dataclass(frozen=True)
class CableAction:
    """What management asks for one cable: its tau_max, Gamma_c scale and drum offset (with rate)."""

    tau_max: float
    gamma_scale: float
    q_offset: float
    q_offset_rate: float


def strategy1_action(t: float, v_col: float, tau_min: float, management_s: float) -> CableAction:
    """Strategy 1 on the collided cable, t seconds after it started."""
    s, _ = s_curve(t, management_s)
    return CableAction(tau_min + (max(v_col, tau_min) - tau_min) * s, s, 0.0, 0.0)


def release_floor(least: dict[int, float], cable: int, tau_d_c: float) -> float:
    """The tension under which the collided cable is not released further: the least the pose
    allows it ({cable: N}, the controller's report) once known, the desired tension before (the first tick)."""
    return least.get(cable, tau_d_c)


def next_release(current: float, applied: float, tau_c: float, loaded: float, alpha: float, l_u: float,
                 es: float, release_max: float) -> float:
    """Strategy 2's release target (m). While a release is still being applied, it stands; once
    applied, a cable still loaded above `loaded` gets eq. (19) again on top; never over release_max."""
    if applied < current - 1e-6 or tau_c <= loaded:
        return current
    return min(current + release_length(alpha, tau_c, l_u, es), release_max)


def recovery_action(t: float, start: CableAction, nominal_tau_max: float, recovery_s: float) -> CableAction:
    """From the action at the end of the collision back to nominal: the release wound back
    over the first half, then tau_max and the Gamma_c scale over the second."""
    half = 0.5 * recovery_s
    r, dr = s_curve(t, half)
    s, _ = s_curve(t - half, half)
    tau_max = nominal_tau_max + (min(start.tau_max, nominal_tau_max) - nominal_tau_max) * s
    return CableAction(tau_max, 1.0 + (start.gamma_scale - 1.0) * s, start.q_offset * r, start.q_offset * dr)
