"""The emulated CRAFT: the truth on the far side of the bus.

It never shares state with the supervisor: it takes motor torques and gives
encoder angles and dynamometer tensions (through drivers.plant_side over CAN).
Its robot is built with the config's mismatch factors (mass, ES, friction), it
carries the unmodelled communication cable, and the emulated hand presses the
cables as the scenario says. Time advances only through `advance` (one tick,
in `substeps` semi-implicit Euler steps).

- Platform: 6-DOF rigid body (mass, inertia, gravity), centre of mass at the origin.
- Cables: elastic and unilateral, tau = ES (L - l_u)/l_u + ES c_d d/dt[(L - l_u)/l_u],
  never negative (a slack cable pulls nothing), through the swivel pulleys.
- Winches: I_m q'' = Gamma - (load and friction), load r_d tau. Winding in, the
  gearbox loses (1/eta - 1) of the load; paying out, a non-backdrivable gear lets
  the load drive nothing (self-locking limit, back efficiency 0), so tension alone
  never turns the drum: only motor torque does.
- Hand: a compliant hand (stiffness, damping) pressing cable c at a point. The
  cable bends around the contact point C (two straight segments, one tension);
  C sits where the hand force balances the cable's pull, solved every substep.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .config import Config
from .model import CableRobot, build_robot, igem, pulley_exit, unstretched_length
from .pose import rotate_by, rotation
from .scenario import Collision, Scenario
from .trajectory import quintic


@dataclass
class PlantState:
    t: float
    position: np.ndarray
    rot: np.ndarray
    velocity: np.ndarray
    omega: np.ndarray
    q: np.ndarray
    qd: np.ndarray


@dataclass
class Contact:
    """The hand on one cable: where it started and where it is."""

    collision: Collision
    origin: np.ndarray | None = None     # P0, contact point on the straight cable at onset
    direction: np.ndarray | None = None  # unit push direction
    x: float = 0.0                       # contact point C = origin + x * direction
    force: float = 0.0                   # true contact force (N), plant only

    def depth(self, t: float) -> tuple[float, float]:
        """Hand rest indentation and its rate: quintic press, hold, quintic release."""
        c = self.collision
        tau = t - c.start
        if tau <= 0.0 or tau >= c.ramp + c.hold + c.release:
            return 0.0, 0.0
        if tau < c.ramp:
            s, ds, _ = quintic(tau / c.ramp)
            return c.depth * s, c.depth * ds / c.ramp
        if tau < c.ramp + c.hold:
            return c.depth, 0.0
        s, ds, _ = quintic((tau - c.ramp - c.hold) / c.release)
        return c.depth * (1.0 - s), -c.depth * ds / c.release


@dataclass
class Truth:
    """What only the plant knows, per tick."""

    tension: np.ndarray = field(default_factory=lambda: np.zeros(8))
    contact_force: float = 0.0
    contact_cable: int = 0           # 1..8, 0 for none
    contact_point: np.ndarray | None = None


def auto_direction(u: np.ndarray) -> np.ndarray:
    """Horizontal, across the cable: the way a person brushes a cable sideways."""
    d = np.cross(u, [0.0, 0.0, 1.0])
    n = np.linalg.norm(d)
    return d / n if n > 1e-9 else np.array([1.0, 0.0, 0.0])


def _norm(v: np.ndarray) -> float:
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


class Plant:
    def __init__(self, cfg: Config, scenario: Scenario, seed: int | None = None):
        pc = cfg.plant
        self.cfg = cfg
        self.robot: CableRobot = build_robot(
            cfg, mass_factor=pc.mass_factor, stiffness_factor=pc.stiffness_factor, friction_factor=pc.friction_factor
        )
        self.dt = cfg.period
        self.h = self.dt / pc.substeps
        self.substeps = pc.substeps
        self.eta = pc.gear_efficiency
        self.eta_back = 0.0 if pc.non_backdrivable else pc.gear_efficiency
        self.damping_time = pc.cable_damping
        self.hang_point = np.array(pc.comm_cable.hang_point)
        self.comm_weight = pc.comm_cable.mass_per_length * cfg.robot.gravity
        self.hand_k, self.hand_c = pc.hand.stiffness, pc.hand.damping
        self.rng = np.random.default_rng(scenario.seed if seed is None else seed)
        self.noise = pc.tension_noise
        self.tension_range = pc.tension_range
        self.counts_per_rad = pc.encoder_counts_per_rev / (2 * np.pi)
        self.contacts = [Contact(c) for c in sorted(scenario.collisions, key=lambda c: c.start)]
        self.torque = np.zeros(8)
        self.truth = Truth()
        self.inertia_body = self.robot.inertia_body
        self.state = self._equilibrium_start()
        self._tension(self.state)

    # -- set-up ---------------------------------------------------------------------

    def _equilibrium_start(self) -> PlantState:
        """Homed at the initial pose, at rest, drums set so that the true robot is in
        static equilibrium there with its minimum-norm tension distribution."""
        r = self.cfg.robot
        p0 = np.array(r.initial_pose.position)
        rot0 = rotation(np.radians(r.initial_pose.orientation_deg))
        geo = igem(self.robot, p0, rot0)
        w_ext = np.zeros(6)
        w_ext[2] = self.robot.mass * self.robot.gravity + self.comm_weight * _norm(self.hang_point - p0)
        tau = -np.linalg.pinv(geo.w) @ w_ext
        l_u = unstretched_length(geo.length, tau, self.robot.stiffness)
        q0 = (self.robot.l_ref - l_u) / self.robot.drum_radius
        return PlantState(0.0, p0, rot0, np.zeros(3), np.zeros(3), q0, np.zeros(8))

    # -- one substep ----------------------------------------------------------------

    def _active_contact(self, t: float) -> Contact | None:
        for c in self.contacts:
            if c.collision.start <= t < c.collision.end:
                return c
        return None

    def _tension(self, s: PlantState) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cable tensions, the unit vectors along which they pull the anchors, and the levers."""
        rob = self.robot
        lever = rob.anchors @ s.rot.T
        anchors = s.position + lever
        targets = anchors.copy()
        contact = self._active_contact(s.t)
        bend = None
        if contact is not None:
            bend = self._contact_point(contact, s, anchors)
            if bend is not None:
                targets[contact.collision.cable - 1] = bend
        _exits, u, free, arc = pulley_exit(rob.swivel_points, rob.swivel_axes, rob.pulley_radius, targets)
        length = rob.post_length + arc + free
        pull = -u                                # from the anchor toward the pulley
        anchor_vel = s.velocity + np.cross(s.omega, lever)
        l_dot = np.sum(u * anchor_vel, axis=1)
        if bend is not None:
            i = contact.collision.cable - 1
            seg = anchors[i] - bend
            seg_len = _norm(seg)
            length[i] += seg_len
            pull[i] = -seg / seg_len
            l_dot[i] = -pull[i] @ anchor_vel[i]
        l_u = rob.l_ref - rob.drum_radius * s.q
        strain = (length - l_u) / l_u
        strain_rate = (l_dot + rob.drum_radius * s.qd) / l_u
        tau = rob.stiffness * (strain + self.damping_time * strain_rate)
        tau = np.where(strain > 0.0, np.maximum(tau, 0.0), 0.0)
        self.truth.tension = tau
        if bend is None:
            self.truth.contact_force, self.truth.contact_cable, self.truth.contact_point = 0.0, 0, None
        return tau, pull, lever

    def _contact_point(self, contact: Contact, s: PlantState, anchors: np.ndarray) -> np.ndarray | None:
        """Where the hand holds the cable, or None if the hand does not touch it.

        Along the push direction d, the hand rest point is origin + delta d. The contact
        point C = origin + x d balances k (delta - x) + c (delta' - x') (the hand) against
        tau(x) (e1 + e2).d (the two cable segments pulling C back); both sides are monotone
        in x, so a bracketed secant (Illinois) search on [x_free, delta] finds it.
        """
        rob = self.robot
        i = contact.collision.cable - 1
        anchor = anchors[i]
        swivel, axis, radius = rob.swivel_points[i : i + 1], rob.swivel_axes[i : i + 1], rob.pulley_radius[i : i + 1]
        if contact.origin is None:                 # onset: the hand meets the straight cable
            exit_pt, u, free, _ = pulley_exit(swivel, axis, radius, anchor[None])
            contact.origin = exit_pt[0] + contact.collision.position * free[0] * u[0]
            d = contact.collision.direction
            contact.direction = auto_direction(u[0]) if d == "auto" else np.asarray(d, float) / _norm(np.asarray(d))
            contact.x = 0.0
        origin, d = contact.origin, contact.direction
        delta, delta_rate = contact.depth(s.t)
        # Where the straight cable crosses the push line now (the platform moves).
        exit_pt, u, _, _ = pulley_exit(swivel, axis, radius, anchor[None])
        exit_pt, u = exit_pt[0], u[0]
        rel = origin - exit_pt
        along = rel @ u
        x_free = -((rel - along * u) @ d)
        if delta <= x_free:
            contact.force, contact.x = 0.0, x_free
            return None
        # Exit point with the bend at the previous contact point (it moves by micrometres).
        bend_prev = origin + max(contact.x, x_free) * d
        exit_pt, _, _, arc = pulley_exit(swivel, axis, radius, bend_prev[None])
        exit_pt, arc0 = exit_pt[0], rob.post_length[i] + arc[0]
        l_u = rob.l_ref[i] - rob.drum_radius[i] * s.q[i]
        es = rob.stiffness[i]
        x_prev = contact.x
        k, c, h = self.hand_k, self.hand_c, self.h

        def residual(x: float) -> tuple[float, float]:
            p = origin + x * d
            e1, e2 = exit_pt - p, anchor - p
            n1, n2 = _norm(e1), _norm(e2)
            strain = (arc0 + n1 + n2 - l_u) / l_u
            tau = es * strain if strain > 0.0 else 0.0
            hand = k * (delta - x) + c * (delta_rate - (x - x_prev) / h)
            return hand + tau * ((e1 / n1 + e2 / n2) @ d), max(hand, 0.0)

        lo, hi = x_free, delta
        f_lo, _ = residual(lo)
        f_hi, _ = residual(hi)
        if f_hi >= 0.0:                             # cable slack: the hand reaches its rest point
            x = hi
        elif f_lo <= 0.0:
            x = lo
        else:
            side = 0
            x = lo
            for _ in range(40):
                x = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
                f, _ = residual(x)
                if abs(f) < 1e-6 or hi - lo < 1e-10:
                    break
                if f > 0.0:
                    lo, f_lo = x, f
                    if side == 1:
                        f_hi *= 0.5
                    side = 1
                else:
                    hi, f_hi = x, f
                    if side == -1:
                        f_lo *= 0.5
                    side = -1
        _, force = residual(x)
        contact.x, contact.force = x, force
        point = origin + x * d
        self.truth.contact_force, self.truth.contact_cable, self.truth.contact_point = force, i + 1, point
        return point

    def _substep(self, s: PlantState) -> None:
        rob, h = self.robot, self.h
        tau, pull, lever = self._tension(s)
        # Platform.
        forces = tau[:, None] * pull
        force = forces.sum(axis=0)
        force[2] -= rob.mass * rob.gravity + self.comm_weight * _norm(self.hang_point - s.position)
        moment = np.cross(lever, forces).sum(axis=0)
        inertia = s.rot @ self.inertia_body @ s.rot.T
        omega_dot = np.linalg.solve(inertia, moment - np.cross(s.omega, inertia @ s.omega))
        s.velocity += (h / rob.mass) * force
        s.omega += h * omega_dot
        s.position += h * s.velocity
        s.rot = rotate_by(s.rot, h * s.omega)
        # Winches.
        load = rob.drum_radius * tau
        drive_in = self.torque - load / self.eta - rob.friction_coulomb      # net torque if winding in
        drive_out = self.torque - self.eta_back * load + rob.friction_coulomb  # net torque if paying out
        qd = s.qd
        moving_in, moving_out = qd > 0.0, qd < 0.0
        at_rest = ~(moving_in | moving_out)
        net = np.where(moving_in | (at_rest & (drive_in > 0.0)), drive_in, 0.0)
        net = np.where(moving_out | (at_rest & (drive_out < 0.0)), drive_out, net)
        new_qd = (qd + h * net / rob.winch_inertia) / (1.0 + h * rob.friction_viscous / rob.winch_inertia)
        # Friction cannot reverse the motion within a step: it stops the drum.
        new_qd = np.where(qd * new_qd < 0.0, 0.0, new_qd)
        s.qd = new_qd
        s.q = s.q + h * new_qd
        s.t += h

    # -- the tick -------------------------------------------------------------------

    def advance(self, torque: np.ndarray) -> None:
        """Apply the motor torques for one tick."""
        self.torque = np.asarray(torque, float)
        for _ in range(self.substeps):
            self._substep(self.state)
        self.state.t = round(self.state.t / self.dt) * self.dt   # no drift of the clock
        self._tension(self.state)

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        """Encoder angles (quantised) and dynamometer tensions (noisy, within range)."""
        q = np.round(self.state.q * self.counts_per_rad) / self.counts_per_rad
        tau = self.truth.tension + self.noise * self.rng.standard_normal(8)
        return q, np.clip(tau, 0.0, self.tension_range)

    def energy(self) -> float:
        """Kinetic + gravity + elastic energy (for the integrator test; the comm cable excluded)."""
        s, rob = self.state, self.robot
        inertia = s.rot @ self.inertia_body @ s.rot.T
        kinetic = 0.5 * rob.mass * s.velocity @ s.velocity + 0.5 * s.omega @ inertia @ s.omega
        kinetic += 0.5 * np.sum(rob.winch_inertia * s.qd**2)
        geo = igem(rob, s.position, s.rot)
        l_u = rob.l_ref - rob.drum_radius * s.q
        stretch = np.maximum(geo.length - l_u, 0.0)
        elastic = np.sum(0.5 * rob.stiffness * stretch**2 / l_u)
        return float(kinetic + rob.mass * rob.gravity * s.position[2] + elastic)
