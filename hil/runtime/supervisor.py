"""The supervisor: lifecycle and the read / update / write tick (ros2_control style).

Lifecycle (`Lifecycle`): inactive (built: buses open, model built) -> active (ticking) ->
finalized. One tick, each part timed separately by the loop:
  read(now) -> Measurement:            drain the CAN buses into the latest encoder and dynamometer values;
  update(t, measurement) -> TickOutput: control with the safety action of the previous tick, then the
                                       safety pipeline, which gives the action for the next tick
                                       (docs/decisions.md, point 5);
  write(now, command):                 the motor torques and the status frame (the mode), as CAN frames.
The supervisor never sees the plant: everything it knows comes through its endpoint; the platform's pose it
knows from its encoders and dynamometers (hil.runtime.forward, every tick from the last estimate).

Start-up: on the first tick every sensor was heard, the measured pose is solved from the trajectory's first pose;
off it by more than the config's startup tolerance, the run is refused before any torque is written (`refusal`,
event `start_pose`).

Modes (`Mode`): running; protective_stop (the trajectory brought to rest and the pose held; the collision
pipeline suspended only when a sensor is the cause); fault (zero torque: the non-backdrivable winches hold).
What enters each, and the reset that leaves them (with its soft start), are in docs/fail-safe.md; every
entry is an event with its reason.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import StrEnum

import numpy as np

from hil.config import Config
from hil.drivers.endpoints import DRIVES_TIMED_OUT, SUP_STATE_CODES, SensorChecks, SupervisorEndpoint
from hil.runtime import checks_kernel as checks
from hil.runtime.control import Controller, ControlOutput
from hil.runtime.forward import PoseEstimate, PoseTracker
from hil.runtime.jog import Jog
from hil.runtime.model import CableRobot, build_robot
from hil.runtime.pose import wrapped
from hil.runtime.trajectory import QuinticTrajectory
from hil.safety.action import Action
from hil.safety.machine import CollisionSupervisor, SafetyConfig, SafetyInputs, SafetyState, TickSignals

START_ITERATIONS = 30          # Gauss-Newton steps for the first measured pose (from the trajectory's start)
FLOODED_READS_TO_STOP = 10     # reads in a row that hit the read bound: a flood, not a backlog


class Lifecycle(StrEnum):
    """Where the supervisor is in its life (ros2_control's states)."""

    UNCONFIGURED = "unconfigured"
    INACTIVE = "inactive"
    ACTIVE = "active"
    FINALIZED = "finalized"


class Mode(StrEnum):
    """The watchdog's mode; `code` is what SUPERVISOR_STATUS carries (SUP_STATE)."""

    RUNNING = "running"
    PROTECTIVE_STOP = "protective_stop"
    FAULT = "fault"

    @property
    def code(self) -> int:
        return SUP_STATE_CODES[self.value]


@dataclass(slots=True)
class Measurement:
    q: np.ndarray
    tau: np.ndarray
    encoder_age: np.ndarray
    tension_age: np.ndarray

    @property
    def age(self) -> float:
        """Age of the oldest sensor value (s); inf before every sensor was heard."""
        return float(max(self.encoder_age.max(), self.tension_age.max()))

    @property
    def complete(self) -> bool:
        """Every sensor heard: no NaN among q and tau."""
        return not checks.any_nan(self.q, self.tau)


def safety_inputs(robot: CableRobot, t: float, tau_m: np.ndarray, q: np.ndarray, out: ControlOutput) -> SafetyInputs:
    """What the collision pipeline is given at time t: the measured tensions (N) and drum angles (rad), and the
    control output's desired tensions and geometry."""
    geo = out.geometry
    lever, l_u, drum_error = np.empty_like(geo.anchors), np.empty_like(q), np.empty_like(q)
    checks.safety_geometry_into(geo.anchors, out.desired.position, robot.l_ref, robot.drum_radius, q,
                                out.reference.q, lever, l_u, drum_error)
    return SafetyInputs(t, tau_m, out.tau_d, geo.u, geo.w, lever, l_u, robot.stiffness, robot.drum_radius,
                        out.tension_floor, out.least_tension, drum_error, geo.length)


@dataclass(slots=True)
class TickOutput:
    """What one update() decided. Arrays are (m,), 0-based; `signals` is the pipeline's live record,
    valid until the next update (copy it to keep it)."""

    command: np.ndarray              # motor torques Gamma_mg (N m at the drum), what write() sends
    mode: Mode
    action: Action                   # the safety action computed this tick; the controller takes it next tick
    control: ControlOutput | None    # None when nothing was controlled (a sensor never heard, a fault)
    signals: TickSignals             # dtau, |g|, |f_eq|, the pipeline's state and the handled cable
    pose: PoseEstimate | None = None  # the measured pose (None before every sensor was heard)


KEEPERS_EVERY_TICKS = 20    # ticks between looks at the record writer and the telemetry (they report every 50-200 ms)


# The real-time warm-up's scratch collision (Supervisor.warm_up): N over the desired tension, ticks pressed, in all
WARM_PRESS_N, WARM_PRESS_TICKS, WARM_COLLISION_TICKS = 20.0, 250, 1500


class Supervisor:
    def __init__(self, cfg: Config, endpoint: SupervisorEndpoint, trajectory: QuinticTrajectory | None = None):
        self.cfg = cfg
        self.endpoint = endpoint
        ch = cfg.can.checks
        endpoint.checks = SensorChecks(ch.tension_min, ch.tension_max, ch.frozen_ticks, ch.drum_speed_max)
        self.rejects_to_stop, self.joint_error_max = ch.rejects_to_stop, ch.joint_error_max
        self.saturated_ticks_max = ch.saturated_ticks_max
        self.robot = build_robot(cfg)
        self.trajectory = trajectory or QuinticTrajectory.from_config(cfg.trajectory)
        self.controller = Controller(cfg, self.robot, self.trajectory)
        self.action = Action.nominal(self.robot.tau_max)
        self.safety = CollisionSupervisor(SafetyConfig.from_config(cfg.safety), self.robot.tau_min,
                                          self.robot.tau_max, cfg.control.rate_hz)
        self.torque = np.zeros(len(self.robot.l_ref))
        self.lifecycle = Lifecycle.INACTIVE
        self.mode = Mode.RUNNING
        self.ticks = 0
        self.events: list[dict] = []
        self.missing_measurements = 0
        self._untrusted_ticks = 0          # ticks with a stale or rejected sensor since the stop
        self._reset_requested = False
        self._saturated = np.zeros(len(self.robot.l_ref), int)   # ticks in a row each command saturated
        # Half a tick of slack: ages are differences of tick times, not exact multiples.
        self.grace = (cfg.can.sensor_grace_ticks + 0.5) * cfg.period
        self.fault_after_ticks = cfg.can.fault_after_ticks
        self.startup_timeout = cfg.can.startup_timeout_s
        self.heartbeat_ticks = round(cfg.can.heartbeat_timeout_s * cfg.control.rate_hz)
        self.estop_timeout = cfg.can.estop_timeout_s
        self._first_read: float | None = None
        self._estop_silence = 0.0          # s since the safety controller's counter last moved (or the first read)
        self.missed_to_stop = cfg.realtime.missed_deadlines_to_stop
        self._t_updated: float | None = None
        self._recorders: list[tuple[str, object]] = []    # (what it keeps, object with .error): see watch()
        self._failed: set[str] = set()
        self._idle_ticks = 0
        self._foreign_seen = self._flood_seen = self._flooded = 0
        self._qp_failed = 0
        self.qp_failures_to_stop = cfg.control.qp_failures_to_stop
        self._soft_pending, self._armed, self._settled = False, True, 0
        self._tensions_trusted = True
        self.soft_start_s = cfg.control.soft_start_s
        self.threshold = cfg.safety.threshold
        self.arm_settle_ticks = max(1, round(cfg.safety.arm_settle_s * cfg.control.rate_hz))
        self.over_tension = self.robot.tau_max + cfg.safety.threshold
        self._missed_in_row = 0
        self.pose: PoseEstimate | None = None
        self.pose_tracker = PoseTracker(self.robot, cfg.period)
        self.refusal: str | None = None     # why the run must not start (the start pose): the loop stops on it
        self.startup = cfg.startup
        offsets = cfg.winch.encoder_offsets
        self.encoder_offsets = np.array(offsets, float) if offsets else None   # rad, taken off every reading
        self.jog: Jog | None = None          # `hil jog`: one drum moved on its own, the trajectory held
        self.end_t: float | None = None      # s, the run's end (set by the run), for shutdown.rest
        self._resting = self._rested = False

    def _enter(self, t: float, mode: Mode, reason: str, tensions_trusted: bool = True) -> None:
        """Enter a mode with its event. A protective stop for a cause other than the sensors themselves keeps the
        collision pipeline running (the tensions can be trusted); one for a stale or rejected sensor suspends it."""
        self.mode = mode
        self._tensions_trusted = tensions_trusted
        self.events.append({"t": round(t, 4), "kind": mode, "reason": reason})

    def request_reset(self) -> None:
        """The operator's reset (SIGUSR1 to `hil run`): taken at the next tick."""
        self._reset_requested = True

    def reset(self, t: float) -> None:
        """The explicit reset out of a protective stop or a fault. The controller starts again from the measured
        state (a SoftStart over control.soft_start_s, the trajectory held), and the collision pipeline is armed
        again only once dtau has settled: under T_h for safety.arm_settle_s after the ramp."""
        if self.mode != Mode.RUNNING and (held := self._estop_holds()) is not None:
            self.events.append({"t": round(t, 4), "kind": "reset_refused", "reason": f"{held}: release it first"})
            return
        if self.mode != Mode.RUNNING:
            self._enter(t, Mode.RUNNING, f"reset from {self.mode}")
            self._untrusted_ticks = 0
            self._soft_pending, self._armed, self._settled = True, False, 0

    def _watchdog(self, t: float, meas: Measurement) -> None:
        rej = self.endpoint.rejections
        kind, i, run = rej.longest_run() if rej.in_run else ("", 0, 0)
        if checks.oldest(meas.encoder_age, meas.tension_age) > self.grace:
            stale_enc = np.flatnonzero(meas.encoder_age > self.grace)
            stale_ten = np.flatnonzero(meas.tension_age > self.grace)
        else:
            stale_enc = stale_ten = ()
        if self.mode == Mode.RUNNING:
            if run >= self.rejects_to_stop:
                self._enter(t, Mode.PROTECTIVE_STOP, f"{kind} of cable {i + 1}: {run} values in a row rejected "
                                                  f"({rej.reason[kind][i]})", tensions_trusted=False)
            elif len(stale_enc) or len(stale_ten):
                parts = [f"{name} of cables {[int(k) + 1 for k in idx]}" for name, idx in
                         (("encoder", stale_enc), ("dynamometer", stale_ten)) if len(idx)]
                age = 1e3 * max(meas.encoder_age.max(), meas.tension_age.max())
                self._enter(t, Mode.PROTECTIVE_STOP, f"stale {' and '.join(parts)} ({age:.1f} ms > "
                                                  f"{1e3 * self.grace:.1f} ms grace)", tensions_trusted=False)
            return
        if self.mode == Mode.PROTECTIVE_STOP:
            # A sensor that keeps failing (stale, or its latest value rejected) while stopped: fault.
            self._untrusted_ticks += bool(run or len(stale_enc) or len(stale_ten))
            if self._untrusted_ticks >= self.fault_after_ticks:
                self._enter(t, Mode.FAULT, f"sensors stale or rejected for {self._untrusted_ticks} ticks since the "
                                        "stop: not trustworthy")

    def _silence_check(self, t: float, meas: Measurement) -> None:
        """A sensor never heard since the start: after the startup timeout, fault. Without it a
        supervisor whose plant never came up would sit in `running`, commanding nothing, unsaid."""
        if self.mode == Mode.FAULT or t < self.startup_timeout:
            return
        parts = [f"{name} of cables {[int(k) + 1 for k in np.flatnonzero(~np.isfinite(v))]}"
                 for name, v in (("encoder", meas.q), ("dynamometer", meas.tau)) if not np.all(np.isfinite(v))]
        self._enter(t, Mode.FAULT, f"no frame from {' and '.join(parts)} within {self.startup_timeout:g} s of the "
                                "start: nothing to control on")

    def _joint_check(self, t: float, out: ControlOutput, q: np.ndarray) -> None:
        """A drum far from its reference, or its command saturated for long: its encoder (stuck,
        wrong) or its winch is not what the model says, and the joint loop would wind it on: fault."""
        i, err, j, saturated = checks.joint_check_into(out.reference.q, q, out.saturated, self._saturated)
        if err > self.joint_error_max:
            self._enter(t, Mode.FAULT, f"drum of cable {i + 1} is {err:.2f} rad from its reference "
                                    f"(> {self.joint_error_max:g} rad): encoder or winch not trustworthy")
        elif saturated >= self.saturated_ticks_max:
            self._enter(t, Mode.FAULT, f"torque of cable {j + 1} saturated {saturated} ticks in a row: "
                                    "encoder stuck, winch jammed or cable blocked")

    def _arm(self, t: float, softening: bool, dtau: np.ndarray) -> None:
        """After a reset: the pipeline armed once dtau has stayed under T_h for arm_settle_s after the ramp."""
        self._settled = 0 if softening or np.abs(dtau).max() >= self.threshold else self._settled + 1
        if self._settled >= self.arm_settle_ticks:
            self._armed = True
            self.events.append({"t": round(t, 4), "kind": "armed", "reason": f"dtau under {self.threshold:g} N for "
                                f"{self._settled} ticks after the soft start: the collision pipeline watches again"})

    def _limits_check(self, t: float, out: ControlOutput, meas: Measurement) -> None:
        """Outside collision management: qp_failures_to_stop ticks in a row without a tension distribution, or a
        measured tension over tau_max + T_h, is a protective stop (the robot is not where its model can hold it)."""
        self._qp_failed = 0 if out.qp.ok else self._qp_failed + 1
        if self.mode != Mode.RUNNING or self.safety.state != SafetyState.MONITORING:
            return
        if self._qp_failed >= self.qp_failures_to_stop:
            self._enter(t, Mode.PROTECTIVE_STOP, f"no tension distribution for {self._qp_failed} ticks in a row "
                                                 f"({out.qp.status}): the pose cannot be held within the bounds")
            return
        i, over = checks.largest_over(meas.tau, self.over_tension)
        if over > 0.0:
            self._enter(t, Mode.PROTECTIVE_STOP, f"cable {i + 1} carries {meas.tau[i]:.1f} N, over tau_max + T_h "
                                                 f"({self.over_tension[i]:g} N), with no collision managed")

    def _bus_check(self, t: float) -> None:
        """Nobody else drives the winches: a frame on one of the supervisor's own ids from another sender is a
        protective stop naming the id; so are FLOODED_READS_TO_STOP reads in a row that hit the read bound."""
        c = self.endpoint.counters
        if c.foreign_own_id > self._foreign_seen:
            self._foreign_seen = c.foreign_own_id
            if self.mode == Mode.RUNNING:
                fid, channel = self.endpoint.foreign_last
                name = self.endpoint.layout.messages[fid].name
                self._enter(t, Mode.PROTECTIVE_STOP, f"a second talker: frame 0x{fid:03X} ({name}) on {channel} not "
                                                     f"sent by the supervisor ({c.foreign_own_id} so far)")
        self._flooded = self._flooded + 1 if c.flooded_reads > self._flood_seen else 0
        self._flood_seen = c.flooded_reads
        if self._flooded >= FLOODED_READS_TO_STOP and self.mode == Mode.RUNNING:
            self._enter(t, Mode.PROTECTIVE_STOP, f"bus flooded: {self._flooded} reads in a row stopped at their "
                                                 "bound with frames still waiting")

    def _heartbeat_check(self, t: float) -> None:
        """The plant's (or gateway's) status frame, where the layout has one: missing while its sensor frames
        keep coming for longer than the heartbeat timeout (in ticks), a protective stop."""
        silence = self.endpoint.heartbeat_silence()
        if silence is not None and self.mode == Mode.RUNNING and silence > self.heartbeat_ticks:
            self._enter(t, Mode.PROTECTIVE_STOP, f"plant heartbeat silent for {silence} ticks of sensor frames "
                                                 f"(> {self.heartbeat_ticks})")
        if self.endpoint.drive_fault is not None and self.mode != Mode.FAULT:
            self._enter(t, Mode.FAULT, self.endpoint.drive_fault)
        if self.endpoint.plant_flags & DRIVES_TIMED_OUT and self.mode == Mode.RUNNING:
            self._enter(t, Mode.PROTECTIVE_STOP, "the drives report no torque frame from the supervisor within "
                                                 "their timeout (PLANT_FLAGS): they hold at zero torque")

    def _estop_holds(self) -> str | None:
        """Why the e-stop input holds the robot (pressed, or its controller silent past can.estop_timeout_s), or None:
        always None without ESTOP_STATUS in the layout."""
        if not self.endpoint.has_estop:
            return None
        if self.endpoint.estop_pressed:
            return "e-stop pressed (ESTOP_STATUS)"
        if self._estop_silence > self.estop_timeout:
            return (f"e-stop controller silent for {1e3 * self._estop_silence:.0f} ms "
                    f"(> {1e3 * self.estop_timeout:.0f} ms, ESTOP_STATUS)")
        return None

    def _estop_check(self, t: float) -> None:
        """The e-stop input pressed or silent: a protective stop, held until the operator's reset finds it released."""
        if self.mode == Mode.RUNNING and (held := self._estop_holds()) is not None:
            self._enter(t, Mode.PROTECTIVE_STOP, f"{held}: held until released and reset")

    def read(self, now: float) -> Measurement:
        """Drain the buses; the latest values (q rad, tau N; NaN before a sensor was heard) and their ages (s)."""
        self.endpoint.read(now)
        if self.endpoint.has_estop:
            if self._first_read is None and np.isfinite(self.endpoint.encoder.stamp).any():
                self._first_read = now           # the robot's first frame: the safety controller is due from here
            anchor = self._first_read if self._first_read is not None else now
            self._estop_silence = now - max(self.endpoint.estop_heard, anchor)
        enc, ten = self.endpoint.encoder, self.endpoint.tension
        q = enc.value - self.encoder_offsets if self.encoder_offsets is not None else enc.value.copy()
        return Measurement(q, ten.value.copy(), enc.age(now), ten.age(now))

    def update(self, t: float, meas: Measurement) -> TickOutput:
        """One control and safety tick at loop time t (s) on `meas`; the command to write and why."""
        self.lifecycle = Lifecycle.ACTIVE
        if self._reset_requested:
            self._reset_requested = False
            self.reset(t)
        out = self._control(t, meas, self._periods(t))
        return TickOutput(self.torque, self.mode, self.action, out, self.safety.signals, self.pose)

    def _control(self, t: float, meas: Measurement, periods: int) -> ControlOutput | None:
        if not meas.complete:
            # Nothing to control on yet (no frame from some sensor): keep the last command (zero).
            self.missing_measurements += 1
            self._silence_check(t, meas)
            return None
        if self.pose is None:
            self._start_pose(t, meas)
        else:
            self.pose = self.pose_tracker.update(meas.q, meas.tau)
        if self.refusal is not None:
            self.torque = np.zeros_like(self.torque)
            return None
        self._watchdog(t, meas)
        self._bus_check(t)
        self._heartbeat_check(t)
        self._estop_check(t)
        if self.mode == Mode.FAULT:
            self.torque = np.zeros_like(self.torque)
            return None
        if self.mode == Mode.PROTECTIVE_STOP:
            out = self.controller.step(meas.q, replace(self.action, time_scale=0.0), periods, meas.encoder_age)
            self._joint_check(t, out, meas.q)
            self.torque = out.torque if self.mode == Mode.PROTECTIVE_STOP else np.zeros_like(self.torque)
            if self.mode == Mode.PROTECTIVE_STOP and self._tensions_trusted and self._armed:
                self._safety_step(t, meas, out)      # a person may still press a cable: watch and relieve
            return out
        if self._soft_pending:
            self._soft_pending = False
            self.controller.start_soft(meas.q, meas.tau, self.soft_start_s)
        softening = self.controller.soft is not None
        action = replace(self.action, time_scale=0.0) if softening or self._rest_due(t) else self.action
        if self.jog is not None:
            i = self.jog.cable
            action = self.jog.action(action, t, float(meas.tau[i]), float(self.robot.drum_radius[i]), self.cfg.period)
        out = self.controller.step(meas.q, action, periods, meas.encoder_age)
        self.torque = out.torque
        self._joint_check(t, out, meas.q)
        if self.jog is not None:          # the jog's own tension change is not a person: no collision pipeline
            self._limits_check(t, out, meas)
            return out
        if not self._armed:
            self._arm(t, softening, meas.tau - out.tau_d)
            return out
        self._limits_check(t, out, meas)
        if self.mode == Mode.FAULT:
            self.torque = np.zeros_like(self.torque)
            return out
        self._safety_step(t, meas, out)
        return out

    def _rest_due(self, t: float) -> bool:
        """shutdown.rest: from pause_duration + hold_s before the run's end the trajectory is brought to rest and held
        (events bringing_to_rest, then at_rest once its clock has stopped)."""
        if not self.cfg.shutdown.rest or self.end_t is None:
            return False
        if not self._resting and t >= self.end_t - self.cfg.safety.pause_duration - self.cfg.shutdown.hold_s:
            self._resting = True
            self.events.append({"t": round(t, 4), "kind": "bringing_to_rest", "end_s": self.end_t})
        if self._resting and not self._rested and self.controller.rate <= 0.0:
            self._rested = True
            self.events.append({"t": round(t, 4), "kind": "at_rest", "trajectory_t": round(self.controller.traj_time,
                                                                                           4)})
        return self._resting

    def _start_pose(self, t: float, meas: Measurement) -> None:
        """The first measured pose, solved from the trajectory's first one, and the start-up check against it."""
        first = self.trajectory(0.0)
        est = self.pose_tracker.start(meas.q, meas.tau, first.position, first.angles, START_ITERATIONS)
        self.pose = est
        off_mm = float(1e3 * np.linalg.norm(est.position - first.position))
        off_deg = float(np.degrees(np.max(np.abs(wrapped(est.angles - first.angles)))))
        ok = off_mm <= self.startup.pose_tolerance_mm and off_deg <= self.startup.pose_tolerance_deg
        self.events.append({"t": round(t, 4), "kind": "start_pose", "ok": ok,
                            "position": [round(float(x), 5) for x in est.position],
                            "orientation_deg": [round(float(x), 4) for x in np.degrees(est.angles)],
                            "off_mm": round(off_mm, 3), "off_deg": round(off_deg, 4),
                            "residual_mm": round(est.residual_mm, 4), "cables_used": int(est.used.sum())})
        if ok and self.startup.soft_start:
            self._soft_pending, self._armed, self._settled = True, False, 0
            self.controller.rate = 0.0       # the trajectory's clock at rest from the first tick, not ramped down
            self.events.append({"t": round(t, 4), "kind": "soft_start", "duration_s": self.soft_start_s,
                                "detail": "the tensions brought from the measured to the desired, the trajectory "
                                          "held; the collision pipeline armed once they have settled"})
        if not ok:
            self.refusal = (f"refused: the platform is measured {off_mm:.1f} mm and {off_deg:.2f} deg from the "
                            f"trajectory's start (tolerance {self.startup.pose_tolerance_mm:g} mm, "
                            f"{self.startup.pose_tolerance_deg:g} deg): measured at "
                            f"[{', '.join(f'{x:.4f}' for x in est.position)}] m; `hil home` tells more")

    def _safety_step(self, t: float, meas: Measurement, out: ControlOutput) -> None:
        self.action = self.safety.step(safety_inputs(self.robot, t, meas.tau, meas.q, out))

    def _periods(self, t: float) -> int:
        """Loop periods since the last update (1 but after periods the real-time loop lost to a stall)."""
        last, self._t_updated = self._t_updated, t
        return 1 if last is None else max(1, round((t - last) / self.cfg.period))

    def write(self, now: float, command: np.ndarray) -> None:
        """The motor torques (m,) N m as CAN frames, and the status frame with this tick's number and mode."""
        self.endpoint.write(command, now, self.ticks, self.mode.code)
        self.ticks += 1

    def warm_up(self, ticks: int = 200, collision: bool = False) -> list[str]:
        """Run the control and safety code `ticks` times on scratch copies (the supervisor's own state untouched),
        so that first-call costs (compiled kernels, solver set-up, caches) are paid before the first deadline.
        With `collision`, then a press on the scratch robot's last cable (its tension WARM_PRESS_N over the desired
        for WARM_PRESS_TICKS) through detection, identification, both strategies, the end and the recovery, on a
        safety machine whose durations are cut short (WARM_COLLISION_TICKS in all): without it the first managed
        tick of a real-time run paid 6-10 ms of first calls, at the moment a person touches a cable. Returns the
        kinds of the scratch machine's events, in order."""
        ctl = Controller(self.cfg, self.robot, self.trajectory)
        safety_cfg = SafetyConfig.from_config(self.cfg.safety)
        if collision:
            # auto: a minor press on Strategy 1, escalated to 2, walks both strategies' code whatever the config's;
            # composite names the pressed cable's neighbour on this one-cable step, whose |f_eq| then grows past
            # severe_force (the pressed cable's own stays near 0: with largest it would end minor); no phase watched
            # for a join, since the pressed cable itself is not the one managed here
            safety_cfg = replace(safety_cfg, strategy="auto", identifier="composite", twin_lead=0.0, end_hold=0.05,
                                 ramp_excess=None, probe_excess=None, management_duration=0.1, recovery_duration=0.1)
        safety = CollisionSupervisor(safety_cfg, self.robot.tau_min, self.robot.tau_max, self.cfg.control.rate_hz)
        action, q = Action.nominal(self.robot.tau_max), np.zeros(len(self.robot.l_ref))
        tracker = PoseTracker(self.robot, self.cfg.period)
        for k in range(ticks + (WARM_COLLISION_TICKS if collision else 0)):
            out = ctl.step(q, action)
            q = out.reference.q
            tau_m = out.tau_d
            if ticks <= k < ticks + WARM_PRESS_TICKS:
                tau_m = tau_m.copy()
                tau_m[-1] += WARM_PRESS_N
            step = safety.step(safety_inputs(self.robot, k * self.cfg.period, tau_m, q, out))
            if k >= ticks:
                action = step
            if k == 0:
                tracker.start(q, out.tau_d, out.desired.position, out.desired.angles, START_ITERATIONS)
            else:
                tracker.update(q, out.tau_d)
        ctl.held_sample(q, np.ones_like(q))       # a sensor gap's path, and the supervisor's own checks
        checks.warm()
        return [e["kind"] for e in safety.events]

    def deadlines(self, t: float, late: bool, skipped: int) -> None:
        """The loop's word on the tick just run: its command late, and how many periods were lost after it.
        missed_deadlines_to_stop in a row (lost periods count: no command went out) is a protective stop."""
        if late or skipped:
            self._missed_in_row += int(late) + skipped
        else:
            self._missed_in_row = 0
        if self._missed_in_row >= self.missed_to_stop and self.mode == Mode.RUNNING:
            self._enter(t, Mode.PROTECTIVE_STOP, f"{self._missed_in_row} deadlines missed in a row "
                                                 f"(>= {self.missed_to_stop}): the loop cannot hold its rate")

    def watch(self, what: str, keeper: object) -> None:
        """Watch a keeper of the run's record (`error`: None, or why it stopped keeping): the day it fails, a
        protective stop with `what` and the error in its reason (control goes on, the record is what is lost)."""
        self._recorders.append((what, keeper))

    def idle(self) -> None:
        """Work for the idle part of the period: the CAN log's pending lines; then the record's keepers looked at (the
        CAN log every tick, the record writer and the telemetry every KEEPERS_EVERY_TICKS: theirs may cost a lock and
        a syscall): one that failed (a full disk, a process that died) is a protective stop."""
        log = self.endpoint.log
        if log is not None:
            log.write_pending()
            self._look_at("CAN log", log.error)
        self._idle_ticks += 1
        if self._idle_ticks % KEEPERS_EVERY_TICKS == 0:
            for what, keeper in self._recorders:
                self._look_at(what, keeper.error)

    def _look_at(self, what: str, error: str | None) -> None:
        """A keeper's first failure: a record_failed event, and a protective stop when running."""
        if error is None or what in self._failed:
            return
        self._failed.add(what)
        self.events.append({"t": round(self._t_updated or 0.0, 4), "kind": "record_failed", "what": what,
                            "reason": error})
        if self.mode == Mode.RUNNING:
            self._enter(self._t_updated or 0.0, Mode.PROTECTIVE_STOP,
                        f"{what} not written ({error}): the run's record is incomplete")

    def hold_drives(self) -> None:
        """After the last tick: the drives commanded to their holding state (SupervisorEndpoint.write_hold), an
        event `drives_holding` (`commanded` False without a status frame in the layout: zero torques only)."""
        t = (self._t_updated or 0.0) + self.cfg.period
        commanded = self.endpoint.write_hold(t, self.ticks)
        self.events.append({"t": round(t, 4), "kind": "drives_holding", "commanded": commanded})

    def finalize(self) -> None:
        self.lifecycle = Lifecycle.FINALIZED
