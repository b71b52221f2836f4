"""Of two twins, does the pressed cable's dtau rise first? Offline on the detection ticks of kept runs: per twin
detection (the two largest windowed dtau a twin pair, the pressed cable one of them), the larger dtau's, composite's
and the first riser's picks (hil.safety.identification.rise_lead, as `safety.twin_lead` uses it).

    python tools/studies/rise_study.py DIR [DIR ...] [--lead-ms 15]        # DIR from hil evaluate --keep-runs
    python tools/studies/rise_study.py --records DIR --report JSON          # from safety_report.py --records / --json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pandas as pd

from hil.config import DEFAULT_CONFIG, load_config
from hil.runtime.model import build_robot, igem
from hil.runtime.pose import rotation
from hil.safety.identification import rise_lead, twins

WINDOW_TICKS = 20


def kept_runs(folder: Path):
    """(name, collisions, t, dtau, p_des, angles_des) of each run hil evaluate --keep-runs kept."""
    cols = ["t", *(f"tau_m_{i}" for i in range(1, 9)), *(f"tau_d_{i}" for i in range(1, 9)),
            *(f"p_des_{i}" for i in (1, 2, 3)), *(f"angles_des_{i}" for i in (1, 2, 3))]
    for run in sorted(p for p in folder.iterdir() if (p / "summary.json").exists()):
        df = pd.read_parquet(run / "record", columns=cols)
        dtau = df[cols[1:9]].to_numpy() - df[cols[9:17]].to_numpy()
        yield (run.name, json.loads((run / "summary.json").read_text())["collisions"], df["t"].to_numpy(), dtau,
               df[cols[17:20]].to_numpy(), df[cols[20:23]].to_numpy())


def records(folder: Path, report: Path):
    """The same from safety_report.py's --records npz files and its --json rows."""
    by: dict[str, list[dict]] = {}
    for row in json.loads(report.read_text()):
        by.setdefault(row["scenario"], []).append(row)
    for name, collisions in by.items():
        z = np.load(folder / f"{name}.npz")
        yield name, collisions, z["t"], z["tau_m"] - z["tau_d"], z["p_des"], z["angles_des"]


def twin_rows(runs, robot, rate_hz: float) -> pd.DataFrame:
    rows = []
    for name, collisions, t, dtau, p_des, angles_des in runs:
        for c in collisions:
            if c.get("t_detected") is None:
                continue
            k = int(np.searchsorted(t, c["t_detected"] - 1e-6))
            mean = dtau[k - WINDOW_TICKS + 1:k + 1].mean(axis=0)
            a, b = (int(i) for i in np.argsort(mean)[::-1][:2])
            true = c["cable_true"] - 1
            if int(twins(igem(robot, p_des[k], rotation(angles_des[k])).w)[a]) != b or true not in (a, b):
                continue
            lead = rise_lead(dtau[:k + 1], a, b, rate_hz)
            if lead is not None:
                rows.append({"run": name, "t": c["t_detected"], "larger_right": true == a, "ratio": mean[a] / mean[b],
                             "lead_ms": 1e3 * lead / rate_hz,
                             "composite_right": c["identified_by"]["composite"] - 1 == true})
    return pd.DataFrame(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dirs", nargs="*", type=Path)
    ap.add_argument("--records", type=Path)
    ap.add_argument("--report", type=Path)
    ap.add_argument("--lead-ms", type=float, default=15.0)
    args = ap.parse_args()
    cfg = load_config(DEFAULT_CONFIG)
    robot, rate = build_robot(cfg), cfg.control.rate_hz
    samples = [(str(d), kept_runs(d)) for d in args.dirs]
    if args.records:
        samples.append((str(args.records), records(args.records, args.report)))
    for label, runs in samples:
        df = twin_rows(runs, robot, rate)
        sure = df.lead_ms.abs() >= args.lead_ms
        first_right = (df.lead_ms < 0) == df.larger_right
        print(f"{label}: {len(df)} twin detections; the larger dtau right {int(df.larger_right.sum())}, composite "
              f"{int(df.composite_right.sum())}; the first to rise by {args.lead_ms:g} ms or more right "
              f"{int((first_right & sure).sum())} of {int(sure.sum())}")


if __name__ == "__main__":
    main()
