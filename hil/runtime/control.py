"""The CRAFT control scheme of Fig. 2 / Fig. 10, one tick:

trajectory(t) -> IGEM at the desired pose -> IDM (w_ext) -> QP (tau_d, with the
safety action's per-cable tau_max) -> elasto-static inverse (q_d, plus the
release offset) -> joint PID (Gamma_c, scaled per cable) -> sat(r_d tau_d + Gamma_c).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from hil.config import Config
from hil.runtime import control_kernel as kernel
from hil.runtime.joint import JointState, PidGains, motor_command, pid_step
from hil.runtime.model import CableRobot, Geometry, drum_angle, igem, inverse_dynamics, unstretched_length
from hil.runtime.tension import TensionDistributor, TensionResult, least_tensions
from hil.runtime.trajectory import Desired, QuinticTrajectory, quintic
from hil.safety.action import Action


@dataclass(slots=True)
class JointReference:
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray


@dataclass(slots=True)
class ControlOutput:
    desired: Desired
    geometry: Geometry        # IGEM at the desired pose: U_d = geometry.u.T, W_d = geometry.w
    w_ext: np.ndarray
    qp: TensionResult
    tau_d: np.ndarray         # the tensions used this tick (the last feasible ones if the QP failed)
    reference: JointReference
    gamma_c: np.ndarray       # joint corrector output, before the safety scale
    torque: np.ndarray        # Gamma_mg, saturated
    saturated: np.ndarray     # bool per cable
    # {cable: N}: lowered bounds lifted to stay feasible; the least tensions the pose allows the lowered cables
    # together (the floors they would be held at). Empty when nothing is lowered (or lifted).
    tension_floor: dict[int, float] = field(default_factory=dict)
    least_tension: dict[int, float] = field(default_factory=dict)
    traj_time: float = 0.0    # s: the trajectory's own time this tick (it pauses during management)


def joint_reference(
    robot: CableRobot,
    geo: Geometry,
    twist: np.ndarray,
    tau_d: np.ndarray,
    history: tuple[np.ndarray, np.ndarray] | None,
    dt: float,
) -> tuple[JointReference, tuple[np.ndarray, np.ndarray]]:
    """q_d from the elasto-static inverse of the IGEM, with its derivatives.

    l_u = L - s with the stretch s = L tau/(ES + tau). dL/dt = W^T v exactly (W^T is the
    length Jacobian); d2L/dt2 and ds/dt come from backward differences over the previous
    ticks. The stretch's second derivative is left out of q_d'': it is a sub-micrometre
    term, and tau_d' jumps where the quintic's jerk does (phase boundaries), which a
    second difference would turn into one-tick spikes of the feed-forward torque.
    """
    l_u = unstretched_length(geo.length, tau_d, robot.stiffness)
    stretch = geo.length - l_u
    l_dot = geo.w.T @ twist
    if history is None:
        history = (l_dot, stretch)
    l_dot_prev, s1 = history
    l_ddot = (l_dot - l_dot_prev) / dt
    s_dot = (stretch - s1) / dt
    q = drum_angle(robot, l_u)
    ref = JointReference(q, -(l_dot - s_dot) / robot.drum_radius, -l_ddot / robot.drum_radius)
    return ref, (l_dot, stretch)


FLOOR_MARGIN = 0.5   # N above the least feasible tension: a feasible set, not a single point


@dataclass
class SoftStart:
    """From the measured state to the controller's own over `duration` s, the trajectory held meanwhile:
    the drum reference offset by (1 - s) (q0 - q_d0) and the feed-forward tension tau0 + s (tau_d - tau0),
    s the quintic from 0 to 1; q0 and tau0 measured when it starts, q_d0 the reference then."""

    duration: float
    q0: np.ndarray
    tau0: np.ndarray
    offset: np.ndarray | None = None
    elapsed: float = 0.0

    def blend(self, tau_d: np.ndarray) -> tuple[float, float, np.ndarray]:
        """(s, ds/dt, the blended tension) at the current time of the ramp."""
        s, ds, _ = quintic(min(self.elapsed / self.duration, 1.0))
        return s, ds / self.duration, self.tau0 + s * (tau_d - self.tau0)


class Controller:
    """The control scheme with its state: the QP, the PID state and the derivative history."""

    def __init__(self, cfg: Config, robot: CableRobot, trajectory: QuinticTrajectory, compiled: bool = True):
        """compiled: the tick's arithmetic in hil.runtime.control_kernel (the default); False: the numpy functions
        it stands for, the reference the tests hold the compiled path to."""
        self.cfg, self.robot, self.trajectory = cfg, robot, trajectory
        self.compiled = compiled
        self.dt = cfg.period
        self.gains = PidGains.triple_pole(cfg.control.pid_bandwidth)
        self.rc = 1.0 / (2 * np.pi * cfg.control.velocity_filter_hz)
        self.alpha = self.dt / (self.dt + self.rc)
        self.qp = TensionDistributor(n_cables=len(robot.l_ref), compiled=compiled, solver=cfg.control.tension_solver)
        self.joint = JointState.zeros(len(robot.l_ref))
        m = len(robot.l_ref)
        # The compiled path's constants, gains and state (rows: control_kernel.CONSTS, STATE).
        self._consts = np.array([getattr(robot, name) for name in kernel.CONSTS], float)
        self._gains = np.array([self.dt, self.gains.kp, self.gains.ki, self.gains.kd, self.alpha,
                                cfg.control.integral_limit])
        self._state = np.zeros((len(kernel.STATE), m))
        self._started = False
        self._held_error = np.zeros(m)       # rad: the tracking error at each drum's last fresh sample
        self._below_nominal = robot.tau_max - 1e-9                              # a bound under it is lowered
        self._held = np.empty(m)                                             # held_sample's buffer
        self._last_ref: tuple[np.ndarray, np.ndarray] | None = None     # the last tick's q_d, qd_d
        self._history: tuple[np.ndarray, np.ndarray] | None = None
        self.last_tau: np.ndarray | None = None
        self.qp_failures = 0
        self._least_key: tuple[tuple[int, ...], np.ndarray, np.ndarray, dict[int, float] | None] | None = None
        # Trajectory time and its rate: the safety pipeline can bring the motion to rest and resume it.
        self.traj_time, self.rate = 0.0, 1.0
        self.pause_duration = cfg.safety.pause_duration
        self.soft: SoftStart | None = None

    def desired_tension(self, geo: Geometry, w_ext: np.ndarray, action: Action
                        ) -> tuple[TensionResult, np.ndarray, dict[int, float], dict[int, float]]:
        """The QP; if it is infeasible because the safety pipeline lowered bounds, those bounds are
        lifted to the least tensions the other cables allow them together (plus FLOOR_MARGIN) and the QP
        solved again (docs/decisions.md, point 4). A failure that remains is counted and the last tensions held.
        With bounds lowered, those least tensions are also returned, feasible or not: Strategy 2
        stops releasing at them (safety.management). Returns (result, tau_d, floor, least), floor and least
        {cable: N} (empty: nothing lowered, or nothing lifted)."""
        robot = self.robot
        result = self.qp.solve(geo.w, w_ext, robot.tau_min, action.tau_max)
        floor: dict[int, float] = {}
        least: dict[int, float] = {}
        below = self._below_nominal
        lowered = () if not kernel.count_below(action.tau_max, below) else \
            tuple(int(c) for c in np.flatnonzero(action.tau_max < below))
        if lowered and result.null_basis is not None:
            values = self._least_of(lowered, geo.w, w_ext, result)
            if values is not None:
                least = {c: max(v + FLOOR_MARGIN, float(robot.tau_min[c])) for c, v in values.items()}
            if result.infeasible and least:
                floor = {c: v for c, v in least.items() if v > action.tau_max[c]}
                tau_max = action.tau_max.copy()
                for c, v in floor.items():
                    tau_max[c] = v
                result = self.qp.solve(geo.w, w_ext, robot.tau_min, tau_max)
        if result.ok:
            self.last_tau = result.tau
            return result, result.tau, floor, least
        self.qp_failures += 1
        held = self.last_tau if self.last_tau is not None else robot.tau_min.copy()
        return result, held, floor, least

    def _least_of(self, cables: tuple[int, ...], w: np.ndarray, w_ext: np.ndarray,
                  result: TensionResult) -> dict[int, float] | None:
        """least_tensions for the lowered cables, kept while the pose (w, w_ext) stands: the trajectory is held
        during management, and the solve costs tens of microseconds (tools/bench_control.py)."""
        key = self._least_key
        if key is not None and key[0] == cables and np.array_equal(key[1], w) and np.array_equal(key[2], w_ext):
            return key[3]
        robot = self.robot
        value = least_tensions(result.particular, result.null_basis, robot.tau_min, robot.tau_max, cables)
        self._least_key = (cables, w.copy(), w_ext.copy(), value)
        return value

    def advance_time(self, target_rate: float, periods: int = 1) -> tuple[float, float, float]:
        """Trajectory time, rate and rate derivative this tick: the rate moves toward the target
        at 1 / pause_duration per second (a linear ramp of speed: a smooth stop, a smooth start).
        periods > 1: the loop lost periods-1 of them (a stall in real time); the trajectory's time went on."""
        slope = 1.0 / self.pause_duration
        if periods > 1:
            extra = (periods - 1) * self.dt
            ramp = min(max((target_rate - self.rate) / extra, -slope), slope)
            self.traj_time += self.rate * extra
            self.rate += ramp * extra
        rate_dot = min(max((target_rate - self.rate) / self.dt, -slope), slope)     # np.clip: 3 us a scalar
        t, rate = self.traj_time, self.rate
        self.rate = rate + rate_dot * self.dt
        self.traj_time = t + rate * self.dt
        return t, rate, rate_dot if abs(target_rate - rate) > 1e-12 else 0.0

    def held_sample(self, q: np.ndarray, age: np.ndarray, periods: int = 1) -> np.ndarray:
        """The drum angles (m,) rad the joint loop should use now, from samples q (m,) rad that are age (m,) s old,
        `periods` periods after the last tick. A sample older than half a period is replaced by the reference now
        (the last tick's, carried forward at its rate) less the tracking error of that drum's last fresh sample:
        during a sensor gap the loop holds the error it last saw instead of reading a stopped drum (a growing
        error it would drive into saturation, then a jump back). Fresh samples are returned unchanged."""
        if self._last_ref is None:
            return q
        q_d, qd_d = self._last_ref
        out = self._held
        return q if kernel.held_into(q, age, q_d, qd_d, periods * self.dt, 0.5 * self.dt, self._held_error, out) \
            else out.copy()

    def start_soft(self, q: np.ndarray, tau: np.ndarray, duration: float) -> None:
        """Begin a SoftStart from the measured drum angles q (rad) and tensions tau (N): the joint loop's
        integral, velocity and derivative history start again, so that nothing from before carries over."""
        self.soft = SoftStart(duration, q.copy(), np.where(np.isfinite(tau), tau, self.robot.tau_min))
        self._state[:] = 0.0
        self._started = False
        self.joint = JointState.zeros(len(self.robot.l_ref))
        self._history = None
        self._last_ref = None

    def _soften(self, q: np.ndarray, geo: Geometry, action: Action, tau_d: np.ndarray, elapsed: float
                ) -> tuple[Action, np.ndarray]:
        soft, robot = self.soft, self.robot
        s, ds, tau_ff = soft.blend(tau_d)
        if soft.offset is None:           # the reference the loop would track now, without the ramp
            l_u = unstretched_length(geo.length, tau_ff, robot.stiffness)
            soft.offset = soft.q0 - (drum_angle(robot, l_u) + action.q_offset)
        soft.elapsed += elapsed
        if soft.elapsed >= soft.duration:
            self.soft = None
        return replace(action, q_offset=action.q_offset + (1.0 - s) * soft.offset,
                       q_offset_rate=action.q_offset_rate - ds * soft.offset), tau_ff

    def step(self, q: np.ndarray, action: Action, periods: int = 1, age: np.ndarray | None = None) -> ControlOutput:
        """One tick on the drum angles q (m,) rad with the previous tick's safety action, `periods` loop
        periods after the last one (more than 1 after a real-time stall: the derivatives, the integral and
        the trajectory's time use the time that really passed). With the samples' ages (m,) s, stale ones are
        held (`held_sample`). The trajectory runs on its own clock (the loop's time until the safety pipeline
        asks for a pause)."""
        if age is not None:
            q = self.held_sample(q, age, periods)
        robot = self.robot
        elapsed = self.dt if periods == 1 else periods * self.dt
        alpha = self.alpha if periods == 1 else elapsed / (elapsed + self.rc)
        traj_t, rate, rate_dot = self.advance_time(action.time_scale, periods)
        if self.compiled and type(self.trajectory) is QuinticTrajectory:
            des, geo, w_ext, twist = self._desired_compiled(traj_t, rate, rate_dot)
        else:
            des = self.trajectory(traj_t, rate, rate_dot, compiled=self.compiled)
            geo = igem(robot, des.position, des.rot)
            twist = np.concatenate((des.velocity, des.omega))
            if self.compiled:
                w_ext = np.empty(6)
                kernel.inverse_dynamics_into(robot.mass, robot.gravity, robot.inertia_body, des.rot, des.accel,
                                             des.omega, des.omega_dot, w_ext)
            else:
                w_ext = inverse_dynamics(robot, des.rot, des.accel, des.omega, des.omega_dot)
        qp, tau_d, floor, least = self.desired_tension(geo, w_ext, action)
        if self.soft is not None:
            action, tau_d = self._soften(q, geo, action, tau_d, elapsed)
        if self.compiled:
            gains = self._gains if periods == 1 else np.array([elapsed, *self._gains[1:4], alpha, self._gains[5]])
            return self._joint_compiled(q, action, des, geo, w_ext, twist, qp, tau_d, floor, least, traj_t, gains)
        ref, self._history = joint_reference(robot, geo, twist, tau_d, self._history, elapsed)
        ref = JointReference(ref.q + action.q_offset, ref.qd + action.q_offset_rate, ref.qdd)
        gamma_c, self.joint = pid_step(
            self.joint, self.gains, robot.winch_inertia, robot.friction_coulomb, robot.friction_viscous,
            ref.q, ref.qd, ref.qdd, q, elapsed, alpha, self.cfg.control.integral_limit,
            hold_integral=action.gamma_c_scale < 1.0,
        )
        torque, saturated = motor_command(robot.drum_radius, tau_d, gamma_c, action.gamma_c_scale, robot.torque_max)
        self._last_ref = (ref.q, ref.qd)
        return ControlOutput(des, geo, w_ext, qp, tau_d, ref, gamma_c, torque, saturated, floor, least, traj_t)

    def _desired_compiled(self, traj_t: float, rate: float, rate_dot: float
                          ) -> tuple[Desired, Geometry, np.ndarray, np.ndarray]:
        """The desired motion along the quintic trajectory, its IGEM and w_ext, in one compiled call
        (control_kernel.desired_into); also the desired twist (6,), velocity then omega."""
        robot, traj = self.robot, self.trajectory
        m = len(robot.l_ref)
        x, twist, accel, w_ext, rot = np.empty(6), np.empty(6), np.empty(6), np.empty(6), np.empty((3, 3))
        anchors, exits, u = np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 3))
        free, length, w = np.empty(m), np.empty(m), np.empty((6, m))
        kernel.desired_into(traj.poses, traj.starts, float(traj_t), float(rate), float(rate_dot), robot.mass,
                            robot.gravity, robot.inertia_body, robot.swivel_points, robot.swivel_axes,
                            robot.pulley_radius, robot.post_length, robot.anchors, x, twist, accel, rot, anchors, exits,
                            u, free, length, w, w_ext)
        des = Desired(x[:3], x[3:], rot, twist[:3], twist[3:], accel[:3], accel[3:])
        return des, Geometry(anchors, exits, u, free, length, w), w_ext, twist

    def _joint_compiled(self, q, action, des, geo, w_ext, twist, qp, tau_d, floor, least, traj_t, gains
                        ) -> ControlOutput:
        m = len(self.robot.l_ref)
        out, saturated = np.empty((len(kernel.OUT), m)), np.empty(m, np.bool_)
        kernel.joint_tick(geo.length, geo.w, twist, tau_d, q, action.q_offset,
                          action.q_offset_rate, action.gamma_c_scale, self._consts, gains, self._state,
                          self._started, out, saturated)
        self._started = True
        self._last_ref = (out[0], out[1])
        return ControlOutput(des, geo, w_ext, qp, tau_d, JointReference(out[0], out[1], out[2]), out[3], out[4],
                             saturated, floor, least, traj_t)
