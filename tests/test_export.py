"""`hil export`: a run's record written as csv, parquet and mat, read back by pandas and scipy.io with the values
of the record and the summary."""

import json
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest
import scipy.io as sio

from hil.evaluation.chunks import FOLDER, RunRecord, whole_column
from hil.run import run
from hil.scenario import Collision, Scenario


@pytest.fixture(scope="module")
def pressed_run(cfg, tmp_path_factory):
    d = tmp_path_factory.mktemp("run")
    sc = Scenario(name="export", seed=5, duration=4.0, collisions=[
        Collision(cable=8, start=1.0, position=0.5, depth=0.15, ramp=0.3, hold=1.0, release=0.5)])
    run(cfg, sc, d, rerun_mode="off")
    return d


@pytest.mark.parametrize("fmt", ["csv", "parquet", "mat"])
def test_an_exported_run_reads_back_with_the_record_s_values(pressed_run, tmp_path, fmt):
    out = tmp_path / f"run.{fmt}"
    proc = subprocess.run([sys.executable, "-m", "hil.cli", "export", str(pressed_run), "--format", fmt, "--out",
                           str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    record = RunRecord(pressed_run / FOLDER)
    events = json.loads((pressed_run / "summary.json").read_text())["events"]
    if fmt == "mat":
        m = sio.loadmat(out, squeeze_me=True)
        col = {k: np.asarray(v) for k, v in m.items() if not k.startswith("__")}
        kinds = [str(k) for k in m["events_kind"]]
        ev_t = np.asarray(m["events_t_s"], float)
    else:
        table = pd.read_csv(out) if fmt == "csv" else pd.read_parquet(out)
        side = out.with_name(f"run-events.{fmt}")
        ev = pd.read_csv(side) if fmt == "csv" else pd.read_parquet(side)
        col = {k: table[k].to_numpy() for k in table.columns}
        kinds, ev_t = list(ev["kind"]), ev["t_s"].to_numpy()
        assert json.loads(ev["event_json"].iloc[1]) == json.loads(json.dumps(events[1], default=str))
    tol = 1e-12 if fmt != "csv" else 1e-9
    np.testing.assert_allclose(col["t_s"], whole_column(record, "t"), rtol=0, atol=tol)
    tau_m, tau_d = whole_column(record, "tau_m"), whole_column(record, "tau_d")
    np.testing.assert_allclose(col["tension_measured_8_N"], tau_m[:, 7], atol=tol)
    np.testing.assert_allclose(col["dtau_8_N"], tau_m[:, 7] - tau_d[:, 7], atol=tol, equal_nan=True)
    np.testing.assert_allclose(col["true_yaw_deg"], np.degrees(whole_column(record, "angles_true")[:, 2]), atol=tol)
    np.testing.assert_allclose(col["measured_x_m"], whole_column(record, "p_meas")[:, 0], atol=tol, equal_nan=True)
    np.testing.assert_allclose(col["contact_force_true_N"], whole_column(record, "contact_force"), atol=tol)
    assert col["contact_force_true_N"].max() > 5.0 and set(np.unique(col["safety_state"])) >= {0.0, 1.0}
    assert kinds == [e["kind"] for e in events] and np.allclose(ev_t, [e["t"] for e in events])


def test_export_of_a_folder_without_a_run_is_one_line(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "hil.cli", "export", str(tmp_path)], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2 and proc.stderr.startswith(f"error: {tmp_path}: record: no record here")
