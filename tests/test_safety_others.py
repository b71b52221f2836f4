"""hil.safety.others: what the cables outside a collision should carry, against an energy minimum."""


import numpy as np
import pytest

from tests.safety_rigs import (
    pose_geometry,
    press_response,
)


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



@pytest.mark.parametrize("seed", [1, 4, 7])
def test_a_cable_s_visibility_is_the_share_of_its_press_left_as_excess_and_split_by_parity_on_craft(robot, seed):
    """safety.others.visibility against a press solved by brute force: the platform's elastic energy minimised by
    scipy with the cable's path lengthened 15 mm and the sources held at the tensions that press gives them; the
    excess over expected_errors, on the most-over cable, per mm of the press's own tension rise. On CRAFT, with one
    cable or a twin pair managed: the other parity visible (share near 1), their own parity not (under VISIBLE_SHARE);
    with none managed, all visible. (The six cables a twin pair leaves hold the other parity's pattern nearly: their
    W_o K_o W_o^T is nearly singular, and the pseudo-inverse leaves that direction out.)"""
    from scipy.optimize import minimize

    from safety.identification import twins
    from safety.others import VISIBLE_SHARE, expected_errors, visibility

    geo, _ = pose_geometry(robot, seed)
    k = robot.stiffness / geo.length
    pair = twins(geo.w)

    def brute_share(sources: np.ndarray, j: int) -> float:
        path = np.zeros(8)
        path[j] = 0.015

        def energy(dx):                       # every cable elastic, the platform free: a quasi-static press
            return 0.5 * float(np.sum(k * (path + geo.w.T @ dx) ** 2))

        dx = minimize(energy, np.zeros(6), method="BFGS", options={"gtol": 1e-12}).x
        dtau = k * (path + geo.w.T @ dx)
        excess = dtau - expected_errors(geo.w, k, dtau, sources, np.zeros(6), np.zeros(8))
        return float(np.nanmax(excess) / dtau[j])

    for managed in [(), (seed % 8,), ((seed + 1) % 8,), (seed % 8, int(pair[seed % 8]))]:
        sources = np.zeros(8, bool)
        sources[list(managed)] = True
        share = visibility(geo.w, k, sources)
        assert np.all(np.isnan(share[sources]))
        for j in np.flatnonzero(~sources):
            np.testing.assert_allclose(share[j], brute_share(sources, j), atol=2e-3)
        seen = share[~sources] > VISIBLE_SHARE
        if not managed:
            assert seen.all()
        else:
            assert list(seen) == [(j - managed[0]) % 2 == 1 for j in np.flatnonzero(~sources)], share


def test_visibility_with_every_cable_a_source_or_all_but_one_is_nan_or_a_share_never_an_error(robot):
    """Every cable slack (a stalled plant: all under slack_tension) leaves no cable to show a press: all NaN, no
    error (a real-time run raised here); all but one a source: that one's share is finite."""
    from safety.others import visibility

    geo, _ = pose_geometry(robot, 2)
    k = robot.stiffness / geo.length
    assert np.isnan(visibility(geo.w, k, np.ones(8, bool))).all()
    sources = np.ones(8, bool)
    sources[4] = False
    share = visibility(geo.w, k, sources)
    assert np.isnan(share[sources]).all() and np.isfinite(share[4])
