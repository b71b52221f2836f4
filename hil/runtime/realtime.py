"""Real-time mode for the loop's process: SCHED_FIFO (reset on fork), a CPU pin, locked memory, a CPU-time bound.

`enter(settings)` applies them and returns what it did; without the privilege it raises RealtimeError
with one line naming what is missing (RLIMIT_RTPRIO, CAP_SYS_NICE), or, with `best_effort`, returns
the warnings and goes on. `leave(state)` goes back to the scheduler the process had. The FIFO loop is
always pinned and bounded: RLIMIT_RTTIME makes the kernel signal (SIGXCPU) a FIFO thread that runs
`rt_time_limit_s` without sleeping, and kill it at twice that. While it holds, the loop's CPU is asked (PM QoS, its
sysfs pm_qos_resume_latency_us; else /dev/cpu_dma_latency for all CPUs, as cyclictest does) not to enter an idle
state slower to leave than `idle_latency_us`.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
import resource
import struct
from dataclasses import dataclass, field
from pathlib import Path

from hil.config import Realtime as RealtimeSettings
from hil.errors import RealtimeError

MCL_CURRENT, MCL_FUTURE = 1, 2
SCHED_RESET_ON_FORK = getattr(os, "SCHED_RESET_ON_FORK", 0x40000000)
PM_QOS_DEVICE = "/dev/cpu_dma_latency"
CPU_QOS = "/sys/devices/system/cpu/cpu{cpu}/power/pm_qos_resume_latency_us"


@dataclass
class RealtimeState:
    """What `enter` changed, for `leave` and the summary."""

    scheduler: int
    priority: int
    cpus: set[int]
    applied: list[str] = field(default_factory=list)     # what took effect, in words
    warnings: list[str] = field(default_factory=list)    # what did not (best effort)
    locked: bool = False
    fifo: bool = False
    qos_fd: int | None = None     # /dev/cpu_dma_latency, held open while the request stands
    qos_restore: tuple[str, str] | None = None     # (a CPU's pm_qos_resume_latency_us, the value it had)


def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)


def privilege_hint() -> str:
    """Why SCHED_FIFO may be refused here, in words: the RLIMIT_RTPRIO limit and CAP_SYS_NICE."""
    soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    cap = has_cap_sys_nice()
    return (f"RLIMIT_RTPRIO is {soft} and the process {'has' if cap else 'lacks'} CAP_SYS_NICE "
            "(fix: `@realtime - rtprio 95` and `@realtime - memlock unlimited` in /etc/security/limits.conf "
            "for the user's group, or setcap cap_sys_nice+ep on the interpreter)")


def has_cap_sys_nice() -> bool:
    """CAP_SYS_NICE (bit 23) in the process's effective capabilities."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("CapEff:"):
                return bool(int(line.split()[1], 16) >> 23 & 1)
    except OSError:
        pass
    return os.geteuid() == 0


def cpus_besides(cpu: int | None) -> set[int]:
    """This process's CPUs without `cpu`: where a helper of a real-time loop on `cpu` may run. Empty when cpu is
    None or is the only one (then the helper stays where it is)."""
    if cpu is None:
        return set()
    return os.sched_getaffinity(0) - {cpu}


def keep_off(cpu: int | None) -> None:
    """This process (and the threads it starts after) on cpus_besides(cpu), if there are any."""
    if others := cpus_besides(cpu):
        os.sched_setaffinity(0, others)


def pick_cpu(wanted: int | None) -> int:
    """The CPU to pin to: `wanted` if the process may run there, else the last CPU it may use."""
    allowed = sorted(os.sched_getaffinity(0))
    return wanted if wanted in allowed else allowed[-1]


def enter(settings: RealtimeSettings) -> RealtimeState:
    """Apply the settings to this process (see the module docstring); RealtimeError without the privilege."""
    state = RealtimeState(os.sched_getscheduler(0), os.sched_getparam(0).sched_priority, os.sched_getaffinity(0))
    cpu = pick_cpu(settings.cpu)
    os.sched_setaffinity(0, {cpu})
    state.applied.append(f"pinned to CPU {cpu}")
    if settings.cpu is not None and cpu != settings.cpu:
        state.warnings.append(f"realtime.cpu {settings.cpu} is not one this process may use "
                              f"({sorted(state.cpus)}): pinned to CPU {cpu} instead")
    if settings.lock_memory:
        # Before SCHED_FIFO: locking faults every page in, which takes long enough to trip RLIMIT_RTTIME.
        libc = _libc()
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
            state.locked = True
            state.applied.append("memory locked (mlockall)")
        else:
            err = ctypes.get_errno()
            _refuse(settings, state, f"mlockall failed: {os.strerror(err)} (RLIMIT_MEMLOCK "
                                     f"{resource.getrlimit(resource.RLIMIT_MEMLOCK)[0]} bytes)")
    if settings.idle_latency_us is not None:
        # Not a privilege the loop needs to be safe, only to be fast: a warning, never a refusal.
        where = CPU_QOS.format(cpu=cpu)
        try:
            state.qos_restore = (where, hold_cpu_idle_latency(settings.idle_latency_us, where))
            state.applied.append(f"CPU {cpu} idle wakes within {settings.idle_latency_us} us ({where})")
        except OSError:
            try:
                state.qos_fd = hold_idle_latency(settings.idle_latency_us)
                state.applied.append(f"idle CPUs wake within {settings.idle_latency_us} us ({PM_QOS_DEVICE})")
            except OSError as e:
                state.warnings.append(f"cannot ask for idle_latency_us {settings.idle_latency_us} ({where}, "
                                      f"{PM_QOS_DEVICE}: {e.strerror}): idle CPUs may halt, and the loop wake slow")
    limit_us = int(settings.rt_time_limit_s * 1e6)
    try:
        resource.setrlimit(resource.RLIMIT_RTTIME, (limit_us, 2 * limit_us))
    except (ValueError, OSError) as e:
        _refuse(settings, state, f"cannot bound the FIFO loop's CPU time (RLIMIT_RTTIME): {e}")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO | SCHED_RESET_ON_FORK, os.sched_param(settings.priority))
        state.fifo = True
        state.applied.append(f"SCHED_FIFO priority {settings.priority} (reset on fork)")
    except PermissionError:
        _refuse(settings, state, f"SCHED_FIFO at priority {settings.priority} not permitted: {privilege_hint()}")
    return state


def hold_idle_latency(latency_us: int, device: str = PM_QOS_DEVICE) -> int:
    """Ask the kernel's PM QoS for CPU wake-ups within latency_us (an int32 written to `device`); the request stands
    while the returned descriptor is open. OSError if the device cannot be opened or written."""
    fd = os.open(device, os.O_WRONLY | os.O_CLOEXEC)
    try:
        os.write(fd, struct.pack("i", latency_us))
    except OSError:
        os.close(fd)
        raise
    return fd


def hold_cpu_idle_latency(latency_us: int, path: str) -> str:
    """Ask one CPU's PM QoS (its sysfs pm_qos_resume_latency_us at `path`) for idle wake-ups within latency_us
    ("n/a" for 0: no idle state but polling); returns the value it had, for `leave`. OSError if it cannot be read or
    written."""
    before = Path(path).read_text().strip()
    Path(path).write_text("n/a" if latency_us == 0 else str(latency_us))
    return before


def _refuse(settings: RealtimeSettings, state: RealtimeState, reason: str) -> None:
    if not settings.best_effort:
        leave(state)
        raise RealtimeError(reason)
    state.warnings.append(reason)


def leave(state: RealtimeState) -> None:
    """Back to the scheduler, priority and CPUs the process had; memory unlocked."""
    if state.qos_fd is not None:
        os.close(state.qos_fd)
        state.qos_fd = None
    if state.qos_restore is not None:
        path, before = state.qos_restore
        with contextlib.suppress(OSError):
            Path(path).write_text(before)
        state.qos_restore = None
    if state.locked:
        _libc().munlockall()
        state.locked = False
    if state.fifo:
        os.sched_setscheduler(0, state.scheduler, os.sched_param(state.priority))
        state.fifo = False
    os.sched_setaffinity(0, state.cpus)
