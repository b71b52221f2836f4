"""The evaluation metrics on hand-made records whose metrics are known by hand."""

import numpy as np
import pytest

from hil.evaluation import metrics
from hil.evaluation.terms import MATCH_GRACE_S


def col(cable, onset, end, detected=None, picked=None, others=None, severity=None, strategy=None, force=0.0,
        relief=None, end_det=None, tension=10.0, tracking=None):
    return {"cable_true": cable, "t_onset": onset, "t_end_true": end, "t_detected": detected,
            "detection_latency_s": None if detected is None else detected - onset, "cable_identified": picked,
            "identified_by": others, "severity": severity, "strategy": strategy, "peak_contact_force_n": force,
            "time_to_relief_s": relief, "t_end_detected": end_det,
            "end_detection_delay_s": None if end_det is None else end_det - end, "peak_tension_n": tension,
            "tension_after_5s_n": tension / 2, "tracking_max_mm_managing": tracking}


RUNS = [
    {"duration_s": 100.0, "false_alarms": 1, "collisions": [
        col(8, 10.0, 15.0, 10.25, 8, {"largest": 4, "composite": 8}, "minor", "1", 3.0, None, 17.5, tracking=1.0),
        col(4, 30.0, 35.0, 30.5, 4, {"largest": 8, "composite": 4}, "severe", "2", 8.0, 1.5, 36.0, tracking=3.0),
    ]},
    {"duration_s": 50.0, "false_alarms": 0, "collisions": [col(7, 20.0, 24.0)]},         # missed
    {"duration_s": 60.0, "false_alarms": 2, "collisions": []},
]


def test_detection_rate_latency_and_false_alarms_per_hour():
    d = metrics.detection_metrics(RUNS)
    assert (d["collisions"], d["detected"], d["false_alarms"]) == (3, 2, 3)
    assert d["detection_rate"] == pytest.approx(2 / 3, abs=1e-4)
    # Collision-free: 100 - 2 windows of (5 + grace), 50 - (4 + grace), 60.
    free_s = 100 - 2 * (5 + MATCH_GRACE_S) + 50 - (4 + MATCH_GRACE_S) + 60
    assert d["collision_free_hours"] == pytest.approx(free_s / 3600, abs=1e-4)
    assert d["false_alarms_per_hour"] == pytest.approx(3 / (free_s / 3600), rel=1e-3)
    assert d["latency_s"] == {"n": 2, "p50": 0.375, "p90": pytest.approx(0.475), "max": 0.5}


def test_identification_accuracy_and_confusion_on_the_same_runs():
    ident = metrics.identification_metrics(RUNS, ["largest", "composite"])
    assert ident["composite"]["right"] == 2 and ident["composite"]["of"] == 3
    assert ident["largest"]["right"] == 0
    assert ident["largest"]["wrong"] == ["4->8", "7->none", "8->4"]
    m = np.array(ident["largest"]["confusion"]["counts"])
    assert m.shape == (8, 9) and m.sum() == 3
    assert m[7, 3] == 1 and m[3, 7] == 1 and m[6, 8] == 1          # 8->4, 4->8, 7->none
    c = np.array(ident["composite"]["confusion"]["counts"])
    assert np.trace(c[:, :8]) == 2


def test_severity_against_the_contact_force_truth():
    sv = metrics.severity_metrics(RUNS, threshold=5.0)
    # 3 N classified minor (right), 8 N severe (right), the missed one (0 N, truth minor) unclassified.
    assert sv["counts"] == [[1, 0, 1], [0, 1, 0]]
    assert (sv["right"], sv["of"]) == (2, 3)
    assert metrics.true_severity(5.0) == "severe" and metrics.true_severity(4.99) == "minor"


def test_strategy_metrics_group_by_the_final_strategy():
    st = metrics.strategy_metrics(RUNS)
    assert set(st) == {"1", "2"}
    assert st["1"]["collisions"] == 1 and st["1"]["time_to_relief_s"]["n"] == 0    # 3 N: never over 5 N
    assert st["2"]["time_to_relief_s"]["max"] == 1.5 and st["2"]["not_relieved"] == 0
    assert st["1"]["end_detection_delay_s"]["max"] == 2.5
    assert st["2"]["tracking_max_mm_managing"]["max"] == 3.0


def test_stats_ignore_missing_values():
    assert metrics.stats([None, None]) == {"n": 0, "p50": None, "p90": None, "max": None}
    s = metrics.stats([1.0, None, 3.0, 2.0])
    assert s["n"] == 3 and s["p50"] == 2.0 and s["max"] == 3.0


def test_alarm_onsets_respect_the_refractory_time():
    t = np.arange(0, 20, 0.5)
    over = np.zeros_like(t, bool)
    over[[2, 3, 4, 10, 30]] = True           # 1.0, 1.5, 2.0 (one episode), 5.0, 15.0
    np.testing.assert_array_equal(metrics.alarm_onsets(t, over, refractory_s=9.0), [1.0, 15.0])
    np.testing.assert_array_equal(metrics.alarm_onsets(t, over, refractory_s=0.5), [1.0, 1.5, 2.0, 5.0, 15.0])


def test_threshold_sweep_on_a_known_signal():
    """A ramp of 10 N/s from 10 s (the collision window 10..20 s) over noise-free 1 N, and
    one 4 N spike at 50 s: the latency is (T_h - 1) / 10 s; the spike is a false alarm
    only for thresholds under 4 N."""
    t = np.arange(0, 60, 0.001)
    sig = np.full_like(t, 1.0)
    ramp = (t >= 10) & (t <= 15)
    sig[ramp] = 1.0 + 10.0 * (t[ramp] - 10.0)
    sig[(t >= 50) & (t < 50.01)] = 4.0
    rows = metrics.threshold_sweep(t, sig, [(10.0, 20.0)], [3.0, 5.0, 100.0], refractory_s=9.0)
    assert rows[0]["latencies_s"][0] == pytest.approx(0.2, abs=2e-3) and rows[0]["false_alarms"] == 1
    assert rows[1]["latencies_s"][0] == pytest.approx(0.4, abs=2e-3) and rows[1]["false_alarms"] == 0
    assert rows[2]["latencies_s"] == [None]
    table = metrics.sweep_table([(50.0, rows), (50.0, rows)])
    assert table[0]["false_alarms"] == 2 and table[0]["false_alarms_per_hour"] == pytest.approx(2 / (100 / 3600))
    assert table[2]["detected"] == 0 and table[2]["collisions"] == 2


def pressed_record(presses, n=20000, force=6.0):
    """A hand-made record: cable 8 touched over each (t0, t1, force) of `presses`."""
    from hil.evaluation.records import Recorder

    rec = Recorder(n, 8)
    t = np.arange(n) * 1e-3
    a = rec.arrays
    a["t"][:] = t
    a["traj_t"][:] = t
    a["contact_cable"][:] = 0
    a["contact_force"][:] = 0.0
    for t0, t1, f in presses:
        on = (t + 1e-3 >= t0) & (t + 1e-3 < t1)      # row k holds the plant's truth after tick k
        a["contact_cable"][on] = 8
        a["contact_force"][on] = f
    a["tension_true"][:] = 20.0
    a["safety_state"][:] = 0
    a["p_true"][:] = 0.0
    a["p_des"][:] = 0.0
    rec.count = n
    return rec


PRESS = {"cable": 8, "position": 0.5, "depth": 0.1, "ramp": 0.5, "hold": 1.0, "release": 0.5}


def test_a_cable_pressed_twice_keeps_each_collision_to_its_own_window():
    """Cable 8 pressed at 1 s (too lightly to be detected) and again at 10 s (detected at
    10.3 s): the second detection belongs to the second collision only, though the row of
    tick 9.999 s already holds the second contact (sweep-049 matched it to the first)."""
    from hil.evaluation.summary import collision_records
    from hil.scenario import Collision, Scenario

    rec = pressed_record(((1.0, 3.0, 6.0), (10.0, 12.0, 6.0)))
    sc = Scenario(name="twice", seed=1, duration=20.0,
                  collisions=[Collision(start=1.0, **PRESS), Collision(start=10.0, **PRESS)])
    events = [{"t": 10.3, "kind": "detected", "cable": 8}, {"t": 10.3, "kind": "identified", "cable": 8}]
    (first, second), false = collision_records(rec, sc, events, 1e-3)
    assert first["t_detected"] is None and first["t_end_true"] == pytest.approx(2.999)
    assert second["t_detected"] == 10.3 and second["detection_latency_s"] == pytest.approx(0.3)
    assert false == 0


def test_a_press_soon_after_another_does_not_lend_it_its_peak():
    """A 3 N press ending at 3 s, a 9 N one from 3.5 s (within the first's 1 s after-window):
    the first's peak contact is its own 3 N, and it needed no relief."""
    from hil.evaluation.summary import collision_records
    from hil.scenario import Collision, Scenario

    rec = pressed_record(((1.0, 3.0, 3.0), (3.5, 5.0, 9.0)))
    sc = Scenario(name="close", seed=1, duration=20.0,
                  collisions=[Collision(start=1.0, **PRESS), Collision(start=3.5, **PRESS)])
    (first, second), _ = collision_records(rec, sc, [], 1e-3)
    assert first["peak_contact_force_n"] == 3.0 and second["peak_contact_force_n"] == 9.0


def test_two_hands_at_once_each_keep_their_contact_detection_and_the_first_its_end():
    """Cable 8 pressed 8 N from 1 s to 4 s and, meanwhile, cable 3 pressed 6 N from 2 s to 3 s: with cable 8 detected
    at 1.1 s and cable 3 joining at 2.2 s (in cable 8's ramp), each collision reads its own cable's contact, takes
    its own detection, and cable 8's end (6 s) is not cut short by the join. With only cable 3 detected (at 2.05 s,
    from monitoring, inside both windows), it is cable 3's and cable 8 is undetected."""
    from hil.evaluation.summary import collision_records
    from hil.safety.state import PHASE_CODES
    from hil.scenario import Collision, Scenario

    rec = pressed_record(())
    a, t = rec.arrays, rec.arrays["t"] + 1e-3
    a["contact_forces"][:] = np.nan
    a["contact_forces"][(t >= 1.0) & (t < 4.0), 7] = 8.0
    a["contact_forces"][(t >= 2.0) & (t < 3.0), 2] = 6.0
    managing = (rec.arrays["t"] >= 1.15) & (rec.arrays["t"] < 6.0)
    a["safety_state"][managing] = 1
    a["safety_phase"][:] = PHASE_CODES["monitoring"]
    a["safety_phase"][managing] = PHASE_CODES["ramp"]
    sc = Scenario(name="two", seed=1, duration=20.0,
                  collisions=[Collision(start=1.0, **PRESS), Collision(start=2.0, **{**PRESS, "cable": 3})])
    events = [{"t": 1.1, "kind": "detected", "cable": 8, "during": "monitoring"},
              {"t": 1.15, "kind": "strategy_started", "cable": 8, "strategy": "2"},
              {"t": 2.2, "kind": "detected", "cable": 3, "during": "another cable's management", "phase": "ramp"},
              {"t": 2.2, "kind": "strategy_started", "cable": 3, "strategy": "2"},
              {"t": 6.0, "kind": "end_detected", "cable": 8}]
    (first, second), false = collision_records(rec, sc, events, 1e-3)
    assert (first["peak_contact_force_n"], second["peak_contact_force_n"]) == (8.0, 6.0)
    assert (first["t_detected"], second["t_detected"], false) == (1.1, 2.2, 0)
    assert first["t_end_detected"] == 6.0 and first["cables_managed"] == [8] and second["cables_managed"] == [3]
    assert (second["state_at_onset"], second["phase_at_onset"], second["managed_at_onset"]) == ("managing", "ramp",
                                                                                                 [8])
    assert (first["during"], second["during"]) == ("monitoring", "ramp")
    (first, second), _ = collision_records(rec, sc, [{"t": 2.05, "kind": "detected", "cable": 3}], 1e-3)
    assert first["t_detected"] is None and second["t_detected"] == 2.05


def test_managing_the_wrong_cable_while_the_touched_one_is_loaded_is_made_worse():
    """Cable 8's contact rising from 3 N at its detection (1.1 s) to 8 N at 4 s: with cable 4 managed it rose 5 N
    and was still over 5 N 1.5 s after detection, made worse; with cable 8 managed, not (it is managed); with cable
    4 managed but the hand gone at 2.0 s (under 5 N by then), not."""
    from hil.evaluation.summary import collision_records
    from hil.scenario import Collision, Scenario

    def record(managed: int, until: float) -> dict:
        rec = pressed_record(())
        a, t = rec.arrays, rec.arrays["t"] + 1e-3
        a["contact_forces"][:] = np.nan
        on = (t >= 1.0) & (t < until)
        a["contact_forces"][on, 7] = np.interp(t[on], [1.1, 4.0], [3.0, 8.0])
        events = [{"t": 1.1, "kind": "detected", "cable": 8, "during": "monitoring"},
                  {"t": 1.15, "kind": "strategy_started", "cable": managed, "strategy": "2"}]
        sc = Scenario(name="w", seed=1, duration=20.0, collisions=[Collision(start=1.0, **PRESS)])
        (c,), _ = collision_records(rec, sc, events, 1e-3)
        return c

    worse = record(4, 4.0)
    assert worse["made_worse"] is True and worse["contact_rise_n"] == pytest.approx(5.0, abs=0.01)
    assert record(8, 4.0)["made_worse"] is False
    assert record(4, 2.0)["made_worse"] is False
    runs = [{"collisions": [worse, record(8, 4.0)]}]
    assert (metrics.management_metrics(runs)["made_worse"], metrics.management_metrics(runs)["wrong_managed"]) == (1,
                                                                                                                  1)


def test_a_collision_scheduled_after_the_run_is_not_reported():
    """A run cut short (hil run --duration 8) of a scenario with presses at 1 and 10 s: one record."""
    from hil.evaluation.summary import collision_records
    from hil.scenario import Collision, Scenario

    rec = pressed_record(((1.0, 3.0, 6.0),), n=8000)
    sc = Scenario(name="cut", seed=1, duration=20.0,
                  collisions=[Collision(start=1.0, **PRESS), Collision(start=10.0, **PRESS)])
    records, false = collision_records(rec, sc, [], 1e-3)
    assert [r["t_onset"] for r in records] == [1.0] and false == 0


def test_lost_track_is_the_first_off_track_tick_outside_the_windows():
    """Off track inside a window (the press itself moves the platform) does not count; the
    first off-track tick after the window's end does; a run that stays on track has none."""
    t = np.arange(0, 30, 0.001)
    windows = [(10.0, 15.0)]
    off = (t >= 12.0) & (t < 13.0)                      # inside the window only
    assert metrics.lost_track_at(t, off, windows) is None
    off |= t >= 14.0                                    # and never back on track
    assert metrics.lost_track_at(t, off, windows) == pytest.approx(15.001, abs=1e-6)
    assert metrics.lost_track_at(t, np.zeros_like(t, bool), windows) is None


def test_off_track_by_position_or_wrapped_angle():
    from hil.evaluation.sweep import OFF_TRACK_M, OFF_TRACK_RAD, off_track

    p_des, a_des = np.zeros((4, 3)), np.zeros((4, 3))
    p_true, a_true = p_des.copy(), a_des.copy()
    p_true[1, 2] = 1.5 * OFF_TRACK_M
    a_true[2, 0] = 1.5 * OFF_TRACK_RAD
    a_true[3, 1], a_des[3, 1] = np.pi - 0.01, -np.pi + 0.01     # 0.02 rad apart across the wrap
    assert off_track(p_true, p_des, a_true, a_des).tolist() == [False, True, True, False]


def test_management_figures_count_the_touched_cable_both_detection_and_relief_against_5_n():
    """By hand: four detected presses, one missed. Touched cable managed: 8 (alone), 4 (with 8), not 3 (7 was);
    both: one. Reaching 5 N: the 6 N, 8 N, 9 N and 12 N presses; in time: two (0.7 s after is late, the missed
    one never); relieved within 1.5 s: the feasible 6 N one (1.0 s), not the feasible 9 N one (2.0 s); the
    infeasible 8 N one (1.2 s) yes; never relieved: none of the detected."""
    def press(cable, managed, force, after, relief, infeasible, detected=1.0):
        c = col(cable, 0.5, 5.0, detected, managed[0] if managed else None, None, "minor", "1", force, relief,
                tracking=2.0)
        c.update(cables_managed=managed, detected_after_5n_s=after, infeasible=infeasible)
        return c
    runs = [{"duration_s": 60.0, "false_alarms": 0, "collisions": [
        press(8, [8], 6.0, -0.05, 1.0, False),
        press(4, [4, 8], 8.0, 0.2, 1.2, True),
        press(3, [7], 9.0, 0.7, 2.0, False),
        press(2, [2], 3.0, None, None, False),
        press(5, [], 12.0, None, None, False, detected=None),
    ]}]
    m = metrics.management_metrics(runs)
    assert (m["detected"], m["touched_managed"], m["managed_both"]) == (4, 2 + 1, 1)
    assert (m["reached_5n"], m["detected_in_time"]) == (4, 2)
    assert (m["relieved_feasible"], m["feasible"], m["relieved_infeasible"], m["infeasible"]) == (1, 2, 1, 1)
    assert m["not_relieved"] == 0 and m["detected_after_5n_s"]["max"] == 0.7


def test_recovery_figures_count_early_ends_recoveries_into_the_hand_redetections_and_probes():
    """By hand: four ends. One declared 1.8 s before the hand left, with the cable slack (0 N of contact at the end),
    wound into the hand while recovering (0.9 N) and detected again; one declared with the hand still pressing
    (2 N); two clean (one after two probes, one of which felt the hand at 0.6 N of contact). One collision never
    ended: not among the ends."""
    def ended(delay, at_end, recovering, again, probes=0, felt=0, probing=None):
        c = col(8, 0.5, 5.0, 1.0, 8, severity="minor", strategy="2", force=6.0, relief=0.5, end_det=5.0 + delay,
                tracking=2.0)
        c.update(infeasible=False, end_detection_delay_s=delay, contact_at_end_n=at_end,
                 peak_contact_recovering_n=recovering, redetected_in_recovery=again, probes=probes, hands_felt=felt,
                 peak_contact_probing_n=probing)
        return c
    never = col(8, 0.5, 5.0, 1.0, 8, severity="minor", strategy="2", force=6.0, relief=0.5, tracking=2.0)
    never["infeasible"] = False
    runs = [{"duration_s": 60.0, "false_alarms": 0, "collisions": [
        ended(-1.8, 0.0, 0.9, 1), ended(-0.5, 2.0, 2.4, 1), ended(0.3, 0.0, 0.0, 0, 2, 1, 0.6), ended(1.0, 0.0, 0.1, 0),
        never]}]
    m = metrics.management_metrics(runs)
    assert (m["ends"], m["ended_before_hand_left"], m["ended_touching"]) == (4, 2, 1)
    assert (m["recovered_into_hand"], m["redetected_in_recovery"]) == (2, 2)     # 0.1 N is under TOUCH_FORCE_N
    assert (m["probes"], m["hands_felt"], m["peak_contact_probing_n"]["max"]) == (2, 1, 0.6)
    assert m["peak_contact_recovering_n"]["max"] == 2.4


def test_second_person_figures_count_the_hands_that_came_while_another_collision_was_handled():
    """By hand: five collisions. Two arrived while monitoring (not counted); of the three that arrived while another
    was handled (two managing, one recovering), two reached 5 N: one detected 0.3 s after reaching it (in time), one
    1.2 s after (late); the third (3 N) was detected too."""
    def press(state, force, after, detected=1.0):
        c = col(3, 0.5, 5.0, detected, 3, None, "minor", "1", force, 1.0)
        c.update(state_at_onset=state, detected_after_5n_s=after)
        return c
    runs = [{"duration_s": 60.0, "false_alarms": 0, "collisions": [
        press("monitoring", 8.0, 0.0), press(None, 9.0, 0.1),
        press("managing", 7.0, 0.3), press("managing", 3.0, None), press("recovering", 11.0, 1.2),
    ]}]
    m = metrics.second_person_metrics(runs)
    assert (m["collisions"], m["while_managing"], m["while_recovering"]) == (3, 2, 1)
    assert (m["detected"], m["reached_5n"], m["detected_in_time"]) == (3, 2, 1)
    assert m["detected_after_5n_s"]["max"] == 1.2


def test_second_hands_are_split_by_phase_and_class_and_a_join_no_hand_matches_is_false():
    """By hand: four second hands (ramp visible and managed, ramp blind and undetected, probing visible detected on
    its twin, recovering of unknown class) and two joins in the events, one of them a hand's detection (its
    t_detected), the other matching none: one false join."""
    def press(phase, visible, detected, managed, force=8.0, after=0.2):
        c = col(3, 0.5, 5.0, detected, 3, None, "minor", "1", force, 1.0)
        c.update(state_at_onset="recovering" if phase == "recovering" else "managing", phase_at_onset=phase,
                 visible=visible, detected_after_5n_s=after if detected is not None else None,
                 cables_managed=managed)
        return c
    cols = [press("ramp", True, 2.0, [3]), press("ramp", False, None, None), press("probing", True, 3.0, [7]),
            press("recovering", None, 4.0, [3, 7])]
    joins = [{"t": 2.0, "kind": "detected", "cable": 3, "during": "another cable's management"},
             {"t": 9.0, "kind": "detected", "cable": 5, "during": "another cable's recovery"},
             {"t": 1.0, "kind": "detected", "cable": 1, "during": "monitoring"}]
    m = metrics.second_person_metrics([{"duration_s": 60.0, "false_alarms": 0, "collisions": cols,
                                        "events": joins}])
    assert m["false_joins"] == 1 and m["touched_managed"] == 2 and m["detected"] == 3
    assert list(m["by_phase"]) == ["ramp", "probing", "recovering"]
    assert (m["by_phase"]["ramp"]["collisions"], m["by_phase"]["ramp"]["detected"]) == (2, 1)
    assert m["by_phase"]["probing"]["touched_managed"] == 0
    assert {k: v["collisions"] for k, v in m["by_class"].items()} == {"visible": 2, "blind": 1, "unknown": 1}
    assert m["by_class"]["visible"]["detected_in_time"] == 2 and m["by_class"]["blind"]["detected"] == 0
