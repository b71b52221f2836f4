"""The telemetry process: attached to the run's shared record, it streams new rows every 0.2 s; the run's side starts,
feeds (events) and stops it. SIGINT and SIGTERM are ignored there: the run decides when it ends."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from hil.evaluation.records import Recorder
from hil.telemetry.server import rerun_executable


class RecordingFiles:
    """recording.rrd, then recording-001.rrd, recording-002.rrd, ... each begun when the one before passed max_bytes;
    the newest `keep` of them kept (the oldest deleted)."""

    def __init__(self, out_dir: Path, max_bytes: int, keep: int):
        self.out_dir, self.max_bytes, self.keep = out_dir, max_bytes, keep
        self.paths = [out_dir / "recording.rrd"]
        self.deleted = 0

    @property
    def current(self) -> Path:
        return self.paths[-1]

    def full(self) -> bool:
        return self.current.exists() and self.current.stat().st_size >= self.max_bytes

    def next(self) -> Path:
        """The next file's path (the oldest beyond `keep` deleted)."""
        self.paths.append(self.out_dir / f"recording-{len(self.paths):03d}.rrd")
        while len(self.paths) - self.deleted > self.keep:
            self.paths[self.deleted].unlink(missing_ok=True)
            self.deleted += 1
        return self.current


class Compactor:
    """`rerun rrd optimize` on each closed recording file, in a process of its own (started at once, put in place at
    the next rotation or at the end): the file is replaced by its compacted copy when that succeeds, kept as it is
    otherwise."""

    def __init__(self) -> None:
        self.running: list[tuple[Path, Path, subprocess.Popen]] = []
        self.done = self.failed = 0

    def start(self, path: Path) -> None:
        tmp = path.with_name(f".{path.name}.optimized")
        cmd = [rerun_executable(), "rrd", "optimize", str(path), "-o", str(tmp)]
        try:
            # A session of its own: a Ctrl-C to the run's process group does not cut it short.
            proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
        except OSError as exc:
            self.failed += 1
            print(f"telemetry: {path.name} not optimized: {exc}", file=sys.stderr)
            return
        self.running.append((path, tmp, proc))

    def reap(self) -> None:
        """Put in place the compactions that are over (at each rotation: a long run's files do not wait for its
        end, nor its finished compactions stay as processes)."""
        running, self.running = self.running, []
        for path, tmp, proc in running:
            if proc.poll() is None:
                self.running.append((path, tmp, proc))
            else:
                self._settle(path, tmp, proc, proc.communicate()[1])

    def finish(self, timeout: float) -> None:
        """Wait for every compaction (at most timeout s in all) and put the copies in place."""
        deadline = time.monotonic() + timeout
        for path, tmp, proc in self.running:
            try:
                _, err = proc.communicate(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.communicate()
                err = b"timed out"
            self._settle(path, tmp, proc, err)
        self.running = []

    def _settle(self, path: Path, tmp: Path, proc: subprocess.Popen, err: bytes | None) -> None:
        """The compacted copy in place of the file if the compaction succeeded (and the file was not deleted by the
        rotation meanwhile); otherwise the file kept as written, said in one line and counted."""
        if proc.returncode == 0 and tmp.exists() and path.exists():
            os.replace(tmp, path)
            self.done += 1
            return
        tmp.unlink(missing_ok=True)
        if path.exists():
            self.failed += 1
            line = (err or b"").decode(errors="replace").strip().splitlines()[-1:] or ["no output"]
            print(f"telemetry: {path.name} not optimized (kept as written): {line[0]}", file=sys.stderr)


COMPACT_TIMEOUT_S = 90.0              # s for the compactions still running when the run ends (a 100 MB file: 4 s)

SAVING_MODES = ("save", "serve")      # the modes that write DIR/recording.rrd
LIVE_MODES = ("serve", "spawn")       # a viewer watches: batches every LIVE_PERIOD_S (its latency)
LIVE_PERIOD_S = 0.2                   # s of wall time between two batches while a viewer watches
SAVE_PERIOD_S = 1.0                   # s, when only the file is written: a chunk per entity a second, 5x fewer


def _flusher_main(shm_name: str, capacity: int, cfg, mode: str, out_dir: str, name: str, server_url: str | None,
                  realtime: bool, events, stop, batches, parts, compacted, compact_failed, alive,
                  avoid_cpu: int | None = None) -> None:
    """The telemetry process: attach to the run's shared record, stream it until told to stop (`stop`, the read end
    of a pipe: a byte, or the run's end closed); `alive` (a lock-free double) the monotonic time of its last batch;
    with avoid_cpu, on the other CPUs only (its own threads and the Rerun SDK's, begun after, inherit it). It shares
    no lock with the run: a run never waits on a lock this process may die holding."""
    import queue

    from hil.runtime.model import build_robot
    from hil.runtime.realtime import keep_off
    from hil.telemetry.stream import Telemetry, open_stream  # the Rerun SDK, imported only where it streams

    keep_off(avoid_cpu)                                   # off the real-time loop's CPU

    # Ctrl-C reaches the whole process group: the run decides when the flusher stops (it sends
    # the rest first); if the run's process dies, the flusher flushes and ends by itself.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    parent = os.getppid()
    rec = Recorder(capacity, cfg.n_cables, attach_to=shm_name)
    files = RecordingFiles(Path(out_dir), round(cfg.record.rrd_max_mb * 1e6), cfg.record.rrd_keep)
    received: list[dict] = []
    tel = Telemetry(open_stream(mode, Path(out_dir), name, server_url, files.current), rec, build_robot(cfg), cfg,
                    [received], realtime, period_s=LIVE_PERIOD_S if mode in LIVE_MODES else SAVE_PERIOD_S)
    tel.log_static()
    compactor = Compactor() if mode in SAVING_MODES and cfg.record.rrd_optimize else None

    def rotate() -> None:
        """Past the size limit, with rows to send: the next file, on a stream of its own (rerun 0.41's SDK holds on
        to memory for as long as a stream lives, about 0.5 MB a second here: a new stream per file bounds it), which
        begins with the static scene again. Looked at before a batch, so that no file holds the static scene alone."""
        if mode in SAVING_MODES and rec.count > tel.sent and files.full():
            tel.stream.flush()
            tel.stream.disconnect()
            if compactor is not None:
                compactor.reap()
                compactor.start(files.current)
            tel.stream = open_stream(mode, Path(out_dir), name, server_url, files.next())
            tel.log_static()
            parts.value = len(files.paths)

    def drain() -> None:
        while True:
            try:
                received.append(events.get_nowait())
            except queue.Empty:
                return

    alive.value = time.monotonic()
    while not _told_to_stop(stop, tel.period_s) and os.getppid() == parent:
        drain()
        rotate()
        tel.flush()
        alive.value = time.monotonic()
    drain()
    rotate()
    tel.flush()
    tel.stream.flush()
    tel.stream.disconnect()
    batches.value = tel.batches
    if compactor is not None:
        if files.current.exists():
            compactor.start(files.current)
        alive.value = time.monotonic() + COMPACT_TIMEOUT_S      # busy, not stalled, until the compactions' deadline
        compactor.finish(COMPACT_TIMEOUT_S)
        compacted.value, compact_failed.value = compactor.done, compactor.failed


def _told_to_stop(stop, timeout: float) -> bool:
    """Whether the run said stop (a byte, or its end of the pipe closed) within timeout s."""
    try:
        return stop.poll(timeout)
    except (EOFError, OSError):
        return True


STALLED_S = 10.0      # s without a batch from a live telemetry process: it is stuck (a viewer or server gone), an error
KILL_GRACE_S = 2.0    # s between SIGTERM and SIGKILL for a telemetry process that does not finish


class TelemetryProcess:
    """The run's side of the telemetry process: starts it, hands it the events (a light thread
    that looks at the event lists every 0.2 s), stops it and waits for its last batch.

    Nothing it shares with the child has a lock (a pipe to stop it, lock-free values, a queue only it writes), so
    a child killed at any moment never blocks the run; a child that stops sending batches for STALLED_S is an
    error; `close` waits at most its timeout, then terminates and kills, and always reaps the child."""

    def __init__(self, rec: Recorder, cfg, mode: str, out_dir: Path, name: str, event_lists: list[list[dict]],
                 realtime: bool, server_url: str | None = None, avoid_cpu: int | None = None):
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        self.events = ctx.Queue()
        self._stop_read, self._stop = ctx.Pipe(duplex=False)
        self.batches, self.parts = ctx.RawValue("i", 0), ctx.RawValue("i", 1)
        self.compacted, self.compact_failed = ctx.RawValue("i", 0), ctx.RawValue("i", 0)
        self.alive = ctx.RawValue("d", 0.0)
        self.error: str | None = None      # set when the process died before it was told to stop
        self._told = False                 # whether close() told it to stop
        self.event_lists, self.sent = event_lists, [0] * len(event_lists)
        self.proc = ctx.Process(target=_flusher_main, name="telemetry", daemon=True,
                                args=(rec.shared_name, rec.capacity, cfg, mode, str(out_dir), name, server_url,
                                      realtime, self.events, self._stop_read, self.batches, self.parts,
                                      self.compacted, self.compact_failed, self.alive, avoid_cpu))
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._forward_loop, name="telemetry-events", daemon=True)

    def start(self) -> TelemetryProcess:
        self.proc.start()
        self._stop_read.close()            # the child's end
        self._started = time.monotonic()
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
            self._look()

    def _look(self) -> None:
        """The child's health into `error` (first failure only): exited before it was told to stop (after, only a
        nonzero exit), or no batch for STALLED_S."""
        if self.error is not None:
            return
        code = self.proc.exitcode
        if code is not None and (code != 0 or not self._told):
            self.error = f"the telemetry process exited with {code}"
        elif self.alive.value and time.monotonic() - self.alive.value > STALLED_S:
            self.error = f"the telemetry process sent no batch for {STALLED_S:g} s (a viewer or server gone?)"

    def close(self, timeout: float = 120.0) -> int:
        """Last events, then stop and wait for the last batch (at most timeout s, less once it stalls); the number
        of batches sent. The child is reaped whatever happened: terminated, then killed, if it does not finish."""
        self._done.set()
        self._thread.join()
        if self.proc.exitcode is None:
            self._forward()
        self._told = True
        with contextlib.suppress(OSError):           # the child gone: its end of the pipe closed
            self._stop.send_bytes(b"s")
        self._stop.close()
        deadline = time.monotonic() + timeout
        while self.proc.exitcode is None and time.monotonic() < deadline:
            self.proc.join(0.2)
            self._look()
            if self.error is not None and self.error.startswith("the telemetry process sent no batch"):
                break
        if self.proc.exitcode is None:
            self.error = self.error or f"the telemetry process did not finish within {timeout:g} s"
            self.proc.terminate()
            self.proc.join(KILL_GRACE_S)
            if self.proc.exitcode is None:
                self.proc.kill()
                self.proc.join()
        self._look()
        self.events.cancel_join_thread()   # what the child never read is dropped, not waited for at exit
        self.events.close()
        return self.batches.value

    def as_dict(self) -> dict:
        """What the summary says of it, once closed."""
        return {"batches": self.batches.value, "recording_files": self.parts.value, "error": self.error,
                "files_optimized": self.compacted.value, "optimize_failures": self.compact_failed.value}
