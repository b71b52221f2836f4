"""The CAN log of a run: every frame sent or received, stamped with the loop's
clock, in a format python-can reads back (`can.LogReader`; .log is the canutils
text format, .blf and .asc work too), in files of a bounded size.

Timestamps are absolute: `epoch` (Unix time, s; the run sets it to the wall clock at its start) plus the loop's
time of the frame, so that candump-style tools and pandas show real dates; the summary's `started_unix_s` gives
the epoch back to whoever wants run time.

Frames are queued by the endpoints during the tick and written by `write_pending`,
which the loop calls after the tick's work, in the idle part of the period: no writer
thread competes with the tick for the GIL. For .log the tick's data and remote frames are
formatted here, a batch per write, as python-can's canutils writer formats them (a test
holds the two equal); error, extended-id and FD frames, and the other formats, go through
python-can's writer.

The current file is always the path given (`can.log`). With `max_bytes`, python-can's
`SizedRotatingLogger` starts a new one once it is that large, the full one renamed
`can-001.log`, `can-002.log`, ... (oldest first); only the newest `keep` of those are kept.
A write that fails (a full disk, a folder gone) ends the log, not the run: `error` says why,
`lost` counts the frames not written, and at `close` the file is cut back to its last whole
line so that it still reads back.
"""

from __future__ import annotations

import contextlib
import io
import os
from pathlib import Path

import can
from can.io.canutils import CanutilsLogWriter


class CanLog:
    """Frames queued with `add` during the tick, written by `write_pending`; `count` frames written so far."""

    def __init__(self, path: str | Path, max_bytes: int = 0, keep: int = 20):
        """max_bytes: the size past which a new file is begun (0: one file, no limit); keep: rotated files kept."""
        self.path = Path(path)
        self.keep = keep
        self._pending: list[tuple[can.Message, float, str | int | None, bool]] = []
        self.parts: list[Path] = []           # the rotated files kept, oldest first
        self.deleted = 0                      # rotated files removed to keep `keep`
        self.count = 0                        # frames in the files (the current one and the parts kept or deleted)
        self.handed = 0                       # frames given to the log
        self._in_parts = 0                    # frames in the rotated files
        self.error: str | None = None
        self.closed = False
        self.epoch = 0.0                      # s, Unix time of loop time 0: added to every frame's stamp
        # The current file's size when last asked, the frames in it then and the frames written since (_full).
        self._size_seen, self._frames_seen, self._since_seen = 0, 0, 0
        self._names: dict[tuple[object, int], str] = {}     # (channel, id) -> "can0 020#", as canutils writes it
        if max_bytes > 0:
            self._writer = can.SizedRotatingLogger(str(self.path), max_bytes=max_bytes)
            self._writer.namer = self._part_name
            self._writer.rotator = self._rotate
        else:
            self._writer = can.Logger(str(self.path))

    def _full(self, writer: can.SizedRotatingLogger) -> bool:
        """Whether the current file has reached max_bytes, looked at before a batch (a tick's frames): a file ends at
        most a batch past it. The file's size (a tell(), 10-15 us on a text file) is asked only once the frames
        written since it was last asked could have filled it at twice their mean length so far."""
        per_frame = self._size_seen / self._frames_seen if self._frames_seen else None
        if per_frame is not None and self._size_seen + 2.0 * per_frame * self._since_seen < writer.max_bytes:
            return False
        size = writer.writer.file_size()
        self._size_seen, self._frames_seen, self._since_seen = size, self._frames_seen + self._since_seen, 0
        return size >= writer.max_bytes

    def _part_name(self, _default: str) -> str:
        return str(self.path.with_name(f"{self.path.stem}-{self._writer.rollover_count + 1:03d}{self.path.suffix}"))

    def _rotate(self, source: str, dest: str) -> None:
        self._in_parts = self.count
        os.replace(source, dest)
        self.parts.append(Path(dest))
        while len(self.parts) > self.keep:
            self.parts.pop(0).unlink(missing_ok=True)
            self.deleted += 1

    def add(self, msg: can.Message) -> None:
        """Queue a frame as it is now: its time, channel and direction are kept, whoever touches it later (an
        in-process receiver stamps the very object the sender logged)."""
        self._pending.append((msg, msg.timestamp, msg.channel, msg.is_rx))

    @property
    def lost(self) -> int:
        """Frames given to the log that are in no file (after a failed write)."""
        return self.handed - self.count

    def write_pending(self) -> None:
        """Write the queued frames; after a failed write they are only counted (`lost`)."""
        pending, self._pending = self._pending, []
        self.handed += len(pending)
        if self.error is not None:
            return
        if not pending:
            return
        try:
            writer = self._writer
            if isinstance(writer, can.SizedRotatingLogger):
                if self._full(writer):
                    writer.do_rollover()
                    writer.rollover_count += 1
                    self._size_seen, self._frames_seen = 0, 0
                self._since_seen += len(pending)
                writer = writer.writer
            if isinstance(writer, CanutilsLogWriter):
                self._write_canutils(writer, pending)
                return
            epoch = self.epoch
            for msg, stamp, channel, rx in pending:
                msg.timestamp, msg.channel, msg.is_rx = epoch + stamp, channel, rx
                writer.on_message_received(msg)
                self.count += 1
        except OSError as exc:
            self._fail(exc)

    def _write_canutils(self, writer: CanutilsLogWriter, pending: list) -> None:
        """The batch as canutils lines, in one write (OSError as from the writer; nothing of the batch is counted
        written when it fails)."""
        epoch, lines, names = self.epoch, [], self._names
        last_stamp, head = None, ""
        for msg, stamp, channel, rx in pending:
            ts = epoch + stamp
            if writer.last_timestamp is None:
                writer.last_timestamp = ts
            if msg.is_error_frame or msg.is_extended_id or msg.is_fd:
                lines.append(canutils_line_of(writer, msg, ts, channel, rx))
                continue
            if ts < writer.last_timestamp:        # canutils' rule: never before the first frame's time
                ts = writer.last_timestamp
            if ts != last_stamp:                  # a tick's frames share their stamp: formatted once
                last_stamp, head = ts, f"({ts:f}) "
            key = (channel, msg.arbitration_id)
            if (name := names.get(key)) is None:
                name = names[key] = f"{_channel_name(writer, channel)} {msg.arbitration_id:03X}#"
            body = "R" if msg.is_remote_frame else msg.data.hex().upper()
            lines.append(f"{head}{name}{body}{' R' if rx else ' T'}\n")
        writer.file.write("".join(lines))
        self.count += len(lines)

    def _fail(self, exc: OSError) -> None:
        """The log ends (`error`); its file is mended at `close`, off the loop's periods."""
        self.error = f"{self.path}: {exc.strerror or exc}"
        with contextlib.suppress(OSError, ValueError):
            self._writer.stop()

    def close(self) -> None:
        """Write everything still pending and close the file (idempotent). After a failure the current file is
        cut back to its last whole line (a line cut by a full disk does not read back) and `count` becomes what
        the files hold."""
        if self.closed:
            return
        self.write_pending()
        self.closed = True
        if self.error is None:
            try:
                self._writer.stop()
            except OSError as exc:
                self._fail(exc)
        if self.error is not None:
            self.count = self._in_parts + cut_to_last_line(self.path)

    def as_dict(self) -> dict:
        """The summary's view: frames written and lost, the rotated files kept, the error if any."""
        return {"frames_logged": self.count, "frames_lost": self.lost, "log": self.path.name,
                "log_parts": [p.name for p in self.parts], "log_parts_deleted": self.deleted,
                "log_error": self.error}


def _channel_name(writer: CanutilsLogWriter, channel) -> str:
    """A channel as canutils writes it: can<N> for a number, the writer's own for None."""
    if isinstance(channel, int) or (isinstance(channel, str) and channel.isdigit()):
        return f"can{channel}"
    return str(writer.channel if channel is None else channel)


def canutils_line_of(writer: CanutilsLogWriter, msg: can.Message, ts: float, channel, rx: bool) -> str:
    """The line python-can's canutils writer writes for msg at time ts, on channel, in direction rx."""
    line, file = io.StringIO(), writer.file
    keep = msg.timestamp, msg.channel, msg.is_rx
    msg.timestamp, msg.channel, msg.is_rx = ts, channel, rx
    writer.file = line
    try:
        writer.on_message_received(msg)
    finally:
        writer.file = file
        msg.timestamp, msg.channel, msg.is_rx = keep
    return line.getvalue()


def cut_to_last_line(path: Path, block: int = 1 << 20) -> int:
    """Truncate the file after its last newline; the number of lines left (frames, in the canutils .log
    format), counted a block at a time. 0 if the file cannot be opened."""
    try:
        with open(path, "rb+") as f:
            lines = end = pos = 0
            while chunk := f.read(block):
                lines += chunk.count(b"\n")
                if (cut := chunk.rfind(b"\n")) >= 0:
                    end = pos + cut + 1
                pos += len(chunk)
            f.truncate(end)
            return lines
    except OSError:
        return 0
