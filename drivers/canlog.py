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
    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._pending: list[can.Message] = []
        self._writer = can.Logger(str(self.path))
        self.count = 0
        self.closed = False

    def add(self, msg: can.Message) -> None:
        self._pending.append(msg)

    def write_pending(self) -> None:
        pending, self._pending = self._pending, []
        for msg in pending:
            self._writer.on_message_received(msg)
        self.count += len(pending)

    def close(self) -> None:
        """Write everything still pending and close the file (idempotent)."""
        if self.closed:
            return
        self.write_pending()
        self.closed = True
        self._writer.stop()
