"""Opening the configured channels as python-can buses. The interface is chosen
by name in the config (inprocess or virtual in one process; socketcan on the rig or vcan; unix_datagram
for a plant in another process): nothing else in the program changes."""

from __future__ import annotations

import can

from .config import Channel


def open_bus(ch: Channel, receive_own_messages: bool = False) -> can.BusABC:
    """The python-can bus of one configured channel (can.CanError and friends from python-can if it cannot open)."""
    kwargs: dict[str, object] = {"interface": ch.interface, "channel": ch.channel}
    if ch.interface in ("virtual", "inprocess"):
        kwargs["receive_own_messages"] = receive_own_messages
    else:
        kwargs["bitrate"] = ch.bitrate
        if ch.fd:
            kwargs["fd"] = True
            if ch.data_bitrate:
                kwargs["data_bitrate"] = ch.data_bitrate
    kwargs.update(ch.options)
    return can.Bus(**kwargs)


def open_buses(channels: list[Channel]) -> dict[str, can.BusABC]:
    buses: dict[str, can.BusABC] = {}
    try:
        for ch in channels:
            buses[ch.name] = open_bus(ch)
    except Exception:
        for b in buses.values():
            b.shutdown()
        raise
    return buses
