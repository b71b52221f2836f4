"""The telemetry process: attached to the run's shared record, it streams new rows every 0.2 s; the run's side starts,
feeds (events) and stops it. SIGINT and SIGTERM are ignored there: the run decides when it ends."""

from __future__ import annotations

import os
import signal
import threading
from pathlib import Path

from hil.evaluation.records import Recorder
from hil.telemetry.stream import Telemetry, open_stream


def _flusher_main(shm_name: str, n: int, cfg, mode: str, out_dir: str, name: str, server_url: str | None,
                  realtime: bool, events, stop, batches) -> None:
    """The telemetry process: attach to the run's shared record, stream it until told to stop."""
    import queue

    from hil.runtime.model import build_robot

    # Ctrl-C reaches the whole process group: the run decides when the flusher stops (it sends
    # the rest first); if the run's process dies, the flusher flushes and ends by itself.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    parent = os.getppid()
    rec = Recorder(n, attach_to=shm_name)
    stream = open_stream(mode, Path(out_dir), name, server_url)
    received: list[dict] = []
    tel = Telemetry(stream, rec, build_robot(cfg), cfg, [received], realtime)
    tel.log_static()

    def drain() -> None:
        while True:
            try:
                received.append(events.get_nowait())
            except queue.Empty:
                return

    while not stop.wait(tel.period_s) and os.getppid() == parent:
        drain()
        tel.flush()
    drain()
    tel.flush()
    stream.flush()
    stream.disconnect()
    batches.value = tel.batches


class TelemetryProcess:
    """The run's side of the telemetry process: starts it, hands it the events (a light thread
    that looks at the event lists every 0.2 s), stops it and waits for its last batch."""

    def __init__(self, rec: Recorder, cfg, mode: str, out_dir: Path, name: str, event_lists: list[list[dict]],
                 realtime: bool, server_url: str | None = None):
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        self.events, self.stop, self.batches = ctx.Queue(), ctx.Event(), ctx.Value("i", 0)
        self.event_lists, self.sent = event_lists, [0] * len(event_lists)
        self.proc = ctx.Process(target=_flusher_main, name="telemetry", daemon=True,
                                args=(rec.shared_name, rec.n, cfg, mode, str(out_dir), name, server_url, realtime,
                                      self.events, self.stop, self.batches))
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._forward_loop, name="telemetry-events", daemon=True)

    def start(self) -> TelemetryProcess:
        self.proc.start()
        self._thread.start()
        return self

    def _forward(self) -> None:
        for j, lst in enumerate(self.event_lists):
            for ev in lst[self.sent[j]:]:
                self.events.put(ev)
                self.sent[j] += 1

    def _forward_loop(self) -> None:
        while not self._done.wait(0.2):
            self._forward()

    def close(self, timeout: float = 120.0) -> int:
        """Last events, then stop and wait for the last batch; the number of batches sent."""
        self._done.set()
        self._thread.join()
        self._forward()
        self.stop.set()
        self.proc.join(timeout)
        if self.proc.is_alive():
            self.proc.terminate()
        return self.batches.value
