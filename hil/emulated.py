"""The emulated plant as a party on the bus: the physics of hil.plant behind the
plant-side endpoint. One `step` = read the torque frames, advance one tick,
publish the encoders and dynamometers stamped with the new time."""

from __future__ import annotations

from drivers.endpoints import PlantEndpoint

from .plant import Plant


class EmulatedPlant:
    def __init__(self, plant: Plant, endpoint: PlantEndpoint):
        self.plant, self.endpoint = plant, endpoint
        self.tick = 0

    def publish(self, now: float) -> None:
        q, tau = self.plant.measure()
        self.endpoint.write(q, tau, now, self.tick)

    def step(self, now: float) -> None:
        self.endpoint.read(now)
        self.plant.advance(self.endpoint.torque.value)
        self.tick += 1
        self.publish(now + self.plant.dt)
