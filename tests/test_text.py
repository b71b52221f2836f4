"""What a person reads (hil.text, the CLI's run report, hil evaluate's report): words and units, never a Python
repr (None, brackets, quotes), and counts that add up."""

from __future__ import annotations

import re

import pytest

from hil.evaluation.metrics import strategy_metrics
from hil.run import run
from hil.scenario import Collision, Scenario
from hil.text import collision_line, event_line, value_text

REPR = re.compile(r"None|\[|\]|\{|\}|'\w*'|True|False")       # a quoted string: a repr's


@pytest.fixture(scope="module")
def summary(cfg, tmp_path_factory):
    firm = Collision(cable=8, start=1.0, position=0.5, depth=0.15, ramp=0.5, hold=1.5, release=0.5)
    faint = Collision(cable=3, start=5.0, position=0.5, depth=0.005, ramp=0.5, hold=0.5, release=0.5)
    out = run(cfg, Scenario(name="words", seed=2, duration=7.0, collisions=[firm, faint]),
              tmp_path_factory.mktemp("words"), rerun_mode="off")
    return out.summary


def test_every_event_of_a_collision_run_reads_in_words(summary):
    kinds = {e["kind"] for e in summary["events"]}
    assert {"start_pose", "detected", "identified", "classified", "strategy_started", "drives_holding"} <= kinds
    for ev in summary["events"]:
        line = event_line(ev)
        assert not REPR.search(line), line
        assert line.startswith(f"{ev['t']:8.3f} s  {ev['kind']}")
    det = next(e for e in summary["events"] if e["kind"] == "detected")
    assert re.search(r"dtau \d+(\.\d+)? N", event_line(det))                # a value with its unit


def test_a_collision_reads_whole_whatever_is_missing(summary):
    firm, faint = summary["collisions"]
    assert faint["t_detected"] is None and firm["t_end_detected"] is None      # the run ends before its end
    for c in (firm, faint):
        assert not REPR.search(collision_line(c)), collision_line(c)
    assert f"end not detected (the hand left at {firm['t_end_true']:g} s)" in collision_line(firm)
    assert collision_line(faint).startswith("collision on cable 3 at 5 s: not detected (peak contact")


@pytest.mark.parametrize(("key", "value", "text"), [
    ("length_m", 0.0131, "to pay out 13.1 mm"), ("cables", [2, 6], "cables 2 and 6"),
    ("all", {"largest": 7, "gx": 5}, "each identifier: largest 7, gx 5"), ("probed", False, "without a probe"),
    ("strategy", "2", "Strategy 2"), ("position", [1.5, 2.0, 0.86889], "position 1.5, 2, 0.8689 m"),
    ("some_new_field", None, "some new field none"),
    ("ranking", {"largest_dtau": [[8, 9.12], [4, 6.2]], "smallest_g": [[8, 0.31], [1, 2.0]]},
     "largest dtau cable 8 (9.12 N) > cable 4 (6.2 N), smallest |g| cable 8 (0.31 N) < cable 1 (2 N)")])
def test_values_have_their_units(key, value, text):
    assert value_text(key, value) == text


def test_the_strategy_counts_add_up():
    """Time to relief is over the presses that reached 5 N of contact: it says how many, and how many did not."""
    cols = [{"strategy": "1", "peak_contact_force_n": f, "peak_tension_n": 20.0, "time_to_relief_s": r,
             "end_detection_delay_s": 5.0, "t_end_detected": 9.0}
            for f, r in ((8.0, 0.3), (6.0, None), (2.0, None), (1.0, None))]
    m = strategy_metrics([{"collisions": cols}])["1"]
    assert m["collisions"] == 4 and m["reached_5n"] == 2
    assert m["time_to_relief_s"]["n"] + m["not_relieved"] == m["reached_5n"]
