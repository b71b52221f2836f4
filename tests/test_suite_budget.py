"""The test suite's time budgets per marker (tests/conftest.py): summed per test, over budget named with the
slowest."""

from __future__ import annotations

from tests.conftest import budget_lines, marker_group


def test_each_test_counts_against_one_group():
    assert marker_group({"realtime": 1, "slow": 1}) == "realtime"
    assert marker_group({"slow": 1}) == "slow"
    assert marker_group({"test_x": 1}) == "unmarked"


def test_a_group_within_its_budget_is_one_line_and_one_over_names_its_slowest():
    spent = {"slow": [(30.0, "a"), (50.0, "b"), (1.0, "a"), (5.0, "c"), (2.0, "d")],
             "unmarked": [(3.0, "e")], "realtime": [(1.0, "f")]}
    lines = budget_lines(spent, {"slow": 60.0, "unmarked": 10.0})
    assert lines[0] == "  realtime        1 s (no budget)"
    assert lines[1] == "  slow           88 s of 60 s: OVER by 28 s; slowest b 50 s, a 31 s, c 5 s"
    assert lines[2] == "  unmarked        3 s of 10 s"
