"""End to end in lock-step against the emulated plant, through the CAN buses."""

import json
import shutil
import tempfile
import time
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

from hil.config import DATA, load_config
from hil.drivers.unixdgram import UnixDatagramBus
from hil.evaluation.summary import TIMING_KEYS
from hil.run import BUS_FOLDER_PREFIX, private_buses, run
from hil.scenario import Scenario
from tests.test_collisions import assert_quiet


def strip_timing(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in TIMING_KEYS}


@pytest.mark.slow
def test_the_60s_trajectory_without_collision(cfg, tmp_path):
    out = run(cfg, Scenario(name="traj", seed=1, duration=60.0), tmp_path, rerun_mode="off")
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["ticks"] == 60000 and s["duration_s"] == 60.0
    assert s["tracking"]["position_max_mm"] < 10.0
    assert cfg.tension.min <= s["tension"]["desired_min_n"] and s["tension"]["desired_max_n"] <= cfg.tension.max
    assert s["tension"]["qp_failures"] == 0
    # The measured pose (forward kinematics of the encoders) against the truth: 0.1 mm of it is the plant's 1 %
    # stiffness error, which the model does not know; its tracking figure is the one a rig would print.
    ms = s["tracking"]["measured"]
    assert ms["estimate_error_max_mm"] < 0.25 and ms["estimate_error_max_deg"] < 0.05
    assert abs(ms["position_max_mm"] - s["tracking"]["position_max_mm"]) < 0.3
    # The paper's observation: without collision |dtau| stays within about 4.5 N.
    dtau = out.recorder["tau_m"] - out.recorder["tau_d"]
    assert np.abs(dtau[500:]).max() < 5.0 and 0.4 < dtau.std() < 1.2
    assert_quiet(cfg, s, out.recorder)     # seed 1 of test_collisions.py's no-false-alarm runs
    print("60 s lock-step:", json.dumps({k: s[k] for k in ("tracking", "tension", "wall_s", "realtime_factor")}))


@pytest.fixture(scope="module")
def short_runs(cfg, tmp_path_factory):
    runs = {}
    for name, seed in (("a", 3), ("b", 3), ("c", 4)):
        d = tmp_path_factory.mktemp(name)
        runs[name] = run(cfg, Scenario(name="short", seed=seed, duration=2.0), d, rerun_mode="off")
    return runs


def test_same_seed_same_summary(short_runs):
    a, b = (json.loads((short_runs[k].out_dir / "summary.json").read_text()) for k in "ab")
    assert strip_timing(a) == strip_timing(b)
    assert np.array_equal(short_runs["a"].recorder["tau_m"], short_runs["b"].recorder["tau_m"])


def test_different_seed_different_noise(short_runs):
    ta, tc = short_runs["a"].recorder["tau_m"], short_runs["c"].recorder["tau_m"]
    assert not np.allclose(ta, tc)


def test_the_can_log_gives_back_the_measurements(cfg, short_runs):
    """Decode can.log with cantools and the DBC: the encoder and tension values the
    supervisor received at each tick are the ones it controlled on."""
    rec = short_runs["a"].recorder
    db = cantools.database.load_file(str(cfg.resolve(cfg.can.dbc)))
    q = {}
    tau = {}
    sent_torque = {}
    epoch = short_runs["a"].summary["started_unix_s"]
    assert abs(epoch - time.time()) < 3600                         # absolute: the run's start, Unix time
    for msg in can.LogReader(str(short_runs["a"].out_dir / "can.log")):
        k = round((msg.timestamp - epoch) * 1000)
        m = db.get_message_by_frame_id(msg.arbitration_id)
        values = m.decode(msg.data)
        for name, v in values.items():
            kind, _, cable = name.partition("_")
            if kind == "ENCODER" and msg.is_rx:
                q.setdefault(k, {})[int(cable)] = v
            elif kind == "TENSION" and msg.is_rx:
                tau.setdefault(k, {})[int(cable)] = v
            elif kind == "TORQUE" and not msg.is_rx:
                sent_torque.setdefault(k, {})[int(cable)] = v
    ticks = rec["t"]
    assert len(q) == len(ticks)
    for i, t in enumerate(ticks):
        k = round(t * 1000)
        assert np.allclose([q[k][c] for c in range(1, 9)], rec["q"][i], atol=1e-9)
        assert np.allclose([tau[k][c] for c in range(1, 9)], rec["tau_m"][i], atol=1e-9)
        assert np.allclose([sent_torque[k][c] for c in range(1, 9)], rec["torque"][i], atol=1.0001e-3)   # 2 mN m steps


def test_a_run_without_rerun_does_not_import_the_rerun_sdk_nor_osqp():
    """What `hil run --rerun off` imports (hil.run, hil.cli): not the Rerun SDK (the telemetry process imports it
    where it streams) nor osqp (only a cable count without an exact tension solver sets it up). Each cost every
    process 0.6 s and 0.15 s at its start (docs/performance.md)."""
    import subprocess
    import sys

    code = "import sys, hil.run, hil.cli; print(sorted({'rerun', 'osqp'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", out



def test_a_private_bus_folder_goes_with_its_sockets_when_the_run_ends_or_fails(monkeypatch):
    """`--plant process` puts its unix-datagram buses in a folder of its own (hil.run.private_buses): every channel
    in it while the run lasts, the folder and the sockets in it gone afterwards, after a failure too."""
    base = Path(tempfile.mkdtemp(prefix="pb-"))        # short: a socket's path has at most 107 bytes
    monkeypatch.setattr(tempfile, "tempdir", str(base))
    try:
        cfg = load_config(DATA / "two-process.yaml")
        with private_buses(cfg) as own:
            (folder,) = base.glob(BUS_FOLDER_PREFIX + "*")
            assert {Path(ch.channel).parent for ch in own.can.channels} == {folder}
            bus = UnixDatagramBus(channel=own.can.channels[0].channel)
            assert any(folder.rglob("*")), "the bus made no socket in the folder"
            bus.shutdown()
        assert not list(base.glob(BUS_FOLDER_PREFIX + "*"))
        with pytest.raises(RuntimeError), private_buses(cfg):
            raise RuntimeError("the run failed")
        assert not list(base.glob(BUS_FOLDER_PREFIX + "*"))
        inline = load_config()
        with private_buses(inline) as same:              # no unix-datagram channel: the config as it is, no folder
            assert same is inline and not list(base.glob(BUS_FOLDER_PREFIX + "*"))
    finally:
        monkeypatch.undo()
        shutil.rmtree(base)
