"""The supervisor: lifecycle and the read / update / write tick (ros2_control style).

Lifecycle: configured (buses open, model built) -> active (ticking) -> finalized
(log flushed, buses shut). One tick:
  read():   drain the CAN buses into the latest encoder / dynamometer values;
  update(): control with the safety action of the previous tick, then the safety
            pipeline, which gives the action for the next tick (BRIEF, point 5);
  write():  the motor torques, as CAN frames.
Each is timed separately by the loop. The supervisor never sees the plant.

Modes (the watchdog): running; protective_stop (a sensor is older than its grace: the
trajectory is brought to rest and the pose held on the last good measurements, the
collision pipeline suspended, since dtau on stale tensions means nothing); fault (still
stale fault_after_ticks later: the measurements are not trustworthy, every drum gets zero
torque, which a non-backdrivable winch holds where it is). Leaving either needs an explicit
`reset()`; every entry is an event with its reason.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from drivers.endpoints import SupervisorEndpoint
from safety.action import Action
from safety.machine import CollisionSupervisor, SafetyConfig, SafetyInputs

from .config import Config
from .control import Controller, ControlOutput
from .model import build_robot
from .trajectory import QuinticTrajectory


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
        self._stale_since: float | None = None
        # Half a tick of slack: ages are differences of tick times, not exact multiples.
        self.grace = (cfg.can.sensor_grace_ticks + 0.5) * cfg.period
        self.fault_after = cfg.can.fault_after_ticks * cfg.period

    def _enter(self, t: float, mode: str, reason: str) -> None:
        self.mode = mode
        self.events.append({"t": round(t, 4), "kind": mode, "reason": reason})

    def reset(self, t: float) -> None:
        """The explicit reset out of a protective stop or a fault (the trajectory resumes)."""
        if self.mode != "running":
            self._enter(t, "running", f"reset from {self.mode}")
            self._stale_since = None

    def _watchdog(self, t: float, meas: Measurement) -> None:
        stale_enc = np.flatnonzero(meas.encoder_age > self.grace)
        stale_ten = np.flatnonzero(meas.tension_age > self.grace)
        if not (len(stale_enc) or len(stale_ten)):
            self._stale_since = None
            return
        self._stale_since = t if self._stale_since is None else self._stale_since
        if self.mode == "running":
            parts = [f"{name} of cables {[int(i) + 1 for i in idx]}" for name, idx in
                     (("encoder", stale_enc), ("dynamometer", stale_ten)) if len(idx)]
            age = 1e3 * max(meas.encoder_age.max(), meas.tension_age.max())
            self._enter(t, "protective_stop", f"stale {' and '.join(parts)} ({age:.1f} ms > "
                                              f"{1e3 * self.grace:.1f} ms grace)")
        elif self.mode == "protective_stop" and t - self._stale_since >= self.fault_after:
            self._enter(t, "fault", f"sensors stale for {1e3 * (t - self._stale_since):.0f} ms: not trustworthy")

    def read(self, now: float) -> Measurement:
        self.endpoint.read(now)
        enc, ten = self.endpoint.encoder, self.endpoint.tension
        return Measurement(enc.value.copy(), ten.value.copy(), enc.age(now), ten.age(now))

    def update(self, t: float, meas: Measurement) -> ControlOutput | None:
        self.state = "active"
        if not meas.complete:
            # Nothing to control on yet (no frame from some sensor): keep the last command.
            self.missing_measurements += 1
            return None
        self._watchdog(t, meas)
        if self.mode == "fault":
            self.torque = np.zeros_like(self.torque)
            return None
        if self.mode == "protective_stop":
            out = self.controller.step(t, meas.q, replace(self.action, time_scale=0.0))
            self.torque = out.torque
            return out
        out = self.controller.step(t, meas.q, self.action)
        self.torque = out.torque
        rob = self.robot
        self.action = self.safety.step(SafetyInputs(
            t, meas.tau, out.tau_d, out.geometry.u, out.geometry.w, out.geometry.anchors - out.desired.position,
            rob.l_ref - rob.drum_radius * meas.q, rob.stiffness, rob.drum_radius, out.tension_floor))
        return out

    def write(self, now: float, tick: int) -> None:
        self.endpoint.write(self.torque, now, tick)

    def finalize(self) -> None:
        self.state = "finalized"
