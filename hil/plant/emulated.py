"""The emulated plant as a party on the bus: the physics of hil.plant behind the
plant-side endpoint. One `step` = read the torque frames, advance one tick,
publish the encoders and dynamometers stamped with the new time. Faults of the
scenario (hil.faults) are applied to what is published and to the torques applied."""

from __future__ import annotations

import numpy as np

from hil.drivers.endpoints import PlantEndpoint
from hil.plant.faults import FaultInjector
from hil.plant.physics import Plant


class EmulatedPlant:
    def __init__(self, plant: Plant, endpoint: PlantEndpoint, faults: FaultInjector | None = None):
        self.plant, self.endpoint, self.faults = plant, endpoint, faults
        self.tick = 0
        self.applied = np.zeros(8)

    def publish(self, now: float) -> None:
        q, tau = self.plant.measure()
        if self.faults is not None:
            if self.faults.crashed(now):
                return
            q, tau = self.faults.sensors(now, q, tau)
        self.endpoint.write(q, tau, now, self.tick)

    def step(self, now: float) -> None:
        if self.faults is None or not self.faults.crashed(now):
            self.endpoint.read(now)
            received = self.endpoint.torque.value
            self.applied = received if self.faults is None else self.faults.torque(now, received, self.applied)
        self.plant.advance(self.applied)
        self.tick += 1
        self.publish(now + self.plant.dt)
