"""A python-can bus over AF_UNIX datagram sockets: several processes on one machine share a CAN bus without SocketCAN.

`interface: unix_datagram`, `channel: DIR` (a folder; created private, 0700, if missing; one that exists must be
ours and closed to others, or the bus refuses to start: on a shared machine anyone who can enter DIR reads every
frame and can send their own). Socket files are 0600. Each party binds one socket
file in DIR and sends every frame to every other socket file there, so that every party sees every
other's frames, in order, and not its own, as on a bus. Registered through python-can's
`can.interface` entry point, so python-can's own tools use it too:
`python -m can.logger -i unix_datagram -c DIR`.

Sends never block: a peer whose receive queue is full does not get the frame, which is counted per
peer (`queue_full`) and raised as can.CanOperationError, never dropped silently. A peer whose socket
file is left but closed (a process that died) is forgotten and its file removed (`peers_lost`).
The kernel bounds each socket's queue at net.unix.max_dgram_qlen datagrams (10 by default on Linux):
at 1 kHz with eight frames a tick, a party that stalls for more than a millisecond or two loses frames
unless that limit is raised (docs/realtime.md: `sysctl -w net.unix.max_dgram_qlen=512`).
"""

from __future__ import annotations

import contextlib
import os
import socket
import stat
import struct
import time
from collections import Counter
from pathlib import Path

import can

HEADER = struct.Struct("<dIBB")      # timestamp (s), arbitration id, flags, dlc; then the data bytes
EXTENDED, REMOTE, ERROR, FD, BRS, ESI = 1, 2, 4, 8, 16, 32
PEER_RESCAN_S = 0.05                # s: how often the folder is listed for parties that joined
RECEIVE_BUFFER = 1 << 20            # bytes asked for the socket's receive buffer
QLEN_FILE = Path("/proc/sys/net/unix/max_dgram_qlen")


def encode_frame(msg: can.Message) -> bytes:
    """One frame as a datagram: HEADER then the data (up to 64 bytes)."""
    flags = ((EXTENDED if msg.is_extended_id else 0) | (REMOTE if msg.is_remote_frame else 0)
             | (ERROR if msg.is_error_frame else 0) | (FD if msg.is_fd else 0)
             | (BRS if msg.bitrate_switch else 0) | (ESI if msg.error_state_indicator else 0))
    return HEADER.pack(msg.timestamp, msg.arbitration_id, flags, msg.dlc) + bytes(msg.data)


def decode_frame(data: bytes, channel: str) -> can.Message:
    """The frame of a datagram made by encode_frame; ValueError for a datagram that is not one."""
    if len(data) < HEADER.size:
        raise ValueError(f"datagram of {len(data)} bytes is shorter than a frame header")
    stamp, fid, flags, dlc = HEADER.unpack_from(data)
    payload = data[HEADER.size:]
    if len(payload) > 64:
        raise ValueError(f"datagram carries {len(payload)} data bytes (at most 64)")
    return can.Message(timestamp=stamp, arbitration_id=fid, is_extended_id=bool(flags & EXTENDED),
                       is_remote_frame=bool(flags & REMOTE), is_error_frame=bool(flags & ERROR),
                       is_fd=bool(flags & FD), bitrate_switch=bool(flags & BRS),
                       error_state_indicator=bool(flags & ESI), dlc=dlc, data=payload, channel=channel,
                       check=False)


def max_dgram_qlen() -> int | None:
    """The kernel's per-socket datagram queue limit, or None where it cannot be read."""
    try:
        return int(QLEN_FILE.read_text())
    except (OSError, ValueError):
        return None


def private_folder(folder: Path) -> None:
    """Make `folder` (0700, its parents as the umask says) or check the one there: a real directory (no symlink)
    owned by this user, with no access for group or others. can.CanInitializationError in one line otherwise."""
    try:
        folder.parent.mkdir(parents=True, exist_ok=True)
        folder.mkdir(mode=0o700)
    except FileExistsError:
        pass
    except OSError as exc:
        raise can.CanInitializationError(f"bus folder {folder}: {exc.strerror or exc}") from None
    st = os.lstat(folder)
    if stat.S_ISLNK(st.st_mode) or not stat.S_ISDIR(st.st_mode):
        raise can.CanInitializationError(f"bus folder {folder} is not a directory of its own (a symlink or a file)")
    if st.st_uid != os.geteuid():
        raise can.CanInitializationError(f"bus folder {folder} belongs to uid {st.st_uid}, not to this user "
                                         f"({os.geteuid()}): another user could read and send frames; remove it")
    if st.st_mode & 0o077:
        raise can.CanInitializationError(f"bus folder {folder} is open to others (mode {stat.S_IMODE(st.st_mode):o}):"
                                         f" chmod 700 it, or remove it")
    for parent in folder.resolve().parents:     # none that another user could rename it out of
        pst = os.stat(parent)
        if pst.st_uid not in (0, os.geteuid()) or (pst.st_mode & 0o022 and not pst.st_mode & stat.S_ISVTX):
            raise can.CanInitializationError(f"bus folder {folder}: {parent} lets another user move it (owner uid "
                                             f"{pst.st_uid}, mode {stat.S_IMODE(pst.st_mode):o})")


class UnixDatagramBus(can.BusABC):
    """One party on a bus made of the socket files in one folder."""

    def __init__(self, channel: str | Path, receive_own_messages: bool = False, **kwargs: object):
        self.folder = Path(channel)
        private_folder(self.folder)
        self.path = self.folder / f"{os.getpid()}-{id(self):x}.sock"
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        with contextlib.suppress(OSError):
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
        old = os.umask(0o177)            # the socket file 0600 from the start
        try:
            self._sock.bind(str(self.path))
        finally:
            os.umask(old)
        self._sock.setblocking(False)
        self._peers: list[str] = []
        self._scanned = -1.0
        self.queue_full: Counter[str] = Counter()   # frames a peer's full queue did not take, per peer
        self.peers_lost = 0
        self.not_frames = 0                          # datagrams that were not frames (ignored)
        self.receive_own_messages = receive_own_messages
        self._channel = str(channel)
        self.channel_info = f"unix datagram bus in {self.folder}"
        super().__init__(channel=str(channel), **kwargs)

    # -- peers ----------------------------------------------------------------------------

    def _rescan(self, now: float) -> None:
        own = self.path.name
        with os.scandir(self.folder) as it:
            self._peers = sorted(e.path for e in it if e.name.endswith(".sock") and e.name != own)
        self._scanned = now

    def _forget(self, peer: str) -> None:
        self.peers_lost += 1
        with contextlib.suppress(OSError):
            os.unlink(peer)
        with contextlib.suppress(ValueError):
            self._peers.remove(peer)

    # -- python-can's bus -------------------------------------------------------------------

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """To every other party, at once (never blocks); CanOperationError names the peers that could not take it."""
        now = time.monotonic()
        if now - self._scanned > PEER_RESCAN_S:
            self._rescan(now)
        data = encode_frame(msg)
        full = []
        for peer in list(self._peers):
            try:
                self._sock.sendto(data, peer)
            except BlockingIOError:
                self.queue_full[peer] += 1
                full.append(peer)
            except (ConnectionRefusedError, FileNotFoundError):     # ECONNREFUSED, ENOENT: nobody there
                self._forget(peer)
            except OSError as e:
                raise can.CanOperationError(f"{self.folder}: send to {Path(peer).name}: {e.strerror}") from None
        if self.receive_own_messages:
            with contextlib.suppress(BlockingIOError):
                self._sock.sendto(data, str(self.path))
        if full:
            names = ", ".join(Path(p).name for p in full)
            raise can.CanOperationError(f"{self.folder}: receive queue full at {names}: frame not delivered there")

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        while True:
            try:
                data = self._sock.recv(HEADER.size + 64)
            except BlockingIOError:
                if timeout == 0.0:
                    return None, False
                self._sock.settimeout(timeout)
                try:
                    data = self._sock.recv(HEADER.size + 64)
                except (TimeoutError, BlockingIOError):
                    return None, False
                finally:
                    self._sock.setblocking(False)
            try:
                return decode_frame(data, self._channel), False
            except ValueError:
                self.not_frames += 1
                if timeout == 0.0:
                    continue

    def fileno(self) -> int:
        return self._sock.fileno()

    def shutdown(self) -> None:
        """Close the socket and remove its file; safe to call twice."""
        if self._is_shutdown:
            return
        super().shutdown()
        self._sock.close()
        with contextlib.suppress(OSError):
            self.path.unlink()
