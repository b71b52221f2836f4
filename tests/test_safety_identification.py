"""hil.safety.identification: the identifiers, the twins and the rise times, on cases built from the model."""


import numpy as np
import pytest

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
from hil.safety.machine import pair_partner
from tests.safety_rigs import (
    bent,
    consistent_dtau,
    pose_geometry,
    press_response,
)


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
