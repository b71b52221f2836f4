"""Benchmark of the frame path alone: one tick's CAN frames through both endpoints over the in-process bus.

    .venv/bin/python tools/bench_frames.py [--ticks 20000]            # this checkout's drivers, step by step
    .venv/bin/python tools/bench_frames.py --against REV [--blocks 60]  # REV's drivers/ against this checkout's

Per tick, as the lock-step loop does them: the plant's sensor and status frames written (PlantEndpoint.write), read
and checked by the supervisor (SupervisorEndpoint.read), the supervisor's torque and status frames written and read
by the plant, and the CAN log's pending lines written. No physics and no control: what the frames cost.

Alone it prints the mean time of each step (us per tick). With --against, REV's drivers/ (git archive) are imported
as a package of their own beside this checkout's, and blocks of BLOCK_TICKS ticks of each run interleaved in this one
process: this host's speed moves 20-40 % within minutes, and only a ratio taken within the same moments is the
code's. Prints both means and the ratio REV / this checkout (above 1: this checkout is faster), with the spread of
the blocks' ratios.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import numpy as np
from git_tree import unpack  # tools/ is this script's folder, first on sys.path

from hil.config import Config, load_config

ROOT = Path(__file__).resolve().parent.parent
WARM_TICKS = 300
BLOCK_TICKS = 500
STEPS = ("plant write", "supervisor read", "supervisor write", "plant read", "CAN log")
OPENED: list = []          # every bus a rig opened, shut down at the end


def drivers_at(rev: str, into: Path) -> str:
    """REV's drivers/ unpacked under `into` as a package named drivers_<rev>; its name (`into` put on sys.path)."""
    name = "drivers_" + "".join(c if c.isalnum() else "_" for c in rev)
    unpack(rev, into, "drivers")
    (into / "drivers").rename(into / name)
    sys.path.insert(0, str(into))
    return name


def rig(cfg: Config, package: str, tag: str, log_dir: Path) -> tuple[Callable[[int], np.ndarray], object]:
    """Endpoints of `package` (a drivers package) over their own in-process wires; a function that runs n ticks and
    returns the seconds each step took, summed, and the supervisor's endpoint."""
    mod: dict[str, ModuleType] = {n: importlib.import_module(f"{package}.{n}")
                                  for n in ("codec", "canlog", "endpoints", "inprocess")}
    layout = mod["codec"].load_layout(cfg.resolve(cfg.can.dbc), {ch.name: ch.messages for ch in cfg.can.channels},
                                      cfg.n_cables)
    wire = mod["inprocess"].InProcessBus
    sup_buses = {c.name: wire(f"{tag}-{c.name}") for c in cfg.can.channels}
    plant_buses = {c.name: wire(f"{tag}-{c.name}") for c in cfg.can.channels}
    OPENED.extend((*sup_buses.values(), *plant_buses.values()))
    log = mod["canlog"].CanLog(log_dir / f"{tag}.log")
    sup = mod["endpoints"].SupervisorEndpoint(layout, sup_buses, log, cfg.control.rate_hz)
    plant = mod["endpoints"].PlantEndpoint(layout, plant_buses, None, cfg.control.rate_hz)
    m = layout.n_cables
    q, tau, torque = np.linspace(0.1, 0.8, m), np.linspace(20.0, 60.0, m), np.linspace(-1.0, 1.0, m)
    tick = [0]

    def ticks(n: int) -> np.ndarray:
        s0 = s1 = s2 = s3 = s4 = 0.0                 # plain floats: the timing itself costs little beside the steps
        perf = time.perf_counter
        for _ in range(n):
            k = tick[0] = tick[0] + 1
            now = k * 1e-3
            c0 = perf()
            plant.write(q + 1e-4 * (k % 7), tau + 0.01 * (k % 13), now, k, 0)     # values that move
            c1 = perf()
            sup.read(now)
            c2 = perf()
            sup.write(torque, now, k, 0)
            c3 = perf()
            plant.read(now)
            c4 = perf()
            log.write_pending()
            c5 = perf()
            s0, s1, s2, s3, s4 = s0 + c1 - c0, s1 + c2 - c1, s2 + c3 - c2, s3 + c4 - c3, s4 + c5 - c4
        return np.array([s0, s1, s2, s3, s4])

    ticks(WARM_TICKS)
    return ticks, sup


def rejected(sup) -> int:
    return sum(sum(v) for v in sup.rejections.as_dict().values())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--ticks", type=int, default=20000)
    ap.add_argument("--against", metavar="REV", help="a commit whose drivers/ to compare with this checkout's")
    ap.add_argument("--blocks", type=int, default=60, help="with --against: blocks of each, interleaved")
    args = ap.parse_args()
    cfg = load_config()
    with tempfile.TemporaryDirectory() as d:
        if args.against is None:
            ticks, sup = rig(cfg, "hil.drivers", "bench", Path(d))
            per_tick = 1e6 * ticks(args.ticks) / args.ticks
            for name, us in zip(STEPS, per_tick, strict=True):
                print(f"  {name:<17} {us:7.2f} us")
            print(f"  frame path        {per_tick.sum():7.2f} us a tick ({args.ticks} ticks)")
            sups = [sup]
        else:
            old, old_sup = rig(cfg, drivers_at(args.against, Path(d)), "old", Path(d))
            new, new_sup = rig(cfg, "hil.drivers", "new", Path(d))
            sups, totals, ratios = [old_sup, new_sup], np.zeros(2), []
            for i in range(args.blocks):
                pair = (old, new) if i % 2 else (new, old)         # each goes first half the time
                spent = {f: f(BLOCK_TICKS).sum() for f in pair}
                totals += [spent[old], spent[new]]
                ratios.append(spent[old] / spent[new])
            us = 1e6 * totals / (args.blocks * BLOCK_TICKS)
            p10, p50, p90 = np.percentile(ratios, [10, 50, 90])
            print(f"  frame path: {args.against} {us[0]:.2f} us a tick, this checkout {us[1]:.2f} us a tick: "
                  f"{args.against} / this {totals[0] / totals[1]:.3f} (blocks of {BLOCK_TICKS} ticks: p10 {p10:.3f}, "
                  f"median {p50:.3f}, p90 {p90:.3f}; {args.blocks} each)")
    for bus in OPENED:
        bus.shutdown()
    if any(rejected(s) for s in sups):
        raise SystemExit("bench_frames: values were rejected: the bench's frames are not a tick's")


if __name__ == "__main__":
    main()
