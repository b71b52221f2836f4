"""The Rerun recording of a run, read back with the pinned rerun-sdk's own API, against
the run's summary.json and its recorded arrays."""

import json

import numpy as np
import pyarrow.compute as pc
import pytest
from scipy.spatial.transform import Rotation

from hil.run import run
from hil.runtime.pose import quaternions_xyzw, rotation
from hil.scenario import Collision, Scenario
from hil.telemetry.layout import CABLE_COLOURS, cable_states
from hil.telemetry.readback import read_recording


def _seconds(col) -> np.ndarray:
    return pc.cast(col, "int64").to_numpy() * 1e-9


def _values(col) -> np.ndarray:
    return np.array([np.nan if v is None else v[0] for v in col.to_pylist()])


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, cfg):
    out = tmp_path_factory.mktemp("rrd")
    col = Collision(cable=8, start=5.0, position=0.5, depth=0.10, ramp=0.5, hold=2.0, release=0.5)
    result = run(cfg, Scenario(name="rrd-c8", seed=3, duration=7.0, collisions=[col]), out, rerun_mode="save")
    return result, json.loads((out / "summary.json").read_text()), out / "recording.rrd"


def test_recording_has_the_entities_of_the_contract(recorded):
    _, _, rrd = recorded
    tab = read_recording(rrd, ["/**"])
    entities = {name.split(":")[0] for name in tab.column_names if name.startswith("/")}
    for i in range(1, 9):
        for base in ("/signals/dtau", "/signals/g", "/signals/tension/measured", "/signals/tension/desired",
                     "/signals/corrector", "/signals/motor_torque", "/world/cables"):
            assert f"{base}/cable_{i}" in entities
    for e in ("/signals/dtau/threshold", "/signals/f_eq/value", "/collided/measured", "/world/platform",
              "/world/platform_desired", "/world/hand", "/timing/tick_us", "/timing/deadline_miss",
              "/events/detected", "/events/identified", "/world/pulleys", "/world/frame"):
        assert e in entities, e


def test_dtau_in_the_recording_crosses_the_threshold_at_the_reported_detection(recorded, cfg):
    result, summary, rrd = recorded
    (c,) = summary["collisions"]
    tab = read_recording(rrd, ["/signals/dtau/**"])
    t = _seconds(tab.column("sim_time"))
    dtau = np.stack([_values(tab.column(f"/signals/dtau/cable_{i}:Scalars:scalars")) for i in range(1, 9)], axis=1)
    assert t.size == result.recorder.count                   # nothing lost: every tick is there
    np.testing.assert_allclose(dtau, result.recorder["tau_m"] - result.recorder["tau_d"], atol=1e-9)
    over = np.flatnonzero(np.nanmax(dtau, axis=1) > cfg.safety.threshold)
    assert t[over[0]] == pytest.approx(c["t_detected"], abs=1e-6)
    detected = next(e for e in summary["events"] if e["kind"] == "detected")
    assert int(np.nanargmax(dtau[over[0]])) + 1 == detected["cable"]
    ev = read_recording(rrd, ["/events/detected"])
    assert _seconds(ev.column("sim_time"))[0] == pytest.approx(c["t_detected"], abs=1e-6)
    assert "cable 8" in ev.column("/events/detected:TextLog:text").to_pylist()[0][0]


def test_platform_pose_in_the_recording_is_the_plant_truth(recorded):
    result, _, rrd = recorded
    tab = read_recording(rrd, ["/world/platform"])
    t = _seconds(tab.column("sim_time"))
    trans = np.array([v[0] for v in tab.column("/world/platform:Transform3D:translation").to_pylist()])
    rec = result.recorder
    k = np.searchsorted(rec["t"], t - 1e-9)
    np.testing.assert_allclose(trans, rec["p_true"][k], atol=1e-6)
    assert 0.5 * rec.count / 40 < t.size <= rec.count / 40 + 1       # decimated 3D


def test_quaternions_match_the_rotation_convention():
    a = np.random.default_rng(1).uniform(-1.0, 1.0, (50, 3))
    r = Rotation.from_quat(quaternions_xyzw(a)).as_matrix()
    for i in range(50):
        np.testing.assert_allclose(r[i], rotation(a[i]), atol=1e-12)


def test_cable_states_colour_collided_released_and_slack():
    sl = {"tau_m": np.full((3, 8), 20.0), "collided": np.array([0, 8, 8]), "q_offset": np.zeros((3, 8))}
    sl["q_offset"][2, 7] = -0.1
    sl["tau_m"][:, 2] = 0.1
    st = cable_states(sl)
    names = list(CABLE_COLOURS)
    assert [names[s] for s in st[:, 7]] == ["normal", "collided", "released"]
    assert all(names[s] == "slack" for s in st[:, 2])
    assert (st[:, [0, 1, 3, 4, 5, 6]] == 0).all()


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _listeners(port: int) -> set[str]:
    """Local addresses listening on `port` (IPv4 and IPv6), from /proc/net/tcp*."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as f:
            for line in f.readlines()[1:]:
                local, state = line.split()[1], line.split()[3]
                addr, p = local.split(":")
                if state == "0A" and int(p, 16) == port:
                    found.add(addr)
    return found


def test_serve_mode_listens_on_loopback_only_and_stops_with_the_run(tmp_path):
    from hil.telemetry.server import start_server, stop_server

    grpc, web = _free_port(), _free_port()
    proc = start_server(grpc, web)
    try:
        assert _listeners(grpc) == {"0100007F"} and _listeners(web) == {"0100007F"}    # 127.0.0.1
    finally:
        stop_server(proc)
    assert proc.poll() is not None
    assert _listeners(grpc) == set() and _listeners(web) == set()
