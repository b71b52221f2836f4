"""The endpoints on both sides of the bus.

Supervisor side: the encoder and dynamometer readers (latest value and the time
of the latest frame per cable, so every sensor's age is known) and the
motor-torque writer. Plant side: their counterparts (torque reader, encoder and
dynamometer writers). Frames that cannot be used are counted, never fatal:
unknown ids, wrong lengths, values that are not finite, error frames, and for an
E2E-protected message (the torque frames) a bad CRC or a counter out of sequence:
such a frame is ignored, as a safety-rated drive does, and the last good one holds. On the
supervisor side every decoded value is also checked against what its sensor can
give (`SensorChecks`): a tension outside the dynamometer's range, a tension frozen
on one value for longer than noise allows, an encoder step faster than the drum can
turn. A rejected value is not used (its sensor ages), and is counted per sensor and
cable, with the length of the current run of rejections, which the supervisor
turns into a protective stop.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import can
import numpy as np

from .canlog import CanLog
from .codec import E2EPacker, FrameError, KindPacker, Layout, MessageCodec
from .codec_kernel import warm as warm_codecs
from .sensor_kernel import encoders_kept, tensions_kept
from .sensor_kernel import warm as warm_sensor_checks

DRIVES_TIMED_OUT = 1         # PLANT_FLAGS bit 0: a drive heard no torque frame within its timeout (and holds at zero)
DRIVES_HOLDING = 2           # PLANT_FLAGS bit 1: the drives are in their holding state (asked by HOLD_STATE)
# SUP_STATE's codes, the one copy in Python of the DBC's VAL_ table (tests/test_codes.py ties every DBC to it): the
# supervisor's modes (hil.runtime.supervisor.Mode) and its end-of-run command.
SUP_STATE_CODES = {"running": 0, "protective_stop": 1, "fault": 2, "hold": 3}
RUNNING_STATE = SUP_STATE_CODES["running"]
HOLD_STATE = SUP_STATE_CODES["hold"]   # the supervisor's end-of-run command, drives to their holding state (zero
#                              torque, brake; torque frames ignored until SUP_STATE says running, 0, again)
MAX_FRAMES_PER_READ = 256     # a read takes at most this many frames (about 30 ticks' worth); the rest waits
MAX_COUNTER_STEP = 3          # an E2E frame's counter may run 1..3 ahead of the last one taken (2 frames lost)


@dataclass
class FrameCounters:
    received: int = 0
    sent: int = 0
    unknown_id: int = 0
    bad_length: int = 0
    not_finite: int = 0
    error_frames: int = 0
    send_errors: int = 0
    foreign_own_id: int = 0       # frames on an id this endpoint sends, from another sender: a second talker
    extended_id: int = 0          # extended-id frames (the layout's ids are standard: never decoded as ours)
    remote_frames: int = 0
    flooded_reads: int = 0        # reads that stopped at MAX_FRAMES_PER_READ with frames still waiting
    bad_crc: int = 0              # E2E frames whose CRC does not hold: ignored
    out_of_sequence: int = 0      # E2E frames repeated, or too far ahead of the last one taken: ignored

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


@dataclass
class Latest:
    """Latest decoded value per cable and when it came (the loop's clock), NaN/-inf before any."""

    value: np.ndarray     # (m,)
    stamp: np.ndarray     # (m,) s

    @classmethod
    def empty(cls, m: int, value: float = np.nan) -> Latest:
        """Nothing heard yet from m cables (each value `value`)."""
        return cls(np.full(m, value), np.full(m, -np.inf))

    def age(self, now: float) -> np.ndarray:
        return now - self.stamp

    def update(self, idx: np.ndarray, values: np.ndarray, now: float, ok: np.ndarray | None = None) -> None:
        """The values of cables idx (0-based), those where `ok` holds, heard at `now`."""
        if ok is not None:
            idx, values = idx[ok], values[ok]
        self.value[idx] = values
        self.stamp[idx] = now


@dataclass(frozen=True)
class SensorChecks:
    tension_min: float = -10.0        # N: below this a dynamometer reading is not a tension
    tension_max: float = 500.0        # N: the dynamometer's full scale
    frozen_ticks: int = 50            # the same tension this many frames in a row: the sensor is stuck
    drum_speed_max: float = 60.0      # rad/s: an encoder step faster than this is not the drum
    encoder_step_slack: float = 1e-4  # rad: quantisation and timing slack on that bound


@dataclass
class Rejections:
    """Rejected values per sensor kind and cable; `run` is the current run of rejections in a row."""

    count: dict[str, np.ndarray]      # (m,) per sensor kind
    run: dict[str, np.ndarray]        # (m,) per sensor kind
    reason: dict[str, list[str]]      # m strings per sensor kind
    in_run: bool = False              # some sensor's latest value was rejected (its run is not zero)

    @classmethod
    def none(cls, m: int) -> Rejections:
        """No rejection yet on m cables."""
        return cls({k: np.zeros(m, int) for k in SENSORS}, {k: np.zeros(m, int) for k in SENSORS},
                   {k: [""] * m for k in SENSORS})

    def mark(self, kind: str, cables: np.ndarray, bad: np.ndarray, why: list[str]) -> None:
        if not bad.any():                 # the 1 kHz case: no Python loop, no strings
            if self.in_run:
                self.run[kind][cables] = 0
                self.in_run = any(r.any() for r in self.run.values())
            return
        self.in_run = True
        for j, i in enumerate(cables):
            if bad[j]:
                self.count[kind][i] += 1
                self.run[kind][i] += 1
                self.reason[kind][i] = why[j]
            else:
                self.run[kind][i] = 0

    def longest_run(self) -> tuple[str, int, int]:
        """(sensor kind, cable index, run length) of the longest current run."""
        kind = max(SENSORS, key=lambda k: self.run[k].max())
        i = int(np.argmax(self.run[kind]))
        return kind, i, int(self.run[kind][i])

    def as_dict(self) -> dict[str, list[int]]:
        return {k: v.tolist() for k, v in self.count.items()}


SENSORS = ("encoder", "dynamometer")


def check_tension(values: np.ndarray, previous: np.ndarray, same: np.ndarray, checks: SensorChecks
                  ) -> tuple[np.ndarray, list[str]]:
    """Which tensions to reject, and why; `same` (frames in a row with an unchanged value) is
    updated in place."""
    same[:] = np.where(values == previous, same + 1, 0)
    out_of_range = (values < checks.tension_min) | (values > checks.tension_max)
    bad = out_of_range | (same >= checks.frozen_ticks)
    if not bad.any():
        return bad, []
    why = [(f"out of range: {v:.2f} N" if r else f"frozen at {v:.2f} N for {int(n)} frames") if b else ""
           for v, r, n, b in zip(values, out_of_range, same, bad, strict=True)]
    return bad, why


def check_encoder(values: np.ndarray, previous: np.ndarray, since: np.ndarray, checks: SensorChecks
                  ) -> tuple[np.ndarray, list[str]]:
    """Which encoder angles to reject: a step from the last accepted one faster than the drum."""
    step = np.abs(values - previous)
    limit = checks.drum_speed_max * since + checks.encoder_step_slack
    bad = np.isfinite(previous) & (step > limit)
    if not bad.any():
        return bad, []
    why = [f"jump of {step[j]:.4f} rad in {1e3 * since[j]:.1f} ms" if bad[j] else "" for j in range(len(values))]
    return bad, why


_new_message = can.Message.__new__


def sent_frame(frame_id: int, data: bytes | bytearray, now: float, channel: str) -> can.Message:
    """The can.Message that can.Message(arbitration_id=frame_id, data=data, is_extended_id=False, timestamp=now,
    channel=channel, is_rx=False) makes (a standard-id data frame, its data a bytearray, dlc its length), made by
    setting its slots: python-can's constructor and its keyword handling cost twice as much, twice a frame."""
    msg = _new_message(can.Message)
    msg.timestamp, msg.arbitration_id, msg.channel, msg.is_rx = now, frame_id, channel, False
    msg.is_extended_id = msg.is_remote_frame = msg.is_error_frame = msg.is_fd = False
    msg.bitrate_switch = msg.error_state_indicator = False
    msg.data = data if type(data) is bytearray else bytearray(data)
    msg.dlc = len(msg.data)
    return msg


class Endpoint:
    """Common part: buses by channel, the layout, counters, the log."""

    def __init__(self, layout: Layout, buses: dict[str, can.BusABC], log: CanLog | None = None,
                 rate_hz: float = 1000.0):
        warm_codecs()                             # the compiled codecs' first calls, before any loop runs
        self.layout, self.buses, self.log = layout, buses, log
        self.rate_hz = rate_hz
        self.counters = FrameCounters()
        self._tx = {m.frame_id: (buses[layout.channel_of[m.frame_id]], layout.channel_of[m.frame_id])
                    for m in layout.messages.values()}
        self._tx_ids: frozenset[int] = frozenset()      # the ids this endpoint sends (set by each side)
        self.foreign_last: tuple[int, str] | None = None  # (id, channel) of the last frame a second talker sent
        self._tx_counter: dict[int, int] = {}     # E2E: the next rolling counter per id sent
        self._rx_counter: dict[int, int] = {}     # E2E: the counter of the last frame taken per id received
        self._every_ticks: dict[int, int] = {}    # ticks between two frames of a periodic message, per id
        # Per bus, what takes its waiting frames, at most so many: the bus's own batch take where it has one
        # (hil.drivers.inprocess), python-can's recv one frame at a time otherwise.
        self._receivers = [(name, getattr(bus, "take", None) or _one_by_one(bus)) for name, bus in buses.items()]
        # Frames outside the layout that a profile takes itself (hil.drivers.cia402's PDOs): {(channel, id):
        # handler(data, now)}, struct.error (a frame of the wrong length) counted as bad_length.
        self._extra_rx: dict[tuple[str, int], Callable[[bytes | bytearray, float], None]] = {}

    def _every(self, codec: MessageCodec) -> int:
        """Ticks between two frames of a periodic (status) message (worked out once per message)."""
        ticks = self._every_ticks.get(codec.frame_id)
        if ticks is None:
            ticks = max(1, round((codec.cycle_time_ms or 0) * self.rate_hz / 1000.0))
            self._every_ticks[codec.frame_id] = ticks
        return ticks

    def _send(self, codec: MessageCodec, values: np.ndarray | list[float], now: float, protect: bool = True) -> None:
        """One frame of `codec` with `values`; an E2E message with the next rolling counter and its CRC (protect=False:
        without them, as a node that does not know the protection)."""
        bus, channel = self._tx[codec.frame_id]
        counter = 0
        if codec.e2e is not None:
            counter = self._tx_counter.get(codec.frame_id, 0)
            self._tx_counter[codec.frame_id] = (counter + 1) % codec.e2e.modulo
        self._put(bus, sent_frame(codec.frame_id, codec.encode(values, counter, protect), now, channel))

    def _send_data(self, codec: MessageCodec, data: bytes | bytearray, now: float) -> None:
        """One frame of `codec` whose data is packed already (an E2E frame's counter moved on by the caller)."""
        bus, channel = self._tx[codec.frame_id]
        self._put(bus, sent_frame(codec.frame_id, data, now, channel))

    def _send_all(self, codecs: list[MessageCodec], frames: list[bytearray], now: float) -> None:
        """A tick's frames of `codecs`, packed already (frames[k] for codecs[k]), in order, each as `_send_data`."""
        tx = self._tx
        for codec, data in zip(codecs, frames, strict=True):
            bus, channel = tx[codec.frame_id]
            self._put(bus, sent_frame(codec.frame_id, data, now, channel))

    def _send_raw(self, channel: str, frame_id: int, data: bytes, now: float) -> None:
        """One frame outside the layout (a profile's own, hil.drivers.cia402) on `channel`, counted and logged."""
        self._put(self.buses[channel], sent_frame(frame_id, data, now, channel))

    def _put(self, bus: can.BusABC, msg: can.Message) -> None:
        """msg onto bus: counted as sent and logged, or counted as a send error (a full queue, a bus gone)."""
        try:
            bus.send(msg)
        except can.CanError:
            self.counters.send_errors += 1
            return
        self.counters.sent += 1
        if self.log is not None:
            self.log.add(msg)

    def _drain(self, now: float):
        """The frames waiting on every bus, decoded: yields (codec, values). At most MAX_FRAMES_PER_READ a read
        (a flood is counted, not drained without bound); error, remote and extended-id frames, unknown ids and
        frames on this endpoint's own ids (another sender's) are counted and not used."""
        budget = MAX_FRAMES_PER_READ
        c = self.counters
        for name, take in self._receivers:
            for msg in take(budget):
                budget -= 1
                c.received += 1
                msg.timestamp, msg.channel, msg.is_rx = now, name, True
                if self.log is not None:
                    self.log.add(msg)
                if msg.is_error_frame:
                    c.error_frames += 1
                    continue
                if msg.is_extended_id:
                    c.extended_id += 1
                    continue
                if msg.is_remote_frame:
                    c.remote_frames += 1
                    continue
                if msg.arbitration_id in self._tx_ids:
                    c.foreign_own_id += 1
                    self.foreign_last = (msg.arbitration_id, name)
                    continue
                if self._extra_rx and (handler := self._extra_rx.get((name, msg.arbitration_id))) is not None:
                    try:
                        handler(msg.data, now)
                    except struct.error:
                        c.bad_length += 1
                    continue
                codec = self.layout.messages.get(msg.arbitration_id)
                if codec is None:
                    self.counters.unknown_id += 1
                    continue
                try:
                    if codec.e2e is not None:
                        counter, crc_ok, values = codec.unpack_protected(msg.data)
                        if not self._in_sequence(codec, counter, crc_ok):
                            continue
                        finite = True                 # integers times a finite scale
                    else:
                        values, finite = codec.decode_values(msg.data)
                except FrameError:
                    self.counters.bad_length += 1
                    continue
                if not finite:
                    self.counters.not_finite += 1
                    continue
                yield codec, values
        if budget == 0:
            c.flooded_reads += 1


    def _in_sequence(self, codec: MessageCodec, counter: int, crc_ok: bool) -> bool:
        """An E2E frame's check: its CRC holds and its counter is 1..MAX_COUNTER_STEP past the last one taken (any,
        for the first); counted when not."""
        if not crc_ok:
            self.counters.bad_crc += 1
            return False
        last = self._rx_counter.get(codec.frame_id)
        if last is not None and not 1 <= (counter - last) % codec.e2e.modulo <= MAX_COUNTER_STEP:
            self.counters.out_of_sequence += 1
            return False
        self._rx_counter[codec.frame_id] = counter
        return True


class SupervisorEndpoint(Endpoint):
    """Reads encoders and dynamometers, writes motor torques and the heartbeat."""

    def __init__(self, layout: Layout, buses: dict[str, can.BusABC], log: CanLog | None = None,
                 rate_hz: float = 1000.0, checks: SensorChecks | None = None):
        super().__init__(layout, buses, log, rate_hz)
        m = layout.n_cables
        self.encoder, self.tension = Latest.empty(m), Latest.empty(m)
        self.checks = checks or SensorChecks()
        self.rejections = Rejections.none(m)
        self._same = np.zeros(m, np.int64)
        self._min_dt = 1.0 / rate_hz                 # s: the least time an encoder step is taken over
        warm_sensor_checks()
        self._cables = np.arange(m)
        self._last_tension = np.full(m, np.nan)
        self.sensed_since_status: int | None = None   # reads with sensor frames since the last status frame
        self.plant_flags = 0                           # PLANT_FLAGS of the last status frame (bit 0: drives timed out)
        self.drive_fault: str | None = None            # why a drive cannot be trusted (CiA 402: EMCY, heartbeat lost)
        # The safety controller's ESTOP_STATUS (absent from the layout: no e-stop input): the button, and when its
        # counter last moved (its heartbeat; a counter that stays is a controller that stopped, not one alive).
        self.has_estop = "ESTOP_STATUS" in _names(layout)
        self.estop_pressed = False
        self.estop_heard = -np.inf
        self._estop_counter: int | None = None
        self._torque = layout.of_kind("TORQUE")
        self._torque_index = [_index_of(c.cables) for c in self._torque]
        # The torque frames packed in one compiled call where they are all E2E-protected cable frames.
        self._torque_packer = E2EPacker(self._torque) if E2EPacker.fits(self._torque) else None
        self._status = layout.by_name("SUPERVISOR_STATUS") if "SUPERVISOR_STATUS" in _names(layout) else None
        self._tx_ids = frozenset(c.frame_id for c in (*self._torque, *([self._status] if self._status else [])))
        # One tick's values per sensor kind before they are checked: plain lists (cheaper than numpy per frame).
        self._batch = {kind: ([0.0] * m, [False] * m) for kind in ("ENCODER", "TENSION")}
        # Per sensor frame id: (kind, its batch, where its cables sit in it (a slice when they are consecutive,
        # else None), a True per cable).
        self._slots = {c.frame_id: (c.kind, self._batch[c.kind], at if isinstance(at := _index_of(c.cables), slice)
                                    else None, [True] * len(c.cables))
                       for c in layout.messages.values() if c.kind in self._batch}

    def read(self, now: float) -> None:
        """Every waiting frame: the encoder and dynamometer values checked and kept (`encoder`, `tension`).

        The values of one tick are checked together, once per sensor kind (a batch); a second frame for a
        cable already in the batch first closes it, so that each frame is checked against the one before it."""
        slots = self._slots
        sensed = self._sensed = False
        for codec, values in self._drain(now):
            if (slot := slots.get(codec.frame_id)) is not None:
                sensed = True
                kind, batch, at, marks = slot
                vals, new = batch
                if at is not None:                       # consecutive cables: list slices
                    if True in new[at]:
                        self._check(kind, batch, now)
                    vals[at], new[at] = values, marks
                    continue
                cables = codec.cables
                for i in cables:
                    if new[i]:
                        self._check(kind, batch, now)
                        break
                for i, v in zip(cables, values, strict=True):
                    vals[i], new[i] = v, True
            elif codec.name == "PLANT_STATUS":
                self.sensed_since_status = 0
                self.plant_flags = int(values[1])
            elif codec.name == "ESTOP_STATUS":
                self.estop_pressed = values[0] >= 0.5
                if int(values[1]) != self._estop_counter:
                    self._estop_counter, self.estop_heard = int(values[1]), now
        sensed = sensed or self._sensed                      # frames a profile took itself (the PDOs of cia402)
        if sensed and self.sensed_since_status is not None:
            self.sensed_since_status += 1
        for kind, batch in self._batch.items():
            if any(batch[1]):
                self._check(kind, batch, now)

    def _check(self, kind: str, batch: tuple[list[float], list[bool]], now: float) -> None:
        """The batch's values checked and the good ones kept; the batch emptied."""
        values_in, new = batch
        if all(new) and self._all_good(kind, values_in, now):
            new[:] = [False] * len(new)
            return
        idx = np.flatnonzero(new)
        values = np.array(values_in)[idx]
        if kind == "ENCODER":
            since = np.maximum(now - self.encoder.stamp[idx], 1.0 / self.rate_hz)
            bad, why = check_encoder(values, self.encoder.value[idx], since, self.checks)
            self.rejections.mark("encoder", idx, bad, why)
            self.encoder.update(idx, values, now, ~bad)
        else:
            same = self._same[idx]
            bad, why = check_tension(values, self._last_tension[idx], same, self.checks)
            self._same[idx], self._last_tension[idx] = same, values
            self.rejections.mark("dynamometer", idx, bad, why)
            self.tension.update(idx, values, now, ~bad)
        new[:] = [False] * len(new)

    def _all_good(self, kind: str, values: list[float], now: float) -> bool:
        """A whole tick of one sensor kind kept at once if no value is rejected (the 1 kHz case, in one compiled call,
        hil.drivers.sensor_kernel); False, with nothing changed, otherwise."""
        c, tick = self.checks, np.array(values)
        if kind == "ENCODER":
            sensor = "encoder"
            if not encoders_kept(tick, self.encoder.value, self.encoder.stamp, now, self._min_dt, c.drum_speed_max,
                                 c.encoder_step_slack):
                return False
        else:
            sensor = "dynamometer"
            if not tensions_kept(tick, self._last_tension, self._same, c.tension_min, c.tension_max, c.frozen_ticks,
                                 self.tension.value, self.tension.stamp, now):
                return False
        if self.rejections.in_run:
            self.rejections.mark(sensor, self._cables, np.zeros(len(values), bool), [])
        return True

    def heartbeat_silence(self) -> int | None:
        """Reads that brought sensor frames since the plant's status frame was last heard; None before the first
        one (or without PLANT_STATUS in the layout). Counted in reads, not seconds: a loop that stalled has
        heard nothing either, and a silent bus is the sensor watchdog's."""
        return self.sensed_since_status

    def write(self, torque: np.ndarray, now: float, tick: int, state: int = 0) -> None:
        """The torque frames (N m, (m,)), and every cycle of SUPERVISOR_STATUS the tick and the mode's code."""
        values, counters = np.asarray(torque, np.float64), self._tx_counter
        packer = self._torque_packer
        frames = None if packer is None else packer.pack(values, [counters.get(c.frame_id, 0) for c in self._torque])
        if frames is None:                        # no packer, or a NaN: the per-frame path (which raises on it)
            for codec, at in zip(self._torque, self._torque_index, strict=True):
                self._send(codec, values[at], now)
        else:
            for codec in self._torque:
                counters[codec.frame_id] = (counters.get(codec.frame_id, 0) + 1) % codec.e2e.modulo
            self._send_all(self._torque, frames, now)
        if self._status is not None and tick % self._every(self._status) == 0:
            self._send(self._status, np.array([tick, state], float), now)

    def write_hold(self, now: float, tick: int) -> bool:
        """Zero torque frames, then SUPERVISOR_STATUS with HOLD_STATE at once: the drives to their holding state.
        False (only the zero torques sent) without SUPERVISOR_STATUS in the layout."""
        for codec in self._torque:
            self._send(codec, np.zeros(len(codec.cables)), now)
        if self._status is None:
            return False
        self._send(self._status, np.array([tick, HOLD_STATE], float), now)
        return True


class PlantEndpoint(Endpoint):
    """Reads motor torques, writes encoders, dynamometers and the plant heartbeat."""

    def __init__(self, layout: Layout, buses: dict[str, can.BusABC], log: CanLog | None = None,
                 rate_hz: float = 1000.0):
        super().__init__(layout, buses, log, rate_hz)
        self.torque = Latest.empty(layout.n_cables, value=0.0)
        self.supervisor_state: int | None = None       # SUP_STATE of the supervisor's last status frame
        self._encoder = layout.of_kind("ENCODER")
        self._tension = layout.of_kind("TENSION")
        # Each sensor kind's frames packed in one compiled call where the DBC allows it (struct path, no E2E); made at
        # the first write, from the kinds' frames as a profile left them (cia402 sends the positions in its TPDOs).
        self._packers: list[KindPacker | None] | None = None
        self._cables = {m.frame_id: _index_of(m.cables) for m in layout.of_kind("TORQUE")}
        self._status = layout.by_name("PLANT_STATUS") if "PLANT_STATUS" in _names(layout) else None
        self._estop = layout.by_name("ESTOP_STATUS") if "ESTOP_STATUS" in _names(layout) else None
        self.estop_counter = 0
        self._tx_ids = frozenset(c.frame_id for c in (*self._encoder, *self._tension,
                                                      *([self._status] if self._status else []),
                                                      *([self._estop] if self._estop else [])))

    def read(self, now: float) -> None:
        """Every waiting frame: the torques kept (`torque`), the supervisor's state from its status frame."""
        for codec, values in self._drain(now):
            if codec.kind == "TORQUE":
                at = self._cables[codec.frame_id]
                self.torque.value[at], self.torque.stamp[at] = values, now
            elif codec.name == "SUPERVISOR_STATUS":
                self.supervisor_state = int(values[1])

    def drive_faults(self, emcy: dict[int, int], silent: set[int]) -> None:
        """Faults of CiA 402 drives ({cable: EMCY code}, cables whose heartbeat is silent): none with DBC frames."""

    def write(self, q: np.ndarray, tau: np.ndarray, now: float, tick: int, flags: int = 0) -> None:
        """A frame is sent when every value it carries exists (NaN: a dropped sensor, hil.faults). q and tau (m,)
        float64 (rad, N)."""
        if self._packers is None:
            self._packers = [KindPacker(c) if KindPacker.fits(c) else None for c in (self._encoder, self._tension)]
        for codecs, packer, values in ((self._encoder, self._packers[0], q), (self._tension, self._packers[1], tau)):
            if packer is not None and (frames := packer.pack(values)) is not None:    # None: a NaN in the tick
                self._send_all(codecs, frames, now)
                continue
            source = values.tolist()                                     # plain floats
            total = sum(source)
            whole = total == total                                       # no NaN in the tick (a NaN sum has one)
            for codec in codecs:
                carried = [source[i] for i in codec.cables]
                if whole or not any(v != v for v in carried):            # a frame with a NaN is not sent
                    self._send(codec, carried, now)
        if self._status is not None and tick % self._every(self._status) == 0:
            self._send(self._status, np.array([tick, flags], float), now)

    def write_estop(self, pressed: bool, now: float, tick: int, advance: bool = True) -> None:
        """The emulated safety controller's ESTOP_STATUS, every cycle of it: the button, and the counter moved on
        by one (advance False: it stays, as a controller's that stopped would). Nothing without it in the layout."""
        if self._estop is not None and tick % self._every(self._estop) == 0:
            self.estop_counter = (self.estop_counter + advance) % 256
            self._send(self._estop, np.array([float(pressed), self.estop_counter]), now)


def _one_by_one(bus: can.BusABC) -> Callable[[int], Iterator[can.Message]]:
    """take(most) for a bus without one: its frames by python-can's recv(timeout=0), pulled one at a time as they are
    used (a frame that comes meanwhile is taken too), at most `most`."""
    def take(most: int) -> Iterator[can.Message]:
        while most > 0 and (msg := bus.recv(timeout=0.0)) is not None:
            most -= 1
            yield msg
    return take


def _index_of(cables: tuple[int, ...]) -> slice | np.ndarray:
    """Where a frame's cables sit in an (m,) array: a slice when they are consecutive (cheaper to assign)."""
    if list(cables) == list(range(cables[0], cables[0] + len(cables))):
        return slice(cables[0], cables[0] + len(cables))
    return np.array(cables, int)


def _names(layout: Layout) -> set[str]:
    return {m.name for m in layout.messages.values()}

