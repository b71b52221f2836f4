"""The CDPR model: inverse geometric elasto-static model (IGEM) with swivel
pulleys and elastic cables, the wrench matrix, and the inverse dynamic model.

Sign convention (the paper's): u_i is the unit vector from the exit point E_i
on pulley i toward the platform anchor B_i; W = [u_i ; (R b_i) x u_i] (6 x m).
The cables pull the platform with the wrench -W tau, so the tension
distribution solves W tau = -w_ext (eq. 6), and W^T = d(lengths)/d[p; theta].

Pulley: cable i comes up along the swivel axis z_i, meets the pulley at the
swivel point D_i (on the axis), wraps over a pulley of radius r whose plane
contains z_i and the target point, and leaves it at the exit point E_i,
tangent toward the target. Its length from the drum is
    post_length + r * wrapped_angle + |E_i - target|.
Elasticity: length = l_u (1 + tau / ES), l_u the unstretched length.
Drum: l_u = l_ref - r_d q, q positive winds cable in.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from hil.config import Config
from hil.runtime.igem_kernel import igem_into
from hil.runtime.pose import cross, rotation

HOMING_TENSION = 20.0  # N: cable tension at which the encoders are zeroed (a convention)


@dataclass(frozen=True)
class CableRobot:
    """The arrays of one robot, from its config (nominal or true parameters)."""

    swivel_points: np.ndarray     # D_i, (m, 3)
    swivel_axes: np.ndarray       # z_i, (m, 3)
    pulley_radius: np.ndarray     # (m,)
    post_length: np.ndarray       # (m,)
    anchors: np.ndarray           # B_i in the platform frame, (m, 3)
    drum_radius: np.ndarray       # (m,)
    winch_inertia: np.ndarray     # (m,)
    friction_coulomb: np.ndarray  # (m,)
    friction_viscous: np.ndarray  # (m,)
    torque_max: np.ndarray        # (m,)
    stiffness: np.ndarray         # ES, (m,)
    mass: float
    inertia_body: np.ndarray      # (3, 3), platform frame
    gravity: float
    tau_min: np.ndarray
    tau_max: np.ndarray
    l_ref: np.ndarray             # unstretched length at q = 0 (encoder zero), (m,)


@dataclass(slots=True)
class Geometry:
    anchors: np.ndarray    # B_i, base frame (m, 3)
    exits: np.ndarray      # E_i (m, 3)
    u: np.ndarray          # unit vectors E_i -> B_i, (m, 3)
    free: np.ndarray       # |B_i - E_i| (m,)
    length: np.ndarray     # post + arc + free (m,)
    w: np.ndarray          # wrench matrix (6, m)


def pulley_exit(
    swivel_points: np.ndarray, axes: np.ndarray, radius: np.ndarray, targets: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Exit points, unit vectors toward the targets, free lengths and wrapped arc lengths."""
    v = targets - swivel_points
    xs = v - np.sum(v * axes, axis=1, keepdims=True) * axes
    xs /= np.linalg.norm(xs, axis=1, keepdims=True)
    centres = swivel_points + radius[:, None] * xs
    ct = targets - centres
    a = np.sum(ct * xs, axis=1)
    h = np.sum(ct * axes, axis=1)
    d = np.hypot(a, h)
    free = np.sqrt(np.maximum(d * d - radius * radius, 0.0))
    theta = np.arctan2(h, a) + np.arccos(np.clip(radius / d, -1.0, 1.0))
    exits = centres + radius[:, None] * (np.cos(theta)[:, None] * xs + np.sin(theta)[:, None] * axes)
    u = (targets - exits) / free[:, None]
    return exits, u, free, radius * (np.pi - theta)


def wrench_matrix(u: np.ndarray, lever: np.ndarray) -> np.ndarray:
    """W (6 x m) from unit vectors (m,3) and the anchors relative to the platform origin (m,3)."""
    return np.vstack((u.T, cross(lever, u).T))


def igem(robot: CableRobot, position: np.ndarray, rot: np.ndarray) -> Geometry:
    """The IGEM at a pose (compiled: the same formulas as `igem_reference`, checked by the tests)."""
    n = len(robot.l_ref)
    anchors, exits, u = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    free, length, w = np.empty(n), np.empty(n), np.empty((6, n))
    igem_into(robot.swivel_points, robot.swivel_axes, robot.pulley_radius, robot.post_length, robot.anchors,
              position, rot, anchors, exits, u, free, length, w)
    return Geometry(anchors, exits, u, free, length, w)


def igem_reference(robot: CableRobot, position: np.ndarray, rot: np.ndarray) -> Geometry:
    """The IGEM in numpy, vectorised over the cables: the reference for the compiled one."""
    lever = robot.anchors @ rot.T
    anchors = position + lever
    exits, u, free, arc = pulley_exit(robot.swivel_points, robot.swivel_axes, robot.pulley_radius, anchors)
    return Geometry(anchors, exits, u, free, robot.post_length + arc + free, wrench_matrix(u, lever))


def unstretched_length(length: np.ndarray, tension: np.ndarray, stiffness: np.ndarray) -> np.ndarray:
    return length / (1.0 + tension / stiffness)


def drum_angle(robot: CableRobot, l_u: np.ndarray) -> np.ndarray:
    return (robot.l_ref - l_u) / robot.drum_radius


def unstretched_from_angle(robot: CableRobot, q: np.ndarray) -> np.ndarray:
    return robot.l_ref - robot.drum_radius * q


def inverse_dynamics(
    robot: CableRobot,
    rot: np.ndarray,
    accel: np.ndarray,
    omega: np.ndarray,
    omega_dot: np.ndarray,
    w_e: np.ndarray | None = None,
) -> np.ndarray:
    """w_ext of eq. (4): I_p dv + C v - w_e - w_g, with the centre of mass at the platform origin."""
    inertia = rot @ robot.inertia_body @ rot.T
    w = np.empty(6)
    w[:3] = robot.mass * accel
    w[2] += robot.mass * robot.gravity          # - w_g, gravity along -z
    w[3:] = inertia @ omega_dot + cross(omega, inertia @ omega)
    if w_e is not None:
        w -= w_e
    return w


def calibrate_swivel_points(
    exit_points: np.ndarray, axes: np.ndarray, radius: np.ndarray, anchors0: np.ndarray, iterations: int = 50
) -> np.ndarray:
    """Swivel points D_i such that the pulley's exit point at the initial pose is the public A_i."""
    d = exit_points.copy()
    for _ in range(iterations):
        exits, *_ = pulley_exit(d, axes, radius, anchors0)
        err = exit_points - exits
        d += err
        if np.abs(err).max() < 1e-12:
            break
    return d


def build_robot(
    cfg: Config,
    *,
    pulley_radius: float | None = None,
    mass_factor: float = 1.0,
    stiffness_factor: float = 1.0,
    friction_factor: float = 1.0,
) -> CableRobot:
    """The robot of a config. The factors make the plant's 'true' robot; both share
    one encoder zero (l_ref), set by the homing convention below."""
    r, m = cfg.robot, cfg.n_cables
    ones = np.ones(m)
    exits = np.array([r.exit_points[i] for i in range(1, m + 1)])
    anchors = np.array([r.platform_anchors[i] for i in range(1, m + 1)])
    axes = np.tile(np.array(cfg.pulleys.swivel_axis), (m, 1))
    radius = ones * (cfg.pulleys.radius if pulley_radius is None else pulley_radius)
    p0 = np.array(r.initial_pose.position)
    r0 = rotation(np.radians(r.initial_pose.orientation_deg))
    swivel = calibrate_swivel_points(exits, axes, radius, p0 + anchors @ r0.T) if radius.any() else exits
    w = cfg.winch
    robot = CableRobot(
        swivel_points=swivel,
        swivel_axes=axes,
        pulley_radius=radius,
        post_length=ones * cfg.pulleys.post_length,
        anchors=anchors,
        drum_radius=ones * w.drum_radius,
        winch_inertia=ones * w.inertia,
        friction_coulomb=ones * w.friction_coulomb * friction_factor,
        friction_viscous=ones * w.friction_viscous * friction_factor,
        torque_max=ones * w.torque_max,
        stiffness=ones * cfg.cable.axial_stiffness * stiffness_factor,
        mass=r.payload_mass * mass_factor,
        inertia_body=np.diag(r.platform_inertia_diag) * mass_factor,
        gravity=r.gravity,
        tau_min=ones * cfg.tension.min,
        tau_max=ones * cfg.tension.max,
        l_ref=np.zeros(m),
    )
    # Encoder zero: the homing pose is the initial pose with every cable at HOMING_TENSION,
    # computed with the nominal ES so that supervisor and plant share one encoder reference.
    geo = igem(robot, p0, r0)
    l_ref = unstretched_length(geo.length, HOMING_TENSION * ones, ones * cfg.cable.axial_stiffness)
    return replace(robot, l_ref=l_ref)
