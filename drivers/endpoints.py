"""The endpoints on both sides of the bus.

Supervisor side: the encoder and dynamometer readers (latest value and the time
of the latest frame per cable, so every sensor's age is known) and the
motor-torque writer. Plant side: their counterparts (torque reader, encoder and
dynamometer writers). Frames that cannot be used are counted, never fatal:
unknown ids, wrong lengths, values that are not finite, error frames.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import can
import numpy as np

from .canlog import CanLog
from .codec import FrameError, Layout, MessageCodec

N = 8


@dataclass
class FrameCounters:
    received: int = 0
    sent: int = 0
    unknown_id: int = 0
    bad_length: int = 0
    not_finite: int = 0
    error_frames: int = 0
    send_errors: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


@dataclass
class Latest:
    """Latest decoded value per cable and when it came (the loop's clock), NaN/-inf before any."""

    value: np.ndarray = field(default_factory=lambda: np.full(N, np.nan))
    stamp: np.ndarray = field(default_factory=lambda: np.full(N, -np.inf))

    def age(self, now: float) -> np.ndarray:
        return now - self.stamp

    def update(self, codec: MessageCodec, values: np.ndarray, now: float) -> None:
        idx = list(codec.cables)
        self.value[idx] = values
        self.stamp[idx] = now


class Endpoint:
    """Common part: buses by channel, the layout, counters, the log."""

    def __init__(self, layout: Layout, buses: dict[str, can.BusABC], log: CanLog | None = None,
                 rate_hz: float = 1000.0):
        self.layout, self.buses, self.log = layout, buses, log
        self.rate_hz = rate_hz
        self.counters = FrameCounters()
        self._tx = {m.frame_id: (m, buses[layout.channel_of[m.frame_id]]) for m in layout.messages.values()}

    def _every(self, codec: MessageCodec) -> int:
        """Ticks between two frames of a periodic (status) message."""
        return max(1, round((codec.cycle_time_ms or 0) * self.rate_hz / 1000.0))

    def _send(self, codec: MessageCodec, values: np.ndarray, now: float) -> None:
        _, bus = self._tx[codec.frame_id]
        msg = can.Message(
            arbitration_id=codec.frame_id, data=codec.encode(values), is_extended_id=False,
            timestamp=now, channel=self.layout.channel_of[codec.frame_id], is_rx=False,
        )
        try:
            bus.send(msg)
        except can.CanError:
            self.counters.send_errors += 1
            return
        self.counters.sent += 1
        if self.log is not None:
            self.log.add(msg)

    def _drain(self, now: float):
        """Every frame waiting on every bus, decoded: yields (codec, values)."""
        for name, bus in self.buses.items():
            while (msg := bus.recv(timeout=0.0)) is not None:
                self.counters.received += 1
                msg.timestamp, msg.channel, msg.is_rx = now, name, True
                if self.log is not None:
                    self.log.add(msg)
                if msg.is_error_frame:
                    self.counters.error_frames += 1
                    continue
                codec = self.layout.messages.get(msg.arbitration_id)
                if codec is None:
                    self.counters.unknown_id += 1
                    continue
                try:
                    values = codec.decode(msg.data)
                except FrameError:
                    self.counters.bad_length += 1
                    continue
                if not np.all(np.isfinite(values)):
                    self.counters.not_finite += 1
                    continue
                yield codec, values


class SupervisorEndpoint(Endpoint):
    """Reads encoders and dynamometers, writes motor torques and the heartbeat."""

    def __init__(self, layout: Layout, buses: dict[str, can.BusABC], log: CanLog | None = None,
                 rate_hz: float = 1000.0):
        super().__init__(layout, buses, log, rate_hz)
        self.encoder, self.tension = Latest(), Latest()
        self.plant_tick = -1
        self._torque = layout.of_kind("TORQUE")
        self._status = layout.by_name("SUPERVISOR_STATUS") if "SUPERVISOR_STATUS" in _names(layout) else None

    def read(self, now: float) -> None:
        for codec, values in self._drain(now):
            if codec.kind == "ENCODER":
                self.encoder.update(codec, values, now)
            elif codec.kind == "TENSION":
                self.tension.update(codec, values, now)
            elif codec.name == "PLANT_STATUS":
                self.plant_tick = int(values[0])

    def write(self, torque: np.ndarray, now: float, tick: int, state: int = 0) -> None:
        for codec in self._torque:
            self._send(codec, torque[list(codec.cables)], now)
        if self._status is not None and tick % self._every(self._status) == 0:
            self._send(self._status, np.array([tick, state], float), now)


class PlantEndpoint(Endpoint):
    """Reads motor torques, writes encoders, dynamometers and the plant heartbeat."""

    def __init__(self, layout: Layout, buses: dict[str, can.BusABC], log: CanLog | None = None,
                 rate_hz: float = 1000.0):
        super().__init__(layout, buses, log, rate_hz)
        self.torque = Latest(value=np.zeros(N))
        self._encoder = layout.of_kind("ENCODER")
        self._tension = layout.of_kind("TENSION")
        self._status = layout.by_name("PLANT_STATUS") if "PLANT_STATUS" in _names(layout) else None

    def read(self, now: float) -> None:
        for codec, values in self._drain(now):
            if codec.kind == "TORQUE":
                self.torque.update(codec, values, now)

    def write(self, q: np.ndarray, tau: np.ndarray, now: float, tick: int, flags: int = 0) -> None:
        for codec in self._encoder:
            self._send(codec, q[list(codec.cables)], now)
        for codec in self._tension:
            self._send(codec, tau[list(codec.cables)], now)
        if self._status is not None and tick % self._every(self._status) == 0:
            self._send(self._status, np.array([tick, flags], float), now)


def _names(layout: Layout) -> set[str]:
    return {m.name for m in layout.messages.values()}

