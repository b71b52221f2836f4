"""What a two-process run sustains: `hil run --plant process` (the emulated plant as its own `hil emulate`
process, over the config's buses: unix_datagram in config/two-process.yaml), in real time.

    .venv/bin/python tools/two_process.py [--duration S] [--config PATH] [--scenario PATH] [--rt] [--out DIR]

Prints the link's figures from the run's summary.json: measurement frames received per second against
those the plant sent, measurement age p50 / p99 per sensor kind, missed deadlines and skipped periods,
the plant's late ticks, the supervisor's mode and stop reasons.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path


def two_process(duration: float, config: str, out: Path, scenario: str | None = None, rt: bool = False) -> dict:
    """One `hil run --plant process`; its link figures (RuntimeError if the run failed)."""
    cmd = [sys.executable, "-m", "hil.cli", "run", "--config", config, "--plant", "process", "--duration",
           f"{duration:g}", "--rerun", "off", "--out", str(out), *(["--scenario", scenario] if scenario else []),
           *(["--rt"] if rt else [])]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=duration + 600)
    if proc.returncode not in (0, 3):
        raise RuntimeError(f"hil run exited {proc.returncode}: {proc.stderr[-2000:]}")
    s = json.loads((out / "summary.json").read_text())
    t, plant = s["timing"], (s.get("plant") or {}).get("process", {})
    wall = s["wall_s"] or 1.0
    return {
        "duration_s": duration, "rt": rt, "ticks": s["ticks"],
        "measurement_frames_per_s": round(s["can"]["supervisor"]["received"] / wall, 1),
        "plant_frames_per_s": round(plant.get("frames", {}).get("sent", 0) / (plant.get("wall_s") or 1.0), 1),
        "encoder_age_p50_ms": t.get("encoder_age_p50_ms"), "encoder_age_p99_ms": t.get("encoder_age_p99_ms"),
        "dynamometer_age_p50_ms": t.get("dynamometer_age_p50_ms"),
        "dynamometer_age_p99_ms": t.get("dynamometer_age_p99_ms"),
        "deadline_misses": t["deadline_misses"], "skipped_periods": t.get("skipped_periods"),
        "missed_rate": round((t["deadline_misses"] + (t.get("skipped_periods") or 0)) / max(1, round(duration * 1000)),
                             5),
        "wakeup_latency_p99_us": t.get("wakeup_latency_p99_us"), "tick_p99_us": t["tick_p99_us"],
        "plant_late_ticks": plant.get("late_ticks"), "send_errors": s["can"]["supervisor"].get("send_errors"),
        "tension_error_max_n": s["tension"]["measured_error_max_n"],
        "supervisor_mode": s["supervisor_mode"],
        "stops": [e for e in s["events"] if e["kind"] in ("protective_stop", "fault")],
        "collisions": [{k: c[k] for k in ("cable_true", "cable_identified", "detection_latency_s", "strategy",
                                          "time_to_relief_s", "t_end_detected")} for c in s["collisions"]],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--config", default="two-process")
    ap.add_argument("--scenario")
    ap.add_argument("--rt", action="store_true")
    ap.add_argument("--out", type=Path, default=Path("runs") / "two-process")
    args = ap.parse_args()
    print(json.dumps(two_process(args.duration, args.config, args.out, args.scenario, args.rt), indent=1))


if __name__ == "__main__":
    main()
