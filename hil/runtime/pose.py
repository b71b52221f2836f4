"""The pose convention, stated once.

A pose is a position p (m, base frame) and the fixed-axis roll-pitch-yaw angles
(a, b, c) (rad): R = Rz(c) @ Ry(b) @ Rx(a) maps platform-frame vectors to the
base frame. Twists are [dp/dt, omega] with omega the angular velocity in the
base frame; wrenches are [force, moment about the platform origin], base frame.
"""

from __future__ import annotations

import math

import numpy as np


def rotation(angles: np.ndarray) -> np.ndarray:
    a, b, c = angles
    ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    return np.array(
        [
            [cc * cb, cc * sb * sa - sc * ca, cc * sb * ca + sc * sa],
            [sc * cb, sc * sb * sa + cc * ca, sc * sb * ca - cc * sa],
            [-sb, cb * sa, cb * ca],
        ]
    )


def rate_matrix(angles: np.ndarray) -> np.ndarray:
    """E(angles) such that omega = E @ d(angles)/dt."""
    _, b, c = angles
    cb, sb, cc, sc = np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    return np.array([[cb * cc, -sc, 0.0], [cb * sc, cc, 0.0], [-sb, 0.0, 1.0]])


def angular_velocity_acceleration(
    angles: np.ndarray, rates: np.ndarray, accels: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """omega and d(omega)/dt from the angles and their first two derivatives."""
    _, b, c = angles
    _, db, dc = rates
    cb, sb, cc, sc = np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    e = rate_matrix(angles)
    de = np.array(
        [
            [-sb * cc * db - cb * sc * dc, -cc * dc, 0.0],
            [-sb * sc * db + cb * cc * dc, -sc * dc, 0.0],
            [-cb * db, 0.0, 0.0],
        ]
    )
    return e @ rates, e @ accels + de @ rates


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b along the last axis; np.cross's axis handling costs more than the product for 3-vectors."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=-1)


def skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def rotate_by(r: np.ndarray, omega_dt: np.ndarray) -> np.ndarray:
    """R advanced by a base-frame rotation vector (Rodrigues), re-orthonormalised."""
    angle = float(np.linalg.norm(omega_dt))
    if angle < 1e-12:
        return r
    k = skew(omega_dt / angle)
    step = np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)
    r = step @ r
    return 1.5 * r - 0.5 * (r @ r.T) @ r      # one Newton step of the polar decomposition: stays orthonormal


def angles_of(r: np.ndarray) -> np.ndarray:
    """Inverse of `rotation` (away from pitch = +-90 deg), (3,) rad."""
    return np.array(angle_values(r))


def angle_values(r: np.ndarray) -> tuple[float, float, float]:
    """angles_of as three floats (roll, pitch, yaw), rad."""
    r0, r1, r2 = r.tolist()           # plain floats: cheaper than five numpy scalar reads, the same numbers
    return math.atan2(r2[1], r2[2]), -math.asin(min(max(r2[0], -1.0), 1.0)), math.atan2(r1[0], r0[0])


def quaternions_xyzw(angles: np.ndarray) -> np.ndarray:
    """Unit quaternions (x, y, z, w) of R = Rz(c) Ry(b) Rx(a), for rows of angles (n, 3)."""
    h = 0.5 * np.asarray(angles, float)
    ca, sa = np.cos(h[:, 0]), np.sin(h[:, 0])
    cb, sb = np.cos(h[:, 1]), np.sin(h[:, 1])
    cc, sc = np.cos(h[:, 2]), np.sin(h[:, 2])
    # q = qz(c) * qy(b) * qx(a)
    return np.stack([cc * cb * sa - sc * sb * ca,
                     cc * sb * ca + sc * cb * sa,
                     sc * cb * ca - cc * sb * sa,
                     cc * cb * ca + sc * sb * sa], axis=1)


def wrapped(a: np.ndarray) -> np.ndarray:
    """Angles (rad) wrapped into (-pi, pi]; any shape."""
    return np.angle(np.exp(1j * np.asarray(a)))
