"""The safety functions on inputs built from the model (U and W at real poses) where the
right answer is known by construction."""

import numpy as np
import pytest

from hil.runtime.model import igem
from hil.runtime.pose import rotation
from hil.safety.classification import end_force, equivalent_force, severity
from hil.safety.detection import detect, tension_error
from hil.safety.identification import (
    composite,
    composite_pick,
    composite_ranking,
    g_values,
    gx,
    identify,
    largest,
    rise_lead,
    rise_time,
    twins,
    wrench,
    wrench_scores,
)
from hil.safety.machine import CollisionSupervisor, SafetyConfig, SafetyInputs, pair_partner
from hil.safety.management import (
    CableAction,
    next_release,
    recovery_action,
    release_floor,
    release_length,
    s_curve,
    strategy1_action,
)


def pose_geometry(robot, seed=0):
    rng = np.random.default_rng(seed)
    p = np.array([rng.uniform(1.3, 2.3), rng.uniform(1.6, 2.8), rng.uniform(0.8, 1.3)])
    return igem(robot, p, rotation(np.radians(rng.uniform(-4, 4, 3)))), p


def bent(u, rng, angle_deg=20.0):
    """A unit vector `angle_deg` away from u (the collided cable's new direction)."""
    perp = np.cross(u, rng.normal(size=3))
    perp /= np.linalg.norm(perp)
    a = np.radians(angle_deg)
    return np.cos(a) * u + np.sin(a) * perp


def consistent_dtau(u, c, u_cr, dtau_c):
    """dtau with U_r dtau = 0 (eq. 13): the others balance the collided cable's change (min norm)."""
    others = [i for i in range(8) if i != c]
    sol, *_ = np.linalg.lstsq(u[others].T, -u_cr * dtau_c, rcond=None)
    dtau = np.zeros(8)
    dtau[others], dtau[c] = sol, dtau_c
    return dtau


def test_detection_threshold():
    dtau = tension_error(np.array([10.0, 20, 30, 40, 5, 6, 7, 8]), np.array([9.0, 20, 30, 40, 5, 6, 7, 2.9]))
    assert detect(dtau, 5.0) and not detect(dtau, 5.2)
    assert not detect(np.full(8, 5.0), 5.0)          # strictly above (eq. 10)


def test_g_against_its_definition(robot):
    geo, _ = pose_geometry(robot)
    dtau = np.random.default_rng(1).normal(0, 5, 8)
    g = g_values(geo.u, dtau)
    for x in range(8):
        s = sum(geo.u[i] * dtau[i] for i in range(8) if i != x)
        assert np.isclose(g[x], np.linalg.norm(s) - abs(dtau[x]))


@pytest.mark.parametrize("c", range(8))
def test_g_vanishes_on_the_collided_cable(robot, c):
    rng = np.random.default_rng(c)
    geo, _ = pose_geometry(robot, c)
    dtau = consistent_dtau(geo.u, c, bent(geo.u[c], rng), 12.0)
    g = np.abs(g_values(geo.u, dtau))
    assert g[c] < 1e-9 and np.delete(g, c).min() > 0.05
    assert gx(geo.u, dtau)[0] == c


def test_largest_and_its_margin():
    dtau = np.array([1.0, 9.0, 2.0, 7.5, 0, 0, 0, 0])
    assert largest(dtau) == (1, 1.5)


def test_composite_ranking_is_the_two_largest_dtau_and_the_two_smallest_g_by_brute_force():
    rng = np.random.default_rng(5)
    for _ in range(200):
        u = rng.normal(size=(8, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        dtau = rng.normal(scale=4.0, size=8)
        rank = composite_ranking(u, dtau)
        g = [abs(np.linalg.norm(sum(u[j] * dtau[j] for j in range(8) if j != x)) - abs(dtau[x])) for x in range(8)]
        by_dtau = sorted(range(8), key=lambda i: -dtau[i])[:2]
        by_g = sorted(range(8), key=lambda i: g[i])[:2]
        assert [c - 1 for c, _ in rank["largest_dtau"]] == by_dtau
        assert [c - 1 for c, _ in rank["smallest_g"]] == by_g
        assert [v for _, v in rank["smallest_g"]] == pytest.approx([g[i] for i in by_g], abs=1e-4)
        pick, _ = composite(u, dtau)
        assert pick in by_dtau                                  # composite picks among the two largest dtau


def test_composite_rules(robot):
    geo, _ = pose_geometry(robot, 3)
    u = geo.u
    rng = np.random.default_rng(3)
    # One cable in the intersection: a consistent collision where that cable also rises most.
    dtau = consistent_dtau(u, 5, bent(u[5], rng, 30), 15.0)
    pick, margin = composite(u, dtau)
    assert pick == 5 and margin > 0


# dtau (N), |g| (N), the pick by the rule as written in safety.identification, its margin.
COMPOSITE_CASES = [
    # one cable in both sets: it (0 is 2nd largest dtau and 1st smallest |g|)
    ([9, 10, 1, 0, 0, 0, 0, 0], [1, 7, 2, 5, 5, 5, 5, 5], 0, 6.0),
    # the two largest dtau are the two smallest |g|: the smaller |g| of them
    ([9, 10, 1, 0, 0, 0, 0, 0], [3, 2, 6, 5, 5, 5, 5, 5], 1, 1.0),
    # no overlap: of the two largest dtau, the smaller |g| (the diagonal-pair case)
    ([0, 0, 0, 8, 0, 0, 0, 9], [1, 2, 5, 6, 5, 5, 5, 4], 7, 2.0),
    ([0, 0, 0, 9, 0, 0, 0, 8], [1, 2, 5, 3, 5, 5, 5, 4], 3, 1.0),
]


@pytest.mark.parametrize(("dtau", "g", "pick", "margin"), COMPOSITE_CASES)
def test_composite_rule_on_written_cases(dtau, g, pick, margin):
    assert composite_pick(np.array(dtau, float), np.array(g, float)) == (pick, margin)


@pytest.mark.parametrize("c", range(8))
def test_wrench_identifier_on_a_consistent_six_dof_case(robot, c):
    """All six equilibrium rows hold with cable c's force turned: the wrench criterion is 0 on c."""
    rng = np.random.default_rng(10 + c)
    geo, p = pose_geometry(robot, c)
    lever = geo.anchors - p
    w = geo.w
    tau_d = np.full(8, 20.0)
    tau_mc = 32.0
    u_cr = bent(geo.u[c], rng, 25)
    w_cr = np.concatenate((u_cr, np.cross(lever[c], u_cr)))
    others = [i for i in range(8) if i != c]
    rhs = -(w_cr * tau_mc - w[:, c] * tau_d[c])
    sol, *_ = np.linalg.lstsq(w[:, others], rhs, rcond=None)
    dtau = np.zeros(8)
    dtau[others], dtau[c] = sol, tau_mc - tau_d[c]
    scores = wrench_scores(w, lever, dtau, tau_d + dtau, tau_d)
    assert scores[c] < 1e-12 and np.delete(scores, c).min() > 1e-3
    assert wrench(w, lever, dtau, tau_d + dtau, tau_d)[0] == c
    assert identify("wrench", geo.u, w, lever, dtau, tau_d + dtau, tau_d)[0] == c
    with pytest.raises(ValueError, match="unknown identifier"):
        identify("nope", geo.u, w, lever, dtau, tau_d, tau_d)


def test_equivalent_force_and_severity(robot):
    geo, _ = pose_geometry(robot)
    dtau = np.arange(8.0)
    assert np.allclose(equivalent_force(geo.u, dtau), geo.u.T @ dtau)
    assert np.allclose(equivalent_force(geo.u, dtau, 3), geo.u.T @ dtau - geo.u[3] * 3.0)
    assert severity(10.5, 10.0) == "severe" and severity(9.9, 10.0) == "minor"


def settled(w, stiffness, c, dtau_c):
    """dtau (m,) N of a rig whose cable c carries dtau_c more than desired and whose other cables, drums held, settle
    by their stiffness (N/m): the platform moves by the dx that balances it, W_o K_o W_o^T dx = -w_c dtau_c, and
    the others change by K_o W_o^T dx (platform statics and Hooke, solved whole)."""
    others = [i for i in range(w.shape[1]) if i != c]
    wo, ko = w[:, others], stiffness[others]
    dx = np.linalg.solve((wo * ko) @ wo.T, -w[:, c] * dtau_c)
    dtau = np.zeros(w.shape[1])
    dtau[others], dtau[c] = ko * (wo.T @ dx), dtau_c
    return dtau


RIG_LENGTH = 5.0     # m: the unstretched length the synthetic rigs below give every cable (their stiffness ES / 5 m)


def slack_dtau(geo, robot, c, tau_d_c):
    """Cable c slack (tension 0, dtau_c = -tau_d_c), the platform held by the others (settled): its statics give
    U_{-c} dtau_{-c} = u_c tau_d_c."""
    return settled(geo.w, robot.stiffness / RIG_LENGTH, c, -tau_d_c)


@pytest.mark.parametrize("c", [0, 3, 7])
def test_end_force_counts_a_released_cable_s_shortfall_back(robot, c):
    """A slack collided cable at a pose that needs 8.5 N of it: eq. (17) reads the missing
    tension as an 8.5 N force on the platform, the end force as none. A loaded (bent) cable:
    both are eq. (17)."""
    rng = np.random.default_rng(20 + c)
    geo, _ = pose_geometry(robot, c)
    slack = slack_dtau(geo, robot, c, 8.5)
    assert np.linalg.norm(equivalent_force(geo.u, slack, c)) == pytest.approx(8.5, rel=1e-9)
    assert np.linalg.norm(end_force(geo.u, slack, c)) < 1e-9
    loaded = consistent_dtau(geo.u, c, bent(geo.u[c], rng, 15), 12.0)
    assert np.allclose(end_force(geo.u, loaded, c), equivalent_force(geo.u, loaded, c))
    assert np.linalg.norm(end_force(geo.u, loaded, c)) > 1.0


def test_s_curve():
    assert s_curve(-1.0, 5.0) == (1.0, 0.0) and s_curve(6.0, 5.0) == (0.0, 0.0)
    ts = np.linspace(0, 5, 501)
    s = np.array([s_curve(t, 5.0)[0] for t in ts])
    ds = np.array([s_curve(t, 5.0)[1] for t in ts])
    assert np.all(np.diff(s) <= 1e-15) and abs(ds[0]) < 1e-12 and abs(ds[-1]) < 1e-12
    assert np.allclose(np.gradient(s, ts)[1:-1], ds[1:-1], atol=2e-3)


def test_strategy_1_endpoints():
    a0, a5 = strategy1_action(0.0, 21.0, 1.0, 5.0), strategy1_action(5.0, 21.0, 1.0, 5.0)
    assert (a0.tau_max, a0.gamma_scale) == (21.0, 1.0)
    assert (a5.tau_max, a5.gamma_scale) == (1.0, 0.0)


def test_release_of_eq_19_and_its_ratchet():
    assert np.isclose(release_length(1.5, 30.0, 5.0, 20000.0), 1.5 * 30.0 * 5.0 / 20000.0)
    first = release_length(1.5, 30.0, 5.0, 20000.0)
    # Not applied yet: the target stands. Applied, still loaded: eq. (19) again on top. Relieved: stands.
    assert next_release(first, 0.5 * first, 20.0, 6.0, 1.5, 5.0, 20000.0, 0.15) == first
    assert np.isclose(next_release(first, first, 20.0, 6.0, 1.5, 5.0, 20000.0, 0.15),
                      first + release_length(1.5, 20.0, 5.0, 20000.0))
    assert next_release(first, first, 4.0, 6.0, 1.5, 5.0, 20000.0, 0.15) == first
    assert next_release(0.149, 0.149, 90.0, 6.0, 1.5, 5.0, 20000.0, 0.15) == 0.15


def test_recovery_winds_the_release_back_before_the_bounds_return():
    start = CableAction(1.0, 0.0, -0.5, 0.0)
    mid = recovery_action(1.5, start, 100.0, 3.0)
    assert abs(mid.q_offset) < 1e-12 and mid.tau_max == 1.0 and mid.gamma_scale == 0.0
    end = recovery_action(3.0, start, 100.0, 3.0)
    assert (end.tau_max, end.gamma_scale, end.q_offset) == (100.0, 1.0, 0.0)


def machine_config(**changes):
    base = dict(threshold=5.0, severe_force=10.0, end_force=5.0, end_hold=1.0, management_duration=5.0,
                release_alpha=1.5, release_speed=0.05, release_max=0.15, recovery_duration=3.0, strategy="auto",
                identifier="composite", identify_window=0.02, identify_delay=0.1, pause=True)
    base.update(changes)
    return SafetyConfig(**base)


def drive(sup, robot, geo, lever, dtau_of_t, ticks):
    """Step the machine at 1 kHz with tau_d = 20 N and tau_m = tau_d + dtau_of_t(t); the actions."""
    tau_d = np.full(8, 20.0)
    actions = []
    for k in range(ticks):
        t = k * 1e-3
        inp = SafetyInputs(t, tau_d + dtau_of_t(t), tau_d, geo.u, geo.w, lever, np.full(8, 5.0), robot.stiffness,
                           robot.drum_radius)
        actions.append(sup.step(inp))
    return actions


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


def test_release_floor_is_the_least_tension_of_the_pose_once_known():
    assert release_floor({5: 8.5}, 5, 20.0) == 8.5
    assert release_floor({2: 8.5}, 5, 20.0) == 20.0        # another cable's: not this one's
    assert release_floor({2: 8.5, 5: 9.0}, 5, 20.0) == 9.0  # two lowered: this one's
    assert release_floor({}, 5, 20.0) == 20.0               # not reported yet: the desired tension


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


def press_response(w, es, length):
    """The tensions' change (N per m) when one cable's path is lengthened with the drums held, column c for cable c:
    K (I - W^T (W K W^T)^-1 W K), K = diag(ES / l); the platform settles where W dtau = 0 (a quasi-static press)."""
    k = np.diag(es / length)
    return k - k @ w.T @ np.linalg.solve(w @ k @ w.T, w @ k)


@pytest.mark.parametrize("seed", range(5))
def test_the_twin_is_the_cable_a_press_raises_most_beside_the_pressed_one(robot, seed):
    """twins(W) from the null space's rows against the stiffness response of a press (independent: K-weighted):
    the other cable whose tension a press raises most is the twin. On CRAFT that is i +- 4; with the cables
    renumbered, the twins follow the cables (derived from the geometry, not from the numbering)."""
    geo, _ = pose_geometry(robot, seed)
    tw = twins(geo.w)
    assert list(tw) == [(i + 4) % 8 for i in range(8)]
    resp = press_response(geo.w, robot.stiffness, geo.length)
    for c in range(8):
        raised = np.delete(np.arange(8), c)[np.argmax(np.delete(resp[:, c], c))]
        assert raised == tw[c] and resp[tw[c], c] > 0.5 * resp[c, c]
    perm = np.random.default_rng(seed).permutation(8)
    renumbered = twins(geo.w[:, perm])
    assert [perm[j] for j in renumbered] == [tw[perm[i]] for i in range(8)]


def test_equivalent_and_end_force_without_several_cables(robot):
    geo, _ = pose_geometry(robot, 3)
    dtau = np.random.default_rng(3).normal(0, 5, 8)
    both = equivalent_force(geo.u, dtau, [1, 5])
    assert np.allclose(both, sum(geo.u[i] * dtau[i] for i in range(8) if i not in (1, 5)))
    assert np.allclose(equivalent_force(geo.u, dtau, [2]), equivalent_force(geo.u, dtau, 2))
    short = dtau.copy()
    short[[1, 5]] = [-4.0, 3.0]
    assert np.allclose(end_force(geo.u, short, [1, 5]), equivalent_force(geo.u, short, [1, 5]) - 4.0 * geo.u[1])


def test_pair_partner_only_for_twins_within_the_ratio(robot):
    geo, _ = pose_geometry(robot, 2)
    dtau = np.array([6.0, 0.5, 0.2, 0.1, 5.6, 0.3, 0.0, 0.4])     # 1 and 5, twins, 6.0 / 5.6 = 1.07
    assert pair_partner(dtau, geo.w, 0, 1.1) == 4 and pair_partner(dtau, geo.w, 4, 1.1) == 0
    assert pair_partner(dtau, geo.w, 0, 1.05) is None               # over the ratio
    assert pair_partner(dtau, geo.w, 0, 1.0) is None                # 1: never
    assert pair_partner(dtau, geo.w, 2, 1.1) is None                # the pick is not one of the two
    neighbours = np.array([6.0, 5.6, 0.2, 0.1, 0.5, 0.3, 0.0, 0.4])   # 1 and 2: not twins
    assert pair_partner(neighbours, geo.w, 0, 1.5) is None
    assert pair_partner(dtau, np.full_like(geo.w, np.nan), 0, 1.1) is None    # no geometry: never both (no raise)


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


def locked_drum_rig(robot, ticks: int, extra=lambda t, sup: 0.0, while_locked: bool = False) -> CollisionSupervisor:
    """Cable 6 pressed 8 N from 1 s to 3 s; from then on its locked drum holds it at 5 N however low the bound asks
    (4 N over a bound lowered to tau_min, 1 N), following the desired tension once that is higher, the others
    settled (with `while_locked`, only while its joint loop is scaled to 0: Strategy 1); noise of 0.6 N; extra(t,
    sup) N more on top ((m,) or 0). The machine after `ticks` ticks at 1 kHz with tau_d = 20 N."""
    rng = np.random.default_rng(9)
    geo, p = pose_geometry(robot, 4)
    lever = geo.anchors - p
    hit = consistent_dtau(geo.u, 5, bent(geo.u[5], rng, 10), 8.0)
    sup = CollisionSupervisor(machine_config(), robot.tau_min, robot.tau_max, 1000.0)
    tau_d = np.full(8, 20.0)
    for k in range(ticks):
        t = k * 1e-3
        desired = tau_d.copy()
        desired[5] = min(20.0, float(sup.action.tau_max[5]))
        tau_m = desired + rng.normal(0.0, 0.6, 8)
        if 1.0 <= t < 3.0:
            tau_m += hit
        elif t >= 3.0 and (not while_locked or sup.action.gamma_c_scale[5] == 0.0):
            tau_m += settled(geo.w, robot.stiffness / RIG_LENGTH, 5, max(5.0 - desired[5], 0.0))
        tau_m += extra(t, sup)
        sup.step(SafetyInputs(t, tau_m, desired, geo.u, geo.w, lever, np.full(8, RIG_LENGTH), robot.stiffness,
                              robot.drum_radius))
    return sup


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


def probe_run(robot, leaves: float, needed: bool = False,
              **config) -> tuple[list[dict], list[tuple[float, float, float]]]:
    """Strategy 2 on cable 6 against a toy of its physics: the cable carries its desired tension plus
    K_PROBE N/m of every metre of it the hand's bend takes up past its release (a 12 mm bend: 36 N at no release),
    none below 0; the other cables balance its load (eq. 13); noise 0.3 N. The hand is on from 1 s to `leaves`.
    Without the hand the cable hangs slack once released, or (`needed`: a pose that needs it) stays taut, 2.5 N over
    its desired tension and 90 N/m more of every metre wound back (the platform's weight taken back, slowly).
    The events, and (t, released m, the load the hand made) at every tick the hand was on."""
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
        tau_m += rng.normal(0.0, 0.3, 8)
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


def _energy_minimum(w, k, sources, dtau_sources, drum_error, e):
    """The same rig solved independently: the platform displacement dx minimising the taut cables' elastic energy
    sum k_i (w_i . dx + drum_error_i)^2 / 2 less the work of the sources' and the model error's wrench, by scipy;
    the taut cables' tension errors at that dx (Hooke: -k (w_i . dx + drum_error_i))."""
    from scipy.optimize import minimize

    o = ~sources
    load = w[:, sources] @ dtau_sources - e

    def energy(dx):
        stretch = w[:, o].T @ dx + drum_error[o]
        return 0.5 * float(np.sum(k[o] * stretch**2)) - float(load @ dx)

    dx = minimize(energy, np.zeros(6), method="BFGS", options={"gtol": 1e-10}).x
    out = np.full(len(k), np.nan)
    out[o] = -k[o] * (w[:, o].T @ dx + drum_error[o])
    return out


@pytest.mark.parametrize("seed", [0, 3, 6])
def test_the_others_expected_errors_are_the_rig_s_energy_minimum(robot, seed):
    """safety.others.expected_errors against the platform's elastic energy minimised by scipy: one managed cable with
    any tension error, a slack one, drum errors of a millimetre and a model error wrench."""
    from safety.others import expected_errors

    rng = np.random.default_rng(seed)
    geo, _ = pose_geometry(robot, seed)
    k = robot.stiffness / geo.length
    sources = np.zeros(8, bool)
    sources[[seed % 8, (seed + 3) % 8]] = True
    dtau = np.zeros(8)
    dtau[sources] = rng.uniform(-20, 10, 2)
    drum = rng.normal(0, 1e-3, 8)
    e = rng.normal(0, 2, 6)
    got = expected_errors(geo.w, k, dtau, sources, e, drum)
    want = _energy_minimum(geo.w, k, sources, dtau[sources], drum, e)
    assert np.all(np.isnan(got[sources]))
    np.testing.assert_allclose(got[~sources], want[~sources], atol=1e-3 * np.abs(want[~sources]).max())
    balance = geo.w[:, ~sources] @ got[~sources] + geo.w[:, sources] @ dtau[sources]
    np.testing.assert_allclose(balance, e, atol=1e-6 * np.abs(e).max() + 1e-9)     # the platform balanced


def test_a_press_on_an_outside_cable_shows_over_the_expected_errors_and_a_release_does_not(robot):
    """With cable 1 paid out 20 mm, the rig solved whole by the press response: the others carry what expected_errors
    predicts from cable 1's tension. A 15 mm press on cable 4 on top leaves cable 4 and its twin 8 over it, alike, by
    more than anyone else.
    CRAFT's null space is two patterns, one on the odd cables and one on the even: with odd cable 1 taken as it is,
    what remains of it lies on the even cables, and a press on an odd one (3) is explained by cable 1's tension
    (under 0.1 N of excess): these sensors cannot tell it then."""
    from safety.others import expected_errors

    geo, _ = pose_geometry(robot, 2)
    k = robot.stiffness / geo.length
    r = press_response(geo.w, robot.stiffness, geo.length)
    sources = np.zeros(8, bool)
    sources[0] = True

    def excess(path: np.ndarray) -> np.ndarray:
        dtau = r @ path
        return dtau - expected_errors(geo.w, k, dtau, sources, np.zeros(6), np.zeros(8))

    release = np.zeros(8)
    release[0] = -0.02
    assert np.nanmax(np.abs(excess(release))) < 1e-6
    even, odd = release.copy(), release.copy()
    even[3], odd[2] = 0.015, 0.015
    top = np.argsort(np.nan_to_num(excess(even), nan=-np.inf))[::-1][:2]
    assert sorted(top) == [3, 7] and excess(even)[3] > 5.0 and abs(excess(even)[7] / excess(even)[3] - 1) < 0.1
    assert np.nanmax(np.abs(excess(odd))) < 0.1 and (r @ odd)[2] > 20.0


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


@pytest.mark.parametrize("seed", range(3))
def test_a_bend_is_read_whatever_the_pose_error_and_a_slack_cable_is_left_out(robot, seed):
    """safety.closure.path_excess on synthetic residuals: a pose error (any twist, W^T dx) and the model's own
    calibration errors (in e0) read no bend; 6 mm more path on one cable reads 6 mm, to first order exactly; with
    another cable slack (its residual garbage) the bend is still read from the seven taut ones; a slack cable's own
    bend is not read (NaN)."""
    from hil.safety.closure import path_excess

    geo, _ = pose_geometry(robot, seed)
    rng = np.random.default_rng(seed)
    calibration = rng.normal(0.0, 2e-3, 8)
    e0 = geo.w.T @ rng.normal(0.0, 3e-3, 6) + calibration
    pose_error = geo.w.T @ rng.normal(0.0, 5e-3, 6)
    taut = np.ones(8, bool)
    assert abs(path_excess(geo.w, pose_error + calibration, e0, taut, 2)) < 1e-12
    bend = np.zeros(8)
    bend[2] = 6e-3
    e = pose_error + calibration + bend
    assert path_excess(geo.w, e, e0, taut, 2) == pytest.approx(6e-3, rel=1e-9)
    assert path_excess(geo.w, e, e0, taut, 6) == pytest.approx(6e-3, rel=0.3)       # the twin reads it nearly alike
    e[5] += 0.05                                                                      # cable 6 slack: garbage
    taut[5] = False
    assert path_excess(geo.w, e, e0, taut, 2) == pytest.approx(6e-3, rel=1e-9)
    assert np.isnan(path_excess(geo.w, e, e0, taut, 5))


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


def test_the_rise_time_is_where_a_ramp_passes_a_quarter_of_its_last_value():
    """A ramp x[199 + i] = i / 100 (i = 1..100), then held at 1: with no smoothing the last sample under a quarter of
    its end is 223 (0.24); with a trailing mean of 10 samples, indexed by each window's first sample, the last window
    under it starts at 219 (its mean (j - 199 + 4.5) / 100 < 0.25); a step, the sample before the step."""
    x = np.concatenate((np.zeros(200), np.linspace(0.0, 1.0, 101)[1:], np.ones(100)))
    assert rise_time(x, 1) == 223
    assert rise_time(x, 10) == 219
    step = np.concatenate((np.zeros(150), np.ones(150)))
    assert rise_time(step, 1) == 149


@pytest.mark.parametrize("shift", [-40, -15, 0, 15, 40])
def test_the_lead_of_one_rise_over_another_is_their_shift_in_ticks(shift):
    """Two cables' dtau rising alike, cable 2's `shift` ticks after cable 6's (negative: before), over a noisy base:
    rise_lead(2, 6) is the shift within 2 ticks, whatever the two rises' sizes (6 rises to 0.7 of 2); None on a
    history shorter than the window and its base."""
    rng = np.random.default_rng(3)
    n, m = 400, 8
    t = np.arange(n)
    ramp = np.clip((t - 250) / 100.0, 0.0, 1.0)
    hist = rng.normal(0.0, 0.05, (n, m))
    hist[:, 1] += 8.0 * np.clip((t - 250 - shift) / 100.0, 0.0, 1.0) if shift else 8.0 * ramp
    hist[:, 5] += 5.6 * ramp
    assert abs(rise_lead(hist, 1, 5, 1000.0) - shift) <= 2
    assert abs(rise_lead(hist, 5, 1, 1000.0) + shift) <= 2
    assert rise_lead(hist[-300:], 1, 5, 1000.0) is None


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
