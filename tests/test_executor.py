"""hil evaluate's executors: the same scenarios through the local process pool and through a Dask LocalCluster of two
workers give the same metrics; a job that fails is reported by its scenario's name, the others go on."""

from __future__ import annotations

import json

import pytest

from hil.cli import main
from hil.config import DEFAULT_CONFIG
from hil.evaluation.sweep import Job, evaluate, job_files, run_job

SCENARIOS = """
- {name: quiet, seed: 3, duration: 2.0}
- name: press
  seed: 4
  duration: 4.0
  collisions: [{cable: 8, start: 1.0, position: 0.5, depth: 0.08, ramp: 0.3, hold: 1.0, release: 0.3}]
- {name: broken, seed: 5, duration: 2.0, trajectory_file: /nonexistent/path.csv}
"""


def test_dask_gives_the_process_pool_s_metrics_and_names_a_failed_job(tmp_path):
    pytest.importorskip("dask.distributed")
    path = tmp_path / "s.yaml"
    path.write_text(SCENARIOS)
    pool = evaluate(DEFAULT_CONFIG, path, jobs=2, progress=False)
    dask = evaluate(DEFAULT_CONFIG, path, progress=False, executor="dask", scheduler="local:2")
    assert dask["jobs"] == 2
    assert dask["scenarios"] == pool["scenarios"] and dask["aggregate"] == pool["aggregate"]
    assert [e["scenario"] for e in dask["errors"]] == ["broken"] == [e["scenario"] for e in pool["errors"]]
    assert "path.csv" in dask["errors"][0]["error"]
    press = next(r for r in dask["scenarios"] if r["scenario"] == "press")
    assert json.dumps(press)                                       # data, not objects, came back


def test_a_job_carries_its_config_and_dbc_as_text(tmp_path):
    """Not a path: a worker elsewhere has none of this checkout's files."""
    name, files = job_files(DEFAULT_CONFIG)
    texts = dict(files)
    assert name == "config.yaml" and "extends" not in texts["config.yaml"] and "BO_ 16 TORQUE_CMD_1_4" in texts[
        "craft.dbc"]
    r = run_job(Job(name, {"name": "q", "seed": 1, "duration": 0.3}, files=files))
    assert "error" not in r and r["duration_s"] == 0.3


def test_the_dask_executor_needs_a_scheduler(capsys, tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(SCENARIOS)
    assert main(["evaluate", "--scenarios", str(path), "--executor", "dask"]) == 2
    assert "error: --scheduler: --executor dask needs" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["evaluate", "--scenarios", str(path), "--executor", "dask", "--scheduler", "local:0"])
