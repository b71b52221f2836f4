"""hil.safety.machine: the collision state machine driven tick by tick on inputs built from the model."""


from collections import Counter

import numpy as np
import pytest

from hil.safety import machine as machine_module
from hil.safety.classification import equivalent_force
from hil.safety.machine import CollisionSupervisor, SafetyInputs, TransitionError
from hil.safety.state import TRANSITIONS, SafetyState, diagram
from tests.safety_rigs import (
    RIG_LENGTH,
    bent,
    consistent_dtau,
    drive,
    locked_drum_rig,
    machine_config,
    pose_geometry,
    press_response,
    settled,
    slack_dtau,
)


def test_the_state_machine_sequence(robot):
    """A synthetic minor collision on cable 6 from t = 1 s to 3 s: detected, identified, classified
    minor, Strategy 1, end detected after 1 s of quiet once the 5 s ramp is over, recovered after
    the recovery time."""
    rng = np.random.default_rng(4)
    geo, p = pose_geometry(robot, 4)
    lever = geo.anchors - p
    hit = consistent_dtau(geo.u, 5, bent(geo.u[5], rng, 10), 8.0)
    sup = CollisionSupervisor(machine_config(), robot.tau_min, robot.tau_max, 1000.0)
    actions = drive(sup, robot, geo, lever, lambda t: hit if 1.0 <= t < 3.0 else np.zeros(8), 12000)
    kinds = [e["kind"] for e in sup.events]
    assert kinds == ["detected", "identified", "classified", "strategy_started", "end_detected", "recovered"]
    ev = {e["kind"]: e for e in sup.events}
    assert ev["detected"]["t"] == 1.0 and ev["identified"]["cable"] == 6
    assert ev["identified"]["t"] == pytest.approx(1.1, abs=1e-9)      # identify_delay after detection
    assert ev["classified"]["severity"] == "minor" and ev["strategy_started"]["strategy"] == "1"
    # Quiet from 3.0 s, but counted from the end of the 5 s ramp (6.0 s), held 1 s; then 3 s of recovery.
    assert ev["end_detected"]["t"] == pytest.approx(ev["strategy_started"]["t"] + 6.0, abs=2e-3)
    assert ev["recovered"]["t"] == pytest.approx(ev["end_detected"]["t"] + 3.0, abs=2e-3)
    # The action: bound and corrector of cable 6 only, the trajectory held, all back at the end.
    during = actions[2500]
    assert during.tau_max[5] < 20.0 and during.gamma_c_scale[5] < 1.0 and during.time_scale == 0.0
    assert np.all(np.delete(during.tau_max, 5) == robot.tau_max[0])
    final = actions[-1]
    assert np.all(final.tau_max == robot.tau_max) and np.all(final.gamma_c_scale == 1.0) and final.time_scale == 1.0


def test_a_press_on_another_cable_while_one_recovers_is_detected_and_joins_the_managed_cables(robot):
    """Cable 6 pressed from 1 s to 3 s (end detected about 7.1 s, recovering until about 10.1 s), then cable 3 (not
    its twin) pressed from 8 s to 9.5 s, during that recovery: detected on the first tick, identified 3, and both
    cables managed again until one end and one recovery (`detect_in_recovery`: without it, nothing outside the
    recovering cables is looked at, and a real-time run detected such a press 3 s late)."""
    rng = np.random.default_rng(4)
    geo, p = pose_geometry(robot, 4)
    lever = geo.anchors - p
    first = consistent_dtau(geo.u, 5, bent(geo.u[5], rng, 10), 8.0)
    second = consistent_dtau(geo.u, 2, bent(geo.u[2], rng, 10), 8.0)
    sup = CollisionSupervisor(machine_config(detect_in_recovery=True), robot.tau_min, robot.tau_max, 1000.0)
    actions = drive(sup, robot, geo, lever,
                    lambda t: first if 1.0 <= t < 3.0 else second if 8.0 <= t < 9.5 else np.zeros(8), 18000)
    kinds = [e["kind"] for e in sup.events]
    end1 = kinds.index("end_detected")
    assert kinds[:end1 + 1] == ["detected", "identified", "classified", "strategy_started", "end_detected"]
    det2 = sup.events[end1 + 1]
    assert det2["kind"] == "detected" and det2["during"] == "another cable's recovery"
    assert 8.0 < det2["t"] <= 8.0 + 0.1 + 0.02 + 1e-3      # others_hold after the 20 ms window has risen
    ident = sup.events[end1 + 2]
    assert ident["kind"] == "identified" and ident["cable"] == 3 and ident["identifier"] == "excess"
    started = [e["cable"] for e in sup.events[end1 + 1:] if e["kind"] == "strategy_started"]
    assert sorted(started) == [3, 6]
    assert kinds[-2:] == ["end_detected", "recovered"] and kinds.count("recovered") == 1
    during = actions[8500]                                  # both bounds lowered, the trajectory held
    assert during.tau_max[2] < robot.tau_max[2] and during.tau_max[5] < robot.tau_max[5] and during.time_scale == 0
    assert np.all(actions[-1].tau_max == robot.tau_max) and actions[-1].time_scale == 1.0


def test_a_severe_collision_escalates_to_strategy_2(robot):
    rng = np.random.default_rng(6)
    geo, p = pose_geometry(robot, 6)
    lever = geo.anchors - p
    weak = consistent_dtau(geo.u, 2, bent(geo.u[2], rng, 10), 6.0)
    sup = CollisionSupervisor(machine_config(), robot.tau_min, robot.tau_max, 1000.0)
    # Detected minor (|f_eq| about 6 N), then the push grows threefold: |f_eq| 18 N, severe.
    act = drive(sup, robot, geo, lever,
                lambda t: weak * (1.0 + 2.0 * min(1.0, (t - 0.1) / 0.5)) if t >= 0.1 else np.zeros(8), 2000)[-1]
    kinds = [e["kind"] for e in sup.events]
    assert "escalated" in kinds and "release_started" in kinds
    strategies = [e["strategy"] for e in sup.events if e["kind"] == "strategy_started"]
    assert strategies[-1] == "2" and act.q_offset[2] < 0 and act.gamma_c_scale[2] == 1.0


def test_a_minor_collision_still_loaded_after_release_after_is_released(robot):
    """The minor press of the escalation test held at |f_eq| about 6 N (never severe): with release_after 0.4 s,
    Strategy 1 becomes Strategy 2 0.4 s after |f_eq| passed end_force, event `unrelieved`; a press gone within
    0.3 s stays on Strategy 1; without release_after the held press stays on Strategy 1 too."""
    rng = np.random.default_rng(6)
    geo, p = pose_geometry(robot, 6)
    lever = geo.anchors - p
    weak = consistent_dtau(geo.u, 2, bent(geo.u[2], rng, 10), 6.0)

    def run(release_after, until):
        sup = CollisionSupervisor(machine_config(release_after=release_after), robot.tau_min, robot.tau_max, 1000.0)
        act = drive(sup, robot, geo, lever, lambda t: weak if 0.1 <= t < until else np.zeros(8), 2500)[-1]
        return sup, act

    held, act = run(0.4, 3.0)
    kinds = [e["kind"] for e in held.events]
    assert "escalated" not in kinds and kinds.count("unrelieved") == 1
    unrelieved = next(e for e in held.events if e["kind"] == "unrelieved")
    started = next(e for e in held.events if e["kind"] == "strategy_started")
    assert started["strategy"] == "1" and unrelieved["f_eq"] >= 5.0
    assert 0.4 <= unrelieved["t"] - started["t"] <= 0.4 + 0.03
    assert [e["strategy"] for e in held.events if e["kind"] == "strategy_started"] == ["1", "2"]
    assert act.q_offset[2] < 0                                   # paid out
    gone, act = run(0.4, 0.1 + 0.3)
    assert "unrelieved" not in [e["kind"] for e in gone.events] and act.q_offset[2] == 0.0
    never, act = run(None, 3.0)
    assert "unrelieved" not in [e["kind"] for e in never.events] and act.q_offset[2] == 0.0


def test_strategy_2_releases_only_above_the_desired_tension_and_ends_on_a_slack_cable(robot):
    """Strategy 2 on cable 6 (a synthetic rig whose tensions do not answer the release):
    pressed 15 N over its desired 20 N until 2 s, then the cable 8 N under its desired tension
    (above tau_min + T_h, but below what the pose needs: no further release), then slack from
    3 s, the others holding the platform. The end is detected 1 s after the ramp, though
    eq. (17) alone would read 20 N for ever (without the probe, whose rig this is not: the tensions do not answer)."""
    c = 5
    rng = np.random.default_rng(4)
    geo, p = pose_geometry(robot, 4)
    lever = geo.anchors - p
    pressed = consistent_dtau(geo.u, c, bent(geo.u[c], rng, 10), 15.0)
    under = slack_dtau(geo, robot, c, 8.0)
    slack = slack_dtau(geo, robot, c, 20.0)
    sup = CollisionSupervisor(machine_config(strategy="2", identify_delay=0.0, end_probe=False), robot.tau_min,
                              robot.tau_max, 1000.0)
    drive(sup, robot, geo, lever,
          lambda t: np.zeros(8) if t < 0.1 else pressed if t < 2.0 else under if t < 3.0 else slack, 9500)
    ev = {e["kind"]: e for e in reversed(sup.events)}       # the first of each kind
    assert ev["identified"]["cable"] == c + 1 and ev["strategy_started"]["strategy"] == "2"
    # (the rig keeps the cable slack for ever: once recovered, the others' 20-25 N over their desired are a press)
    extended = [e["t"] for e in sup.events if e["kind"] == "release_extended" and e["t"] < ev["end_detected"]["t"]]
    assert extended and max(extended) < 2.0 + 0.03          # none once the cable is under its desired + T_h
    assert np.linalg.norm(equivalent_force(geo.u, slack, c)) > 19.0
    assert ev["end_detected"]["t"] == pytest.approx(ev["strategy_started"]["t"] + 6.0, abs=2e-3)
    assert ev["recovered"]["t"] == pytest.approx(ev["end_detected"]["t"] + 3.0, abs=2e-3)


def released_extensions(robot, least, **config):
    """Strategy 2 on cable 6, pressed 15 N over its desired 20 N until 0.5 s, then at 16 N
    until 2 s, then at 12 N until 3 s; `least` the controller's report. Extension times."""
    c = 5
    rng = np.random.default_rng(4)
    geo, p = pose_geometry(robot, 4)
    lever = geo.anchors - p
    pressed = consistent_dtau(geo.u, c, bent(geo.u[c], rng, 10), 15.0)
    sup = CollisionSupervisor(machine_config(strategy="2", identify_delay=0.0, **config), robot.tau_min,
                              robot.tau_max, 1000.0)
    tau_d = np.full(8, 20.0)
    for k in range(3000):
        t = k * 1e-3
        dtau = (np.zeros(8) if t < 0.1 else pressed if t < 0.5 else slack_dtau(geo, robot, c, 4.0) if t < 2.0
                else slack_dtau(geo, robot, c, 8.0))
        sup.step(SafetyInputs(t, tau_d + dtau, tau_d, geo.u, geo.w, lever, np.full(8, 5.0), robot.stiffness,
                              robot.drum_radius, {}, least))
    assert [e["strategy"] for e in sup.events if e["kind"] == "strategy_started"] == ["2"]
    return [e["t"] for e in sup.events if e["kind"] == "release_extended"]


def test_strategy_2_releases_down_to_the_least_tension_of_the_pose_plus_t_h(robot):
    """At 16 N, under its desired 20 N + T_h but over the pose's least 8.5 N + T_h, the cable is
    released further: the hand is relieved without waiting for the 5 s ramp. At 12 N, not."""
    ext = released_extensions(robot, {5: 8.5})
    assert any(0.5 < t < 2.0 for t in ext) and max(ext) < 2.0 + 0.03
    # The desired-tension gate (the least not known, or the config's choice) waits: nothing past the press.
    assert all(t < 0.5 + 0.03 for t in released_extensions(robot, {}))
    assert all(t < 0.5 + 0.03 for t in released_extensions(robot, {5: 8.5}, release_until="desired"))


def test_recovery_raises_a_floored_bound_from_the_floor(robot):
    """At a pose that cannot be held with cable 6 under 12 N (the controller lifts its bound to
    that floor and says so), the recovery ramps the bound from 12 N, not from the 1 N it asked
    for: from 1 N the first half of its rise would do nothing and the rest would jolt."""
    rng = np.random.default_rng(4)
    geo, p = pose_geometry(robot, 4)
    lever = geo.anchors - p
    hit = consistent_dtau(geo.u, 5, bent(geo.u[5], rng, 10), 8.0)
    sup = CollisionSupervisor(machine_config(), robot.tau_min, robot.tau_max, 1000.0)
    tau_d = np.full(8, 20.0)
    bounds = []
    for k in range(11000):
        t = k * 1e-3
        floor = {5: 12.0} if sup.action.tau_max[5] < 12.0 else {}
        inp = SafetyInputs(t, tau_d + (hit if 1.0 <= t < 3.0 else 0.0), tau_d, geo.u, geo.w, lever, np.full(8, 5.0),
                           robot.stiffness, robot.drum_radius, floor)
        act = sup.step(inp)
        bounds.append((t, sup.state, float(act.tau_max[5])))
    ev = {e["kind"]: e for e in sup.events}
    assert "infeasible" in ev and "recovered" in ev
    t0 = ev["end_detected"]["t"]
    recovering = [(t, b) for t, state, b in bounds if state == "recovering" and t > t0 + 5e-4]   # from the next tick
    assert min(b for _, b in recovering) >= 12.0 - 1e-9
    # Half-way through the second half, the bound is half-way from the floor to nominal.
    mid = next(b for t, b in recovering if t >= t0 + 2.25 - 1e-9)
    assert mid == pytest.approx(12.0 + 0.5 * (robot.tau_max[5] - 12.0), rel=1e-2)


def test_a_twin_pair_within_the_ratio_is_managed_both_and_recovered_both(robot):
    """A synthetic press raising cables 2 and 6 nearly alike (the response of a press on 2, the twin's share raised
    to 0.95 of the pressed one's, as a slow press makes it): both are
    managed (an event says why), both bounds ramp down while the other cables keep theirs, the end is judged
    without both, and both come back to nominal."""
    geo, p = pose_geometry(robot, 4)
    lever = geo.anchors - p
    resp = press_response(geo.w, robot.stiffness, geo.length)[:, 1]
    hit = 8.0 * resp / resp[1]
    hit[5] = 0.95 * hit[1]
    sup = CollisionSupervisor(machine_config(both_within=1.1, identifier="largest"), robot.tau_min, robot.tau_max,
                              1000.0)
    actions = drive(sup, robot, geo, lever, lambda t: hit if 1.0 <= t < 3.0 else np.zeros(8), 12000)
    kinds = [e["kind"] for e in sup.events]
    assert kinds == ["detected", "identified", "managing_both", "classified", "strategy_started",
                     "strategy_started", "end_detected", "recovered"]
    both = next(e for e in sup.events if e["kind"] == "managing_both")
    assert sorted(both["cables"]) == [2, 6] and "twins" in both["detail"]
    during = actions[2500]
    assert during.tau_max[1] < 20.0 and during.tau_max[5] < 20.0
    assert np.all(np.delete(during.tau_max, [1, 5]) == robot.tau_max[0])
    final = actions[-1]
    assert np.all(final.tau_max == robot.tau_max) and np.all(final.gamma_c_scale == 1.0)
    single = CollisionSupervisor(machine_config(both_within=1.0, identifier="largest"), robot.tau_min,
                                 robot.tau_max, 1000.0)
    drive(single, robot, geo, lever, lambda t: hit if 1.0 <= t < 3.0 else np.zeros(8), 3000)
    assert "managing_both" not in [e["kind"] for e in single.events]


def recovery_run(robot, again: float, lasting: float = np.inf) -> list[dict]:
    """locked_drum_rig for 11 s; from the end's declaration + 0.5 s, `again` N more on cable 6 (a hand) for
    `lasting` s."""
    geo, _ = pose_geometry(robot, 4)
    t_end: list[float | None] = [None]

    def hand_after_the_end(t: float, sup: CollisionSupervisor):
        t_end[0] = t_end[0] or next((e["t"] for e in sup.events if e["kind"] == "end_detected"), None)
        if t_end[0] is not None and t_end[0] + 0.5 <= t < t_end[0] + 0.5 + lasting:
            return settled(geo.w, robot.stiffness / RIG_LENGTH, 5, again)
        return 0.0

    return locked_drum_rig(robot, 11000, hand_after_the_end).events


def test_recovery_takes_a_locked_drums_offset_for_no_hand_and_a_new_press_for_one(robot):
    """A managed cable whose drum holds it about 4 N over its lowered desired tension, plus noise, crosses dtau > T_h
    now and then (a 2.5-sigma event at 1 kHz): not a hand, the recovery goes on. A press of 6 N more during the
    recovery is a hand: back to managing; the same 6 N for two ticks (a spike of the measurement) is not."""
    quiet = recovery_run(robot, 0.0)
    assert "recovered" in [e["kind"] for e in quiet]
    assert not [e for e in quiet if e.get("during") == "recovery"]
    pressed = recovery_run(robot, 6.0)
    again = [e for e in pressed if e.get("during") == "recovery"]
    end = next(e["t"] for e in pressed if e["kind"] == "end_detected")
    assert again and end + 0.5 <= again[0]["t"] < end + 0.52
    spike = recovery_run(robot, 6.0, lasting=0.002)
    assert "recovered" in [e["kind"] for e in spike] and not [e for e in spike if e.get("during") == "recovery"]


def test_the_paper_literal_switches(robot):
    """escalate False: the growing press of the escalation test stays minor on Strategy 1. release_ratchet False:
    Strategy 2 releases eq. (19) once, never extended. end_rule paper: the end counted from the strategy's start
    (1 s after the press stops, not after the 5 s ramp), on eq. (17) alone."""
    rng = np.random.default_rng(6)
    geo, p = pose_geometry(robot, 6)
    lever = geo.anchors - p
    weak = consistent_dtau(geo.u, 2, bent(geo.u[2], rng, 10), 6.0)
    growing = lambda t: weak * (1.0 + 2.0 * min(1.0, (t - 0.1) / 0.5)) if t >= 0.1 else np.zeros(8)  # noqa: E731
    once = CollisionSupervisor(machine_config(escalate=False), robot.tau_min, robot.tau_max, 1000.0)
    drive(once, robot, geo, lever, growing, 2000)
    assert "escalated" not in [e["kind"] for e in once.events]
    assert [e["strategy"] for e in once.events if e["kind"] == "strategy_started"] == ["1"]
    assert released_extensions(robot, {5: 8.5}, release_ratchet=False) == []
    assert released_extensions(robot, {5: 8.5})                          # the ratchet, for contrast
    hit = consistent_dtau(geo.u, 5, bent(geo.u[5], rng, 10), 8.0)
    press = lambda t: hit if 1.0 <= t < 3.0 else np.zeros(8)            # noqa: E731
    paper = CollisionSupervisor(machine_config(end_rule="paper"), robot.tau_min, robot.tau_max, 1000.0)
    drive(paper, robot, geo, lever, press, 8000)
    end = next(e["t"] for e in paper.events if e["kind"] == "end_detected")
    assert end == pytest.approx(4.0, abs=0.05)                         # quiet from 3 s, held 1 s


def probe_run(robot, leaves: float, needed: bool = False, extra=lambda t, sup: 0.0,
              **config) -> tuple[list[dict], list[tuple[float, float, float]]]:
    """Strategy 2 on cable 6 against a toy of its physics: the cable carries its desired tension plus
    K_PROBE N/m of every metre of it the hand's bend takes up past its release (a 12 mm bend: 36 N at no release),
    none below 0; the other cables balance its load (eq. 13); noise 0.3 N. The hand is on from 1 s to `leaves`.
    Without the hand the cable hangs slack once released, or (`needed`: a pose that needs it) stays taut, 2.5 N over
    its desired tension and 90 N/m more of every metre wound back (the platform's weight taken back, slowly);
    extra(t, sup) N more on top ((m,) or 0). The events, and (t, released m, the load the hand made) at every tick
    the hand was on."""
    c, bend = 5, 0.012
    rng = np.random.default_rng(11)
    geo, p = pose_geometry(robot, 4)
    lever = geo.anchors - p
    pull = consistent_dtau(geo.u, c, bent(geo.u[c], rng, 10), 1.0)
    sup = CollisionSupervisor(machine_config(strategy="2", identify_delay=0.0, **config), robot.tau_min,
                              robot.tau_max, 1000.0)
    base = np.full(8, 20.0)
    touched = []
    max_release = [0.0]
    for k in range(int((leaves + 12.0) * 1000)):
        t = k * 1e-3
        desired = base.copy()
        desired[c] = min(20.0, float(sup.action.tau_max[c]))
        released = -float(sup.action.q_offset[c]) * float(robot.drum_radius[c])
        tau_m = desired.copy()
        if 1.0 <= t < leaves:
            cable = max(desired[c] + K_PROBE * (bend - released), 0.0)
            tau_m += pull * (cable - desired[c])
            touched.append((t, released, max(cable - desired[c], 0.0)))
        elif needed and t >= leaves:
            wound = max(0.0, start_release - released) if (start_release := max_release[0]) else 0.0
            tau_m += pull * (2.5 + 90.0 * wound)
        else:
            tau_m[c] = max(desired[c] - K_PROBE * released, 0.0)
        max_release[0] = max(max_release[0], released)
        tau_m += rng.normal(0.0, 0.3, 8) + extra(t, sup)
        sup.step(SafetyInputs(t, tau_m, desired, geo.u, geo.w, lever, np.full(8, 5.0), robot.stiffness,
                              robot.drum_radius))
    return sup.events, touched


K_PROBE = 3000.0       # N/m: a cable of some metres bent around a soft hand


def test_the_probe_feels_a_hand_on_a_slack_released_cable_and_ends_only_once_it_has_left(robot):
    """A hand held on a released cable for 14 s. Without the probe the end comes while it is still there (the cable
    hangs slack: nothing tells) and the recovery winds the cable into it: detected again. With the probe: the hand
    is felt before the release is wound back (at most a few N of load), the cable paid out again, and the end
    declared only after the hand has left, with no detection during recovery."""
    leaves = 15.0
    events, _ = probe_run(robot, leaves, end_probe=False)
    end = next(e["t"] for e in events if e["kind"] == "end_detected")
    assert end < leaves
    assert [e for e in events if e.get("during") == "recovery"]
    events, touched = probe_run(robot, leaves)
    kinds = [e["kind"] for e in events]
    assert "probe_started" in kinds and "hand_felt" in kinds
    felt = [e for e in events if e["kind"] == "hand_felt"]
    assert all(e["cable"] == 6 and 2.0 < e["dtau"] < 4.0 for e in felt)
    assert all(0.010 < e["released_m"] < 0.012 for e in felt)          # the bend's 12 mm less about 1 mm of load
    first_probe = next(e["t"] for e in events if e["kind"] == "probe_started")
    while_probing = [load for t, _, load in touched if t > first_probe]
    assert max(while_probing) < 5.0                                    # the probe's touch: under T_h
    end = next(e for e in events if e["kind"] == "end_detected")
    assert end["t"] > leaves and end["probed"] is True
    assert not [e for e in events if e.get("during") == "recovery"]
    assert "recovered" in kinds


def test_without_a_hand_the_probe_winds_the_release_back_and_the_end_follows(robot):
    """The hand gone before the management's ramp is over: the probe winds the whole release back at probe_speed,
    feels nothing, and the end is declared when it is wound back (released length / probe speed after it began)."""
    events, _ = probe_run(robot, 2.0)
    start = next(e for e in events if e["kind"] == "probe_started")
    end = next(e for e in events if e["kind"] == "end_detected")
    assert "hand_felt" not in [e["kind"] for e in events]
    assert end["t"] - start["t"] == pytest.approx(start["released_m"][0] / 0.01, abs=0.1)
    assert end["probed"] is True and "recovered" in [e["kind"] for e in events]


def test_a_released_cable_the_pose_needs_takes_the_weight_back_slowly_and_is_no_hand(robot):
    """Released at a pose that needs it, the cable stays taut over its desired tension (2.5 N) and takes the
    platform's weight back as it is wound (90 N/m, 2 N over its 20-odd mm): over probe_threshold from the start, and
    rising, but never by 2 N within 0.5 s. No hand is felt and the end follows the wind-back; a hand on it, as
    above, is still felt."""
    events, _ = probe_run(robot, 2.0, needed=True)
    assert "probe_started" in [e["kind"] for e in events] and "hand_felt" not in [e["kind"] for e in events]
    assert next(e for e in events if e["kind"] == "end_detected")["probed"] is True
    events, _ = probe_run(robot, 15.0, needed=True)
    assert "hand_felt" in [e["kind"] for e in events]
    assert next(e for e in events if e["kind"] == "end_detected")["t"] > 15.0


# -- a second person: the others' expected errors (safety.others) ------------------------------------------------


def test_a_press_outside_a_managed_collision_joins_it_once_the_ramp_is_over(robot):
    """Cable 6 pressed 1-3 s and managed; its locked drum holds it up to 4 N over its lowered bound, the others
    settled (a physical rig). At 6.5 s (the ramp over at 6 s, the end not before 7 s) cable 3 is pressed: the
    others carry what a press response gives. Detected within others_hold + the window, named 3, both managed. The
    same press during the ramp (at 2.5 s) is not looked for then, and one without a hand raises nothing."""
    geo, _ = pose_geometry(robot, 4)
    second = press_response(geo.w, robot.stiffness, RIG_LENGTH)[:, 2] * 0.01       # 10 mm more path on cable 3

    def run(t_second: float | None) -> list[dict]:
        def press(t: float, _sup):
            return second if t_second is not None and t_second <= t < t_second + 1.5 else 0.0
        return locked_drum_rig(robot, 12000, press, while_locked=True).events

    assert second[2] > 8.0
    quiet = run(None)
    assert [e["kind"] for e in quiet].count("detected") == 1 and quiet[-1]["kind"] == "recovered"
    assert next(e["cable"] for e in quiet if e["kind"] == "identified") == 6
    events = run(6.5)
    joined = [e for e in events if e["kind"] == "detected" and e["during"] == "another cable's management"]
    assert len(joined) == 1 and joined[0]["cable"] == 3 and 6.5 < joined[0]["t"] <= 6.5 + 0.1 + 0.02 + 1e-3
    started = {e["cable"] for e in events if e["kind"] == "strategy_started"}
    assert started == {3, 6}
    early = run(2.5)
    assert not [e for e in early if e["kind"] == "detected" and e["during"] == "another cable's management"]


def bent_rig(robot, bend_until: float | None, ticks: int = 14000, closure: bool = True) -> list[dict]:
    """A Strategy 1 collision on cable 6 (a press of 8 N from 1 s to 3 s, then its locked drum holding it at 5 N, as
    locked_drum_rig) whose lengths the machine is given: every cable's path closes on the straight line but cable
    6's, bent 4 mm more than before the detection from 1 s until `bend_until` (None: never), a light hand resting on
    it that loads neither it nor the platform enough for |f_eq|; `closure`: safety.end_closure. The events."""
    rng = np.random.default_rng(9)
    geo, p = pose_geometry(robot, 4)
    lever = geo.anchors - p
    hit = consistent_dtau(geo.u, 5, bent(geo.u[5], rng, 10), 8.0)
    sup = CollisionSupervisor(machine_config(end_closure=closure, closure_threshold=0.0025, strategy="1"),
                              robot.tau_min, robot.tau_max, 1000.0)
    tau_d, length = np.full(8, 20.0), np.full(8, RIG_LENGTH)
    for k in range(ticks):
        t = k * 1e-3
        desired = tau_d.copy()
        desired[5] = min(20.0, float(sup.action.tau_max[5]))
        tension = desired.copy()
        if 1.0 <= t < 3.0:
            tension += hit
        elif t >= 3.0:
            tension += settled(geo.w, robot.stiffness / RIG_LENGTH, 5, max(5.0 - desired[5], 0.0))
        path = length.copy()
        if t >= 1.0 and (bend_until is None or t < bend_until):
            path[5] += 4e-3
        l_u = path / (1.0 + tension / robot.stiffness)          # the drums (encoders) against the true tensions
        sup.step(SafetyInputs(t, tension + rng.normal(0.0, 0.6, 8), desired, geo.u, geo.w, lever, l_u,
                              robot.stiffness, robot.drum_radius, length=length))
    return sup.events


def test_the_end_waits_while_a_managed_cable_s_length_does_not_close(robot):
    """safety.end_closure: |f_eq| is quiet from 3 s and the ramp is over at 6.1 s, so the end would come at 7.1 s;
    with a bend of 4 mm on the managed cable it waits (hand_felt by its length, checked again every end_hold) until
    a check finds the bend gone; with no bend after the press at 7.1 s; with the bend for ever, never (and at 7.1 s
    with end_closure off)."""
    def end_of(events):
        return next(e["t"] for e in events if e["kind"] == "end_detected")

    closed = bent_rig(robot, bend_until=3.0)
    assert end_of(closed) == pytest.approx(7.1, abs=0.02)
    assert not [e for e in closed if e["kind"] == "hand_felt"]
    held = bent_rig(robot, bend_until=10.0)
    felt = [e for e in held if e["kind"] == "hand_felt"]
    assert felt and felt[0]["by"] == "length" and felt[0]["cable"] == 6
    assert felt[0]["t"] == pytest.approx(7.1, abs=0.02) and felt[0]["path_excess_mm"] == pytest.approx(4.0, abs=0.3)
    assert 10.0 <= end_of(held) < 10.0 + 1.0 + 0.02       # at the first check (every end_hold) that finds it gone
    never = bent_rig(robot, bend_until=None)
    assert "end_detected" not in [e["kind"] for e in never]
    assert end_of(bent_rig(robot, bend_until=None, ticks=7500, closure=False)) == pytest.approx(7.1, abs=0.02)


def test_of_two_twins_the_one_that_rose_first_is_managed_alone(robot):
    """A synthetic press on cable 2 whose twin (6) follows 30 ms later and rises higher (1.05 times: the twin of a
    slow press): with twin_lead 15 ms the machine manages cable 2 alone and says why (a lead of 22 ms: both still
    rising at detection, a quarter of each one's level is passed 0.75 x 30 ms apart); without it, the pair rule
    manages both; a lag of 5 ms is under 15: the pair rule as without it. A twin rising to 12 N is the larger at
    detection (about 1.27 times): the first riser overrides it with twin_lead_within 1.5, not with 1.2."""
    geo, p = pose_geometry(robot, 4)
    lever = geo.anchors - p
    resp = press_response(geo.w, robot.stiffness, geo.length)[:, 1]

    def press(lag: float, twin_level: float = 8.4):
        def dtau(t: float) -> np.ndarray:
            out = 8.0 * np.clip((t - 1.0) / 0.4, 0.0, 1.0) * resp / resp[1]
            out[5] = twin_level * np.clip((t - 1.0 - lag) / 0.4, 0.0, 1.0)
            return out
        return dtau

    def managed(twin_lead: float, lag: float, within: float = 1.2, twin_level: float = 8.4) \
            -> tuple[list[int], list[dict]]:
        sup = CollisionSupervisor(machine_config(both_within=1.1, identifier="largest", twin_lead=twin_lead,
                                                 twin_lead_within=within, identify_delay=0.0),
                                  robot.tau_min, robot.tau_max, 1000.0)
        drive(sup, robot, geo, lever, press(lag, twin_level), 2000)
        started = [e["cable"] for e in sup.events if e["kind"] == "strategy_started"]
        return started, sup.events

    cables, events = managed(0.015, 0.03)
    assert cables == [2]
    (ident,) = [e for e in events if e["kind"] == "identified"]
    assert ident["identifier"] == "twin_lead" and "before its twin" in ident["detail"]
    assert 19 <= float(ident["detail"].split("rose ")[1].split(" ms")[0]) <= 26
    assert sorted(managed(0.0, 0.03)[0]) == [2, 6]
    assert sorted(managed(0.015, 0.005)[0]) == [2, 6]
    for within, cables_then, by in ((1.5, [2], "twin_lead"), (1.2, [6], "largest")):
        cables, events = managed(0.015, 0.03, within, twin_level=12.0)
        (ident,) = [e for e in events if e["kind"] == "identified"]
        assert (sorted(set(cables)), ident["identifier"]) == (cables_then, by), within
        assert 1.2 < ident["ranking"]["largest_dtau"][0][1] / ident["ranking"]["largest_dtau"][1][1] < 1.5


def test_the_docstring_s_diagram_is_the_transition_table():
    """The diagram a reader sees in the machine's docstring is the table the machine is held to, edge for edge."""
    doc = [line.strip() for line in machine_module.__doc__.splitlines()]
    drawn = [" ".join(line.split()) for line in doc if "-->" in line]
    assert drawn == [" ".join(line.split()) for line in diagram()]
    assert len(drawn) == len(TRANSITIONS) == len(set(TRANSITIONS))


def test_a_state_change_outside_the_table_is_refused(robot):
    sup = CollisionSupervisor(machine_config(), robot.tau_min, robot.tau_max, 1000.0)
    with pytest.raises(TransitionError, match="monitoring --end_detected--> recovering"):
        sup._enter(SafetyState.RECOVERING, "end_detected")
    assert sup.state == SafetyState.MONITORING and not sup.taken


def test_every_transition_of_the_table_is_walked_and_none_outside_it(robot):
    """Rigs that together take every edge: a collision to its recovery, a press joining a managed and a recovering
    collision, a recovering cable loaded again. Every edge they take is in the table (`_enter` raises otherwise),
    and every edge of the table is taken by one of them."""
    rng = np.random.default_rng(4)
    geo, p = pose_geometry(robot, 4)
    lever = geo.anchors - p
    first = consistent_dtau(geo.u, 5, bent(geo.u[5], rng, 10), 8.0)
    second = consistent_dtau(geo.u, 2, bent(geo.u[2], rng, 10), 8.0)
    in_recovery = CollisionSupervisor(machine_config(detect_in_recovery=True), robot.tau_min, robot.tau_max, 1000.0)
    drive(in_recovery, robot, geo, lever,
          lambda t: first if 1.0 <= t < 3.0 else second if 8.0 <= t < 9.5 else np.zeros(8), 18000)
    press = press_response(geo.w, robot.stiffness, RIG_LENGTH)[:, 2] * 0.01
    in_management = locked_drum_rig(robot, 12000, lambda t, _s: press if 6.5 <= t < 8.0 else 0.0, while_locked=True)
    t_end: list[float | None] = [None]

    def hand_after_the_end(t: float, sup: CollisionSupervisor):
        t_end[0] = t_end[0] or next((e["t"] for e in sup.events if e["kind"] == "end_detected"), None)
        if t_end[0] is not None and t_end[0] + 0.5 <= t:
            return settled(geo.w, robot.stiffness / RIG_LENGTH, 5, 6.0)
        return 0.0

    again = locked_drum_rig(robot, 11000, hand_after_the_end)
    taken = Counter()
    for sup in (in_recovery, in_management, again):
        taken.update(sup.taken)
    assert set(taken) == set(TRANSITIONS), {str(t) for t in set(TRANSITIONS) - set(taken)}
    joined_from = {t.source for t in taken if t.trigger == "joined"}
    assert joined_from == {SafetyState.MANAGING, SafetyState.RECOVERING}


WATCHED = {"ramp_excess": 11.0, "probe_excess": 7.0}     # every phase watched, as config/craft.yaml


def _second_press(robot, t0: float, lasting: float = 1.5, depth_m: float = 0.012):
    """extra(t, sup) for the rigs: cable 3 pressed from t0 for `lasting` s, its path `depth_m` longer (the press
    response of the rig's stiffness: what every cable then carries)."""
    geo, _ = pose_geometry(robot, 4)
    second = press_response(geo.w, robot.stiffness, RIG_LENGTH)[:, 2] * depth_m
    return lambda t, _sup: second if t0 <= t < t0 + lasting else 0.0


def _joins(events: list[dict]) -> list[dict]:
    return [e for e in events if e["kind"] == "detected" and e.get("during") == "another cable's management"]


def test_a_second_press_during_the_ramp_joins_without_restarting_the_first_s_ramp(robot):
    """Cable 6 pressed 1-3 s and managed (its ramp 1.1-6.1 s); cable 3 pressed at 3.5 s, during that ramp: detected
    within others_hold + the window, named 3, managed on a ramp of its own, and the end waits for that ramp. Not
    watching the ramp (ramp_excess None, the former rule) misses it; with no second press nothing joins."""
    press = _second_press(robot, 3.5)
    alone = locked_drum_rig(robot, 14000, **WATCHED)
    assert not _joins(alone.events) and alone.events[-1]["kind"] == "recovered"
    both = locked_drum_rig(robot, 18000, press, **WATCHED)
    (join,) = _joins(both.events)
    assert join["cable"] == 3 and 3.5 < join["t"] <= 3.5 + 0.1 + 0.02 + 1e-3
    started = [e["cable"] for e in both.events if e["kind"] == "strategy_started"]
    assert started == [6, 3]
    ends = [e["t"] for e in both.events if e["kind"] == "end_detected"]
    assert ends and ends[0] >= join["t"] + 5.0                    # after the joined cable's own ramp
    unwatched = locked_drum_rig(robot, 14000, press, ramp_excess=None, probe_excess=7.5)
    assert not _joins(unwatched.events)


def test_a_second_press_while_the_first_hand_is_still_on_joins(robot):
    """Two people at once: cable 2 pressed from 1 s to 4 s, cable 3 from 2 s (the first hand still on, the ramp
    under way), each tension pattern the rig's press response. Cable 2 is detected and managed, cable 3 joins within
    others_hold + the window of its press, and both are managed."""
    geo, p = pose_geometry(robot, 4)
    lever = geo.anchors - p
    response = press_response(geo.w, robot.stiffness, RIG_LENGTH)
    first, second = response[:, 1] * 0.01, response[:, 2] * 0.012
    sup = CollisionSupervisor(machine_config(identifier="largest", **WATCHED), robot.tau_min, robot.tau_max, 1000.0)
    drive(sup, robot, geo, lever,
          lambda t: (first if 1.0 <= t < 4.0 else 0.0) + (second if 2.0 <= t < 3.5 else 0.0), 4000)
    assert next(e["cable"] for e in sup.events if e["kind"] == "identified") == 2
    (join,) = _joins(sup.events)
    assert join["cable"] == 3 and 2.0 < join["t"] <= 2.0 + 0.1 + 0.02 + 1e-3
    assert {m.cable for m in sup.collision.managed} == {1, 2}


def test_a_joining_press_whose_twin_shows_alike_brings_both_cables(robot):
    """The two-people rig above: cable 3's press leaves cable 3 and its twin 7 over what they should carry within
    1.14 times. With join_both_within 1.5 both join (managing_both on the excess, strategy_started for each); with
    the first press's both_within (1.1) only cable 3 does."""
    geo, p = pose_geometry(robot, 4)
    lever = geo.anchors - p
    response = press_response(geo.w, robot.stiffness, RIG_LENGTH)
    first, second = response[:, 1] * 0.01, response[:, 2] * 0.012
    managed = {}
    for within in (None, 1.5):
        sup = CollisionSupervisor(machine_config(identifier="largest", both_within=1.1, join_both_within=within,
                                                 **WATCHED), robot.tau_min, robot.tau_max, 1000.0)
        drive(sup, robot, geo, lever,
              lambda t: (first if 1.0 <= t < 4.0 else 0.0) + (second if 2.0 <= t < 3.5 else 0.0), 4000)
        (join,) = _joins(sup.events)
        both = [e for e in sup.events if e["kind"] == "managing_both" and e["t"] == join["t"]]
        managed[within] = ({m.cable + 1 for m in sup.collision.managed}, both)
    assert managed[None][0] == {2, 3} and not managed[None][1]
    assert managed[1.5][0] == {2, 3, 7}
    (both,) = managed[1.5][1]
    assert both["cables"] == [3, 7] and 1.0 < both["ratio"] < 1.5


def test_with_visible_only_a_cable_no_press_can_show_on_never_joins(robot):
    """Cable 6 managed (locked_drum_rig, every phase watched). 15 N more on cable 8 alone from 3.5 s, a pattern no
    press makes: 8 is of cable 6's parity, where a press leaves under VISIBLE_SHARE of itself as excess. Without
    visible_only it joins; with it, it does not, while the physical press on cable 3 (the other parity) still does,
    as fast."""
    lone = np.zeros(8)
    lone[7] = 15.0

    def on_8(t, _sup):
        return lone if 3.5 <= t < 5.0 else 0.0

    plain = locked_drum_rig(robot, 9000, on_8, **WATCHED)
    assert _joins(plain.events)[0]["cable"] == 8
    guarded = locked_drum_rig(robot, 9000, on_8, visible_only=True, **WATCHED)
    assert not _joins(guarded.events)
    press = locked_drum_rig(robot, 9000, _second_press(robot, 3.5), visible_only=True, **WATCHED)
    unguarded = locked_drum_rig(robot, 9000, _second_press(robot, 3.5), **WATCHED)
    (join,) = _joins(press.events)
    assert join["cable"] == 3 and join["t"] == _joins(unguarded.events)[0]["t"]


def test_the_first_cable_s_ramp_goes_on_when_another_joins(robot):
    """The bound of the first managed cable tick by tick: the same with a second press joining at 3.5 s as without
    it (the rig's noise is the same stream), until the first collision's ramp is over."""
    bounds = {}
    for name, extra in (("alone", lambda t, s: 0.0), ("joined", _second_press(robot, 3.5))):
        seen = []

        def watch(t, sup, extra=extra, seen=seen):
            seen.append(float(sup.action.tau_max[5]))
            return extra(t, sup)

        locked_drum_rig(robot, 6000, watch, **WATCHED)
        bounds[name] = np.array(seen)
    np.testing.assert_allclose(bounds["joined"][1100:6000], bounds["alone"][1100:6000], atol=1e-9)


def test_a_second_press_during_a_probe_stops_it_and_joins(robot):
    """Strategy 2 on cable 6 (the probe rig); once its probe winds the release back, cable 3 is pressed: detected
    while probing (probe_excess), the probe stopped, cable 3 managed; without probe_excess it is not seen then."""
    t_probe = [None]

    def press_in_probe(t, sup):
        if t_probe[0] is None:
            t_probe[0] = next((e["t"] for e in sup.events if e["kind"] == "probe_started"), None)
        start = t_probe[0]
        return _second_press(robot, start + 0.2)(t, sup) if start is not None else 0.0

    # (this toy rig's first hand is no stiffness pattern: watched during the ramp it would join cable 4 at once)
    events, _ = probe_run(robot, 2.0, extra=press_in_probe, ramp_excess=None, probe_excess=7.5)
    (join,) = _joins(events)
    assert join["cable"] == 3 and t_probe[0] + 0.2 < join["t"] <= t_probe[0] + 0.2 + 0.1 + 0.02 + 1e-3
    stopped = [e for e in events if e["kind"] == "probe_stopped" and e["t"] == join["t"]]
    assert stopped and "a press joined" in stopped[0]["detail"]
    assert 3 in [e["cable"] for e in events if e["kind"] == "strategy_started"]
    t_probe[0] = None
    quiet, _ = probe_run(robot, 2.0, ramp_excess=None, probe_excess=7.5)
    assert not _joins(quiet)
    t_probe[0] = None
    blind, _ = probe_run(robot, 2.0, extra=press_in_probe, ramp_excess=None, probe_excess=None)
    assert not [e for e in _joins(blind) if e["t"] < t_probe[0] + 0.5]
