"""`hil rt-check`: a cyclictest-style check of this machine with the loop's own clock and settings.

`measure(rate_hz, duration_s)` wakes at every period of the real-time clock and records how late it
woke (s). `machine()` reads what decides real-time behaviour here, each finding with the fix a lab
would apply. `verdict` says whether the configured rate can be held.
"""

from __future__ import annotations

import os
import platform
import resource
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hil.runtime.clock import SPIN_S, RealtimeClock
from hil.runtime.realtime import has_cap_sys_nice


@dataclass(frozen=True)
class Finding:
    what: str         # e.g. "kernel preemption"
    value: str        # what was read
    ok: bool          # good enough for a 1 kHz loop
    fix: str          # what a lab would do about it ("" when ok)


def measure(rate_hz: float, duration_s: float, spin_s: float = SPIN_S) -> np.ndarray:
    """Wake-up latency (s) of every period of `duration_s` at `rate_hz`, with the clock spinning `spin_s` before
    each deadline as the loop's does, in the calling process's scheduling."""
    period = 1.0 / rate_hz
    n = max(1, round(duration_s * rate_hz))
    clock = RealtimeClock(period, spin_s)
    late = np.empty(n)
    clock.start()
    for k in range(n):
        late[k] = clock.wait(k + 1).jitter
    return late


def latency_figures(late: np.ndarray, period: float) -> dict:
    """p50 / p99 / p99.9 / max in us; overruns: wake-ups later than one period; the longest run of them."""
    us = late * 1e6
    over = late > period
    longest = run = 0
    for o in over:
        run = run + 1 if o else 0
        longest = max(longest, run)
    return {"wakeups": int(late.size), "p50_us": round(float(np.percentile(us, 50)), 1),
            "p99_us": round(float(np.percentile(us, 99)), 1), "p99_9_us": round(float(np.percentile(us, 99.9)), 1),
            "max_us": round(float(us.max()), 1), "overruns": int(over.sum()),
            "overrun_rate": round(float(over.mean()), 6), "longest_overrun_run": int(longest)}


def verdict(fig: dict, period: float, missed_to_stop: int) -> str:
    """fits: p99 within a tenth of the period and no stall near the overrun stop; marginal: p99 within half
    the period; does not fit otherwise."""
    stall = fig["max_us"] * 1e-6
    if fig["p99_us"] * 1e-6 <= 0.1 * period and stall < 0.5 * missed_to_stop * period:
        return "fits"
    if fig["p99_us"] * 1e-6 <= 0.5 * period and stall < missed_to_stop * period:
        return "marginal"
    return "does not fit"


def _read(path: str) -> str | None:
    try:
        return Path(path).read_text().strip()
    except OSError:
        return None


def machine() -> list[Finding]:
    """What this machine offers a real-time loop, each with its fix."""
    out = []
    rt = _read("/sys/kernel/realtime") == "1" or "PREEMPT_RT" in platform.version()
    model = "PREEMPT_RT" if rt else ("PREEMPT_DYNAMIC" if "PREEMPT_DYNAMIC" in platform.version()
                                     else "PREEMPT" if "PREEMPT" in platform.version() else "voluntary / none")
    preempt = _read("/sys/kernel/debug/sched/preempt")
    kernel = f"{model} ({platform.release()})" + (f", mode {preempt}" if preempt else "")
    out.append(Finding("kernel preemption", kernel,
                       rt, "" if rt else "a PREEMPT_RT kernel (Debian: linux-image-rt-amd64; Ubuntu Pro: "
                                         "realtime kernel), or preempt=full on the boot line of a PREEMPT_DYNAMIC one"))
    soft, hard = resource.getrlimit(resource.RLIMIT_RTPRIO)
    cap = has_cap_sys_nice()
    limits = f"RLIMIT_RTPRIO {soft} (hard {hard}), CAP_SYS_NICE {'yes' if cap else 'no'}"
    out.append(Finding("SCHED_FIFO permission", limits,
                       cap or soft >= 80, "" if cap or soft >= 80 else
                       "`@realtime - rtprio 95` and `@realtime - memlock unlimited` in /etc/security/limits.conf, "
                       "the user in group realtime, log in again"))
    rt_runtime = _read("/proc/sys/kernel/sched_rt_runtime_us")
    out.append(Finding("RT throttling (sched_rt_runtime_us)", rt_runtime or "unknown", True,
                       "" if rt_runtime != "-1" else "-1 lets a runaway FIFO task take a CPU for good: keep 950000"))
    governors = sorted({g for g in (_read(f"/sys/devices/system/cpu/cpu{c}/cpufreq/scaling_governor")
                                    for c in range(os.cpu_count() or 1)) if g})
    gov_ok = governors in ([], ["performance"])
    out.append(Finding("CPU frequency governor", ", ".join(governors) or "no cpufreq (fixed, or the hypervisor's)",
                       gov_ok, "" if gov_ok else "cpupower frequency-set -g performance (and C-states off in the "
                                                 "BIOS, or processor.max_cstate=1)"))
    isolated = _read("/sys/devices/system/cpu/isolated") or ""
    out.append(Finding("isolated CPUs", isolated or "none", bool(isolated),
                       "" if isolated else "isolcpus=1 nohz_full=1 rcu_nocbs=1 on the boot line, the loop pinned "
                                           "there (realtime.cpu: 1)"))
    qlen = _read("/proc/sys/net/unix/max_dgram_qlen")
    ok = qlen is not None and int(qlen) >= 128
    out.append(Finding("unix datagram queue (two processes)", f"net.unix.max_dgram_qlen {qlen}", ok,
                       "" if ok else "sysctl -w net.unix.max_dgram_qlen=512 (only for the emulated plant in its own "
                                     "process over unix_datagram)"))
    out.append(Finding("CAN adapter interrupts", "see /proc/interrupts", True,
                       "on the rig: the adapter's IRQ on the loop's CPU or a neighbour (echo N > "
                       "/proc/irq/IRQ/smp_affinity_list), and its IRQ thread at a FIFO priority above the loop's"))
    return out
