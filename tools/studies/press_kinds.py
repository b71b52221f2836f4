"""Presses of every kind (config/scenarios/presses-*.yaml, tools/make_sweep.py): detection, relief and every
identifier's pick, per push direction about the cable and per press time, and composite's confusion matrix.

    python tools/studies/press_kinds.py config/scenarios/presses-heldout.yaml [--jobs 2] [--json OUT]

The runs manage with the config's identification (the default: the largest dtau, the first of two twins to rise
deciding between them); at each identification every identifier's pick is recorded (`identified_by`), so all are
compared on the same signals, and the confusion of the managed cable is printed beside composite's.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
from collections import defaultdict
from pathlib import Path

from hil.config import DEFAULT_CONFIG
from hil.evaluation.sweep import Job, run_job
from hil.safety.identification import IDENTIFIERS
from hil.scenario import load_scenarios

SPEED_BINS = ((0.0, 0.2, "0.1-0.2 s"), (0.2, 0.4, "0.2-0.4 s"), (0.4, 0.7, "0.4-0.7 s"), (0.7, 9.0, "0.7-1 s"))


def cases(scenarios_path: str, jobs: int, keep: Path | None = None, identifier: str | None = None) -> list[dict]:
    """One row per press: its kind (cable, around, ramp, depth) beside what the run's summary says of it; each run's
    directory kept under `keep` if given; managed with `identifier` (None: the config's)."""
    scenarios = load_scenarios(scenarios_path, 8)
    work = [Job(str(DEFAULT_CONFIG), s.model_dump(), identifier, None, (), str(keep) if keep else None)
            for s in scenarios]
    with multiprocessing.get_context("spawn").Pool(jobs) as pool:
        results = pool.map(run_job, work)
    rows = []
    for sc, res in zip(scenarios, results, strict=True):
        if "error" in res:
            raise RuntimeError(f"{sc.name}: {res['error']}")
        pressed = sorted(sc.collisions, key=lambda c: c.start)
        for col, rec in zip(pressed, res["collisions"], strict=True):
            rows.append({"scenario": sc.name, "cable": col.cable, "around": col.around, "ramp": col.ramp,
                         "depth": col.depth, "peak_n": rec["peak_contact_force_n"], "detected": rec["t_detected"],
                         "latency_s": rec["detection_latency_s"], "relief_s": rec["time_to_relief_s"],
                         "picks": rec["identified_by"] or {}, "managed": rec["cable_identified"],
                         "cables_managed": rec.get("cables_managed") or [],
                         "strategy": rec["strategy"], "infeasible": rec["infeasible"]})
    return rows


def twin(cable: int) -> int:
    return (cable + 3) % 8 + 1


def table(rows: list[dict], key, labels) -> list[dict]:
    """Per group: presses, reaching 5 N, detected, each identifier's right picks among the detected, composite's
    twin misses, the touched cable among the managed ones, a pair managed both, relief within 1.5 s among the
    detected that reached 5 N."""
    groups: dict = defaultdict(list)
    for r in rows:
        groups[key(r)].append(r)
    out = []
    for label in labels:
        g = groups.get(label, [])
        det = [r for r in g if r["detected"] is not None]
        strong = [r for r in det if (r["peak_n"] or 0) >= 5.0]
        row = {"group": label, "presses": len(g), "reached_5n": sum((r["peak_n"] or 0) >= 5.0 for r in g),
               "detected": len(det)}
        for name in IDENTIFIERS:
            row[name] = sum(r["picks"].get(name) == r["cable"] for r in det)
        row["composite_twin"] = sum(r["picks"].get("composite") == twin(r["cable"]) for r in det)
        row["touched_managed"] = sum(r["cable"] in r["cables_managed"] for r in det)
        row["both"] = sum(len(r["cables_managed"]) > 1 for r in det)
        row["relief_1.5s"] = f"{sum(r['relief_s'] is not None and r['relief_s'] <= 1.5 for r in strong)}/{len(strong)}"
        out.append(row)
    return out


def speed_of(r: dict) -> str:
    return next(label for lo, hi, label in SPEED_BINS if lo <= r["ramp"] < hi)


def confusion(rows: list[dict], name: str | None) -> list[list[int]]:
    """Pressed cable (rows) against identifier `name`'s pick (columns), over the detected presses; name None: the
    cable the run managed (the identified one)."""
    m = [[0] * 8 for _ in range(8)]
    for r in rows:
        pick = r["managed"] if name is None else r["picks"].get(name)
        if r["detected"] is not None and pick:
            m[r["cable"] - 1][pick - 1] += 1
    return m


def markdown(t: list[dict]) -> str:
    keys = list(t[0])
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(str(r[k]) for k in keys) + " |" for r in t]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--keep", type=Path, help="keep every run's directory (record, summary) under this folder")
    ap.add_argument("--identifier", help="manage with this identifier (default: the config's)")
    args = ap.parse_args()
    rows = cases(args.scenarios, args.jobs, args.keep, args.identifier)
    arounds = sorted({r["around"] for r in rows})
    by_dir = table(rows, lambda r: r["around"], arounds)
    by_speed = table(rows, speed_of, [b[2] for b in SPEED_BINS])
    overall = table(rows, lambda r: "all", ["all"])
    print(f"{args.scenarios}: {len(rows)} presses")
    print("\nall\n" + markdown(overall))
    print("\nby push direction about the cable (deg; 0 across, 90 up, -90 down)\n" + markdown(by_dir))
    print("\nby press time (ramp)\n" + markdown(by_speed))
    m = confusion(rows, "composite")
    managed = confusion(rows, None)
    for title, c in (("composite's confusion", m), ("the managed cable's confusion (the run's identification)",
                                                    managed)):
        print(f"\n{title} (rows: the pressed cable, columns: the pick)\n"
              + markdown([{"pressed": i + 1, **{str(j + 1): c[i][j] for j in range(8)}} for i in range(8)]))
    if args.json:
        args.json.write_text(json.dumps({"rows": rows, "overall": overall, "by_direction": by_dir,
                                         "by_speed": by_speed, "confusion_composite": m, "confusion_managed": managed},
                                        indent=1))


if __name__ == "__main__":
    main()
