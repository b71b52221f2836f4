"""CiA 402 drives on the bus planned before anything starts: the bus load of SYNC, PDOs, heartbeats and SDO with the
sensors' frames, against the ceiling, and what fits (hil.drivers.busload.cia402_*); the drives' config refused in one
line when it is not whole; `hil run` refusing the profile until its cyclic path exists."""

from __future__ import annotations

import pytest

from hil.cli import main
from hil.config import load_config
from hil.drivers.busload import (
    cia402_advice,
    cia402_buses_needed,
    cia402_loads,
    cia402_rate_that_fits,
    classic_frame_bits,
)
from hil.errors import ConfigError
from hil.run import layout_of

CIA402 = "config/craft-cia402.yaml"
DRIVE_FRAMES = ("SYNC", "RPDO", "TPDO", "heartbeat", "SDO")


def _drives_only(load) -> float:
    return sum(share for name, _, share in load.messages if name.startswith(DRIVE_FRAMES))


def _spread(cfg, per_bus: dict[str, int], **changes):
    """The config's drives `per_bus` {channel: drives} (node ids 1.. on each), other fields changed by `changes`."""
    buses = [b for b, n in per_bus.items() for _ in range(n)]
    nodes = [k + 1 for n in per_bus.values() for k in range(n)]
    return cfg.drives.model_copy(update={"buses": buses, "node_ids": nodes, **changes})


def test_the_frame_sizes_and_the_issue_figures_by_hand():
    """SYNC 55, a 4-byte RPDO 95, an 8-byte TPDO 135 bits (the bit-stuffing bound); eight drives at 1 kHz on one
    1 Mbit/s bus 190 %, four 98 %, two 52 %, eight at 250 Hz 47 %, before sensors, SDO and heartbeats."""
    assert (classic_frame_bits(0), classic_frame_bits(4), classic_frame_bits(8)) == (55, 95, 135)
    cfg = load_config(CIA402)
    layout, quiet = layout_of(cfg), {"heartbeat_ms": 65535, "sdo_per_s": 0.0}
    for drives, rate, expected in ((8, 1000, 1.895), (4, 1000, 0.975), (2, 1000, 0.515), (8, 250, 0.47375)):
        d = _spread(cfg, {"can1": drives}, **quiet)
        (load,) = [x for x in cia402_loads(layout, cfg.can.channels, rate, d) if x.channel == "can1"]
        assert _drives_only(load) == pytest.approx(expected, abs=2e-4)


def test_what_fits_is_the_edge_of_the_ceiling():
    """The rate that fits brings the binding bus to the ceiling exactly and none over it; the buses needed fit, one
    fewer does not (each like the busiest configured one)."""
    cfg = load_config(CIA402)
    layout, d, chans = layout_of(cfg), cfg.drives, cfg.can.channels
    top = cia402_rate_that_fits(layout, chans, d)
    loads = cia402_loads(layout, chans, top, d)
    assert max(x.load for x in loads) == pytest.approx(d.ceiling, abs=1e-9)
    assert max(x.load for x in cia402_loads(layout, chans, top * 1.01, d)) > d.ceiling
    n = cia402_buses_needed(layout, chans, 1000.0, d)
    assert n == 4

    def busiest(k: int) -> float:
        per_bus = -(-8 // k)
        return cia402_loads(layout, [chans[0]], 1000.0, _spread(cfg, {"can0": per_bus}))[0].load

    assert busiest(n) <= d.ceiling < busiest(n - 1)
    assert "4 buses" in cia402_advice(layout, chans, 1000.0, d) and "500 Hz" in cia402_advice(layout, chans, 1000.0, d)


def test_bus_load_and_check_config_say_it_does_not_fit_and_what_does(capsys):
    assert main(["bus-load", "--config", CIA402]) == 1
    out = capsys.readouterr()
    assert "TPDO1 node 4" in out.out and "4 buses of 8 drives spread evenly fit at 1000 Hz" in out.out
    assert "can0 at 115% of its bitrate, over the 70 % ceiling" in out.err
    assert main(["check-config", "--config", CIA402]) == 1
    assert "to fix: bus load can0 (CiA 402), bus load can1 (CiA 402)" in capsys.readouterr().out


def test_a_cia402_config_that_fits_passes(tmp_path):
    """At 250 Hz the same buses are under the ceiling: bus-load exits 0."""
    path = tmp_path / "slow.yaml"
    path.write_text(f"extends: {(load_config(CIA402).source)}\ncontrol:\n  rate_hz: 250\n")
    assert main(["bus-load", "--config", str(path)]) == 0


@pytest.mark.parametrize(("drives", "says"), [
    ("{profile: cia402, buses: [can0], rated_torque_mnm: 1, encoder_counts_per_rev: 1}", "needs node_ids"),
    ("{profile: cia402, node_ids: [1, 2, 3, 4, 5, 6, 7, 8], buses: [can0, can0, can0, can0, can1, can1, can1, can9],"
     " rated_torque_mnm: 1, encoder_counts_per_rev: 1}", "can9: not among can.channels"),
    ("{profile: cia402, node_ids: [1, 1, 3, 4, 5, 6, 7, 8], buses: [can0, can0, can0, can0, can1, can1, can1, can1],"
     " rated_torque_mnm: 1, encoder_counts_per_rev: 1}", "node 1 given twice on can0"),
    ("{profile: cia402, node_ids: [1, 2, 3], buses: [can0, can0, can0], rated_torque_mnm: 1, "
     "encoder_counts_per_rev: 1}", "must give 8 node ids"),
    ("{profile: cia403}", "drives.profile"),
])
def test_a_drives_section_that_is_not_whole_is_one_line(tmp_path, drives, says):
    path = tmp_path / "bad.yaml"
    path.write_text(f"extends: {load_config().source}\ndrives: {drives}\n")
    with pytest.raises(ConfigError, match=says) as err:
        load_config(path)
    assert "\n" not in str(err.value)


def test_the_same_node_id_on_two_buses_is_fine_and_run_refuses_the_profile_in_one_line(capsys, tmp_path):
    cfg = load_config(CIA402)
    assert cfg.drives.node_ids[0] == cfg.drives.node_ids[4] and cfg.drives.buses[0] != cfg.drives.buses[4]
    assert main(["run", "--config", CIA402, "--duration", "1", "--rerun", "off", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "drives.profile: cia402: the CANopen start-up and cyclic path are not built yet" in err[0]
    assert not (tmp_path / "r").exists()
