"""Bus-load budget: the bits every channel carries per second at the loop rate,
from the DBC's frames with worst-case bit stuffing, against the channel's bitrate.

Classic CAN, 11-bit id, n data bytes: 47 + 8n fixed bits (SOF .. interframe space)
plus at most floor((34 + 8n - 1) / 4) stuff bits (Davis et al., 2007). 29-bit ids:
67 + 8n and floor((54 + 8n - 1) / 4). CAN FD: the arbitration and end fields run
at the nominal bitrate, the data phase (DLC, data, stuff count, CRC) at the data
bitrate when bit-rate switching is on; stuffing counted at its worst likewise.

CiA 402 drives (`drives.profile: cia402`, `cia402_loads`): per bus with drives, a SYNC (0 bytes) every cycle, an RPDO
and a TPDO per drive every cycle (the loop's period), every drive's heartbeat and the supervisor's own (1 byte each,
every heartbeat period), and SDO traffic (8-byte request and reply); on top, the DBC's other frames (sensors,
status, e-stop) on their channels. The drives' own encoder and torque frames of the DBC are not sent then.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .cia402 import RPDO, TPDO
from .codec import Layout
from .config import Channel, Drives
from .errors import BusLoadError

WARN_LOAD = 0.70
MAX_LOAD = 1.00


def classic_frame_bits(n_bytes: int, extended: bool = False) -> int:
    if extended:
        return 67 + 8 * n_bytes + (54 + 8 * n_bytes - 1) // 4
    return 47 + 8 * n_bytes + (34 + 8 * n_bytes - 1) // 4


def fd_frame_time(n_bytes: int, nominal: float, data: float, extended: bool = False) -> float:
    """Seconds on the wire for one CAN FD frame with bit-rate switching."""
    arb = (29 if extended else 17) + 13            # SOF..BRS and CRC delim, ACK, EOF, IFS
    arb += (arb - 14) // 4                         # stuffing in the arbitration field
    crc = 17 if n_bytes <= 16 else 21
    data_bits = 1 + 4 + 8 * n_bytes + 4 + crc      # ESI, DLC, data, stuff count, CRC
    data_bits += (5 + 8 * n_bytes - 1) // 4 + (crc + 4) // 4   # dynamic and fixed stuff bits
    return arb / nominal + data_bits / data


@dataclass(frozen=True)
class ChannelLoad:
    channel: str
    bitrate: int
    frames_per_s: float
    bits_per_s: float
    load: float                                    # busy fraction of the wire
    messages: list[tuple[str, float, float]]       # name, frames per second, share of the load


def bus_loads(layout: Layout, channels: list, rate_hz: float) -> list[ChannelLoad]:
    """Load of every channel: cable frames go out every tick, the others at their DBC cycle time."""
    out = []
    for ch in channels:
        msgs, busy, frames = [], 0.0, 0.0
        for m in layout.messages.values():
            if layout.channel_of[m.frame_id] != ch.name:
                continue
            per_s = rate_hz if m.kind or not m.cycle_time_ms else 1000.0 / m.cycle_time_ms
            ext = m.message.is_extended_frame
            if ch.fd:
                t = fd_frame_time(m.length, ch.bitrate, ch.data_bitrate or ch.bitrate, ext)
            else:
                t = classic_frame_bits(m.length, ext) / ch.bitrate
            busy += per_s * t
            frames += per_s
            msgs.append((m.name, per_s, per_s * t))
        out.append(ChannelLoad(ch.name, ch.bitrate, frames, busy * ch.bitrate, busy, msgs))
    return out


def check_loads(loads: list[ChannelLoad], source: str = "(layout)") -> list[str]:
    """Warnings over WARN_LOAD; raises BusLoadError for a channel over MAX_LOAD."""
    over = [c for c in loads if c.load > MAX_LOAD]
    if over:
        names = ", ".join(f"{c.channel} {100 * c.load:.0f}%" for c in over)
        raise BusLoadError(source, "can.channels", f"does not fit: {names} (over 100% of the bitrate)")
    return [f"{c.channel} at {100 * c.load:.0f}% of its bitrate (over {100 * WARN_LOAD:.0f}%)"
            for c in loads if c.load > WARN_LOAD]


def format_loads(loads: list[ChannelLoad]) -> str:
    lines = []
    for c in loads:
        lines.append(f"{c.channel}: {c.frames_per_s:.0f} frames/s, {c.bits_per_s / 1e3:.1f} kbit/s worst case, "
                     f"{100 * c.load:.1f}% of {c.bitrate / 1e6:g} Mbit/s")
        for name, per_s, share in c.messages:
            lines.append(f"  {name:<20} {per_s:7.0f} /s  {100 * share:5.1f}%")
    return "\n".join(lines)


DRIVE_KINDS = frozenset({"TORQUE", "ENCODER"})     # the DBC frames a CiA 402 drive's PDOs stand for
STANDARD_RATES_HZ = (1000.0, 800.0, 500.0, 400.0, 250.0, 200.0, 125.0, 100.0, 50.0)


def _dbc_traffic(layout: Layout, ch: Channel, rate_hz: float, skip: frozenset[str]) -> list[tuple[str, float, float]]:
    """(name, frames/s, busy s/s) of the DBC's messages on channel ch, but those of the kinds in skip."""
    out = []
    for m in layout.messages.values():
        if layout.channel_of[m.frame_id] != ch.name or m.kind in skip:
            continue
        per_s = rate_hz if m.kind or not m.cycle_time_ms else 1000.0 / m.cycle_time_ms
        ext = m.message.is_extended_frame
        t = (fd_frame_time(m.length, ch.bitrate, ch.data_bitrate or ch.bitrate, ext) if ch.fd
             else classic_frame_bits(m.length, ext) / ch.bitrate)
        out.append((m.name, per_s, per_s * t))
    return out


def _drive_traffic(drives: Drives, nodes: list[int], bitrate: int, rate_hz: float) -> list[tuple[str, float, float]]:
    """(name, frames/s, busy s/s) of the CiA 402 traffic of drives `nodes` on a classic bus of `bitrate` bit/s: a
    SYNC, and per drive an RPDO and a TPDO (hil.drivers.cia402's mapping), every cycle; heartbeats; SDO."""
    if not nodes:
        return []
    beat = 1000.0 / drives.heartbeat_ms
    out = [("SYNC", rate_hz, rate_hz * classic_frame_bits(0) / bitrate)]
    for node in nodes:
        out.append((f"RPDO1 node {node}", rate_hz, rate_hz * classic_frame_bits(RPDO.size) / bitrate))
        out.append((f"TPDO1 node {node}", rate_hz, rate_hz * classic_frame_bits(TPDO.size) / bitrate))
        out.append((f"heartbeat node {node}", beat, beat * classic_frame_bits(1) / bitrate))
    out.append(("heartbeat supervisor", beat, beat * classic_frame_bits(1) / bitrate))
    if drives.sdo_per_s > 0:
        out.append(("SDO", 2 * drives.sdo_per_s, 2 * drives.sdo_per_s * classic_frame_bits(8) / bitrate))
    return out


def cia402_loads(layout: Layout, channels: list[Channel], rate_hz: float, drives: Drives) -> list[ChannelLoad]:
    """Load of every channel with CiA 402 drives (drives.node_ids on drives.buses, one per cable), at rate_hz."""
    out = []
    for ch in channels:
        nodes = [n for n, b in zip(drives.node_ids, drives.buses, strict=True) if b == ch.name]
        msgs = _dbc_traffic(layout, ch, rate_hz, DRIVE_KINDS) + _drive_traffic(drives, nodes, ch.bitrate, rate_hz)
        busy = sum(share for _, _, share in msgs)
        out.append(ChannelLoad(ch.name, ch.bitrate, sum(f for _, f, _ in msgs), busy * ch.bitrate, busy, msgs))
    return out


def cia402_rate_that_fits(layout: Layout, channels: list[Channel], drives: Drives) -> float:
    """The highest loop rate (Hz) at which every channel stays under drives.ceiling with its drives as configured:
    the cyclic frames (SYNC, PDOs, the DBC's per-tick frames) scale with the rate, the rest does not."""
    best = math.inf
    for ch in channels:
        fixed = sum(share for _, _, share in cia402_loads(layout, [ch], 0.0, drives)[0].messages)
        per_hz = sum(share for _, _, share in cia402_loads(layout, [ch], 1.0, drives)[0].messages) - fixed
        if per_hz > 0:
            best = min(best, (drives.ceiling - fixed) / per_hz)
    return max(best, 0.0)


def _one_drive(drives: Drives, rate_hz: float, bitrate: int, first: bool) -> float:
    """The busy fraction one more drive adds to a bus: its part of _drive_traffic, and with the bus's first drive
    (first) the bus's own part too (SYNC, the supervisor's heartbeat, SDO)."""
    one = sum(s for _, _, s in _drive_traffic(drives, [1], bitrate, rate_hz))
    return one if first else sum(s for _, _, s in _drive_traffic(drives, [1, 2], bitrate, rate_hz)) - one


def cia402_buses_needed(layout: Layout, channels: list[Channel], rate_hz: float, drives: Drives) -> int | None:
    """The fewest buses that carry all the drives under drives.ceiling at rate_hz, each drive on the bus it loads
    least. As many buses as configured or more: the configured channels keep their other DBC frames, added ones (at
    the first channel's bitrate) carry drives only; fewer: those frames shared out evenly over them. None if no count
    up to one bus a drive fits."""
    m, k = len(drives.node_ids), len(channels)
    fixed_bits = [ch.bitrate * sum(s for _, _, s in _dbc_traffic(layout, ch, rate_hz, DRIVE_KINDS)) for ch in channels]
    for n in range(1, m + k + 1):
        rates = ([ch.bitrate for ch in channels] + [channels[0].bitrate] * n)[:n]
        if n >= k:
            loads = [b / r for b, r in zip(fixed_bits + [0.0] * (n - k), rates, strict=True)]
        else:
            loads = [sum(fixed_bits) / n / r for r in rates]
        counts = [0] * n
        for _ in range(m):
            adds = [_one_drive(drives, rate_hz, rates[b], counts[b] == 0) for b in range(n)]
            b = min(range(n), key=lambda i: loads[i] + adds[i])
            loads[b] += adds[b]
            counts[b] += 1
        if max(loads) <= drives.ceiling:
            return n
    return None


def cia402_advice(layout: Layout, channels: list[Channel], rate_hz: float, drives: Drives) -> str:
    """One line: what fits (the buses needed at rate_hz, the highest standard rate on the buses configured)."""
    n = cia402_buses_needed(layout, channels, rate_hz, drives)
    top = cia402_rate_that_fits(layout, channels, drives)
    std = next((r for r in STANDARD_RATES_HZ if r <= top), None)
    buses = (f"{len(drives.node_ids)} drives fit on {n} bus{'es' if n > 1 else ''} at {rate_hz:g} Hz"
             if n is not None else f"not even one drive a bus fits at {rate_hz:g} Hz")
    rate = (f"the buses as configured fit up to {top:.0f} Hz" + (f" ({std:g} Hz, a standard rate)" if std else "")
            if top > 0 else "the buses as configured do not fit at any rate")
    return f"under the {100 * drives.ceiling:.0f} % ceiling: {buses}; {rate}"
