"""The run's files on a disk that fills: the CAN log in rotated files of a bounded size, a full disk as a
protective stop with a record that reads back, the summary's reserved room."""

from __future__ import annotations

import errno
import json
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path

import can
import numpy as np
import pytest

from hil.drivers.canlog import CanLog, cut_to_last_line


def _frame(i: int) -> can.Message:
    return can.Message(timestamp=i * 1e-3, arbitration_id=0x200 + i % 4, data=bytes(8), is_extended_id=False,
                       channel="can0")


def _frames_in(path: Path) -> int:
    with can.LogReader(str(path)) as reader:
        return sum(1 for _ in reader)


def test_the_can_log_rotates_into_numbered_files_and_keeps_the_newest(tmp_path):
    log = CanLog(tmp_path / "can.log", max_bytes=20_000, keep=3)
    for i in range(5000):
        log.add(_frame(i))
        if i % 100 == 99:
            log.write_pending()
    log.close()
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(["can.log", *[p.name for p in log.parts]])
    assert len(log.parts) == 3 and log.deleted > 0
    numbers = [int(p.stem.split("-")[1]) for p in log.parts]
    assert numbers == list(range(numbers[0], numbers[0] + 3))          # consecutive, oldest first
    line = max(len(x) for x in log.path.read_text().splitlines()) + 1
    assert all(20_000 <= p.stat().st_size <= 20_000 + 100 * line for p in log.parts)   # at most a batch past
    # Every frame is in a file kept or in one deleted, none twice; the kept ones read back in order.
    kept = sum(_frames_in(p) for p in [*log.parts, log.path])
    assert kept < log.count == 5000 and log.lost == 0
    stamps = [m.timestamp for p in [*log.parts, log.path] for m in can.LogReader(str(p))]
    assert stamps == sorted(stamps) and stamps[-1] == pytest.approx(4.999)


def test_the_log_asks_its_file_size_only_near_the_limit(tmp_path, monkeypatch):
    """Batches of 20 frames (a tick's) into 200 kB files: the size is asked on few batches, and every file still ends
    within a batch past the limit."""
    asked = []
    real = can.io.canutils.CanutilsLogWriter.file_size
    monkeypatch.setattr(can.io.canutils.CanutilsLogWriter, "file_size", lambda self: asked.append(1) or real(self))
    log = CanLog(tmp_path / "can.log", max_bytes=200_000, keep=100)
    for i in range(40_000):
        log.add(_frame(i))
        if i % 20 == 19:
            log.write_pending()
    log.close()
    line = max(len(x) for x in log.path.read_text().splitlines()) + 1
    assert len(log.parts) >= 4 and all(200_000 <= p.stat().st_size <= 200_000 + 20 * line for p in log.parts)
    assert len(asked) < 2000 / 10, f"the size was asked on {len(asked)} of 2000 batches"


def test_a_write_that_fails_ends_the_log_and_what_is_on_disk_reads_back(tmp_path):
    log = CanLog(tmp_path / "can.log")
    real = log._writer.file
    calls = []

    class FullAfter60Batches:
        def write(self, text):
            calls.append(1)
            if len(calls) > 60:
                raise OSError(errno.ENOSPC, "No space left on device")
            return real.write(text)

        def __getattr__(self, name):
            return getattr(real, name)

    log._writer.file = FullAfter60Batches()
    for i in range(4000):
        log.add(_frame(i))
        if i % 50 == 49:
            log.write_pending()
    log._writer.file = real
    log.close()
    assert log.error == f"{tmp_path / 'can.log'}: No space left on device"
    assert log.count == _frames_in(log.path) == 3000
    assert log.lost == 4000 - log.count > 0


def _odd_frames(rng) -> list[tuple[can.Message, float, object, bool]]:
    """Frames of every kind the canutils writer knows, with the stamp, channel and direction the log is given."""
    out = []
    for i in range(400):
        kind = rng.integers(6)
        data = bytes(rng.integers(0, 256, rng.integers(0, 9)).tolist())
        msg = can.Message(arbitration_id=int(rng.integers(0, 0x800)), data=data, is_extended_id=False)
        if kind == 1:
            msg = can.Message(arbitration_id=int(rng.integers(0, 1 << 29)), data=data, is_extended_id=True)
        elif kind == 2:
            msg = can.Message(arbitration_id=0x123, is_remote_frame=True, dlc=len(data), is_extended_id=False)
        elif kind == 3:
            msg = can.Message(is_error_frame=True, data=data)
        elif kind == 4:
            msg = can.Message(arbitration_id=0x321, data=bytes(12), is_fd=True, bitrate_switch=bool(i % 2),
                              is_extended_id=False)
        channel = ["can0", "vcan1", 3, "2", None][i % 5]
        stamp = float(rng.uniform(-0.5, 2.0)) if i else 0.25          # some before the first frame's time
        out.append((msg, stamp, channel, bool(i % 3)))
    return out


def test_the_logs_own_lines_are_python_cans_canutils_lines(tmp_path):
    """The batch path writes what python-can's CanutilsLogWriter writes for the same frames, byte for byte, for every
    kind of frame, channel and stamp; and the file reads back through can.LogReader."""
    frames = _odd_frames(np.random.default_rng(7))
    log = CanLog(tmp_path / "can.log")
    log.epoch = 1.8e9
    for f in frames:
        log._pending.append(f)
    log.write_pending()
    log.close()
    with can.io.canutils.CanutilsLogWriter(str(tmp_path / "reference.log")) as ref:
        for msg, stamp, channel, rx in frames:
            msg.timestamp, msg.channel, msg.is_rx = 1.8e9 + stamp, channel, rx
            ref.on_message_received(msg)
    assert (tmp_path / "can.log").read_text() == (tmp_path / "reference.log").read_text()
    assert log.count == _frames_in(log.path) == len(frames)


@pytest.mark.parametrize("block", [1, 7, 64, 1 << 20])
def test_a_cut_line_is_removed_whatever_the_block(tmp_path, block):
    path = tmp_path / "can.log"
    path.write_bytes(b"(0.1) can0 100#00\n(0.2) can0 101#01\n(0.3) can0 1")
    assert cut_to_last_line(path, block) == 2
    assert path.read_bytes() == b"(0.1) can0 100#00\n(0.2) can0 101#01\n"
    assert cut_to_last_line(path, block) == 2                          # whole lines stay as they are


def _hil_run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hil.cli", "run", *args], capture_output=True, text=True,
                          timeout=600)


@contextmanager
def small_disk(path: Path, size: str):
    path.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
                             capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here (needs root and CAP_SYS_ADMIN): {mounted.stderr.strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", str(path)], check=False)


def test_a_full_disk_is_a_protective_stop_with_a_summary_and_a_log_that_reads_back(tmp_path):
    """A 3 MB disk for a 10 s run (can.log grows 20 MB a minute): the log fills it mid-run; control goes on,
    the robot comes to a protective stop saying why, and every file left reads back."""
    with small_disk(tmp_path / "disk", "3m") as disk:
        out = disk / "run"
        proc = _hil_run("--duration", "10", "--rerun", "off", "--out", str(out))
        assert proc.returncode == 3, proc.stderr
        s = json.loads((out / "summary.json").read_text())
        (stop,) = [e for e in s["events"] if e["kind"] == "protective_stop"]
        assert stop["reason"] == (f"CAN log not written ({out / 'can.log'}: No space left on device): "
                                  "the run's record is incomplete")
        assert s["supervisor_mode"] == "protective_stop" and s["ticks"] == 10000     # the loop ran to its end
        assert s["can"]["frames_logged"] == _frames_in(out / "can.log") > 0
        assert s["can"]["frames_lost"] > 0
        assert sorted(p.name for p in out.iterdir()) == [".lock", "can.log", "record", "summary.json"]   # no reserve
        #                                                                                         nor temporary file
        # The record's parts could not be written either: said, counted, and the summary's figures still whole
        # (taken from the ring as the chunks went by).
        record = s["record"]
        assert record["error"] == f"{out / 'record' / 'part-00000.parquet'}: No space left on device"
        assert record["rows_written"] + record["rows_lost"] == 10000 and record["rows_lost"] > 0
        assert not list((out / "record").glob("*.tmp"))
        assert s["tracking"]["position_max_mm"] is not None and s["timing"]["tick_p99_us"] is not None
        assert [e["what"] for e in s["events"] if e["kind"] == "record_failed"] == ["CAN log"]


def test_no_room_for_the_summary_is_refused_before_the_run(tmp_path):
    with small_disk(tmp_path / "disk", "512k") as disk:
        proc = _hil_run("--duration", "1", "--rerun", "off", "--out", str(disk / "run"))
        assert proc.returncode == 1
        assert proc.stderr.strip().splitlines()[-1] == (f"error: --out: {disk / 'run'}: no room for the run's summary "
                                                        "(No space left on device)")
        assert not (disk / "run" / "can.log").exists()


def test_an_out_folder_that_cannot_be_written_is_refused_in_one_line(tmp_path):
    """A read-only filesystem as --out (root ignores file modes, not a read-only mount)."""
    ro = tmp_path / "ro"
    ro.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m,ro", "tmpfs", str(ro)], capture_output=True,
                             text=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a read-only tmpfs here: {mounted.stderr.strip()}")
    try:
        for out, why in ((ro / "run", f"{ro / 'run'}: cannot be made (Read-only file system)"),):
            proc = _hil_run("--duration", "1", "--rerun", "off", "--out", str(out))
            assert proc.returncode == 1 and proc.stderr.strip().splitlines()[-1] == f"error: --out: {why}"
    finally:
        subprocess.run(["umount", str(ro)], check=False)


def test_links_a_second_run_and_an_open_folder_are_refused_in_one_line_and_change_nothing(tmp_path):
    """--out holding a symbolic link under one of the run's names (the summary's reserve to a victim file, a dangling
    can.log), a folder another run holds (its lock taken here), and a folder every user may write in: each refused
    before the run in one line (exit 1), the victim file unchanged, the dangling link's target never made."""
    import fcntl
    import os

    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    cases = {}
    out = tmp_path / "reserve"
    out.mkdir()
    (out / ".summary-reserve").symlink_to(victim)
    cases[out] = f"{out / '.summary-reserve'} is a symbolic link: refused"
    out = tmp_path / "dangling"
    out.mkdir()
    (out / "can.log").symlink_to(tmp_path / "victim2.txt")
    cases[out] = f"{out / 'can.log'} is a symbolic link: refused"
    out = tmp_path / "open"
    out.mkdir()
    os.chmod(out, 0o777)
    cases[out] = f"{out} is writable by every user (mode 777)"
    out = tmp_path / "held"
    out.mkdir()
    held = os.open(out / ".lock", os.O_RDWR | os.O_CREAT, 0o600)
    fcntl.flock(held, fcntl.LOCK_EX)
    cases[out] = f"{out}: another run is writing there"
    try:
        for folder, says in cases.items():
            proc = _hil_run("--duration", "0.2", "--rerun", "off", "--out", str(folder))
            last = proc.stderr.strip().splitlines()[-1]
            assert proc.returncode == 1 and last.startswith("error: --out: ") and says in last, (folder, last)
            assert not (folder / "summary.json").exists()
    finally:
        os.close(held)
    assert victim.read_text() == "keep me" and not (tmp_path / "victim2.txt").exists()
    ok = _hil_run("--duration", "0.2", "--rerun", "off", "--out", str(tmp_path / "held"))
    assert ok.returncode == 0 and (tmp_path / "held" / "summary.json").exists()     # the lock let go: it runs
