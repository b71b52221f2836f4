"""Emulated CiA 402 drives in cyclic synchronous torque mode (hil.drivers.cia402): the PDO codec against cantools on
the generated DBC, the 402 state machine and the supervisor's walk through it, the scaling, and runs end to end
against the DBC profile's."""

from __future__ import annotations

import functools
import json

import can
import cantools
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.cli import main
from hil.config import load_config
from hil.drivers import cia402 as c4
from hil.run import run
from hil.scenario import Collision, Scenario

CIA402 = "config/craft-cia402.yaml"


@functools.cache
def _can0_dbc():
    return cantools.database.load_string(c4.mapping_dbc(load_config(CIA402).drives, "can0"), "dbc")


@settings(max_examples=300, deadline=None)
@given(word=st.one_of(st.integers(0, 0xFFFF), st.sampled_from([0, 0xFFFF])),
       torque=st.one_of(st.integers(-32768, 32767), st.sampled_from([-32768, 32767, 0])),
       position=st.one_of(st.integers(-(2**31), 2**31 - 1), st.sampled_from([-(2**31), 2**31 - 1, 0])))
def test_the_pdo_codec_equals_cantools_on_the_generated_dbc(word, torque, position):
    db = _can0_dbc()
    rpdo, tpdo = db.get_message_by_frame_id(c4.RPDO1 + 1), db.get_message_by_frame_id(c4.TPDO1 + 2)
    assert rpdo.decode(c4.RPDO.pack(word, torque)) == {"controlword": word, "target_torque": torque}
    assert tpdo.decode(c4.TPDO.pack(word, position, torque)) == {"statusword": word, "position_actual": position,
                                                                  "torque_actual": torque}
    assert bytes(rpdo.encode({"controlword": word, "target_torque": torque})) == c4.RPDO.pack(word, torque)
    assert {m.frame_id for m in db.messages} == {c4.SYNC_ID, c4.NMT_ID, 0x77F, 0x201, 0x202, 0x181, 0x182, 0x601,
                                                 0x602, 0x581, 0x582, 0x701, 0x702, 0x081, 0x082}


def test_the_walk_reaches_operation_enabled_and_the_stops_leave_it():
    """From Switch on disabled the supervisor's commands take a drive to Operation enabled in three steps, whatever it
    answers on the way; Quick stop, Disable voltage and a fault leave it, and only a fault reset clears the fault."""
    state, seen = c4.SWITCH_ON_DISABLED, []
    for _ in range(3):
        state = c4.next_state(state, c4.controlword_for(state))
        seen.append(state)
    assert seen == [c4.READY_TO_SWITCH_ON, c4.SWITCHED_ON, c4.OPERATION_ENABLED]
    assert c4.next_state(c4.OPERATION_ENABLED, c4.QUICK_STOP) == c4.QUICK_STOP_ACTIVE
    assert c4.next_state(c4.OPERATION_ENABLED, c4.DISABLE_VOLTAGE) == c4.SWITCH_ON_DISABLED
    assert c4.next_state(c4.FAULT, c4.ENABLE_OPERATION) == c4.FAULT
    assert c4.next_state(c4.FAULT, 0x80) == c4.SWITCH_ON_DISABLED
    assert c4.next_state(c4.SWITCH_ON_DISABLED, c4.ENABLE_OPERATION) == c4.SWITCH_ON_DISABLED   # no skipping
    for word in (0x0021, 0x0023, 0x0027, 0x0007, 0x0040, 0x0008, 0x0237, 0x1627):    # other bits do not matter
        assert c4.state_of(word) in (c4.READY_TO_SWITCH_ON, c4.SWITCHED_ON, c4.OPERATION_ENABLED,
                                     c4.QUICK_STOP_ACTIVE, c4.SWITCH_ON_DISABLED, c4.FAULT)
    assert c4.state_of(0x1627) == c4.OPERATION_ENABLED and c4.state_of(0x0208) == c4.FAULT


def test_the_scaling_by_hand():
    """1270 mN m rated, gear 10: 12.7 N m at the drum is 1000 per mille; 4096 counts a motor turn, gear 10: a drum
    turn is 40960 counts; both saturate at their integers' ends."""
    s = c4.Scaling(load_config(CIA402).drives)
    assert s.torque_per_mille(12.7) == 1000 and s.drum_torque(1000) == pytest.approx(12.7)
    assert s.counts(2 * np.pi) == 40960 and s.drum_angle(40960) == pytest.approx(2 * np.pi)
    assert s.torque_per_mille(1e6) == 32767 and s.counts(-1e9) == -(2**31)


@pytest.fixture(scope="module")
def both_profiles(tmp_path_factory):
    """The same 7 s run with a press on cable 8, on the DBC profile and on emulated CiA 402 drives."""
    col = Collision(cable=8, start=3.0, position=0.5, depth=0.12, ramp=0.5, hold=2.0, release=0.5)
    out = {}
    for name, path in (("dbc", None), ("cia402", CIA402)):
        cfg = load_config(path) if path else load_config()
        d = tmp_path_factory.mktemp(name)
        run(cfg, Scenario(name=f"press-{name}", seed=3, duration=7.0, collisions=[col]), d, rerun_mode="off")
        out[name] = (json.loads((d / "summary.json").read_text()), d)
    return out


def test_a_press_is_handled_as_with_the_dbc_profile(both_profiles):
    (dbc, _), (c402, _) = both_profiles["dbc"], both_profiles["cia402"]
    a, b = dbc["collisions"][0], c402["collisions"][0]
    assert b["cable_identified"] == a["cable_identified"] == 8
    assert abs(b["t_detected"] - a["t_detected"]) <= 0.01 and b["strategy"] == a["strategy"]
    assert abs(b["peak_contact_force_n"] - a["peak_contact_force_n"]) <= 0.3 and a["peak_contact_force_n"] > 2.0
    if a["time_to_relief_s"] is None:    # released (the default's Strategy 2) before the contact reached 5 N: in both
        assert b["time_to_relief_s"] is None and max(a["peak_contact_force_n"], b["peak_contact_force_n"]) < 5.0
    else:
        assert b["time_to_relief_s"] is not None and abs(b["time_to_relief_s"] - a["time_to_relief_s"]) <= 0.05
    assert abs(c402["tracking"]["position_max_mm"] - dbc["tracking"]["position_max_mm"]) <= 0.1
    assert c402["false_alarms"] == 0 and c402["supervisor_mode"] == "running"
    counters = c402["can"]["supervisor"]
    assert counters["unknown_id"] == counters["bad_length"] == counters["foreign_own_id"] == 0


def test_the_can_log_shows_the_start_up_the_walk_and_the_shut_down_decoded_by_the_generated_dbc(both_profiles):
    """Before the first tick, per drive: NMT pre-operational, every object of startup_objects by SDO download (each
    answered by a download response), NMT start. Then the first RPDOs: Shutdown, Switch on, Enable operation,
    answered by Ready to switch on, Switched on, Operation enabled; the last: Quick stop with zero torque, then NMT
    pre-operational."""
    from hil.drivers.cia402_startup import startup_objects
    _, d = both_profiles["cia402"]
    cfg = load_config(CIA402)
    dbs = {bus: cantools.database.load_string(c4.mapping_dbc(cfg.drives, bus), "dbc") for bus in set(cfg.drives.buses)}
    words: dict[tuple[str, int], list[int]] = {}
    status: dict[tuple[str, int], list[int]] = {}
    last_rpdo: dict[tuple[str, int], dict] = {}
    sequence: dict[tuple[str, int], list[tuple]] = {}       # per drive: NMT, SDO and the first RPDO, in order
    with can.LogReader(str(d / "can.log")) as reader:
        for msg in reader:
            db = dbs.get(msg.channel)
            if db is None or msg.arbitration_id == c4.SYNC_ID:
                continue
            fid = msg.arbitration_id
            if fid == c4.NMT_ID:
                v = db.decode_message(fid, msg.data)
                sequence.setdefault((msg.channel, v["node"]), []).append(("nmt", v["command"]))
                continue
            if c4.SDO_RX < fid < c4.SDO_RX + 0x80 or c4.SDO_TX < fid < c4.SDO_TX + 0x80:
                v = db.decode_message(fid, msg.data)
                node = fid - (c4.SDO_RX if fid >= c4.SDO_RX else c4.SDO_TX)
                side = "sdo" if fid >= c4.SDO_RX else "reply"
                sequence.setdefault((msg.channel, node), []).append((side, v["index"], v["subindex"], v["command"]))
                continue
            if c4.RPDO1 < fid < c4.RPDO1 + 0x80:
                values = db.decode_message(fid, msg.data)
                words.setdefault((msg.channel, fid - c4.RPDO1), []).append(values["controlword"])
                last_rpdo[(msg.channel, fid - c4.RPDO1)] = values
            elif c4.TPDO1 < fid < c4.TPDO1 + 0x80:
                status.setdefault((msg.channel, fid - c4.TPDO1), []).append(
                    c4.state_of(db.decode_message(fid, msg.data)["statusword"]))
    assert len(words) == 8
    for (bus, node), seq in sequence.items():
        objects = [(e.index, e.sub) for e in startup_objects(cfg.drives, node, cfg.control.rate_hz, 0)]
        assert seq[0] == ("nmt", c4.NMT_PRE_OPERATIONAL) and seq[-2] == ("nmt", c4.NMT_START), (bus, node)
        assert seq[-1] == ("nmt", c4.NMT_PRE_OPERATIONAL)                  # the shut-down
        writes = [x for x in seq if x[0] == "sdo"]
        replies = [x for x in seq if x[0] == "reply"]
        assert [(i, s) for _, i, s, _ in writes] == objects
        assert [(i, s) for _, i, s, _ in replies] == objects and all(c == 0x60 for *_, c in replies)
    assert len(sequence) == 8
    for key, w in words.items():
        assert w[:4] == [c4.SHUTDOWN, c4.SWITCH_ON, c4.ENABLE_OPERATION, c4.ENABLE_OPERATION], key
        assert status[key][:3] == [c4.READY_TO_SWITCH_ON, c4.SWITCHED_ON, c4.OPERATION_ENABLED], key
        assert last_rpdo[key] == {"controlword": c4.QUICK_STOP, "target_torque": 0}


@pytest.mark.parametrize("plant", ["none", "process"])
def test_a_rig_or_a_plant_process_with_cia402_drives_is_refused_in_one_line(capsys, tmp_path, plant):
    assert main(["run", "--config", CIA402, "--plant", plant, "--duration", "1", "--rerun", "off", "--out",
                 str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"cia402 with --plant {plant}: not tried yet" in err[0]
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize(("fault", "says", "within_s"), [
    ({"kind": "emcy", "sensor": "drive", "cable": 3, "start": 1.5},
     "EMCY from drive node 1 on can1 (cable 3): 0x8611 following error", 0.002),
    ({"kind": "drop", "sensor": "drive", "cable": 5, "start": 1.5},
     "no heartbeat from drive node 1 on can2 (cable 5)", 0.27),
])
def test_an_emcy_and_a_lost_heartbeat_are_faults_naming_the_drive_with_nothing_lost(tmp_path, fault, says, within_s):
    """A drive that faults (EMCY) or whose heartbeat stops: a fault naming its node, bus, cable and the error's meaning,
    within a tick (EMCY) or the heartbeat's lost time (2.5 periods of 100 ms); the drives then get Quick stop, and the
    drums, turning at up to 1 rad/s, coast to rest within 0.3 s and stand still (non-backdrivable winches at zero
    torque); every row and frame on disk."""
    cfg = load_config(CIA402)
    scenario = Scenario.model_validate({"name": "f", "seed": 1, "duration": 2.5, "faults": [fault]})
    result = run(cfg, scenario, tmp_path, rerun_mode="off")
    s = result.summary
    (ev,) = [e for e in s["events"] if e["kind"] == "fault"]
    assert says in ev["reason"] and 1.5 <= ev["t"] <= 1.5 + within_s
    assert s["supervisor_mode"] == "fault" and s["record"]["rows_lost"] == 0 and s["can"]["frames_lost"] == 0
    assert s["record"]["rows_written"] == s["ticks"] == 2500
    t, q = result.recorder["t"], result.recorder["q"]
    still = q[t >= ev["t"] + 0.3]                         # the drums coast to rest on their friction, then hold
    assert np.abs(still - still[0]).max() < 1e-9


def test_drives_whose_supervisor_goes_silent_fault_by_themselves_and_hold(cfg):
    """The supervisor runs 1 s, then nothing more comes from it: its heartbeat lost (2.5 periods), every emulated drive
    goes to Fault, says so by EMCY 0x8130 and applies zero torque; the drums stand still."""
    from hil.drivers.bus import open_buses
    from hil.drivers.cia402 import Cia402PlantEndpoint, Cia402SupervisorEndpoint
    from hil.evaluation.records import Recorder
    from hil.plant.emulated import EmulatedPlant
    from hil.plant.physics import Plant
    from hil.run import layout_of
    from hil.runtime.loop import run_loop
    from hil.runtime.supervisor import Supervisor

    c = load_config(CIA402)
    layout = layout_of(c)
    sup_buses, plant_buses = open_buses(c.can.channels), open_buses(c.can.channels)
    try:
        sup = Supervisor(c, Cia402SupervisorEndpoint(layout, sup_buses, c.drives))
        end = Cia402PlantEndpoint(layout, plant_buses, c.drives)
        plant = EmulatedPlant(Plant(c, Scenario(name="s", seed=1, duration=3)), end)
        run_loop(sup, plant, 1000, "lockstep", Recorder(1000, 8).record)
        assert end.all_enabled and np.abs(plant.applied).max() > 0.1
        faulted_at, qs = None, []
        for k in range(1000, 1500):
            plant.step(k * c.period)
            qs.append(plant.plant.state.q.copy())
            if faulted_at is None and all(s == c4.FAULT for s in end.state):
                faulted_at = k * c.period
        emcy = []
        for bus in sup_buses.values():
            while (msg := bus.recv(timeout=0.0)) is not None:
                if c4.EMCY < msg.arbitration_id < c4.EMCY + 0x80:
                    emcy.append(c4.EMCY_FRAME.unpack(bytes(msg.data))[0])
    finally:
        for b in (*sup_buses.values(), *plant_buses.values()):
            b.shutdown()
    last_beat = 0.9                  # s: every 100 ms from t = 0, the last one the supervisor sent
    assert faulted_at is not None and last_beat + 0.25 <= faulted_at <= last_beat + 0.26
    assert emcy == [c4.HEARTBEAT_ERROR] * 8 and np.all(plant.applied == 0.0)
    after = np.array(qs[round((faulted_at - 1.0) / c.period) + 150:])
    assert np.abs(after - after[0]).max() < 1e-9


def test_the_drive_fault_suite_ends_as_expected_and_a_drive_fault_needs_cia402_drives(tmp_path, capsys):
    """`hil evaluate` on faults-cia402.yaml: each scenario as its `expect` says; the same file on the DBC profile is
    refused in one line (its drive faults would do nothing)."""
    suite = "config/scenarios/faults-cia402.yaml"
    assert main(["evaluate", "--config", CIA402, "--scenarios", suite, "--json", str(tmp_path / "r.json")]) == 0
    assert "faults: 4/4 survived" in capsys.readouterr().out
    assert main(["run", "--scenario", suite, "--name", "heartbeat-lost", "--rerun", "off",
                 "--out", str(tmp_path / "dbc")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "a fault on sensor drive needs CiA 402 drives" in err[0]


def test_a_drive_that_refuses_an_object_stops_the_start_up_in_one_line(tmp_path, capsys, monkeypatch):
    """An emulated drive without 0x6060 (modes of operation) answers its download with an SDO abort: `hil run` ends
    before the first tick, exit 1, one line naming the node, the bus and the object."""
    from hil.drivers import cia402_startup as su

    full = su.drive_dictionary

    def without_mode(objects):
        od = full(objects)
        del od[0x6060]
        return od

    monkeypatch.setattr(su, "drive_dictionary", without_mode)
    assert main(["run", "--config", CIA402, "--duration", "1", "--rerun", "off", "--out", str(tmp_path / "r")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "CiA 402 start-up: drive node 1 on can0: SDO download 0x6060:00 (modes of operation) " \
        "failed" in err[0]


def test_a_drive_left_unconfigured_never_enables_and_is_a_fault(tmp_path, monkeypatch):
    """A drive whose start-up did not leave it set for cyclic synchronous torque stays in Switch on disabled: the
    supervisor faults 0.2 s after the start naming it, and no torque reaches its drum."""
    real = c4.Cia402PlantEndpoint.apply_startup

    def cable_4_unconfigured(self, outcome):
        real(self, outcome)
        self.configured[3] = False

    monkeypatch.setattr(c4.Cia402PlantEndpoint, "apply_startup", cable_4_unconfigured)
    result = run(load_config(CIA402), Scenario(name="u", seed=1, duration=1.0), tmp_path, rerun_mode="off")
    (ev,) = [e for e in result.summary["events"] if e["kind"] == "fault"]
    assert "drive node 2 on can1 (cable 4) not in Operation enabled 200 ms after the start" in ev["reason"]
    assert 0.2 <= ev["t"] <= 0.21 and result.summary["supervisor_mode"] == "fault"


def test_the_interpolation_period_by_hand():
    """0x60C2 holds the cycle as n x 10^k s, n a byte: 1 kHz is 1 x 10^-3, 800 Hz 125 x 10^-5, 250 Hz 4 x 10^-3; a
    cycle of 257 us fits no byte at any power."""
    from hil.drivers.cia402_startup import interpolation_period

    assert interpolation_period(1000) == (1, -3) and interpolation_period(1250) == (125, -5)
    assert interpolation_period(4000) == (4, -3) and interpolation_period(250) == (25, -5)
    with pytest.raises(ValueError, match="257 us"):
        interpolation_period(257)


def test_a_malformed_pdo_or_nmt_frame_is_counted_not_taken():
    """A TPDO of 3 bytes at the supervisor, an NMT frame of 1 byte at a drive: each counted as bad_length, nothing
    else changed."""
    from hil.drivers.bus import open_buses
    from hil.drivers.cia402 import Cia402PlantEndpoint, Cia402SupervisorEndpoint
    from hil.run import layout_of

    c = load_config(CIA402)
    layout = layout_of(c)
    sup_buses, plant_buses = open_buses(c.can.channels), open_buses(c.can.channels)
    try:
        sup = Cia402SupervisorEndpoint(layout, sup_buses, c.drives)
        drives = Cia402PlantEndpoint(layout, plant_buses, c.drives)
        plant_buses["can0"].send(can.Message(arbitration_id=c4.TPDO1 + 1, data=b"\x27\x00\x01", is_extended_id=False))
        sup_buses["can0"].send(can.Message(arbitration_id=c4.NMT_ID, data=b"\x80", is_extended_id=False))
        sup.read(0.0)
        drives.read(0.0)
    finally:
        for b in (*sup_buses.values(), *plant_buses.values()):
            b.shutdown()
    assert sup.counters.bad_length == 1 and sup.statusword[0] == 0
    assert drives.counters.bad_length == 1 and all(drives.operational)
