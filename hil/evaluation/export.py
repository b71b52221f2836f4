"""`hil export RUN_DIR`: a run's record as one table people open in MATLAB, pandas or a spreadsheet.

Columns (one row a tick), units in their names: t_s; the pose desired, measured (the supervisor's forward
kinematics) and true (the emulated plant's; absent on a rig), positions in m and angles in deg; per cable 1..m the
measured and desired tensions and their difference dtau (N), the motor torque (N m at the drum), the drum angle
(rad), the true tension (N, emulated); the safety state (SAFETY_STATES), the cable being handled (0: none), the
true contact force (N). The run's events (summary.json) go beside it: a second table `<name>-events.<ext>` (t_s,
kind, cable, and the whole event as JSON), or, in a .mat file, the variables events_t_s, events_kind and
events_json. The record is read part by part and the table written once, in memory (70 float64 columns for
CRAFT: about 2 GB for an hour at 1 kHz, whatever the format).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from hil.errors import ConfigError
from hil.evaluation.chunks import FOLDER, RunRecord
from hil.safety.state import STATE_NAMES

FORMATS = ("csv", "parquet", "mat")
SAFETY_STATES = STATE_NAMES
POSES = (("des", "desired"), ("meas", "measured"), ("true", "true"))
PER_CABLE = (("tau_m", "tension_measured", "N"), ("tau_d", "tension_desired", "N"), ("torque", "torque", "Nm"),
             ("q", "drum_angle", "rad"), ("tension_true", "tension_true", "N"))
KEYS = ("t", "p_des", "angles_des", "p_meas", "angles_meas", "p_true", "angles_true", "tau_m", "tau_d", "torque",
        "q", "tension_true", "safety_state", "collided", "contact_force")


def record_table(record: RunRecord) -> pd.DataFrame:
    """The export's table (see the module's doc) of a run's record, rows in order."""
    parts = []
    for rows in record.parts(KEYS):
        cols: dict[str, np.ndarray] = {"t_s": rows["t"]}
        for short, name in POSES:
            p, a = rows[f"p_{short}"], np.degrees(rows[f"angles_{short}"])
            for k, axis in enumerate("xyz"):
                cols[f"{name}_{axis}_m"] = p[:, k]
            for k, axis in enumerate(("roll", "pitch", "yaw")):
                cols[f"{name}_{axis}_deg"] = a[:, k]
        m = rows["tau_m"].shape[1]
        for key, name, unit in PER_CABLE:
            for i in range(m):
                cols[f"{name}_{i + 1}_{unit}"] = rows[key][:, i]
        for i in range(m):
            cols[f"dtau_{i + 1}_N"] = rows["tau_m"][:, i] - rows["tau_d"][:, i]
        cols["safety_state"] = rows["safety_state"]
        cols["collided_cable"] = rows["collided"]
        cols["contact_force_true_N"] = rows["contact_force"]
        parts.append(pd.DataFrame(cols))
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()


def events_table(events: list[dict]) -> pd.DataFrame:
    return pd.DataFrame({"t_s": [e["t"] for e in events], "kind": [e["kind"] for e in events],
                         "cable": [e.get("cable", 0) for e in events],
                         "event_json": [json.dumps(e, default=str) for e in events]})


def export(run_dir: Path, fmt: str, out: Path | None = None) -> list[Path]:
    """The run in run_dir written as `fmt` (csv, parquet or mat) to `out` (default: run_dir/record.<fmt>); the files
    written. ConfigError for a folder without a record or a summary, or an unknown format."""
    if fmt not in FORMATS:
        raise ConfigError(run_dir, "--format", f"one of {', '.join(FORMATS)}, not {fmt!r}")
    record, summary_path = run_dir / FOLDER, run_dir / "summary.json"
    if not record.is_dir() or not any(record.glob("part-*.parquet")):
        raise ConfigError(run_dir, FOLDER, "no record here (a run's folder has record/part-*.parquet)")
    if not summary_path.exists():
        raise ConfigError(run_dir, "summary.json", "missing: the run's events are in it")
    events = json.loads(summary_path.read_text())["events"]
    table, ev = record_table(RunRecord(record)), events_table(events)
    out = out or run_dir / f"record.{fmt}"
    out.parent.mkdir(parents=True, exist_ok=True)
    if fmt == "mat":
        from scipy.io import savemat

        data = {name: table[name].to_numpy() for name in table.columns}
        data.update(events_t_s=ev["t_s"].to_numpy(float), events_kind=np.array(ev["kind"], dtype=object),
                    events_json=np.array(ev["event_json"], dtype=object))
        savemat(out, data, do_compression=True, oned_as="column")
        return [out]
    side = out.with_name(f"{out.stem}-events{out.suffix}")
    if fmt == "csv":
        table.to_csv(out, index=False)
        ev.to_csv(side, index=False)
    else:
        table.to_parquet(out, index=False)
        ev.to_parquet(side, index=False)
    return [out, side]
