"""Detection latency and identification accuracy of every identifier, on the collisions
of the safety tests: a minor collision on each cable at two trajectory times
(config/scenarios/presses.yaml), the paper's Fig. 5 sequence and its severe collisions
(config/scenarios/paper.yaml).

    .venv/bin/python tools/studies/safety_report.py [--jobs 2] [--json OUT] [--records DIR]

Each run is managed with the configured identifier (largest, and both cables of a twin pair within both_within);
at every identification the pipeline also evaluates the other three on the same signal (event `identified`, key
`all`), so that all four are compared on the same runs.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from multiprocessing import Pool
from pathlib import Path

import numpy as np

from hil.config import DATA, load_config
from hil.run import run
from hil.safety.identification import IDENTIFIERS
from hil.scenario import load_scenarios


def scenarios():
    cases = load_scenarios(DATA / "scenarios" / "presses.yaml", 8)
    paper = {s.name: s for s in load_scenarios(DATA / "scenarios" / "paper.yaml", 8)}
    return cases + [paper[n] for n in ("fig4-cable8", "fig5-sequence-8-4-7", "fig8-minor-strategy1",
                                       "fig9-severe-strategy1", "fig11-severe-strategy2")]


RECORDED = ("t", "tau_m", "tau_d", "p_des", "angles_des", "q", "safety_state", "contact_force", "contact_cable")


def one(job) -> list[dict]:
    scenario, safety, records = job
    with tempfile.TemporaryDirectory() as d:
        out = run(load_config(overrides={"safety": safety}), scenario, Path(d), rerun_mode="off")
        if records is not None:   # for studying identifiers offline on the same signals (read while DIR/record is)
            np.savez_compressed(records / f"{scenario.name}.npz", **{k: out.recorder[k] for k in RECORDED})
    return [{"scenario": scenario.name, **c, "false_alarms": out.summary["false_alarms"]}
            for c in out.summary["collisions"]]


def _value(text: str) -> float | str:
    """A --safety value: a number, else the text (identifier=largest)."""
    try:
        return float(text)
    except ValueError:
        return text


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--records", type=Path, help="save each run's tensions and desired pose here (.npz)")
    ap.add_argument("--safety", nargs="*", default=[], metavar="KEY=VALUE",
                    help="override safety settings, e.g. twin_lead=0.015 identifier=largest")
    args = ap.parse_args()
    safety = {k: [float(x) for x in v.split(",")] if "," in v else _value(v)
              for k, v in (kv.split("=", 1) for kv in args.safety)}
    if args.records:
        args.records.mkdir(parents=True, exist_ok=True)
    with Pool(args.jobs) as pool:
        rows = [r for rs in pool.map(one, [(s, safety, args.records) for s in scenarios()]) for r in rs]
    detected = [r for r in rows if r["t_detected"] is not None]
    lat = np.array([r["detection_latency_s"] for r in detected])
    print(f"{len(rows)} collisions, {len(detected)} detected; false alarms {sum(r['false_alarms'] for r in rows)}")
    print(f"detection latency (s): p50 {np.percentile(lat, 50):.3f}, p90 {np.percentile(lat, 90):.3f}, "
          f"max {lat.max():.3f}")
    print("identification accuracy on the same runs:")
    for name in IDENTIFIERS:
        ok = sum(r["identified_by"][name] == r["cable_true"] for r in detected)
        wrong = [(r["scenario"], r["cable_true"], r["identified_by"][name]) for r in detected
                 if r["identified_by"][name] != r["cable_true"]]
        print(f"  {name:<10} {ok}/{len(detected)}  wrong: {wrong}")
    touched = sum(r["cable_true"] in (r["cables_managed"] or []) for r in detected)
    both = sum(len(r["cables_managed"] or []) > 1 for r in detected)
    print(f"the touched cable managed (the configured pipeline): {touched}/{len(detected)}, "
          f"a pair managed both: {both}")
    print("per collision:")
    for r in rows:
        print(f"  {r['scenario']:<24} cable {r['cable_true']} at traj {r['trajectory_time_at_onset']} s: "
              f"latency {r['detection_latency_s']} s, identified {r['identified_by']} "
              f"at margin {r['identification_margin']} (t {r['t_identified']}), {r['severity']}, "
              f"strategy {r['strategy']}, tension 5 s after {r['tension_after_5s_n']} N, end delay "
              f"{r['end_detection_delay_s']} s")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
