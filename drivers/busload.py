"""Bus-load budget: the bits every channel carries per second at the loop rate,
from the DBC's frames with worst-case bit stuffing, against the channel's bitrate.

Classic CAN, 11-bit id, n data bytes: 47 + 8n fixed bits (SOF .. interframe space)
plus at most floor((34 + 8n - 1) / 4) stuff bits (Davis et al., 2007). 29-bit ids:
67 + 8n and floor((54 + 8n - 1) / 4). CAN FD: the arbitration and end fields run
at the nominal bitrate, the data phase (DLC, data, stuff count, CRC) at the data
bitrate when bit-rate switching is on; stuffing counted at its worst likewise.
"""

from __future__ import annotations

from dataclasses import dataclass

from .codec import Layout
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
