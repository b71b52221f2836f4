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
    """The same 7 s run with a press on cable 8, on the DBC profile and on emulated CiA 402 drives. Seed 4: with
    seed 3 this light press (3.8 N) is one where the first riser is the twin by noise (18 ms ahead) and cable 4 is
    managed alone, on both profiles alike; what is compared here is the profiles, not the identification."""
    col = Collision(cable=8, start=3.0, position=0.5, depth=0.12, ramp=0.5, hold=2.0, release=0.5)
    out = {}
    for name, path in (("dbc", None), ("cia402", CIA402)):
        cfg = load_config(path) if path else load_config()
        d = tmp_path_factory.mktemp(name)
        run(cfg, Scenario(name=f"press-{name}", seed=4, duration=7.0, collisions=[col]), d, rerun_mode="off")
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
        writes = [x for x in seq if x[0] == "sdo" and x[3] & 0xE0 == 0x20]          # download requests
        replies = [x for x in seq if x[0] == "reply" and x[3] == 0x60]
        uploads = [x[1:3] for x in seq if x[0] == "sdo" and x[3] == 0x40]          # upload requests
        read = [x[1:3] for x in seq if x[0] == "reply" and x[3] & 0xE0 == 0x40]
        assert [(i, s) for _, i, s, _ in writes] == objects
        assert [(i, s) for _, i, s, _ in replies] == objects
        assert uploads == read == [(0x6076, 0)]                             # the rated torque read back
        assert len(writes) + len(uploads) == len([x for x in seq if x[0] == "sdo"])
    assert len(sequence) == 8
    for key, w in words.items():
        assert w[:4] == [c4.SHUTDOWN, c4.SWITCH_ON, c4.ENABLE_OPERATION, c4.ENABLE_OPERATION], key
        assert status[key][:3] == [c4.READY_TO_SWITCH_ON, c4.SWITCHED_ON, c4.OPERATION_ENABLED], key
        assert last_rpdo[key] == {"controlword": c4.QUICK_STOP, "target_torque": 0}


def test_a_rig_with_cia402_drives_is_refused_in_one_line(capsys, tmp_path):
    assert main(["run", "--config", CIA402, "--plant", "none", "--duration", "1", "--rerun", "off", "--out",
                 str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cia402 with --plant none: not tried on real drives yet" in err[0]
    assert "drives.try_drives_elsewhere: true to try" in err[0]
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

    full = su.emulated_dictionary

    def without_mode(*args):
        od = full(*args)
        del od[0x6060]
        return od

    monkeypatch.setattr(su, "emulated_dictionary", without_mode)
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


EDS = "config/cia402-drive.eds"


def _eds_with(tmp_path, section: str, key: str | None, value: str | None, name: str = "drive.eds"):
    """The project's EDS with one key of one object's section changed, or (key None) the section dropped (canopen
    reads every object section, whatever the object lists say)."""
    import re

    with open(EDS) as f:
        text = f.read()
    if key is None:
        text, n = re.subn(rf"\[{section}\]\n(?:[^\[\n][^\n]*\n)*", "", text)
    else:
        text, n = re.subn(rf"(\[{section}\]\n(?:[^\[\n][^\n]*\n)*?){key}=[^\n]*", rf"\g<1>{key}={value}", text)
    assert n == 1, (section, key)
    path = tmp_path / name
    path.write_text(text)
    return path


def _config_with_eds(tmp_path, eds) -> str:
    path = tmp_path / "cia402.yaml"
    path.write_text(f"extends: {load_config(CIA402).source}\ndrives:\n  eds: {eds}\n")
    return str(path)


def test_the_project_eds_is_read_by_canopen_and_takes_every_start_up():
    """config/cia402-drive.eds: canopen's import_od reads it, $NODEID resolved per node; every cia402 config's drives
    take their start-up's objects by it, none missing, read-only or of another size."""
    from hil.drivers.cia402_startup import check_eds, load_eds

    od = load_eds(load_config(CIA402).resolve("cia402-drive.eds"), 5)
    assert od[0x1400][1].default == c4.RPDO1 + 5 and od[0x1800][1].default == c4.TPDO1 + 5
    assert od[0x6071].pdo_mappable and od[0x6072].writable and not od[0x6041].writable
    for name in ("config/craft-cia402.yaml", "config/craft-cia402-1.yaml", "config/craft-cia402-2.yaml"):
        cfg = load_config(name)
        assert cfg.drives.eds == "cia402-drive.eds"
        assert check_eds(cfg.drives, cfg.resolve(cfg.drives.eds), cfg.control.rate_hz, 1000) == []


@pytest.mark.parametrize(("section", "key", "value", "says"), [
    ("6060", None, None, "0x6060:00 (modes of operation) is not in drive.eds"),
    ("6072", "AccessType", "ro", "0x6072:00 (max torque (per mille)) is ro in drive.eds: the start-up writes it"),
    ("6072", "DataType", "0x0007",
     "0x6072:00 (max torque (per mille)) is 32 bits in drive.eds, the start-up writes 16"),
    ("6071", "PDOMapping", "0", "0x6071:00 (RPDO1 maps it) cannot be mapped into a PDO in drive.eds (PDOMapping=0)"),
    ("6064", "DataType", "0x0003", "0x6064:00 (TPDO1 maps it) is 16 bits in drive.eds, the mapping has 32"),
])
def test_an_eds_that_lacks_what_the_start_up_needs_stops_it_before_any_frame(tmp_path, capsys, section, key, value,
                                                                             says):
    """Each fault of a drive's EDS is named, node and object, by `hil check-config` (a fix, exit 1) and by `hil run`
    (exit 1 before the first tick, one line, not one frame on the buses)."""
    cfg = _config_with_eds(tmp_path, _eds_with(tmp_path, section, key, value))
    assert main(["check-config", "--config", cfg]) == 1
    out = capsys.readouterr().out
    assert f"fix  drives' EDS: drive node 1 on can0: {says} (and " in out
    run_dir = tmp_path / "r"
    assert main(["run", "--config", cfg, "--duration", "1", "--rerun", "off", "--out", str(run_dir)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"CiA 402 start-up: drive node 1 on can0: {says} (and " in err[0]
    assert err[0].endswith(": no start-up frame sent")
    with can.LogReader(str(run_dir / "can.log")) as reader:       # the shut-down's Quick stop only: no SDO request
        ids = {m.arbitration_id for m in reader}
    assert ids and not [i for i in ids if c4.SDO_RX < i < c4.SDO_RX + 0x80]


def test_a_drive_whose_rated_torque_is_not_the_configs_is_refused_before_the_first_tick(tmp_path, capsys):
    """0x6076 scales every torque: a drive that reads back 1500 mN m against the config's 1270 ends the start-up, one
    line naming the node and both values."""
    cfg = _config_with_eds(tmp_path, _eds_with(tmp_path, "6076", "DefaultValue", "1500"))
    assert main(["run", "--config", cfg, "--duration", "1", "--rerun", "off", "--out", str(tmp_path / "r")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and ("CiA 402 start-up: drive node 1 on can0: motor rated torque 0x6076 reads 1500 mN m, "
                              "drives.rated_torque_mnm says 1270: every torque would be scaled wrong") in err[0]


def test_a_missing_or_broken_eds_is_one_line(tmp_path, capsys):
    broken = tmp_path / "broken.eds"
    broken.write_text("[1000]\nParameterName=x\nObjectType=0x7\nDataType=0x9999\n")
    for eds, says in ((tmp_path / "none.eds", "no such EDS file (drives.eds)"),
                      (broken, "not an EDS canopen can read")):
        cfg = _config_with_eds(tmp_path, eds)
        assert main(["run", "--config", cfg, "--duration", "1", "--rerun", "off", "--out",
                     str(tmp_path / eds.stem)]) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"CiA 402 start-up: {eds}: {says}" in err[0]
        assert main(["check-config", "--config", cfg]) == 1
        assert f"fix  drives' EDS: {eds}: {says}" in capsys.readouterr().out
        assert main(["emulate", "--config", cfg, "--duration", "0.1"]) == 1        # the plant alone: the same line
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"CiA 402 start-up: {eds}: {says}" in err[0]


def test_without_an_eds_the_start_up_runs_unchecked_against_a_dictionary_built_in_code(tmp_path):
    """drives.eds null: check-config says it is not checked; the emulated drives' dictionary is the start-up's objects
    and 0x6076; the run starts every drive as with the EDS."""
    path = tmp_path / "no-eds.yaml"
    path.write_text(f"extends: {load_config(CIA402).source}\ndrives:\n  eds: null\n")
    cfg = load_config(path)
    assert cfg.drives.eds is None
    result = run(cfg, Scenario(name="n", seed=1, duration=0.3), tmp_path / "r", rerun_mode="off")
    (ev,) = [e for e in result.summary["events"] if e["kind"] == "drives_started"]
    assert ev["detail"].count("rated torque 1270 mN m read back, operational") == 8
    assert result.summary["supervisor_mode"] != "fault"
