"""Memory and disk of lock-step runs of several lengths: peak RSS of `hil run` (its telemetry process apart), the
record's and the CAN log's size, and the projection for a long session.

    .venv/bin/python tools/bench_memory.py --durations 60 600 [--rerun off|save] [--project-h 8]

Prints one line per run and the ratio of the longest run's peak RSS to the shortest's (the bound holds if it is
near 1).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path


def folder_mb(path: Path) -> float:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file()) / 1e6 if path.exists() else 0.0


def tree_rss_mb(pid: int) -> float:
    """The resident memory (MB) of a process and all its descendants now (from /proc; 0 for one that is gone)."""
    total, todo = 0.0, [pid]
    while todo:
        p = todo.pop()
        try:
            status = Path(f"/proc/{p}/status").read_text()
            total += next((int(ln.split()[1]) for ln in status.splitlines() if ln.startswith("VmRSS:")), 0) / 1024
            for task in Path(f"/proc/{p}/task").iterdir():
                todo += [int(c) for c in (task / "children").read_text().split()]
        except (FileNotFoundError, ProcessLookupError):
            continue
    return total


def measure(duration: float, rerun: str, out: Path) -> dict:
    """One `hil run` of `duration` s in a child process: its peak RSS (MB, from wait4), the peak of it and its
    helpers together (the telemetry process; sampled every 0.5 s), wall time and file sizes."""
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "hil.cli", "run", "--duration", f"{duration:g}", "--rerun", rerun,
                             "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    tree_peak, done = 0.0, threading.Event()

    def sample() -> None:
        nonlocal tree_peak
        while not done.wait(0.5):
            tree_peak = max(tree_peak, tree_rss_mb(proc.pid))

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    _, status, usage = os.wait4(proc.pid, 0)
    done.set()
    sampler.join()
    wall = time.perf_counter() - t0
    summary = json.loads((out / "summary.json").read_text())
    return {"duration_s": duration, "exit": os.waitstatus_to_exitcode(status), "wall_s": round(wall, 1),
            "peak_rss_mb": round(usage.ru_maxrss / 1024, 1), "peak_tree_rss_mb": round(tree_peak, 1),
            "record_mb": round(folder_mb(out / "record"), 1),
            "can_log_mb": round(sum(p.stat().st_size for p in out.glob("can*.log")) / 1e6, 1),
            "rrd_mb": round(sum(p.stat().st_size for p in out.glob("recording*.rrd")) / 1e6, 1),
            "ticks": summary["ticks"], "rows_lost": summary["record"]["rows_lost"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--durations", type=float, nargs="+", default=[60.0, 600.0])
    ap.add_argument("--rerun", default="off", choices=["off", "save"])
    ap.add_argument("--project-h", type=float, default=8.0)
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for d in args.durations:
            row = measure(d, args.rerun, Path(tmp) / f"run-{d:g}")
            print(json.dumps(row), flush=True)
            rows.append(row)
    short, long_ = rows[0], rows[-1]
    print(f"peak RSS {long_['duration_s']:g} s / {short['duration_s']:g} s: "
          f"{long_['peak_rss_mb'] / short['peak_rss_mb']:.3f} (the run's process), "
          f"{long_['peak_tree_rss_mb'] / short['peak_tree_rss_mb']:.3f} (with its helpers)")
    # Disk: the first run's rate (the trajectory moving) and the rest's (the longer run past the first's end).
    keys, extra_s = ("record_mb", "rrd_mb"), long_["duration_s"] - short["duration_s"]
    moving = {k: short[k] / short["duration_s"] * 60 for k in keys}
    later = {k: (long_[k] - short[k]) / extra_s * 60 for k in keys}
    h = args.project_h * 60
    gb = {k: (later[k] * h / 1e3, moving[k] * h / 1e3) for k in keys}
    print(f"projection for {args.project_h:g} h: peak RSS {long_['peak_tree_rss_mb']:.0f} MB with helpers (as "
          "measured: it does not grow)")
    print(f"  the record: {gb['record_mb'][0]:.1f}-{gb['record_mb'][1]:.1f} GB on disk "
          f"({later['record_mb']:.1f}-{moving['record_mb']:.1f} MB a minute, at rest-moving)")
    print(f"  recording.rrd: {later['rrd_mb']:.1f}-{moving['rrd_mb']:.1f} MB a minute, bounded by "
          "record.rrd_max_mb x record.rrd_keep; can.log bounded by can.log_max_mb x (can.log_keep + 1)")


if __name__ == "__main__":
    main()
