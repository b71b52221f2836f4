"""The supervisor: lifecycle and the read / update / write tick (ros2_control style).

Lifecycle: configured (buses open, model built) -> active (ticking) -> finalized
(log flushed, buses shut). One tick:
  read():   drain the CAN buses into the latest encoder / dynamometer values;
  update(): control with the safety action of the previous tick, then the safety
            pipeline, which gives the action for the next tick (BRIEF, point 5);
  write():  the motor torques, as CAN frames.
Each is timed separately by the loop. The supervisor never sees the plant.

Modes (the watchdog): running; protective_stop (a sensor's values rejected rejects_to_stop
times in a row (drivers.endpoints: out of range, frozen, an impossible encoder step), or a
sensor older than its grace: the trajectory is brought to rest and the pose held on the last good measurements, the
collision pipeline suspended, since dtau on stale tensions means nothing); fault (still
stale or rejected on fault_after_ticks ticks after the stop: the measurements are not
trustworthy; or a drum further than joint_error_max from its reference, which a stuck
encoder causes: every drum gets zero torque, which a non-backdrivable winch holds where it
is). Leaving either needs an explicit `reset()` (in a run: SIGUSR1, the operator's
reset, taken at the next tick); every entry is an event with its reason.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from hil.config import Config
from hil.drivers.endpoints import SensorChecks, SupervisorEndpoint
from hil.runtime.control import Controller, ControlOutput
from hil.runtime.model import build_robot
from hil.runtime.trajectory import QuinticTrajectory
from hil.safety.action import Action
from hil.safety.machine import CollisionSupervisor, SafetyConfig, SafetyInputs


@dataclass(frozen=True)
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
        return bool(np.all(np.isfinite(self.q)) and np.all(np.isfinite(self.tau)))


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
        self.state = "configured"
        self.mode = "running"
        self.events: list[dict] = []
        self.missing_measurements = 0
        self._untrusted_ticks = 0          # ticks with a stale or rejected sensor since the stop
        self._reset_requested = False
        self._saturated = np.zeros(len(self.robot.l_ref), int)   # ticks in a row each command saturated
        # Half a tick of slack: ages are differences of tick times, not exact multiples.
        self.grace = (cfg.can.sensor_grace_ticks + 0.5) * cfg.period
        self.fault_after_ticks = cfg.can.fault_after_ticks
        self.startup_timeout = cfg.can.startup_timeout_s

    def _enter(self, t: float, mode: str, reason: str) -> None:
        self.mode = mode
        self.events.append({"t": round(t, 4), "kind": mode, "reason": reason})

    def request_reset(self) -> None:
        """The operator's reset (SIGUSR1 to `hil run`): taken at the next tick."""
        self._reset_requested = True

    def reset(self, t: float) -> None:
        """The explicit reset out of a protective stop or a fault (the trajectory resumes)."""
        if self.mode != "running":
            self._enter(t, "running", f"reset from {self.mode}")
            self._untrusted_ticks = 0

    def _watchdog(self, t: float, meas: Measurement) -> None:
        rej = self.endpoint.rejections
        kind, i, run = rej.longest_run()
        stale_enc = np.flatnonzero(meas.encoder_age > self.grace)
        stale_ten = np.flatnonzero(meas.tension_age > self.grace)
        if self.mode == "running":
            if run >= self.rejects_to_stop:
                self._enter(t, "protective_stop", f"{kind} of cable {i + 1}: {run} values in a row rejected "
                                                  f"({rej.reason[kind][i]})")
            elif len(stale_enc) or len(stale_ten):
                parts = [f"{name} of cables {[int(k) + 1 for k in idx]}" for name, idx in
                         (("encoder", stale_enc), ("dynamometer", stale_ten)) if len(idx)]
                age = 1e3 * max(meas.encoder_age.max(), meas.tension_age.max())
                self._enter(t, "protective_stop", f"stale {' and '.join(parts)} ({age:.1f} ms > "
                                                  f"{1e3 * self.grace:.1f} ms grace)")
            return
        if self.mode == "protective_stop":
            # A sensor that keeps failing (stale, or its latest value rejected) while stopped: fault.
            self._untrusted_ticks += bool(run or len(stale_enc) or len(stale_ten))
            if self._untrusted_ticks >= self.fault_after_ticks:
                self._enter(t, "fault", f"sensors stale or rejected for {self._untrusted_ticks} ticks since the "
                                        "stop: not trustworthy")

    def _silence_check(self, t: float, meas: Measurement) -> None:
        """A sensor never heard since the start: after the startup timeout, fault. Without it a
        supervisor whose plant never came up would sit in `running`, commanding nothing, unsaid."""
        if self.mode == "fault" or t < self.startup_timeout:
            return
        parts = [f"{name} of cables {[int(k) + 1 for k in np.flatnonzero(~np.isfinite(v))]}"
                 for name, v in (("encoder", meas.q), ("dynamometer", meas.tau)) if not np.all(np.isfinite(v))]
        self._enter(t, "fault", f"no frame from {' and '.join(parts)} within {self.startup_timeout:g} s of the "
                                "start: nothing to control on")

    def _joint_check(self, t: float, out: ControlOutput, q: np.ndarray) -> None:
        """A drum far from its reference, or its command saturated for long: its encoder (stuck,
        wrong) or its winch is not what the model says, and the joint loop would wind it on: fault."""
        err = np.abs(out.reference.q - q)
        self._saturated = np.where(out.saturated, self._saturated + 1, 0)
        i, j = int(np.argmax(err)), int(np.argmax(self._saturated))
        if err[i] > self.joint_error_max:
            self._enter(t, "fault", f"drum of cable {i + 1} is {err[i]:.2f} rad from its reference "
                                    f"(> {self.joint_error_max:g} rad): encoder or winch not trustworthy")
        elif self._saturated[j] >= self.saturated_ticks_max:
            self._enter(t, "fault", f"torque of cable {j + 1} saturated {self._saturated[j]} ticks in a row: "
                                    "encoder stuck, winch jammed or cable blocked")

    def read(self, now: float) -> Measurement:
        self.endpoint.read(now)
        enc, ten = self.endpoint.encoder, self.endpoint.tension
        return Measurement(enc.value.copy(), ten.value.copy(), enc.age(now), ten.age(now))

    def update(self, t: float, meas: Measurement) -> ControlOutput | None:
        self.state = "active"
        if self._reset_requested:
            self._reset_requested = False
            self.reset(t)
        if not meas.complete:
            # Nothing to control on yet (no frame from some sensor): keep the last command (zero).
            self.missing_measurements += 1
            self._silence_check(t, meas)
            return None
        self._watchdog(t, meas)
        if self.mode == "fault":
            self.torque = np.zeros_like(self.torque)
            return None
        if self.mode == "protective_stop":
            out = self.controller.step(t, meas.q, replace(self.action, time_scale=0.0))
            self._joint_check(t, out, meas.q)
            self.torque = out.torque if self.mode == "protective_stop" else np.zeros_like(self.torque)
            return out
        out = self.controller.step(t, meas.q, self.action)
        self.torque = out.torque
        self._joint_check(t, out, meas.q)
        if self.mode == "fault":
            self.torque = np.zeros_like(self.torque)
            return out
        rob = self.robot
        self.action = self.safety.step(SafetyInputs(
            t, meas.tau, out.tau_d, out.geometry.u, out.geometry.w, out.geometry.anchors - out.desired.position,
            rob.l_ref - rob.drum_radius * meas.q, rob.stiffness, rob.drum_radius, out.tension_floor,
            out.least_tension))
        return out

    def write(self, now: float, tick: int) -> None:
        self.endpoint.write(self.torque, now, tick)

    def finalize(self) -> None:
        self.state = "finalized"
