"""The run's full-rate record on disk: the ring's rows written as Parquet parts while the run goes on, read back whole,
by time window, or part by part.

DIR/record/part-00000.parquet, part-00001.parquet, ...: `chunk_rows` rows each (the last one fewer), one row per tick,
columns as records.shapes(m) with a vector column `key` of d values split into `key_1` .. `key_d` (1-based: cable i is
`tau_m_i`). `pandas.read_parquet("DIR/record")` reads the whole run. A part is written to a temporary name and renamed,
so a part that exists is whole.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from hil.errors import RunError
from hil.evaluation.records import PER_CABLE, Recorder, Rows, shapes

FOLDER = "record"
COMPRESSION = "zstd"


def part_path(folder: Path, index: int) -> Path:
    return folder / f"part-{index:05d}.parquet"


def column_names(key: str, shape: tuple[int, ...]) -> list[str]:
    """The Parquet columns of record column `key` of per-row `shape`: itself for a scalar, key_1 .. key_d for d."""
    return [key] if not shape else [f"{key}_{i + 1}" for i in range(shape[0])]


def to_table(rows: Rows) -> pa.Table:
    """Rows as an Arrow table of float64 columns (vector columns split)."""
    names, arrays = [], []
    for key, a in rows.items():
        for i, name in enumerate(column_names(key, a.shape[1:])):
            col = np.ascontiguousarray(a if a.ndim == 1 else a[:, i], dtype=np.float64)
            names.append(name)
            arrays.append(pa.Array.from_buffers(pa.float64(), len(col), [None, pa.py_buffer(col)]))
    # From the buffers, not pa.table(dict) or pa.array: those import pandas on first use where it is installed
    # (0.6-1.3 s holding the GIL, the loop's thread stalled in a lock-step run).
    return pa.Table.from_arrays(arrays, names=names)


def from_table(table: pa.Table, keys: Sequence[str], shape_of: dict[str, tuple[int, ...]]) -> Rows:
    """The record columns `keys` of an Arrow table written by to_table ((n,) or (n, d) arrays, writable), each of
    per-row shape shape_of[key]."""
    out = Rows()
    for key in keys:
        cols = [table.column(n).to_numpy() for n in column_names(key, shape_of[key])]
        out[key] = cols[0].copy() if not shape_of[key] else np.column_stack(cols)     # writable either way
    return out


def write_part(path: Path, rows: Rows) -> None:
    """One part, whole or not at all (a temporary file renamed); OSError as the disk gives it."""
    tmp = path.with_suffix(".tmp")
    try:
        pq.write_table(to_table(rows), tmp, compression=COMPRESSION)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)


class _Written:
    """What a record writer says of itself (ChunkWriter, WriterProcess): rows in no part, and its summary entry."""

    rec: Recorder
    written: int
    parts: int
    error: str | None

    @property
    def rows_lost(self) -> int:
        """Rows of the run in no part."""
        return self.rec.count - self.written

    def as_dict(self) -> dict:
        return {"folder": FOLDER, "parts": self.parts, "rows_written": self.written, "rows_lost": self.rows_lost,
                "error": self.error}


class ChunkWriter(_Written):
    """A thread that takes the ring's rows a chunk at a time as they fill (and the rest at close()): each chunk goes
    into `stats` (the summary's whole-run figures: hil.evaluation.summary.RunStats) and into its part on disk.

    Whatever goes wrong is kept, not raised: `error` (the first failure: a write that failed, or the ring overtaking
    the writer); after a failed write, chunks still reach `stats` but no more parts are written. `written`: the rows
    in parts (0..written-1), `taken`: the rows the stats saw. The loop's supervisor reads `error` to stop the robot
    (hil.runtime.supervisor.Supervisor.idle)."""

    def __init__(self, rec: Recorder, folder: Path, chunk_rows: int, stats=None, poll_s: float = 0.05):
        if not 0 < chunk_rows <= rec.capacity // 2:
            raise ValueError(f"chunk_rows {chunk_rows} must be in 1..{rec.capacity // 2} (half the ring)")
        self.rec, self.folder, self.chunk_rows, self.stats, self.poll_s = rec, folder, chunk_rows, stats, poll_s
        self.written = self.taken = self.parts = 0
        self.error: str | None = None
        self._write_failed = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="record-writer", daemon=True)

    def start(self) -> ChunkWriter:
        self.folder.mkdir(parents=True, exist_ok=True)
        self._thread.start()
        return self

    def _loop(self) -> None:
        while not self._stop.wait(self.poll_s):
            self._take_ready(final=False)

    def _take_ready(self, final: bool) -> None:
        """Every whole chunk the ring holds (at the end, the rest too) into the stats and its part."""
        while True:
            count = self.rec.count
            if count - self.taken < (1 if final else self.chunk_rows):
                return
            if self.taken < self.rec.oldest:         # overwritten before taken: the writer fell behind
                self.error = self.error or f"the record writer fell {count - self.taken} rows behind the loop"
                self._write_failed = True
                self.taken = self.rec.oldest
            k1 = min(count, self.taken + self.chunk_rows)
            rows = self.rec.rows(self.taken, k1)
            if self.stats is not None:
                self.stats.add(rows)
            self.taken = k1
            if self._write_failed:
                continue
            path = part_path(self.folder, self.parts)
            try:
                write_part(path, rows)
            except OSError as exc:
                why = os.strerror(exc.errno) if exc.errno else str(exc)    # Arrow's strerror is a sentence
                self.error, self._write_failed = f"{path}: {why}", True
                continue
            self.parts += 1
            self.written = k1

    def close(self) -> None:
        """Stop the thread and take what is left."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
        self._take_ready(final=True)


def whole_column(record, key: str) -> np.ndarray:
    """Column `key` of every part of a record ((n,) or (n, d)): for runs that fit in memory (tests, plots)."""
    return np.concatenate([p[key] for p in record.parts((key,))] or [np.empty((0, *record.shapes[key]))])


@dataclass(frozen=True)
class Part:
    path: Path
    rows: int
    t_min: float
    t_max: float


def _part(path: Path) -> Part:
    meta = pq.ParquetFile(path).metadata
    t_col = meta.schema.names.index("t")
    stats = [meta.row_group(g).column(t_col).statistics for g in range(meta.num_row_groups)]
    t_min = min((s.min for s in stats if s is not None and s.has_min_max), default=np.nan)
    t_max = max((s.max for s in stats if s is not None and s.has_min_max), default=np.nan)
    return Part(path, meta.num_rows, t_min, t_max)


def cables_of(path: Path) -> int:
    """m, the cable count of a record part (its q_1 .. q_m columns)."""
    names = set(pq.ParquetFile(path).schema_arrow.names)
    m = 0
    while f"{PER_CABLE[0]}_{m + 1}" in names:
        m += 1
    return m


class RunRecord:
    """A run's record read back from DIR/record: column by column (the whole run), by window, or part by part.
    `m`: the robot's cable count (None: read from the first part; 8 with no part)."""

    def __init__(self, folder: Path, m: int | None = None):
        self.folder = folder
        self.part_files = [_part(p) for p in sorted(folder.glob("part-*.parquet"))]
        if m is None:
            m = cables_of(self.part_files[0].path) if self.part_files else 8
        self.shapes = shapes(m)

    @property
    def count(self) -> int:
        return sum(p.rows for p in self.part_files)

    @property
    def t_end(self) -> float:
        """The last row's t (NaN with no rows)."""
        return self.part_files[-1].t_max if self.part_files else np.nan

    def parts(self, keys: Sequence[str]) -> Iterator[Rows]:
        """Each part's columns `keys`, in order (one part in memory at a time)."""
        for p in self.part_files:
            names = [n for k in keys for n in column_names(k, self.shapes[k])]
            yield from_table(pq.read_table(p.path, columns=names), keys, self.shapes)

    def window(self, t0: float, t1: float, keys: Sequence[str]) -> Rows:
        """The rows with t0 <= t <= t1 (read from the parts that overlap it; `t` always included)."""
        keys = ("t", *[k for k in keys if k != "t"])
        names = [n for k in keys for n in column_names(k, self.shapes[k])]
        tables = [pq.read_table(p.path, columns=names) for p in self.part_files if p.t_max >= t0 and p.t_min <= t1]
        if not tables:
            return Rows({k: np.empty((0, *self.shapes[k])) for k in keys})
        rows = from_table(pa.concat_tables(tables), keys, self.shapes)
        keep = (rows["t"] >= t0) & (rows["t"] <= t1)
        return Rows({k: v[keep] for k, v in rows.items()})

    def __getitem__(self, key: str) -> np.ndarray:
        return whole_column(self, key)


class RunRows:
    """A run's rows wherever they are: in the parts written (rows 0..written-1), then in the ring; the interface of
    a Recorder (count, t_end, parts, window, columns by name) for the summary, the tests and the plots."""

    def __init__(self, disk: RunRecord, ring: Recorder, written: int):
        self.disk, self.ring, self.written = disk, ring, written
        self.shapes = ring.shapes

    @property
    def count(self) -> int:
        return self.ring.count

    @property
    def t_end(self) -> float:
        return self.ring.t_end

    def _tail(self, keys: Sequence[str]) -> Rows:
        return self.ring.rows(max(self.written, self.ring.oldest), self.ring.count, keys)

    def parts(self, keys: Sequence[str]) -> Iterator[Rows]:
        yield from self.disk.parts(keys)
        tail = self._tail(keys)
        if tail.count:
            yield tail

    def window(self, t0: float, t1: float, keys: Sequence[str]) -> Rows:
        keys = ("t", *[k for k in keys if k != "t"])
        head, tail = self.disk.window(t0, t1, keys), self._tail(keys)
        keep = (tail["t"] >= t0) & (tail["t"] <= t1)
        return Rows({k: np.concatenate((head[k], tail[k][keep])) for k in keys})

    def __getitem__(self, key: str) -> np.ndarray:
        return whole_column(self, key)


def rewrite_parts(record: RunRecord, update) -> None:
    """Each part replaced by update(its rows, all columns), one part at a time (the plant process's truth merged)."""
    keys = tuple(record.shapes)
    for p, rows in zip(record.part_files, record.parts(keys), strict=True):
        write_part(p.path, update(rows))


def _writer_main(shm_name: str, capacity: int, m: int, folder: str, chunk_rows: int, with_stats: bool,
                 avoid_cpu: int | None, stop, error, conn) -> None:
    """The record writer's process: attached to the run's shared ring, a ChunkWriter's work until told to stop; then
    what it did, sent back on `conn`. SIGINT and SIGTERM are the run's to decide; it ends by itself if the run's
    process dies."""
    import signal

    from hil.evaluation.summary import RunStats
    from hil.runtime.realtime import keep_off

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    keep_off(avoid_cpu)                                   # off the real-time loop's CPU
    parent = os.getppid()
    writer = ChunkWriter(Recorder(capacity, m, attach_to=shm_name), Path(folder), chunk_rows,
                         RunStats() if with_stats else None)
    writer.folder.mkdir(parents=True, exist_ok=True)      # (its thread is not started: this process is the thread)
    conn.send("ready")
    while not stop.wait(writer.poll_s) and os.getppid() == parent:
        writer._take_ready(final=False)
        if writer.error and not error.value:
            error.value = writer.error.encode()[: len(error) - 1]
    writer._take_ready(final=True)
    conn.send({"written": writer.written, "parts": writer.parts, "error": writer.error, "stats": writer.stats})


class WriterProcess(_Written):
    """A ChunkWriter in a process of its own, for real-time runs: its Python work (the stats, the tables) then never
    holds the loop's GIL. Same interface: start, error (while it runs), close, written, parts, stats, rows_lost,
    as_dict. The ring must be shared (Recorder(shared=True))."""

    CLOSE_TIMEOUT_S = 120.0
    READY_TIMEOUT_S = 120.0

    def __init__(self, rec: Recorder, folder: Path, chunk_rows: int, with_stats: bool, avoid_cpu: int | None = None):
        import multiprocessing as mp

        if rec.shared_name is None:
            raise ValueError("the record writer's process needs the ring in shared memory")
        ctx = mp.get_context("spawn")
        self.rec, self.folder = rec, folder
        self._error, self._stop = ctx.Array("c", 1024), ctx.Event()
        self._conn, child = ctx.Pipe(duplex=False)
        self.proc = ctx.Process(target=_writer_main, name="record-writer", daemon=True,
                                args=(rec.shared_name, rec.capacity, rec.m, str(folder), chunk_rows, with_stats,
                                      avoid_cpu, self._stop, self._error, child))
        self.written = self.parts = 0
        self.stats = None
        self._closed_error: str | None = None
        self._closed = False

    def start(self) -> WriterProcess:
        """Started, and returns once it is attached and ready (its start-up, a second or two of imports, kept out of
        the loop's first periods); RunError if it is not ready within READY_TIMEOUT_S."""
        self.proc.start()
        try:
            ready = self._conn.poll(self.READY_TIMEOUT_S) and self._conn.recv() == "ready"
        except EOFError:                        # it died first
            ready = False
        if not ready:
            self.proc.kill()
            raise RunError(f"the record writer's process was not ready within {self.READY_TIMEOUT_S:g} s "
                           f"(exit code {self.proc.exitcode})")
        return self

    @property
    def error(self) -> str | None:
        if self._closed:
            return self._closed_error
        if self._error.value:
            return self._error.value.decode(errors="replace")
        code = self.proc.exitcode
        return None if code is None else f"the record writer's process exited with {code}"

    def close(self) -> None:
        """Stop it, take its report (rows written, parts, stats, error); a process that does not answer is killed
        and its error says so."""
        self._stop.set()
        report = self._conn.recv() if self._conn.poll(self.CLOSE_TIMEOUT_S) else None
        self.proc.join(5.0)
        if self.proc.is_alive():
            self.proc.kill()
        if report is None:
            self._closed_error = self.error or "the record writer's process did not answer"
        else:
            self.written, self.parts, self.stats = report["written"], report["parts"], report["stats"]
            self._closed_error = report["error"]
        self._closed = True
