"""A python-can bus between parties of one process, without the copies and locks of python-can's `virtual` bus.

`interface: inprocess`, `channel: NAME`: every bus opened on the same channel name in this process is a
party on one wire. A frame sent reaches every other party, in order, not the sender; the first receiver
gets the sent `can.Message` itself and any further one a copy, so that a receiver may stamp what it
received (the endpoints do) without touching another's. Queues are deques (append and popleft are
atomic under the GIL), bounded at `queue_limit` frames per party: past it the frame is not delivered
there, counted (`queue_full`) and raised as can.CanOperationError. Lock-step runs are the use: the same
frames, codecs and CAN log as over any other bus, at a fraction of the cost.
"""

from __future__ import annotations

import copy
import time
from collections import deque
from dataclasses import dataclass, field
from typing import ClassVar

import can

QUEUE_LIMIT = 100_000
IDLE_WAIT_S = 1e-3


@dataclass
class _Wire:
    parties: list[InProcessBus] = field(default_factory=list)


class InProcessBus(can.BusABC):
    """One party on the in-process wire named by `channel`."""

    _wires: ClassVar[dict[str, _Wire]] = {}

    def __init__(self, channel: str | int = "inprocess", receive_own_messages: bool = False,
                 queue_limit: int = QUEUE_LIMIT, **kwargs: object):
        self._channel = str(channel)
        self._queue: deque[can.Message] = deque()
        self.queue_limit = queue_limit
        self.queue_full = 0
        self.receive_own_messages = receive_own_messages
        self._wire = self._wires.setdefault(self._channel, _Wire())
        self._wire.parties.append(self)
        self._peers: list[InProcessBus] = []          # who a frame sent here reaches (kept by _rewire)
        _rewire(self._wire)
        self.channel_info = f"in-process wire {self._channel}"
        super().__init__(channel=self._channel, **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """To every other party at once; CanOperationError if some party's queue was full."""
        first, full = True, 0
        for party in self._peers:
            if len(party._queue) >= party.queue_limit:
                party.queue_full += 1
                full += 1
                continue
            party._queue.append(msg if first else copy.copy(msg))
            first = False
        if full:
            raise can.CanOperationError(f"{self.channel_info}: {full} receive queue(s) full: frame not delivered there")

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        try:
            return self._queue.popleft(), False
        except IndexError:
            if timeout is None or timeout > 0:          # another thread may send: do not spin
                time.sleep(IDLE_WAIT_S if timeout is None else min(timeout, IDLE_WAIT_S))
            return None, False

    def take(self, most: int) -> list[can.Message]:
        """The waiting frames, oldest first, at most `most` of them (the rest stay queued), without python-can's
        filtering: the endpoints' hot path, one call a read."""
        pop = self._queue.popleft            # one pop per frame: a frame another thread appends meanwhile stays
        return [pop() for _ in range(min(len(self._queue), most))]

    def shutdown(self) -> None:
        """Leave the wire; safe to call twice."""
        if self._is_shutdown:
            return
        super().shutdown()
        parties = self._wire.parties
        if self in parties:
            parties.remove(self)
        _rewire(self._wire)
        if not parties:
            self._wires.pop(self._channel, None)


def _rewire(wire: _Wire) -> None:
    """Each party's peers: every other party on the wire, and itself too with receive_own_messages."""
    for party in wire.parties:
        party._peers = [p for p in wire.parties if p is not party or party.receive_own_messages]
