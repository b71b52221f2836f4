"""The CAN log of a run: every frame sent or received, stamped with the loop's
clock, in a format python-can reads back (`can.LogReader`; .log is the canutils
text format, .blf and .asc work too).

Frames are queued by the endpoints during the tick and written by `write_pending`,
which the loop calls after the tick's work, in the idle part of the period (about
1.5 us a frame for .log): no writer thread competes with the tick for the GIL.
"""

from __future__ import annotations

from pathlib import Path

import can


class CanLog:
    """Frames queued with `add` during the tick, written by `write_pending`; `count` frames written so far."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._pending: list[tuple[can.Message, float, str | int | None, bool]] = []
        self._writer = can.Logger(str(self.path))
        self.count = 0
        self.closed = False

    def add(self, msg: can.Message) -> None:
        """Queue a frame as it is now: its time, channel and direction are kept, whoever touches it later (an
        in-process receiver stamps the very object the sender logged)."""
        self._pending.append((msg, msg.timestamp, msg.channel, msg.is_rx))

    def write_pending(self) -> None:
        pending, self._pending = self._pending, []
        for msg, stamp, channel, rx in pending:
            msg.timestamp, msg.channel, msg.is_rx = stamp, channel, rx
            self._writer.on_message_received(msg)
        self.count += len(pending)

    def close(self) -> None:
        """Write everything still pending and close the file (idempotent)."""
        if self.closed:
            return
        self.write_pending()
        self.closed = True
        self._writer.stop()
