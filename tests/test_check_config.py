"""hil check-config: the shipped configs pass; a DBC whose torque range is too short, or whose ids sit in CANopen's
predefined set, is named with its fix and exit 1."""

from __future__ import annotations

from hil.check_config import canopen_clash
from hil.cli import main
from hil.config import DEFAULT_CONFIG


def test_the_shipped_configs_pass(capsys):
    for config in (str(DEFAULT_CONFIG), "two-process", "vcan", "rig-template"):
        assert main(["check-config", "--config", config]) == 0
        out = capsys.readouterr().out
        assert "fix" not in out and out.strip().endswith("of 11 ok"), out


def test_a_short_torque_range_and_a_canopen_id_are_named(tmp_path, capsys):
    dbc = (DEFAULT_CONFIG.parent / "craft.dbc").read_text()
    # Torques at 0.0005 N m a step reach only +-2.05 N m; ENCODER_1_2 at 0x181, a TPDO of node 1.
    dbc = dbc.replace("(0.002,0) [-8.192|8.19]", "(0.0005,0) [-2.048|2.0475]")
    dbc = dbc.replace("BO_ 32 ENCODER_1_2", "BO_ 385 ENCODER_1_2")
    dbc = dbc.replace('BA_ "GenMsgCycleTime" BO_ 32 1;', 'BA_ "GenMsgCycleTime" BO_ 385 1;')
    (tmp_path / "rig.dbc").write_text(dbc)
    (tmp_path / "rig.yaml").write_text(f"extends: {DEFAULT_CONFIG}\ncan:\n  dbc: {tmp_path / 'rig.dbc'}\n")
    assert main(["check-config", "--config", str(tmp_path / "rig.yaml")]) == 1
    out = capsys.readouterr().out
    assert "fix  torque signals: -2.048..2.0475 N m" in out and "winch.torque_max" in out
    assert "fix  frame ids and CANopen: 0x181 ENCODER_1_2 (PDO)" in out and "0x001-0x07F or 0x780-0x7DF" in out
    assert "to fix: torque signals, frame ids and CANopen" in out


def test_canopen_ranges():
    assert canopen_clash(0x080) == "SYNC" and canopen_clash(0x701) == "heartbeat" and canopen_clash(0x60A) == "SDO"
    assert canopen_clash(0x008) is None and canopen_clash(0x780) is None and canopen_clash(0x07F) is None
