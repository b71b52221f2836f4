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
    assert main(["evaluate", "--scenarios", str(path), "--executor", "dask", "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert "is not TLS" in capsys.readouterr().err


PROBE = """
import sys
from pathlib import Path
from dask.distributed import Client
try:
    c = Client(sys.argv[1], timeout=5)
    c.submit(lambda: Path(sys.argv[2]).write_text("ran")).result(timeout=5)
except Exception as exc:
    print(type(exc).__name__, exc)
    sys.exit(7)
"""


def test_a_local_dask_cluster_takes_no_client_without_its_credentials(tmp_path):
    """executor_for's local cluster is TLS with temporary credentials: a client without them (here another user,
    uid 65534, where the test runs as root; else this user), on the scheduler's own address, runs nothing (exit 7, no
    file), while the executor's own jobs run."""
    import os
    import subprocess
    import sys

    from hil.evaluation.sweep import executor_for

    marker = tmp_path / "ran"
    os.chmod(tmp_path, 0o777)
    with executor_for("dask", 1, "local:1") as (ex, workers):
        address = ex._client.scheduler.address
        assert address.startswith("tls://127.0.0.1:") and workers == 1
        assert ex.submit(sum, [1, 2]).result(timeout=30) == 3
        other = {"user": 65534, "group": 65534} if os.geteuid() == 0 else {}
        probe = subprocess.run([sys.executable, "-c", PROBE, address, str(marker)], capture_output=True, text=True,
                               timeout=60, **other)
    assert probe.returncode == 7, probe.stderr[-500:]
    assert not marker.exists()
