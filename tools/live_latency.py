"""The live view's latency, measured by a second client of the Rerun server: how far behind the run's clock the newest
data a viewer can have is, sampled through a real-time `hil run --rerun serve`.

    .venv/bin/python tools/live_latency.py [--duration S] [--scenario PATH] [--every S] [--out DIR] [--rt]

The run serves on 127.0.0.1 (hil.telemetry.server's ports). Once it says it has started, a second client
(`rerun --connect <proxy> --save FILE`, the viewer's own receiving code without a window) streams what the server
forwards into FILE; every `--every` seconds a copy of FILE is read back and its newest sim_time taken. Latency =
the run's clock at that moment (wall time since the loop's start, the loop's time in real time) minus that newest
sim_time. Printed: the samples' p50 / p90 / max, the last sample, and the run's missed deadlines (those a client
costs the loop), the .rrd's size and chunk count (`rerun rrd stats`) per minute of run, and the ticks its own
recording holds (`recording_tick_rows`, against `ticks`: the recording read back complete).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow.compute as pc

ROOT = Path(__file__).resolve().parent.parent
PROBE_ENTITY = "/timing/tick_us"          # logged every tick with the signals (hil.telemetry.stream)


def newest_sim_time(rrd: Path) -> float | None:
    """The newest sim_time (s) a copy of the growing client file holds; None before any data (or unreadable)."""
    from hil.telemetry.readback import read_recording

    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / "probe.rrd"
        shutil.copy(rrd, copy)
        try:
            tab = read_recording(copy, [PROBE_ENTITY])
        except Exception:              # a file cut mid-chunk, or nothing yet
            return None
    if tab.num_rows == 0:
        return None
    return float(pc.max(pc.cast(tab.column("sim_time"), "int64")).as_py()) * 1e-9


def rrd_stats(path: Path) -> str:
    rerun = str(Path(sys.executable).with_name("rerun"))
    out = subprocess.run([rerun, "rrd", "stats", str(path)], capture_output=True, text=True, timeout=300)
    return (out.stdout or out.stderr).strip()


def measure(duration: float, scenario: str | None, every: float, out: Path, rt: bool) -> dict:
    from hil.telemetry.server import SERVE_GRPC_PORT

    url = f"rerun+http://127.0.0.1:{SERVE_GRPC_PORT}/proxy"
    cmd = [sys.executable, "-m", "hil.cli", "run", "--clock", "realtime", "--rerun", "serve", "--duration",
           f"{duration:g}", "--out", str(out), "--force", *(["--scenario", scenario] if scenario else []),
           *(["--rt"] if rt else [])]
    out.parent.mkdir(parents=True, exist_ok=True)
    client_file = out.parent / f"{out.name}-client.rrd"
    client_file.unlink(missing_ok=True)
    report = open(out.parent / f"{out.name}-stdout.txt", "w")     # noqa: SIM115 - the run's printout, kept
    run = subprocess.Popen(cmd, stdout=report, stderr=subprocess.PIPE, text=True)
    client = None
    samples: list[tuple[float, float]] = []
    try:
        t0, said = None, []
        for line in run.stderr:                       # "started: NAME, realtime": the loop starts, the server is up
            said.append(line)
            if line.startswith("started:"):
                t0 = time.monotonic()
                rerun = str(Path(sys.executable).with_name("rerun"))
                client = subprocess.Popen([rerun, "--connect", url, "--save", str(client_file)],
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                break
        if t0 is None:
            raise RuntimeError(f"hil run did not start: {''.join(said)[-2000:]}")
        while run.poll() is None and time.monotonic() - t0 < duration:
            time.sleep(every)
            now = time.monotonic() - t0
            newest = newest_sim_time(client_file) if client_file.exists() else None
            if newest is not None and now <= duration:
                samples.append((now, now - newest))
        run.wait(timeout=duration + 300)
    finally:
        if run.poll() is None:
            run.kill()
        if client is not None:
            time.sleep(2.0)
            client.terminate()
            client.wait(timeout=30)
        report.close()
    s = json.loads((out / "summary.json").read_text())
    lat = np.array([x for _, x in samples])
    minutes = s["duration_s"] / 60.0
    size = (out / "recording.rrd").stat().st_size
    return {
        "duration_s": s["duration_s"], "samples": len(lat),
        "latency_s": {"p50": round(float(np.percentile(lat, 50)), 3), "p90": round(float(np.percentile(lat, 90)), 3),
                      "max": round(float(lat.max()), 3), "last": round(float(lat[-1]), 3)} if lat.size else None,
        "deadline_misses": s["timing"]["deadline_misses"], "skipped_periods": s["timing"].get("skipped_periods"),
        "ticks": s["ticks"], "telemetry": s["telemetry"],
        "rrd_mb_per_min": round(size / 1e6 / minutes, 2), "client_rrd": str(client_file),
        "recording_tick_rows": recording_rows(out / "recording.rrd"),
        "rrd_stats": rrd_stats(out / "recording.rrd"),
    }


def recording_rows(path: Path) -> int:
    """The rows of PROBE_ENTITY in the run's own recording (one per tick when it is complete: compare with `ticks`)."""
    from hil.telemetry.readback import read_recording

    return read_recording(path, [PROBE_ENTITY]).num_rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--scenario", help="scenario file (default: the trajectory alone)")
    ap.add_argument("--every", type=float, default=1.0, help="s between two samples")
    ap.add_argument("--out", default="/tmp/live-latency", help="the run's folder")
    ap.add_argument("--rt", action="store_true")
    args = ap.parse_args()
    r = measure(args.duration, args.scenario, args.every, Path(args.out), args.rt)
    stats = r.pop("rrd_stats")
    print(json.dumps(r, indent=2))
    print(stats)


if __name__ == "__main__":
    main()
