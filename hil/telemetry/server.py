"""Rerun's server and web viewer on 127.0.0.1 (`--rerun serve`): start, wait until it listens, stop its group."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from hil.runtime.realtime import cpus_besides

SERVE_GRPC_PORT, SERVE_WEB_PORT = 9877, 9090
STOP_GRACE_S = 5.0         # s: SIGTERM's grace for the server's process group, before SIGKILL


def taken_ports(*ports: int) -> list[int]:
    """Those of the ports that cannot be bound on 127.0.0.1 now (another program listens on them). Connections of
    an earlier run left in TIME_WAIT do not count (SO_REUSEADDR, as the server itself binds): a run just after
    another one is not refused."""
    taken = []
    for port in ports:
        with socket.socket() as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                taken.append(port)
    return taken


def rerun_executable() -> str:
    """The rerun CLI beside this Python (the venv's), else the one on PATH."""
    exe = Path(sys.executable).with_name("rerun")
    return str(exe) if exe.exists() else shutil.which("rerun") or "rerun"


def start_server(grpc_port: int, web_port: int, *files: str, avoid_cpu: int | None = None) -> subprocess.Popen:
    """`rerun --serve-web` bound to 127.0.0.1 (gRPC proxy and web viewer), optionally with files;
    the CLI's usage analytics switched off first (no traffic leaves 127.0.0.1). With avoid_cpu, the server runs on
    the other CPUs only (off a real-time loop's)."""
    cpus = cpus_besides(avoid_cpu)
    exe = rerun_executable()
    subprocess.run([exe, "analytics", "disable"], capture_output=True, check=False)
    proc = subprocess.Popen([exe, "--serve-web", "--bind", "127.0.0.1", "--port", str(grpc_port),
                             "--web-viewer-port", str(web_port), *files],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True,
                            preexec_fn=(lambda: os.sched_setaffinity(0, cpus)) if cpus else None)
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", grpc_port)) == 0:
                return proc
        if proc.poll() is not None:
            raise RuntimeError(f"rerun server exited with {proc.returncode}")
        time.sleep(0.1)
    proc.kill()
    raise RuntimeError(f"rerun server did not listen on 127.0.0.1:{grpc_port} within 20 s")


def stop_server(proc: subprocess.Popen) -> None:
    """The server and its children (the `rerun` entry point runs the real binary as a child, in
    the same process group): SIGTERM, then SIGKILL for whatever is left after 5 s."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGTERM)
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=STOP_GRACE_S)
    deadline = time.monotonic() + STOP_GRACE_S
    while time.monotonic() < deadline:
        try:
            os.killpg(proc.pid, 0)            # anyone left in the group?
        except ProcessLookupError:
            return
        time.sleep(0.05)
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
