"""The supervisor: lifecycle and the read / update / write tick (ros2_control style).

Lifecycle: configured (buses open, model built) -> active (ticking) -> finalized
(log flushed, buses shut). One tick:
  read():   drain the CAN buses into the latest encoder / dynamometer values;
  update(): control with the safety action of the previous tick, then the safety
            pipeline, which gives the action for the next tick (BRIEF, point 5);
  write():  the motor torques, as CAN frames.
Each is timed separately by the loop. The supervisor never sees the plant.
"""

from __future__ import annotations

from dataclasses import dataclass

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
        self.missing_measurements = 0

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
