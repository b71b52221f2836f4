"""The emulated CRAFT: the truth on the far side of the bus.

It never shares state with the supervisor: it takes motor torques and gives
encoder angles and dynamometer tensions (through hil.drivers.endpoints.PlantEndpoint, over CAN).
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
- Hands: any number, one per cable at a time (several people at once), each a
  compliant hand (stiffness, damping) pressing its cable c at a point. The
  cable bends around the contact point C (two straight segments, one tension);
  C sits where the hand force balances the cable's pull, solved every substep:
  along the push direction d, C = origin + x d balances k (delta - x) + c (delta' - x')
  (the hand) against tau(x) (e1 + e2).d (the two segments pulling C back); both sides
  are monotone in x, so a bracketed secant (Illinois) search on [x_free, delta] finds it.
Not modelled: cables touching each other or the platform's body. Nothing here stops a
cable from passing through the platform, as it may once the platform has tumbled (an
unmanaged 15 cm press near the platform can tumble it, docs/paper-reproduction.md).
The inner loop is compiled (hil.plant.kernel).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hil.config import Config
from hil.plant import kernel
from hil.runtime.model import CableRobot, build_robot, igem, pulley_exit, unstretched_length
from hil.runtime.pose import rotation
from hil.runtime.trajectory import quintic
from hil.scenario import Collision, Scenario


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

    tension: np.ndarray              # (m,) N
    contact_force: float = 0.0       # the strongest hand's (N), 0 for none
    contact_cable: int = 0           # its cable, 1..m, 0 for none
    contact_point: np.ndarray | None = None
    contact_dir: np.ndarray | None = None   # the hand's push direction (unit)
    contact_forces: np.ndarray | None = None   # (m,) N: every cable's hand while it touches, NaN where none does


def auto_direction(u: np.ndarray) -> np.ndarray:
    """Horizontal, across the cable: the way a person brushes a cable sideways."""
    d = np.cross(u, [0.0, 0.0, 1.0])
    n = np.linalg.norm(d)
    return d / n if n > 1e-9 else np.array([1.0, 0.0, 0.0])


def pushed_direction(u: np.ndarray, around_deg: float) -> np.ndarray:
    """The push direction (unit) for a cable of unit direction u: auto_direction turned by around_deg about the
    cable, towards up (the side of +z in the plane normal to u) for positive angles."""
    across = auto_direction(u)
    up = np.cross(u, across)
    up = -up if up[2] < 0 else up
    a = math.radians(around_deg)
    return math.cos(a) * across + math.sin(a) * up / _norm(up)


def _norm(v: np.ndarray) -> float:
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


class Plant:
    def __init__(self, cfg: Config, scenario: Scenario):
        pc = cfg.plant
        self.cfg = cfg
        self.robot: CableRobot = build_robot(
            cfg, mass_factor=pc.mass_factor, stiffness_factor=pc.stiffness_factor, friction_factor=pc.friction_factor
        )
        m = cfg.n_cables
        self.dt = cfg.period
        self.h = self.dt / pc.substeps
        self.substeps = pc.substeps
        self.eta = pc.gear_efficiency
        self.eta_back = 0.0 if pc.non_backdrivable else pc.gear_efficiency
        self.damping_time = pc.cable_damping
        self.hang_point = np.array(pc.comm_cable.hang_point)
        self.comm_weight = pc.comm_cable.mass_per_length * cfg.robot.gravity
        self.hand_k, self.hand_c, self.hand_max_force = pc.hand.stiffness, pc.hand.damping, pc.hand.max_force
        self.scenario = scenario
        self.encoder_offsets = np.array(scenario.encoder_offsets if scenario.encoder_offsets else np.zeros(m), float)
        self.rng = np.random.default_rng(scenario.seed)
        self.noise = pc.tension_noise
        self.tension_range = pc.tension_range
        self.counts_per_rad = pc.encoder_counts_per_rev / (2 * np.pi)
        self.contacts = [Contact(c) for c in sorted(scenario.collisions, key=lambda c: c.start)]
        self.torque = np.zeros(m)
        self.truth = Truth(np.zeros(m), contact_forces=np.zeros(m))
        # The kernel's hand arguments, one slot per cable (kernel.evaluate), and its contact outputs.
        self._hand_on = np.zeros(m, np.bool_)
        self._origin, self._dvec = np.zeros((m, 3)), np.zeros((m, 3))
        self._delta, self._rate, self._x_prev, self._f_max = np.zeros(m), np.zeros(m), np.zeros(m), np.ones(m)
        self._touching, self._x, self._force, self._bend = np.zeros(m, np.bool_), np.zeros(m), np.zeros(m), \
            np.zeros((m, 3))
        self._no_hand, self._zero_m3, self._zero_m, self._one_m = np.zeros(m, np.bool_), np.zeros((m, 3)), \
            np.zeros(m), np.ones(m)
        self._no_forces = np.full(m, np.nan)   # the truth's forces with no hand (shared: never written)
        self.inertia_body = self.robot.inertia_body
        self.inertia_body_inv = np.linalg.inv(self.inertia_body)
        self._tau, self._pull, self._lever = np.zeros(m), np.zeros((m, 3)), np.zeros((m, 3))
        self.state = self._equilibrium_start()
        self._warm_up()
        self._tension(self.state)

    # -- set-up ---------------------------------------------------------------------

    def _equilibrium_start(self) -> PlantState:
        """At rest at the scenario's plant_start (default: the config's initial pose, where the encoders were
        homed), drums set so that the true robot is in static equilibrium there with its minimum-norm tension
        distribution."""
        start = self.scenario.plant_start or self.cfg.robot.initial_pose
        p0 = np.array(start.position)
        rot0 = rotation(np.radians(start.orientation_deg))
        geo = igem(self.robot, p0, rot0)
        w_ext = np.zeros(6)
        w_ext[2] = self.robot.mass * self.robot.gravity + self.comm_weight * _norm(self.hang_point - p0)
        tau = -np.linalg.pinv(geo.w) @ w_ext
        l_u = unstretched_length(geo.length, tau, self.robot.stiffness)
        q0 = (self.robot.l_ref - l_u) / self.robot.drum_radius
        return PlantState(0.0, p0, rot0, np.zeros(3), np.zeros(3), q0, np.zeros(len(q0)))

    def _warm_up(self) -> None:
        """Compile (or load from numba's cache) the kernel now, not on the first tick."""
        s = self.state
        scratch = PlantState(s.t, s.position.copy(), s.rot.copy(), s.velocity.copy(), s.omega.copy(), s.q.copy(),
                             s.qd.copy())
        self._substep(scratch)
        self._advance_free(scratch, 1, self._tau.copy(), self._pull.copy(), self._lever.copy())
        self._measured(np.zeros(len(s.q)))    # on zero noise: the plant's random stream is not drawn from

    # -- one substep ----------------------------------------------------------------

    def _active_contacts(self, t: float) -> list[Contact]:
        """The hands on a cable at t (each on its own cable: the scenario refuses two on one)."""
        return [c for c in self.contacts if c.collision.start <= t < c.collision.end]

    def _hands(self, s: PlantState) -> list[Contact]:
        """The kernel's hand arguments at time s.t into their slots (a hand meets the straight cable at onset); the
        hands on."""
        active = self._active_contacts(s.t)
        self._hand_on[:] = False
        for contact in active:
            i = contact.collision.cable - 1
            if contact.origin is None:
                rob = self.robot
                anchor = s.position + s.rot @ rob.anchors[i]
                exit_pt, u, free, _ = pulley_exit(rob.swivel_points[i : i + 1], rob.swivel_axes[i : i + 1],
                                                  rob.pulley_radius[i : i + 1], anchor[None])
                contact.origin = exit_pt[0] + contact.collision.position * free[0] * u[0]
                d = contact.collision.direction
                contact.direction = (pushed_direction(u[0], contact.collision.around) if d == "auto"
                                     else np.asarray(d, float) / _norm(np.asarray(d)))
                contact.x = 0.0
            delta, rate = contact.depth(s.t)
            self._hand_on[i] = True
            self._origin[i], self._dvec[i] = contact.origin, contact.direction
            self._delta[i], self._rate[i], self._x_prev[i] = delta, rate, contact.x
            self._f_max[i] = contact.collision.max_force or self.hand_max_force
        return active

    def _tension(self, s: PlantState) -> None:
        """Tensions, pulls and levers of state s into the work arrays, and every hand's contact (truth)."""
        rob = self.robot
        active = self._hands(s)
        kernel.evaluate(
            rob.swivel_points, rob.swivel_axes, rob.pulley_radius, rob.post_length, rob.anchors, rob.drum_radius,
            rob.stiffness, rob.l_ref, self.damping_time, s.position, s.rot, s.velocity, s.omega, s.q, s.qd,
            self._hand_on, self._origin, self._dvec, self._delta, self._rate, self._x_prev, self._f_max,
            self.hand_k, self.hand_c, self.h, self._tau, self._pull, self._lever, self._touching, self._x,
            self._force, self._bend)
        self.truth.tension = self._tau.copy()
        forces = np.full(len(self._tau), np.nan)
        strongest = None
        for contact in active:
            i = contact.collision.cable - 1
            contact.x, contact.force = float(self._x[i]), float(self._force[i])
            if self._touching[i]:
                forces[i] = contact.force
                if strongest is None or contact.force > strongest.force:
                    strongest = contact
        self.truth.contact_forces = forces
        if strongest is None:
            self._no_contact()
            return
        i = strongest.collision.cable - 1
        self.truth.contact_force, self.truth.contact_cable = strongest.force, strongest.collision.cable
        self.truth.contact_point, self.truth.contact_dir = self._bend[i].copy(), strongest.direction

    def _no_contact(self) -> None:
        self.truth.contact_force, self.truth.contact_cable = 0.0, 0
        self.truth.contact_point = self.truth.contact_dir = None
        self.truth.contact_forces = self._no_forces

    def _advance_free(self, s: PlantState, n_sub: int, tau: np.ndarray, pull: np.ndarray, lever: np.ndarray) -> None:
        """n_sub substeps of s with no hand (kernel.advance_free), the tensions, pulls and levers into tau, pull,
        lever."""
        rob = self.robot
        kernel.advance_free(
            n_sub, rob.swivel_points, rob.swivel_axes, rob.pulley_radius, rob.post_length, rob.anchors,
            rob.drum_radius, rob.stiffness, rob.l_ref, self.damping_time, self.hand_k, self.hand_c, self.h,
            rob.mass, rob.gravity, self.comm_weight, self.hang_point, self.inertia_body, self.inertia_body_inv,
            self.eta, self.eta_back, self.torque, rob.winch_inertia, rob.friction_coulomb, rob.friction_viscous,
            s.position, s.rot, s.velocity, s.omega, s.q, s.qd, tau, pull, lever, self._no_hand, self._zero_m3,
            self._zero_m, self._one_m, self._touching, self._x, self._force, self._bend)

    def _substep(self, s: PlantState) -> None:
        rob = self.robot
        self._tension(s)
        kernel.integrate(
            self._tau, self._pull, self._lever, rob.mass, rob.gravity,
            self.comm_weight * _norm(self.hang_point - s.position), self.inertia_body, self.inertia_body_inv,
            self.eta, self.eta_back, self.torque, rob.drum_radius, rob.winch_inertia, rob.friction_coulomb,
            rob.friction_viscous, self.h, s.position, s.rot, s.velocity, s.omega, s.q, s.qd)
        s.t += self.h

    # -- the tick -------------------------------------------------------------------

    def advance(self, torque: np.ndarray) -> None:
        """Apply the motor torques for one tick (with no hand on a cable during it, the substeps in one compiled
        call: the same arithmetic, in the same order)."""
        self.torque = np.asarray(torque, float)
        s = self.state
        t_end = s.t + self.dt
        if any(c.collision.start <= t_end and c.collision.end > s.t for c in self.contacts):
            for _ in range(self.substeps):
                self._substep(s)
        else:
            self._advance_free(s, self.substeps, self._tau, self._pull, self._lever)
            for _ in range(self.substeps):
                s.t += self.h
            s.t = round(s.t / self.dt) * self.dt   # no drift of the clock
            self.truth.tension = self._tau.copy()
            self._no_contact()
            return
        s.t = round(s.t / self.dt) * self.dt       # no drift of the clock
        self._tension(s)

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        """Encoder angles (quantised, offset by the scenario's encoder_offsets) and dynamometer tensions (noisy,
        within range)."""
        return self._measured(self.rng.standard_normal(len(self.state.q)))

    def _measured(self, normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`measure` with the noise's standard normal draws (m,) given."""
        m = len(self.state.q)
        q, tau = np.empty(m), np.empty(m)
        kernel.measure_into(self.state.q, self.encoder_offsets, self.counts_per_rad, self.truth.tension,
                            self.noise, normal, self.tension_range, q, tau)
        return q, tau

    def measure_reference(self) -> tuple[np.ndarray, np.ndarray]:
        """`measure` in numpy (the test's reference; draws the same noise from the same stream)."""
        q = np.round((self.state.q + self.encoder_offsets) * self.counts_per_rad) / self.counts_per_rad
        tau = self.truth.tension + self.noise * self.rng.standard_normal(len(self.state.q))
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
