"""Frame codecs derived from the DBC.

cantools reads the DBC and stays the reference codec. For the 1 kHz path, each
message whose signals are all byte-aligned little-endian integers of 8, 16 or
32 bits is compiled to one struct format (the same layout, read from the DBC),
which packs and unpacks a whole frame in one call; any other message falls back
to cantools. Tests check the two against each other on random values.

Signals are named KIND_<cable> (TORQUE_3, ENCODER_7, TENSION_1); a message maps
to a kind and the 0-based cable indices of its signals, in signal order. A message
may also carry an end-to-end protection (E2E): a signal named <ANY>_COUNTER (a rolling
counter) and one named <ANY>_CRC (one whole byte: CRC-8 SAE J1850, the CRC of AUTOSAR's
E2E profile 1, over the frame id's two bytes and every other byte of the frame). Such a
message is packed as one little-endian bit field (any signal lengths), still in one call
per frame.
"""

from __future__ import annotations

import operator
import re
import struct
from dataclasses import dataclass
from pathlib import Path

import cantools
import numpy as np

from .codec_kernel import pack_e2e_frames_into, pack_e2e_into, pack_into, unpack_e2e_into
from .errors import LayoutError

_CABLE_SIGNAL = re.compile(r"^(TORQUE|ENCODER|TENSION)_([1-9][0-9]?)$")    # cables 1..99
_E2E_SIGNAL = re.compile(r"^[A-Z0-9_]*_(COUNTER|CRC)$")


def _crc8_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return table


_CRC8 = _crc8_table()
_CRC8_TABLE = np.array(_CRC8, np.int64)       # the same, for the compiled E2E packing


def crc8_sae_j1850(data: bytes) -> int:
    """CRC-8 SAE J1850 (polynomial 0x1D, initial value and final XOR 0xFF; its check value on b"123456789" is
    0x4B), the CRC of AUTOSAR's E2E profile 1."""
    return _crc8_run(0xFF, data) ^ 0xFF


def _crc8_run(crc: int, data) -> int:
    """The CRC-8 SAE J1850 register after `data` from register value `crc` (no final XOR)."""
    table = _CRC8
    for b in data:
        crc = table[crc ^ b]
    return crc


@dataclass(frozen=True)
class E2E:
    """Where a message carries its rolling counter (bit start, length) and its CRC byte."""

    counter_start: int
    counter_bits: int
    crc_byte: int

    @property
    def modulo(self) -> int:
        return 1 << self.counter_bits
_FORMATS = {(8, False): "B", (8, True): "b", (16, False): "H", (16, True): "h", (32, False): "I", (32, True): "i"}


class FrameError(ValueError):
    """A frame that cannot be decoded: wrong length, bad value."""


@dataclass(frozen=True)
class MessageCodec:
    frame_id: int
    name: str
    length: int
    kind: str | None              # TORQUE | ENCODER | TENSION | None (status frames)
    cables: tuple[int, ...]       # 0-based cable per signal, for cable frames
    scale: np.ndarray
    offset: np.ndarray
    raw_min: np.ndarray
    raw_max: np.ndarray
    cycle_time_ms: int | None
    message: cantools.database.can.Message
    _struct: struct.Struct | None
    e2e: E2E | None = None
    _bits: tuple[tuple[int, int, bool], ...] | None = None     # (start, length, signed) per value: the bit-field path

    @classmethod
    def from_message(cls, m: cantools.database.can.Message) -> MessageCodec:
        """Raises ValueError for a message that mixes cable signals with others, a signal of scale 0, or an E2E
        pair that is not a little-endian counter and one whole byte of CRC."""
        e2e_sigs = {_E2E_SIGNAL.match(s.name).group(1): s for s in m.signals if _E2E_SIGNAL.match(s.name)}
        sigs = sorted((s for s in m.signals if not _E2E_SIGNAL.match(s.name)), key=lambda s: s.start)
        zero = [s.name for s in sigs if not s.scale]
        if zero:
            raise ValueError(f"signal {zero[0]} has scale 0: every value would decode the same")
        kinds = {_CABLE_SIGNAL.match(s.name).group(1) if _CABLE_SIGNAL.match(s.name) else None for s in sigs}
        if len(kinds) != 1:
            raise ValueError(f"{m.name}: mixes cable signals with others")
        kind = kinds.pop()
        cables = tuple(int(_CABLE_SIGNAL.match(s.name).group(2)) - 1 for s in sigs) if kind else ()
        e2e = _e2e_of(m, e2e_sigs) if e2e_sigs else None
        fmt, pos = "<", 0
        for s in sigs:
            code = _FORMATS.get((s.length, s.is_signed))
            if code is None or s.byte_order != "little_endian" or s.start != pos or s.start % 8:
                fmt = ""
                break
            fmt += code
            pos += s.length
        if fmt and pos < 8 * m.length:
            fmt += f"{m.length - pos // 8}x"
        bits = None
        if e2e is not None:
            if any(s.byte_order != "little_endian" for s in sigs):
                raise ValueError(f"{m.name}: an E2E-protected message must be little-endian throughout")
            fmt, bits = "", tuple((s.start, s.length, s.is_signed) for s in sigs)
        lo = np.array([-(2 ** (s.length - 1)) if s.is_signed else 0 for s in sigs], float)
        hi = np.array([2 ** (s.length - 1) - 1 if s.is_signed else 2**s.length - 1 for s in sigs], float)
        return cls(
            m.frame_id, m.name, m.length, kind, cables,
            np.array([s.scale for s in sigs], float), np.array([s.offset for s in sigs], float),
            lo, hi, m.cycle_time, m, struct.Struct(fmt) if fmt else None, e2e, bits,
        )

    def __post_init__(self) -> None:
        object.__setattr__(self, "_scale", self.scale.tolist())
        object.__setattr__(self, "_offset", self.offset.tolist())
        object.__setattr__(self, "_lo", self.raw_min.tolist())
        object.__setattr__(self, "_hi", self.raw_max.tolist())
        bits = self._bits or ()
        object.__setattr__(self, "_starts", [start for start, _, _ in bits])
        object.__setattr__(self, "_masks", [(1 << length) - 1 for _, length, _ in bits])
        object.__setattr__(self, "_lo_int", [int(v) for v in self._lo])
        object.__setattr__(self, "_hi_int", [int(v) for v in self._hi])
        # The E2E CRC's register after the frame id's two bytes (its data id), which every frame of the id starts with.
        object.__setattr__(self, "_crc_after_id", _crc8_run(0xFF, self.frame_id.to_bytes(2, "little")))
        # The compiled E2E packing's per-signal arrays (hil.drivers.codec_kernel.pack_e2e_into).
        object.__setattr__(self, "_e2e_arrays", None if self._bits is None or self.e2e is None else (
            self.scale.copy(), self.offset.copy(), self.raw_min.copy(), self.raw_max.copy(),
            np.array(self._starts, np.int64), np.array(self._masks, np.int64)))
        object.__setattr__(self, "_e2e_unpack", None if self._bits is None or self.e2e is None else (
            self.scale.copy(), self.offset.copy(), np.array(self._starts, np.int64), np.array(self._masks, np.int64),
            np.array([signed for _, _, signed in self._bits], np.bool_)))
        # Decoded as raw * scale alone: the struct path with offsets 0 and positive scales (adding an offset of 0
        # would only turn a -0.0 into 0.0, which a positive scale never makes).
        object.__setattr__(self, "_scaled_only", self._struct is not None and not self.offset.any()
                           and bool((self.scale > 0).all()))

    @property
    def signal_names(self) -> list[str]:
        """The value signals (not the E2E pair), in signal order."""
        return [s.name for s in sorted(self.message.signals, key=lambda s: s.start) if not _E2E_SIGNAL.match(s.name)]

    def encode(self, values: np.ndarray, counter: int = 0, protect: bool = True) -> bytes:
        """Physical values, in signal order, saturated to the signals' raw range; with E2E, the rolling counter
        (taken modulo its range) and the CRC (protect=False: counter and CRC bytes left 0, as a node that does not
        know the protection would send)."""
        if self._e2e_arrays is not None and protect:
            return self._encode_e2e(values, counter)
        if self._struct is not None or self._bits is not None:
            raw = self._raw_of(values)
        else:
            raw = np.clip(np.rint((np.asarray(values, float) - self.offset) / self.scale), self.raw_min, self.raw_max)
        if self._struct is not None:
            return self._struct.pack(*raw)
        if self._bits is not None:
            word = 0
            for r, start, mask in zip(raw, self._starts, self._masks, strict=False):     # raw: one per signal
                word |= (r & mask) << start
            e2e = self.e2e
            if e2e is None or not protect:
                return word.to_bytes(self.length, "little")
            word |= (counter % e2e.modulo) << e2e.counter_start
            # The CRC byte is 0 in word: the CRC over the others, then or-ed into its place.
            return (word | self.crc_of(word.to_bytes(self.length, "little")) << (8 * e2e.crc_byte)).to_bytes(
                self.length, "little")
        return self.message.encode(dict(zip(self.signal_names, raw * self.scale + self.offset, strict=True)))

    def _encode_e2e(self, values, counter: int) -> bytes:
        """encode of an E2E frame, in one compiled call (the bit field, the counter and the CRC)."""
        vals = np.asarray(values, np.float64)
        if vals.shape != (len(self._scale),):
            raise ValueError(f"{self.name}: {vals.size} values for {len(self._scale)} signals")
        out = bytearray(self.length)
        e2e = self.e2e
        if pack_e2e_into(vals, *self._e2e_arrays, counter % e2e.modulo, e2e.counter_start, e2e.crc_byte,
                         self._crc_after_id, _CRC8_TABLE, out) >= 0:
            raise ValueError(f"{self.name}: NaN has no raw value")
        return bytes(out)

    def _raw_of(self, values) -> list[int]:
        """The raw integers of physical values: (value - offset) / scale saturated to the raw range, then rounded
        half to even (np.rint's rule), in plain Python: a frame's few values cost less than numpy's calls on them.
        ValueError for a NaN (no raw value stands for it)."""
        vals = values.tolist() if isinstance(values, np.ndarray) else values if type(values) is list else [
            float(v) for v in values]
        if len(vals) != len(self._scale):
            raise ValueError(f"{self.name}: {len(vals)} values for {len(self._scale)} signals")
        out = []
        for v, sc, off, lo, hi in zip(vals, self._scale, self._offset, self._lo_int, self._hi_int, strict=False):
            x = (v - off) / sc
            if x != x:
                raise ValueError(f"{self.name}: NaN has no raw value")
            out.append(lo if x <= lo else hi if x >= hi else round(x))
        return out

    def crc_of(self, data: bytes | bytearray) -> int:
        """The E2E CRC of a frame's data: over the frame id (2 bytes, little-endian) and every byte but the CRC's."""
        k = self.e2e.crc_byte
        return _crc8_run(_crc8_run(self._crc_after_id, data[:k]), data[k + 1:]) ^ 0xFF

    def protection(self, data: bytes | bytearray) -> tuple[int, bool]:
        """An E2E frame's rolling counter and whether its CRC holds (FrameError on a frame of the wrong length)."""
        if len(data) != self.length:
            raise FrameError(f"{self.name}: {len(data)} bytes, expected {self.length}")
        e2e = self.e2e
        counter = (int.from_bytes(data, "little") >> e2e.counter_start) & (e2e.modulo - 1)
        return counter, data[e2e.crc_byte] == self.crc_of(data)

    def unpack_protected(self, data: bytes | bytearray) -> tuple[int, bool, list[float]]:
        """An E2E frame's rolling counter, whether its CRC holds, and its values (those of decode_values), in one
        compiled call; FrameError on a frame of the wrong length. Only for a codec with E2E."""
        if len(data) != self.length:
            raise FrameError(f"{self.name}: {len(data)} bytes, expected {self.length}")
        e2e, out = self.e2e, np.empty(len(self._scale))
        word = unpack_e2e_into(data, *self._e2e_unpack, e2e.counter_start, e2e.modulo - 1, e2e.crc_byte,
                               self._crc_after_id, _CRC8_TABLE, out)
        return word >> 1, bool(word & 1), out.tolist()

    def decode_values(self, data: bytes | bytearray) -> tuple[list[float], bool]:
        """decode as a list of floats, and whether every value is finite for sure (the struct path's integers
        are); the same numbers as `decode`. FrameError on a frame of the wrong length."""
        if self._struct is None and self._bits is None:
            values = self.decode(data)
            return values.tolist(), bool(np.all(np.isfinite(values)))
        if len(data) != self.length:
            raise FrameError(f"{self.name}: {len(data)} bytes, expected {self.length}")
        if self._scaled_only:
            return list(map(operator.mul, self._struct.unpack(data), self._scale)), True
        return [r * s + o for r, s, o in zip(self._raw(data), self._scale, self._offset, strict=True)], True

    def _raw(self, data: bytes | bytearray) -> tuple[int, ...] | list[int]:
        """The raw integers of a frame of the right length (struct or bit-field path)."""
        if self._struct is not None:
            return self._struct.unpack(data)
        word, out = int.from_bytes(data, "little"), []
        for start, length, signed in self._bits:
            v = (word >> start) & ((1 << length) - 1)
            out.append(v - (1 << length) if signed and v >> (length - 1) else v)
        return out

    def decode(self, data: bytes | bytearray) -> np.ndarray:
        """Physical values in signal order; FrameError on a frame of the wrong length."""
        if len(data) != self.length:
            raise FrameError(f"{self.name}: {len(data)} bytes, expected {self.length}")
        if self._struct is not None or self._bits is not None:
            return np.array(self._raw(data), float) * self.scale + self.offset
        d = self.message.decode(bytes(data), decode_choices=False, scaling=True)
        return np.array([float(d[n]) for n in self.signal_names])


def _e2e_of(m: cantools.database.can.Message, pair: dict) -> E2E:
    """The E2E of a message with <ANY>_COUNTER and <ANY>_CRC signals; ValueError if they are not usable."""
    counter, crc = pair.get("COUNTER"), pair.get("CRC")
    if counter is None or crc is None:
        raise ValueError(f"{m.name}: an E2E protection needs both a _COUNTER and a _CRC signal")
    if (crc.length != 8 or crc.start % 8 or crc.byte_order != "little_endian" or crc.is_signed
            or counter.byte_order != "little_endian" or counter.is_signed or not 2 <= counter.length <= 8):
        raise ValueError(f"{m.name}: the E2E CRC must be one whole unsigned byte and the counter 2..8 unsigned "
                         "little-endian bits")
    return E2E(counter.start, counter.length, crc.start // 8)


class KindPacker:
    """Every frame of one kind packed from a tick's values in one compiled call (hil.drivers.codec_kernel): frame k's
    data is byte for byte codecs[k].encode(its values), for codecs on the struct path without E2E (`fits`)."""

    def __init__(self, codecs: list[MessageCodec] | tuple[MessageCodec, ...]):
        """ValueError for a codec that does not fit."""
        if not self.fits(codecs):
            raise ValueError("KindPacker: every codec must be on the struct path, without E2E")
        self.codecs = tuple(codecs)
        cable, scale, offset, lo, hi, at, nbytes, spans = [], [], [], [], [], [], [], []
        base = 0
        for c in self.codecs:
            sigs = sorted((s for s in c.message.signals if not _E2E_SIGNAL.match(s.name)), key=lambda s: s.start)
            for j, s in enumerate(sigs):
                cable.append(c.cables[j])
                at.append(base + s.start // 8)
                nbytes.append(s.length // 8)
            scale += c._scale
            offset += c._offset
            lo += c._lo
            hi += c._hi
            spans.append((base, base + c.length))
            base += c.length
        self._slots = (np.array(cable, np.int64), np.array(scale), np.array(offset), np.array(lo), np.array(hi),
                       np.array(at, np.int64), np.array(nbytes, np.int64))
        self._buf = bytearray(base)
        self._spans = spans

    @staticmethod
    def fits(codecs) -> bool:
        """True when every codec is a cable frame on the struct path, without E2E (and there is one at least)."""
        return bool(codecs) and all(c._struct is not None and c.e2e is None and c.kind is not None for c in codecs)

    def pack(self, values: np.ndarray) -> list[bytearray] | None:
        """Each codec's frame data from values ((m,) float64, physical units, by cable index); None when a value one
        of the frames carries is NaN (no raw value stands for it)."""
        buf = self._buf
        if pack_into(values, *self._slots, buf) >= 0:
            return None
        return [buf[a:b] for a, b in self._spans]


class E2EPacker:
    """Every E2E frame of one kind packed from a tick's values and their rolling counters in one compiled call
    (hil.drivers.codec_kernel.pack_e2e_frames_into): frame k's data is byte for byte codecs[k].encode(its values,
    counters[k]), for cable frames with E2E (`fits`)."""

    def __init__(self, codecs: list[MessageCodec] | tuple[MessageCodec, ...]):
        """ValueError for a codec that does not fit."""
        if not self.fits(codecs):
            raise ValueError("E2EPacker: every codec must be a cable frame with E2E")
        self.codecs = tuple(codecs)
        cable, first, base, at = [], [0], [], 0
        for c in self.codecs:
            cable += c.cables
            first.append(first[-1] + len(c.cables))
            base.append(at)
            at += c.length
        per_value = [np.concatenate([c._e2e_arrays[i] for c in self.codecs]) for i in range(6)]
        self._counters = np.zeros(len(self.codecs), np.int64)
        self._args = (np.array(cable, np.int64), *per_value, np.array(first, np.int64), self._counters,
                      np.array([c.e2e.modulo for c in self.codecs], np.int64),
                      np.array([c.e2e.counter_start for c in self.codecs], np.int64),
                      np.array([c.e2e.crc_byte for c in self.codecs], np.int64),
                      np.array([c._crc_after_id for c in self.codecs], np.int64), np.array(base, np.int64),
                      np.array([c.length for c in self.codecs], np.int64), _CRC8_TABLE)
        self._buf = bytearray(at)
        self._spans = [(b, b + c.length) for b, c in zip(base, self.codecs, strict=True)]

    @staticmethod
    def fits(codecs) -> bool:
        """True when every codec is a cable frame on the E2E bit-field path (and there is one at least)."""
        return bool(codecs) and all(c._e2e_arrays is not None and c.kind is not None for c in codecs)

    def pack(self, values: np.ndarray, counters: list[int]) -> list[bytearray] | None:
        """Each codec's frame data from values ((m,) float64, physical units, by cable index) and its rolling counter
        (taken modulo its range); None when a value one of the frames carries is NaN."""
        held = self._counters
        for f, n in enumerate(counters):          # element by element: cheaper than numpy's slice assignment
            held[f] = n
        buf = self._buf
        if pack_e2e_frames_into(values, *self._args, buf) >= 0:
            return None
        return [buf[a:b] for a, b in self._spans]


@dataclass(frozen=True)
class Layout:
    """The DBC, compiled, with the channel that carries each message."""

    messages: dict[int, MessageCodec]          # by frame id
    channel_of: dict[int, str]                 # frame id -> channel name
    database: cantools.database.can.Database

    @property
    def n_cables(self) -> int:
        """m: the cables the layout carries (load_layout checked each kind carries 1..m once each)."""
        return sum(len(c.cables) for c in self.of_kind("TORQUE"))

    def by_name(self, name: str) -> MessageCodec:
        for m in self.messages.values():
            if m.name == name:
                return m
        raise KeyError(name)

    def of_kind(self, kind: str) -> list[MessageCodec]:
        return [m for m in self.messages.values() if m.kind == kind]


def load_layout(dbc: str | Path, channel_messages: dict[str, list[str]], n_cables: int | None = None) -> Layout:
    """Compile a DBC and check that the channels carry each cable signal (TORQUE_i, ENCODER_i, TENSION_i) of
    cables 1..m exactly once, m = n_cables (None: as many as the torque signals).

    Raises LayoutError (file, key, reason) for a DBC that is missing, unreadable or not a DBC, a
    message the channels name that it lacks, or cable signals not carried exactly once."""
    path = Path(dbc)
    if not path.is_file():
        raise LayoutError(path, "(file)", "no such file" if not path.exists() else "not a regular file")
    try:
        db = cantools.database.load_file(str(path), strict=True)
    except Exception as e:          # cantools raises many kinds (parse errors, overlapping signals, ...)
        raise LayoutError(path, "(file)", f"not a usable DBC: {str(e).splitlines()[0] if str(e) else type(e).__name__}"
                          ) from None
    names = {m.name: m for m in db.messages}
    messages: dict[int, MessageCodec] = {}
    channel_of: dict[int, str] = {}
    for channel, wanted in channel_messages.items():
        for name in wanted:
            if name not in names:
                raise LayoutError(path, f"channel {channel}", f"message {name} is not in the DBC")
            try:
                codec = MessageCodec.from_message(names[name])
            except ValueError as e:
                raise LayoutError(path, name, str(e)) from None
            messages[codec.frame_id] = codec
            channel_of[codec.frame_id] = channel
    m = sum(len(c.cables) for c in messages.values() if c.kind == "TORQUE")
    for kind in ("TORQUE", "ENCODER", "TENSION"):
        cables = sorted(c for msg in messages.values() if msg.kind == kind for c in msg.cables)
        if cables != list(range(m)) or (n_cables is not None and m != n_cables):
            want = n_cables if n_cables is not None else m
            raise LayoutError(path, "channels", f"the channels carry {kind} for cables {[c + 1 for c in cables]}, "
                                                f"need 1..{want} once each")
    return Layout(messages, channel_of, db)
