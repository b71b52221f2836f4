"""Joint control of eqs. (1)-(3) and (7).

With e = q_d - q the closed loop e'' + Kd e' + Kp e + Ki int(e) = 0 (eq. 1)
asks for q'' = q_d'' + Kd (q_d' - q') + Kp (q_d - q) + Ki int(q_d - q): the stable
form of eq. (2) (docs/decisions.md, point 1). Gamma_c = I_m q'' + f_s sign(q_d') + f_v q_d'
(eq. 3) and Gamma_mg = sat(r_d tau_d + scale * Gamma_c) (eq. 7), with a per-cable
scale that the safety pipeline lowers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PidGains:
    kp: float
    ki: float
    kd: float

    @classmethod
    def triple_pole(cls, bandwidth: float) -> PidGains:
        """Gains placing the three closed-loop poles of eq. (1) at -bandwidth."""
        w = bandwidth
        return cls(kp=3 * w * w, ki=w**3, kd=3 * w)


@dataclass(frozen=True)
class JointState:
    integral: np.ndarray      # int(q_d - q) dt
    q_prev: np.ndarray        # last measured angle
    velocity: np.ndarray      # filtered dq/dt
    started: bool = False

    @classmethod
    def zeros(cls, n: int) -> JointState:
        return cls(np.zeros(n), np.zeros(n), np.zeros(n))


def estimate_velocity(state: JointState, q: np.ndarray, dt: float, alpha: float) -> np.ndarray:
    """First-order low-pass of the encoder difference; alpha = dt / (dt + 1/(2 pi fc))."""
    if not state.started:
        return np.zeros_like(q)
    return state.velocity + alpha * ((q - state.q_prev) / dt - state.velocity)


def pid_step(
    state: JointState,
    gains: PidGains,
    inertia: np.ndarray,
    f_s: np.ndarray,
    f_v: np.ndarray,
    q_d: np.ndarray,
    qd_d: np.ndarray,
    qdd_d: np.ndarray,
    q: np.ndarray,
    dt: float,
    alpha: float,
    integral_limit: float,
    hold_integral: np.ndarray | None = None,
) -> tuple[np.ndarray, JointState]:
    """Gamma_c of eq. (3) and the next state. `hold_integral` (bool per cable) freezes the
    integral; the controller sets it where the safety pipeline scales the loop down."""
    velocity = estimate_velocity(state, q, dt, alpha)
    e = q_d - q
    step = e * dt if hold_integral is None else np.where(hold_integral, 0.0, e * dt)
    integral = np.clip(state.integral + step, -integral_limit, integral_limit)
    accel = qdd_d + gains.kd * (qd_d - velocity) + gains.kp * e + gains.ki * integral
    gamma_c = inertia * accel + f_s * np.sign(qd_d) + f_v * qd_d
    return gamma_c, JointState(integral, q.copy(), velocity, True)


def motor_command(
    drum_radius: np.ndarray, tau_d: np.ndarray, gamma_c: np.ndarray, scale: np.ndarray, torque_max: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Gamma_mg = sat(r_d tau_d + scale Gamma_c) of eq. (7), and which cables saturated.
    A command that is not a number (a NaN or an infinity that reached the arithmetic) becomes 0:
    a non-backdrivable winch holds its drum at zero torque, the safest command there is."""
    raw = drum_radius * tau_d + scale * gamma_c
    out = np.clip(np.where(np.isnan(raw), 0.0, raw), -torque_max, torque_max)
    return out, out != raw
