"""Shows that a change kept the behaviour: lock-step summaries of the demo and the paper's scenarios, before and after.

    tools/same_behaviour.py record DIR      # runs every scenario of demo.yaml and paper.yaml (`hil run`, Rerun off)
    tools/same_behaviour.py compare A B     # exit 0 if every summary.json is identical but for wall time and timing

It goes through the `hil` command only (a contract), so the same tool records any commit.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
SCENARIO_FILES = ("config/scenarios/demo.yaml", "config/scenarios/paper.yaml")
# Fields that depend on the machine, not on the behaviour.
MACHINE_FIELDS = frozenset({"wall_s", "timing", "realtime_factor", "telemetry", "started_unix_s"})


def scenario_names(path: Path) -> list[str]:
    """The `name` of every scenario in a scenario file."""
    return [s["name"] for s in yaml.safe_load(path.read_text())]


def record(out: Path, jobs: int, hil: list[str]) -> None:
    """Run every scenario of SCENARIO_FILES into out/NAME/ (summary.json, can.log)."""
    work = [(f, n) for f in SCENARIO_FILES for n in scenario_names(ROOT / f)]

    def one(item: tuple[str, str]) -> tuple[str, int]:
        f, name = item
        shutil.rmtree(out / name, ignore_errors=True)
        cmd = [*hil, "run", "--scenario", str(ROOT / f), "--name", name, "--rerun", "off", "--out", str(out / name)]
        return name, subprocess.run(cmd, capture_output=True, text=True).returncode

    with ThreadPoolExecutor(jobs) as pool:
        for name, code in pool.map(one, work):
            print(f"{name}: exit {code}")


def behaviour(summary: dict, keys: set[str] | None = None) -> dict:
    """The summary without the fields that depend on the machine (and, given `keys`, only those top-level keys:
    a later summary may extend the contract with new keys, which are not a change of behaviour)."""
    return {k: v for k, v in summary.items() if k not in MACHINE_FIELDS and (keys is None or k in keys)}


def differences(a: object, b: object, where: str = "") -> list[str]:
    """Every path at which the JSON value b differs from a, as 'path: a != b'. A key that only b has is an
    extension of the contract, not a difference."""
    if isinstance(a, dict) and isinstance(b, dict):
        return [d for k in sorted(a) for d in differences(a[k], b.get(k, "(missing)"), f"{where}.{k}")]
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [d for i, (x, y) in enumerate(zip(a, b, strict=True)) for d in differences(x, y, f"{where}[{i}]")]
    return [] if a == b else [f"{where}: {a!r} != {b!r}"]


def compare(a: Path, b: Path) -> int:
    """Print the differences of every run in a against b; 0 when there is none."""
    bad = 0
    for run in sorted(p.parent.name for p in a.glob("*/summary.json")):
        left = behaviour(json.loads((a / run / "summary.json").read_text()))
        right_file = b / run / "summary.json"
        if not right_file.exists():
            print(f"{run}: missing in {b}")
            bad += 1
            continue
        right = json.loads(right_file.read_text())
        extended = sorted(set(right) - set(left) - MACHINE_FIELDS)
        diff = differences(left, behaviour(right, set(left)))
        if extended:
            print(f"{run}: new keys (an extension, not compared): {', '.join(extended)}")
        print(f"{run}: {'identical' if not diff else f'{len(diff)} differences'}")
        for d in diff[:20]:
            print(f"  {d}")
        bad += bool(diff)
    return 1 if bad else 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record", help="run the scenarios into a folder")
    r.add_argument("out", type=Path)
    r.add_argument("--jobs", type=int, default=2, help="runs at once")
    r.add_argument("--hil", default=f"{sys.executable} -m hil.cli",
                   help="the command that runs hil (default: this Python's hil.cli)")
    c = sub.add_parser("compare", help="compare two recorded folders")
    c.add_argument("a", type=Path)
    c.add_argument("b", type=Path)
    args = ap.parse_args()
    if args.cmd == "record":
        record(args.out, args.jobs, args.hil.split())
        return 0
    return compare(args.a, args.b)


if __name__ == "__main__":
    sys.exit(main())
