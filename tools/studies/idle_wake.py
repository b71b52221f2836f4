"""What sleeping between ticks costs the loop's stages on this machine, and what the PM QoS request of `--rt` wins back.

    python tools/studies/idle_wake.py [--duration S] [--sleep-us US]

Runs the lock-step loop three times on the no-collision trajectory: as is; with a sleep of --sleep-us after every
tick (as the real-time loop idles); with that sleep while /dev/cpu_dma_latency is held at 0 (hil.runtime.realtime
hold_idle_latency: idle CPUs poll, do not halt). Prints read / update / write / plant p50 and p99 (us) of each.
Lock-step keeps the work identical; only the idle part differs. Needs root (or write access to the device) for the
third run.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path


def one(mode: str, duration: float, sleep_s: float) -> dict:
    from hil.config import load_config
    from hil.run import run
    from hil.runtime import realtime
    from hil.runtime.supervisor import Supervisor
    from hil.scenario import Scenario

    real_idle = Supervisor.idle

    def idle(self):
        real_idle(self)
        time.sleep(sleep_s)

    fd = realtime.hold_idle_latency(0) if mode == "sleep + idle latency 0" else None
    Supervisor.idle = real_idle if mode == "as is" else idle
    try:
        with tempfile.TemporaryDirectory() as out:
            res = run(load_config(), Scenario(name="idle-wake", seed=0, duration=duration), Path(out) / "run",
                      clock="lockstep", rerun_mode="off")
    finally:
        Supervisor.idle = real_idle
        if fd is not None:
            os.close(fd)
    t = res.summary["timing"]
    return {"p50": t["stage_p50_us"], "p99": t["stage_p99_us"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--sleep-us", type=float, default=500.0)
    args = ap.parse_args()
    for mode in ("as is", "sleep", "sleep + idle latency 0"):
        fig = one(mode, args.duration, args.sleep_us * 1e-6)
        cells = ", ".join(f"{k} {fig['p50'][k]:.0f} / {fig['p99'][k]:.0f}" for k in fig["p50"])
        print(f"{mode:24s} us p50 / p99: {cells}")


if __name__ == "__main__":
    main()
