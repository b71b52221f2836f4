"""Benchmark of the loop against the emulated plant, in one process.

    .venv/bin/python tools/bench_loop.py [--duration 60] [--skip-realtime] [--telemetry] [--speed]

Lock-step: the CRAFT trajectory as fast as it runs; prints the speed as a multiple
of real time and the tick compute p50 / p99 of every stage. Real time: the same
trajectory against the wall clock; prints missed deadlines and wake-up jitter.
--telemetry: the lock-step run twice more, with the Rerun recording off and on
(`save`: the background flusher streaming to an .rrd), tick p50 / p99 side by side.
--speed: the lock-step speed (simulated / wall time) over the in-process bus and python-can's `virtual` bus, each
with Rerun off and with `save`, interleaved, in one run; the ratios in-process / virtual and off / save.
Every figure comes from the run's summary.json.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from hil.config import load_config
from hil.run import run
from hil.scenario import Scenario


def report(summary: dict) -> str:
    t = summary["timing"]
    lines = [f"  {summary['ticks']} ticks, {summary['duration_s']} s simulated in {summary['wall_s']} s wall: "
             f"{summary['realtime_factor']}x real time",
             f"  supervisor tick (read+update+write): p50 {t['tick_p50_us']} us, p99 {t['tick_p99_us']} us, "
             f"max {t['tick_max_us']} us; deadline misses {t['deadline_misses']} ({t['deadline_rule']})"]
    for stage in t["stage_p50_us"]:
        lines.append(f"    {stage:<7} p50 {t['stage_p50_us'][stage]:8.1f} us   p99 {t['stage_p99_us'][stage]:8.1f} us")
    if "wakeup_jitter_p50_us" in t:
        lines.append(f"  wake-up jitter: p50 {t['wakeup_jitter_p50_us']} us, p99 {t['wakeup_jitter_p99_us']} us, "
                     f"max {t['wakeup_jitter_max_us']} us")
    tr = summary["tracking"]
    lines.append(f"  tracking max {tr['position_max_mm']} mm, QP failures {summary['tension']['qp_failures']}")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--skip-realtime", action="store_true")
    ap.add_argument("--telemetry", action="store_true")
    ap.add_argument("--speed", action="store_true")
    args = ap.parse_args()
    cfg = load_config()
    if args.telemetry:
        telemetry_cost(cfg, args.duration)
        return
    if args.speed:
        speed(cfg, args.duration)
        return
    clocks = ["lockstep"] if args.skip_realtime else ["lockstep", "realtime"]
    for clock in clocks:
        with tempfile.TemporaryDirectory() as d:
            out = run(cfg, Scenario(name=f"bench-{clock}", seed=1, duration=args.duration), Path(d),
                      clock=clock, rerun_mode="off")
        print(f"{clock}:")
        print(report(out.summary))
        print("  " + json.dumps({"clock": clock, "realtime_factor": out.summary["realtime_factor"],
                                 "timing": out.summary["timing"]}))


def telemetry_cost(cfg, duration: float) -> None:
    rows = {}
    for mode in ("off", "save", "off", "save"):         # interleaved: drift of the machine shows as a spread
        with tempfile.TemporaryDirectory() as d:
            out = run(cfg, Scenario(name=f"bench-rerun-{mode}", seed=1, duration=duration), Path(d),
                      rerun_mode=mode)
            size = (Path(d) / "recording.rrd").stat().st_size if mode == "save" else 0
        t = out.summary["timing"]
        rows.setdefault(mode, []).append((t["tick_p50_us"], t["tick_p99_us"], t["deadline_misses"],
                                          out.summary["realtime_factor"], size))
    print(f"lock-step, {duration:g} s, telemetry off against on (rerun save), two runs each:")
    for mode, rs in rows.items():
        for p50, p99, miss, rtf, size in rs:
            print(f"  {mode:<4} tick p50 {p50:7.1f} us  p99 {p99:7.1f} us  ticks over 1 ms {miss:5d}  "
                  f"{rtf}x real time" + (f"  rrd {size / 1e6:.1f} MB" if size else ""))
    p99_off = min(r[1] for r in rows["off"])
    p99_on = min(r[1] for r in rows["save"])
    print(f"  cost: tick p99 {p99_on - p99_off:+.1f} us (ratio on/off {p99_on / p99_off:.2f}, best of two each)")


def on_bus(cfg, interface: str):
    """The config with every channel on python-can interface `interface` (its channel names kept)."""
    channels = [c.model_copy(update={"interface": interface, "options": {}}) for c in cfg.can.channels]
    return cfg.model_copy(update={"can": cfg.can.model_copy(update={"channels": channels})})


def speed(cfg, duration: float) -> None:
    """Lock-step speed, in-process bus against python-can's virtual bus, Rerun off and save, interleaved."""
    factors: dict[tuple[str, str], float] = {}
    for bus in ("inprocess", "virtual"):
        for mode in ("off", "save"):
            with tempfile.TemporaryDirectory() as d:
                out = run(on_bus(cfg, bus), Scenario(name=f"bench-{bus}-{mode}", seed=1, duration=duration), Path(d),
                          rerun_mode=mode)
            factors[bus, mode] = out.summary["realtime_factor"]
            t = out.summary["timing"]
            print(f"  {bus:<9} rerun {mode:<4} {factors[bus, mode]:5.2f}x real time  (tick p50 {t['tick_p50_us']} us, "
                  f"p99 {t['tick_p99_us']} us; plant p50 {t['stage_p50_us']['plant']} us)", flush=True)
    for mode in ("off", "save"):
        print(f"  in-process / virtual, rerun {mode}: {factors['inprocess', mode] / factors['virtual', mode]:.2f}")
    for bus in ("inprocess", "virtual"):
        print(f"  {bus}: rerun off / save: {factors[bus, 'off'] / factors[bus, 'save']:.2f}")


if __name__ == "__main__":
    main()
