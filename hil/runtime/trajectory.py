"""Trajectories: the experimental one of Section I-C (phases of fifth-order polynomials with zero velocity and
acceleration at every boundary, in position and in the roll-pitch-yaw angles (see hil.pose), from waypoints and
durations in the config), and one sampled in a file (`SampledTrajectory`: a cubic spline through the samples, at
rest at both ends). Both are called the same way: trajectory(t, rate, rate_dot) -> Desired."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hil.config import Trajectory as TrajectoryConfig
from hil.runtime import control_kernel as kernel
from hil.runtime.pose import angular_velocity_acceleration, rotation


@dataclass(slots=True)
class Desired:
    """The desired platform motion at one instant (base frame)."""

    position: np.ndarray
    angles: np.ndarray
    rot: np.ndarray
    velocity: np.ndarray
    omega: np.ndarray
    accel: np.ndarray
    omega_dot: np.ndarray


def quintic(s: float) -> tuple[float, float, float]:
    """10s^3 - 15s^4 + 6s^5 and its first two derivatives in s, for s in [0, 1]."""
    s2 = s * s
    return s2 * s * (10 - 15 * s + 6 * s2), 30 * s2 * (1 - s) ** 2, 60 * s * (1 - s) * (1 - 2 * s)


@dataclass(frozen=True)
class QuinticTrajectory:
    poses: np.ndarray       # (n+1, 6): x, y, z (m), roll, pitch, yaw (rad)
    starts: np.ndarray      # (n+1,): phase start times, last = total duration

    @classmethod
    def from_config(cls, cfg: TrajectoryConfig) -> QuinticTrajectory:
        poses = np.array([[*w.position, *np.radians(w.orientation_deg)] for w in cfg.waypoints])
        return cls(poses, np.concatenate(([0.0], np.cumsum(cfg.durations))))

    @property
    def duration(self) -> float:
        return float(self.starts[-1])

    def coordinates(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pose coordinates (6,) and their first two time derivatives; held at the ends."""
        if t <= 0.0 or t >= self.duration:
            pose = self.poses[0] if t <= 0.0 else self.poses[-1]
            return pose.copy(), np.zeros(6), np.zeros(6)
        k = min(int(np.searchsorted(self.starts, t, side="right")) - 1, len(self.starts) - 2)
        span = self.starts[k + 1] - self.starts[k]
        s, ds, dds = quintic((t - self.starts[k]) / span)
        delta = self.poses[k + 1] - self.poses[k]
        return self.poses[k] + s * delta, (ds / span) * delta, (dds / span**2) * delta

    def __call__(self, t: float, rate: float = 1.0, rate_dot: float = 0.0, compiled: bool = True) -> Desired:
        """The desired motion at trajectory time t (s), travelled at d(t)/d(wall) = rate (time scaling:
        dx/dt = x' rate, d2x/dt2 = x'' rate^2 + x' rate_dot). compiled: hil.runtime.control_kernel's
        arithmetic; False: the numpy functions it stands for (the reference)."""
        if compiled:
            x, dx, ddx = np.empty(6), np.empty(6), np.empty(6)
            kernel.quintic_coordinates(self.poses, self.starts, float(t), x, dx, ddx)
            if rate != 1.0 or rate_dot != 0.0:
                kernel.time_scaled(dx, ddx, float(rate), float(rate_dot))
            rot, omega, omega_dot = np.empty((3, 3)), np.empty(3), np.empty(3)
            kernel.rotation_into(x[3], x[4], x[5], rot)
            kernel.angular_rates(x[3:], dx[3:], ddx[3:], omega, omega_dot)
            return Desired(x[:3], x[3:], rot, dx[:3], omega, ddx[:3], omega_dot)
        return desired_from(*self.coordinates(t), rate, rate_dot)


def desired_from(x: np.ndarray, dx: np.ndarray, ddx: np.ndarray, rate: float = 1.0, rate_dot: float = 0.0) -> Desired:
    """The desired motion from pose coordinates (6,) and their derivatives in trajectory time, time-scaled."""
    if rate != 1.0 or rate_dot != 0.0:
        dx, ddx = dx * rate, ddx * rate * rate + dx * rate_dot
    omega, omega_dot = angular_velocity_acceleration(x[3:], dx[3:], ddx[3:])
    return Desired(x[:3], x[3:], rotation(x[3:]), dx[:3], omega, ddx[:3], omega_dot)


@dataclass(frozen=True)
class SampledTrajectory:
    """Pose samples (times (n,) s from 0, increasing; poses (n, 6): x, y, z m, roll, pitch, yaw rad) joined by a
    cubic spline per coordinate with zero velocity at both ends (scipy's "clamped"): continuous velocities and
    accelerations for the IDM. `coeffs` (4, n-1, 6) are its polynomial pieces, highest power first."""

    times: np.ndarray
    coeffs: np.ndarray

    @classmethod
    def from_samples(cls, times: np.ndarray, poses: np.ndarray) -> SampledTrajectory:
        from scipy.interpolate import CubicSpline

        spline = CubicSpline(times, poses, axis=0, bc_type="clamped")
        return cls(np.asarray(times, float), np.ascontiguousarray(spline.c))

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def coordinates(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pose coordinates (6,) and their first two time derivatives; held at the ends."""
        c = self.coeffs
        if t <= 0.0 or t >= self.duration:
            k, h = (0, 0.0) if t <= 0.0 else (c.shape[1] - 1, float(self.times[-1] - self.times[-2]))
            x = ((c[0, k] * h + c[1, k]) * h + c[2, k]) * h + c[3, k]
            return x, np.zeros(6), np.zeros(6)
        k = min(int(np.searchsorted(self.times, t, side="right")) - 1, c.shape[1] - 1)
        h = t - float(self.times[k])
        a, b, d, e = c[0, k], c[1, k], c[2, k], c[3, k]
        return ((a * h + b) * h + d) * h + e, (3 * a * h + 2 * b) * h + d, 6 * a * h + 2 * b

    def __call__(self, t: float, rate: float = 1.0, rate_dot: float = 0.0, compiled: bool = True) -> Desired:
        """The desired motion at trajectory time t (s), as QuinticTrajectory's (`compiled` is moot here)."""
        return desired_from(*self.coordinates(t), rate, rate_dot)
