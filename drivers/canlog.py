"""The CAN log of a run: every frame sent or received, stamped with the loop's
clock, written by a background thread in a format python-can reads back
(`can.LogReader`; .log is the canutils text format, .blf and .asc work too)."""

from __future__ import annotations

import queue
import threading
from pathlib import Path

import can


class CanLog:
    def __init__(self, path: str | Path, batch: int = 2000):
        self.path = Path(path)
        self._batch_size = batch
        self._batch: list[can.Message] = []
        self._queue: queue.Queue[list[can.Message] | None] = queue.Queue()
        self._writer = can.Logger(str(self.path))
        self._thread = threading.Thread(target=self._run, name="can-log", daemon=True)
        self._thread.start()
        self.count = 0
        self.closed = False

    def _run(self) -> None:
        while (batch := self._queue.get()) is not None:
            for msg in batch:
                self._writer.on_message_received(msg)

    def add(self, msg: can.Message) -> None:
        self._batch.append(msg)
        self.count += 1
        if len(self._batch) >= self._batch_size:
            self._queue.put(self._batch)
            self._batch = []

    def close(self) -> None:
        """Write everything still pending and close the file (idempotent)."""
        if self.closed:
            return
        self.closed = True
        self._queue.put(self._batch)
        self._queue.put(None)
        self._thread.join()
        self._writer.stop()
