"""The unix-datagram CAN transport: a bus between processes on one machine (hil.drivers.unixdgram)."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import can
import numpy as np
import pytest

from hil.drivers.unixdgram import UnixDatagramBus, decode_frame, encode_frame, max_dgram_qlen


def frame(i: int, **kw) -> can.Message:
    return can.Message(arbitration_id=0x100 + i % 16, data=i.to_bytes(4, "little") + bytes(4), is_extended_id=False,
                       timestamp=i * 1e-3, **kw)


def drain(bus: can.BusABC, timeout: float = 0.5) -> list[can.Message]:
    out, deadline = [], time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = bus.recv(timeout=0.05)
        if msg is not None:
            out.append(msg)
        elif out:
            break
    return out


def test_a_frame_survives_the_datagram_whole():
    for msg in (frame(7), can.Message(arbitration_id=0x1ABCDEF, is_extended_id=True, data=b"\x01\x02"),
                can.Message(arbitration_id=0x12, is_remote_frame=True, dlc=3, is_extended_id=False),
                can.Message(arbitration_id=0x33, is_fd=True, bitrate_switch=True, data=bytes(range(64)),
                            is_extended_id=False)):
        back = decode_frame(encode_frame(msg), "x")
        assert back.equals(msg, timestamp_delta=None, check_channel=False), (msg, back)
    with pytest.raises(ValueError, match="shorter than a frame header"):
        decode_frame(b"\x00" * 3, "x")


def test_frames_arrive_in_order_at_every_other_party_and_not_at_the_sender(tmp_path):
    buses = [can.Bus(interface="unix_datagram", channel=str(tmp_path)) for _ in range(3)]
    try:
        a, b, c = buses
        for i in range(8):                   # within the kernel's queue (10 by default)
            a.send(frame(i))
        got_b, got_c = drain(b), drain(c)
        assert [int.from_bytes(m.data[:4], "little") for m in got_b] == list(range(8))
        assert [m.data for m in got_c] == [m.data for m in got_b]
        assert a.recv(timeout=0.05) is None                      # not its own
        c.send(frame(99))
        assert [m.data[:1] for m in drain(a)] == [m.data[:1] for m in drain(b)] == [b"\x63"]
        assert c.recv(timeout=0.05) is None
    finally:
        for bus in buses:
            bus.shutdown()


def test_a_full_queue_is_counted_and_raised_never_blocking(tmp_path):
    sender = UnixDatagramBus(tmp_path)
    deaf = UnixDatagramBus(tmp_path)                  # never reads
    try:
        n, raised, slowest = (max_dgram_qlen() or 10) + 100, 0, 0.0       # more than the kernel queues
        for i in range(n):
            t0 = time.perf_counter()
            try:
                sender.send(frame(i))
            except can.CanOperationError as e:
                raised += 1
                assert "receive queue full" in str(e)
            slowest = max(slowest, time.perf_counter() - t0)
        queued = len(drain(deaf))
        assert queued + raised == n and raised > 0                        # nothing lost unsaid
        assert sum(sender.queue_full.values()) == raised
        assert slowest < 0.05                                             # it never waited for the reader
        qlen = max_dgram_qlen()
        if qlen is not None:
            assert queued <= qlen + 1
    finally:
        sender.shutdown()
        deaf.shutdown()


def test_a_vanished_peer_is_forgotten(tmp_path):
    a, b = UnixDatagramBus(tmp_path), UnixDatagramBus(tmp_path)
    a.send(frame(1))
    b._sock.close()                                   # a process that died: its file left, nobody bound
    time.sleep(0.06)
    a.send(frame(2))                                  # no error for the sender
    assert a.peers_lost == 1 and not b.path.exists()
    a.shutdown()


def _sigint_as_at_a_terminal() -> None:
    """In the child before exec: SIGINT at its default and unblocked, whatever the test worker left (a child inherits
    an ignored or blocked SIGINT, and Python then never turns it into KeyboardInterrupt: the logger would not stop;
    seen twice in full-suite runs, never alone)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def test_python_can_logger_logs_the_traffic(tmp_path):
    bus_dir, log = tmp_path / "bus", tmp_path / "log.asc"
    proc = subprocess.Popen([sys.executable, "-m", "can.logger", "-i", "unix_datagram", "-c", str(bus_dir),
                             "-f", str(log)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            preexec_fn=_sigint_as_at_a_terminal)
    try:
        sender = None
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not (bus_dir.exists() and any(bus_dir.glob("*.sock"))):
            time.sleep(0.05)
        assert bus_dir.exists(), "the logger never joined the bus"
        sender = can.Bus(interface="unix_datagram", channel=str(bus_dir))
        for i in range(20):
            sender.send(frame(i))
            time.sleep(0.002)
        time.sleep(0.3)
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=20)
        if sender is not None:
            sender.shutdown()
    logged = list(can.LogReader(str(log)))
    assert len(logged) == 20, out
    assert [int.from_bytes(bytes(m.data[:4]), "little") for m in logged] == list(range(20))
    assert np.all(np.diff([m.timestamp for m in logged]) >= 0)


def test_the_bus_folder_is_made_private_and_one_open_to_others_is_refused(tmp_path):
    """A missing folder is made 0700 and the socket file is 0600; a folder there with mode 0777, a symlink to a
    folder, or one that another user owns (chowned to uid 65534 where this test runs as root) is refused in one line
    naming it, and nothing is bound in it."""
    import os
    import stat

    bus = UnixDatagramBus(tmp_path / "made")
    try:
        assert stat.S_IMODE(os.stat(tmp_path / "made").st_mode) == 0o700
        assert stat.S_IMODE(os.stat(bus.path).st_mode) == 0o600
    finally:
        bus.shutdown()
    (tmp_path / "open").mkdir()
    os.chmod(tmp_path / "open", 0o777)
    (tmp_path / "real").mkdir(mode=0o700)
    (tmp_path / "link").symlink_to(tmp_path / "real")
    cases = {"open": "open to others (mode 777)", "link": "not a directory of its own"}
    (tmp_path / "shared").mkdir(mode=0o777)
    os.chmod(tmp_path / "shared", 0o777)           # writable by all, no sticky bit: ours could be renamed away
    cases["shared/bus"] = "lets another user move it"
    if os.geteuid() == 0:
        (tmp_path / "theirs").mkdir(mode=0o700)
        os.chown(tmp_path / "theirs", 65534, 65534)
        cases["theirs"] = "belongs to uid 65534"
    for name, says in cases.items():
        with pytest.raises(can.CanInitializationError) as err:
            UnixDatagramBus(tmp_path / name)
        assert says in str(err.value) and str(tmp_path / name) in str(err.value) and "\n" not in str(err.value)
        assert not list((tmp_path / name).glob("*.sock"))
