"""CiA 402 drives on the bus planned before anything starts: the bus load of SYNC, PDOs, heartbeats and SDO with the
sensors' frames, against the ceiling, and what fits (hil.drivers.busload.cia402_*); the drives' config refused in one
line when it is not whole."""

from __future__ import annotations

import pytest

from hil.cli import main
from hil.config import load_config
from hil.drivers.busload import (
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


def _compositions(total: int, parts: int):
    if parts == 1:
        yield (total,)
        return
    for first in range(total + 1):
        for rest in _compositions(total - first, parts - 1):
            yield (first, *rest)


@pytest.mark.parametrize("config", ["config/craft-cia402.yaml", "config/craft-cia402-2.yaml",
                                    "config/craft-cia402-1.yaml"])
@pytest.mark.parametrize("rate", [1000.0, 250.0])
def test_what_fits_is_the_edge_of_the_ceiling(config, rate):
    """The rate that fits brings the binding bus to the ceiling and 1 % more passes it. The buses needed, against every
    way of counting eight drives onto n buses (the configured ones keeping their other frames, added ones empty): the
    fewest n where some way stays under the ceiling; one drive's cost checked against cia402_loads."""
    cfg = load_config(config)
    layout, d, chans = layout_of(cfg), cfg.drives, cfg.can.channels
    top = cia402_rate_that_fits(layout, chans, d)
    assert max(x.load for x in cia402_loads(layout, chans, top, d)) == pytest.approx(d.ceiling, abs=1e-9)
    assert max(x.load for x in cia402_loads(layout, chans, top * 1.01, d)) > d.ceiling

    one = cia402_loads(layout, chans[:1], rate, _spread(cfg, {chans[0].name: 1}))[0]
    two = cia402_loads(layout, chans[:1], rate, _spread(cfg, {chans[0].name: 2}))[0]
    first, more = _drives_only(one), _drives_only(two) - _drives_only(one)
    fixed = [x.load - _drives_only(x) for x in cia402_loads(layout, chans, rate, d)]
    brute = None
    for n in range(len(chans), 13):
        base = fixed + [0.0] * (n - len(chans))
        if any(max(b + (c > 0) * (first + (c - 1) * more) for b, c in zip(base, counts, strict=True)) <= d.ceiling
               for counts in _compositions(8, n)):
            brute = n
            break
    got = cia402_buses_needed(layout, chans, rate, d)
    assert got is not None and (got == brute or (got < len(chans) and brute == len(chans)))


def test_bus_load_and_check_config_say_it_does_not_fit_and_what_does(capsys):
    """Four drives a bus on CRAFT's two buses at 1 kHz: over the ceiling, exit 1, with the buses and the rate that
    fit; at 500 Hz (--rate) they fit; the four buses of craft-cia402.yaml fit at 1 kHz."""
    two = "config/craft-cia402-2.yaml"
    assert main(["bus-load", "--config", two]) == 1
    out = capsys.readouterr()
    assert "TPDO1 node 4" in out.out and "8 drives fit on 4 buses at 1000 Hz" in out.out
    assert "fit up to 594 Hz (500 Hz, a standard rate)" in out.out
    assert "can0 at 115% of its bitrate, over the 70 % ceiling" in out.err
    assert main(["check-config", "--config", two]) == 1
    assert "to fix: bus load can0 (CiA 402), bus load can1 (CiA 402)" in capsys.readouterr().out
    assert main(["bus-load", "--config", two, "--rate", "500"]) == 0
    assert main(["bus-load", "--config", CIA402]) == 0
    assert "fit up to 1017 Hz (1000 Hz, a standard rate)" in capsys.readouterr().out
    assert main(["bus-load", "--config", CIA402, "--rate", "0"]) == 2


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


def test_the_same_node_id_on_two_buses_is_fine():
    cfg = load_config(CIA402)
    assert cfg.drives.node_ids[0] == cfg.drives.node_ids[4] and cfg.drives.buses[0] != cfg.drives.buses[4]
