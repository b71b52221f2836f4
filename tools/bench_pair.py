"""Lock-step speed of this checkout against another commit's (or another interpreter's), run at the same time, each
pinned to one core.

    .venv/bin/python tools/bench_pair.py --against REV [--python OTHER] [--pairs 8] [--duration 15]
    .venv/bin/python tools/bench_pair.py --python OTHER     # this checkout under another interpreter

On a host whose speed moves 20-40 % within minutes, two runs one after the other compare nothing. Here the other
side (REV's tree by git archive, or this checkout; run by OTHER, an interpreter with the project's dependencies such as
another venv's python, or by this one) and this checkout under this interpreter run the 60 s trajectory's first
`duration` seconds (seed 1, Rerun off, in-process bus) at once, one per core, the cores swapped from pair to pair (a
core's own speed cancels out). A first pair compiles the kernels and is not counted. Prints each pair's speeds
(x real time) and tick p50, then the median, min and max of this / the other.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import statistics
import subprocess
import sys
import tempfile
from importlib.machinery import PathFinder
from pathlib import Path
from typing import ClassVar

from git_tree import unpack  # tools/ is this script's folder, first on sys.path

ROOT = Path(__file__).resolve().parent.parent
# The project's packages as the checkout lays them out (pyproject's package-dir).
PACKAGES = {"hil": "hil", "hil.data": "config", "hil.drivers": "drivers", "hil.safety": "safety"}




class TreeFinder:
    """Imports hil and its mapped packages from one tree, ahead of the editable install's finder."""

    mapping: ClassVar[dict[str, str]] = {}

    @classmethod
    def find_spec(cls, fullname: str, path=None, target=None):
        if fullname in cls.mapping:
            where = cls.mapping[fullname]
            return importlib.util.spec_from_file_location(fullname, f"{where}/__init__.py",
                                                          submodule_search_locations=[where])
        parent = fullname.rpartition(".")[0]
        if parent in cls.mapping:
            return PathFinder.find_spec(fullname, [cls.mapping[parent]])
        return None


def child(tree: Path, duration: float) -> None:
    """One run with `tree`'s code; prints its summary's speed and tick p50 as JSON."""
    TreeFinder.mapping = {name: str(tree / folder) for name, folder in PACKAGES.items()}
    sys.meta_path.insert(0, TreeFinder)
    from hil.config import load_config
    from hil.run import run
    from hil.scenario import Scenario
    with tempfile.TemporaryDirectory() as d:
        out = run(load_config(), Scenario(name="pair", seed=1, duration=duration), Path(d), rerun_mode="off")
    s = out.summary
    print(json.dumps({"speed": s["realtime_factor"], "tick_p50_us": s["timing"]["tick_p50_us"]}))


def pair(sides: tuple[tuple[str, Path], tuple[str, Path]], cpus: tuple[int, int], duration: float) -> list[dict]:
    """Both sides' runs at once, each (interpreter, tree), sides[i] pinned to cpus[i]; their JSON lines."""
    procs = [subprocess.Popen([python, __file__, "--child", str(tree), "--duration", str(duration)],
                              stdout=subprocess.PIPE, text=True, preexec_fn=lambda c=cpu: os.sched_setaffinity(0, {c}))
             for (python, tree), cpu in zip(sides, cpus, strict=True)]
    outs = [p.communicate()[0] for p in procs]
    if any(p.returncode for p in procs):
        raise SystemExit(f"a run failed: exit codes {[p.returncode for p in procs]}")
    return [json.loads(o.strip().splitlines()[-1]) for o in outs]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--against", metavar="REV", help="the commit to run beside this checkout")
    ap.add_argument("--python", metavar="OTHER", help="the interpreter of the other side (default: this one)")
    ap.add_argument("--pairs", type=int, default=8)
    ap.add_argument("--duration", type=float, default=15.0)
    ap.add_argument("--child", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child is not None:
        child(args.child, args.duration)
        return
    if args.against is None and args.python is None:
        ap.error("--against REV, --python OTHER or both are needed")
    cores = sorted(os.sched_getaffinity(0))[:2]
    if len(cores) < 2:
        raise SystemExit("two cores are needed: the runs go one per core")
    other = " ".join(x for x in (args.against, args.python and Path(args.python).parent.parent.name) if x)
    with tempfile.TemporaryDirectory() as d:
        sides = ((args.python or sys.executable, unpack(args.against, Path(d)) if args.against else ROOT),
                 (sys.executable, ROOT))
        pair(sides, (cores[0], cores[1]), 2.0)                # the kernels compiled (numba's cache), not counted
        ratios = []
        for i in range(args.pairs):
            cpus = (cores[i % 2], cores[1 - i % 2])
            old, new = pair(sides, cpus, args.duration)
            ratios.append(new["speed"] / old["speed"])
            print(f"  {other} (cpu {cpus[0]}): {old['speed']:.2f}x, tick p50 {old['tick_p50_us']:.1f} us   "
                  f"this (cpu {cpus[1]}): {new['speed']:.2f}x, tick p50 {new['tick_p50_us']:.1f} us   "
                  f"this / {other}: {ratios[-1]:.3f}", flush=True)
    print(f"this / {other}, {args.pairs} pairs of {args.duration:g} s: median {statistics.median(ratios):.3f}, "
          f"min {min(ratios):.3f}, max {max(ratios):.3f}")


if __name__ == "__main__":
    main()
