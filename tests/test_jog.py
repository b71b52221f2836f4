"""hil jog: one drum paid out or wound in on its own, the trajectory held, under a tension limit; the encoder's travel
and the dynamometer's change reported (the emulated plant: the drum follows the command within the joint loop's
error, and the tension moves the way the cable's length does)."""

from __future__ import annotations

import json

import pytest

from hil.cli import main


def _jog(capsys, tmp_path, *args: str) -> tuple[int, dict]:
    code = main(["jog", *args, "--out", str(tmp_path / "jog"), "--json"])
    return code, json.loads(capsys.readouterr().out.strip().splitlines()[-1])


def test_paying_out_lowers_the_tension_and_the_encoder_follows(capsys, tmp_path):
    code, r = _jog(capsys, tmp_path, "3", "10", "--speed", "4")
    assert code == 0 and r["ended"] == "reached" and r["commanded_mm"] == 10.0
    assert abs(r["measured_mm"] - 10.0) < 0.5                       # the drum turned the way and by what was asked
    assert r["tension_after_n"] < r["tension_before_n"] - 3.0        # a longer cable carries less
    s = json.loads((tmp_path / "jog" / "summary.json").read_text())
    assert not [e for e in s["events"] if e["kind"] == "detected"]   # the jog is not a person
    assert s["supervisor_mode"] == "running"


def test_winding_in_stops_at_the_tension_limit(capsys, tmp_path):
    code, r = _jog(capsys, tmp_path, "3", "-10", "--speed", "4", "--tension-max", "28")
    assert code == 0 and r["ended"].startswith("tension") and "over 28 N" in r["ended"]
    assert -10.0 < r["commanded_mm"] < -2.0                          # stopped on the way
    assert r["tension_before_n"] < 25.0 and 25.0 < r["tension_after_n"] < 29.5      # held near the limit


@pytest.mark.parametrize(("args", "message"), [(["9", "5"], "cable 9: the robot has cables 1..8"),
                                                (["2", "0"], "0 mm: not 0, at most 1000 mm"),
                                                (["2", "nan"], "nan mm: not 0, at most 1000 mm"),
                                                (["2", "5", "--speed", "-1"], "-1 mm/s: above 0")])
def test_a_bad_jog_is_one_line(capsys, tmp_path, args, message):
    try:
        code = main(["jog", *args, "--out", str(tmp_path / "j")])
    except SystemExit as e:                            # argparse's one line exits 2 itself
        code = e.code
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
