"""A press on a cable outside the collision being handled: the tension errors the other cables should show, given
what the managed (and slack) cables carry, and how far each one is over that.

While a collision is managed, the desired tensions are not what the cables carry: a released cable hangs slack, a
locked drum holds its cable over its lowered bound, and the platform settles on the others. Quasi-statically the
taut cables still obey their stiffness K = ES / l and the platform its balance, so with the drums where the
controller put them (their error known from the encoders) the others' tension errors follow from the sources' (the
managed cables and any slack one, whose tensions are taken as measured, whatever a hand does to them):

    dtau_o = K_o (W_o^T dx - dl_o),   W_o dtau_o + W_s dtau_s = e

(dx the platform's small displacement, dl_o the drums' error in unstretched length, e the model's own error wrench,
measured before the collision). What the others carry beyond that is a press of their own (docs/safety.md,
"A second person"). With the two cables of a twin pair managed, six cables remain and W_o K_o W_o^T is nearly
singular along the pair's direction: its pseudo-inverse (RCOND) leaves that direction out.
"""

from __future__ import annotations

import numpy as np

RCOND = 1e-3      # relative singular value under which a direction of W_o K_o W_o^T is left out


def expected_errors(w: np.ndarray, stiffness: np.ndarray, dtau: np.ndarray, sources: np.ndarray, e: np.ndarray,
                    drum_error: np.ndarray, pinv: np.ndarray | None = None) -> np.ndarray:
    """The tension errors (m,) N the cables outside `sources` should show; NaN on the sources.

    w (6, m) the wrench matrix at the desired pose; stiffness (m,) N/m, ES / l; dtau (m,) N measured minus desired;
    sources (m,) bool, the cables whose tension is taken as measured; e (6,) the model's error wrench (N, N m);
    drum_error (m,) m, each drum's unstretched length over the controller's; pinv: outside_pinv(w, stiffness,
    sources) if already computed."""
    o = ~sources
    wo, ko = w[:, o], stiffness[o]
    if pinv is None:
        pinv = outside_pinv(w, stiffness, sources)
    kdl = ko * drum_error[o]
    rhs = e - w[:, sources] @ dtau[sources] + wo @ kdl
    out = np.full(len(dtau), np.nan)
    out[o] = ko * (wo.T @ (pinv @ rhs)) - kdl
    return out


def outside_pinv(w: np.ndarray, stiffness: np.ndarray, sources: np.ndarray) -> np.ndarray:
    """(6, 6): the pseudo-inverse of W_o K_o W_o^T over the cables outside `sources` (see expected_errors)."""
    o = ~sources
    wo = w[:, o]
    return np.linalg.pinv((wo * stiffness[o]) @ wo.T, rcond=RCOND)




VISIBLE_SHARE = 0.5   # a cable is visible where a press on it leaves over this share of its own tension rise as excess


def visibility(w: np.ndarray, stiffness: np.ndarray, sources: np.ndarray) -> np.ndarray:
    """(m,) the share of a press's own tension rise that it leaves as excess (the most over expected_errors, on any
    cable), per cable outside `sources`; NaN on the sources. w (6, m) the wrench matrix at the pose, stiffness (m,)
    N/m (ES / l), sources (m,) bool the cables taken as measured.

    The press is quasi-static with the drums held: the tensions change by K (I - W^T (W K W^T)^-1 W K) times the
    extra path. The others' tensions are the sources' plus what the platform's balance leaves free (the null space of
    W_o): a press shows only where that null space moves its cable's tension; elsewhere it goes into moving the
    platform, which the others then hold exactly, and no detector on these tensions and encoders sees it. For CRAFT
    (two null-space patterns, nearly on the odd and on the even cables), one managed cable leaves about 1 on the other
    parity and 0.03 (0.16 at most) on its own; a twin pair the same (its six others nearly keep the other parity's
    pattern, the direction RCOND leaves out). A share over VISIBLE_SHARE is visible."""
    o = ~sources
    out = np.full(w.shape[1], np.nan)
    if not o.any():                     # every cable a source (all slack, say): none to show a press
        return out
    k = np.diag(stiffness)
    response = k - k @ w.T @ np.linalg.solve(w @ k @ w.T, w @ k)       # (m, m): column j, a unit press on cable j
    # expected_errors for every column at once (no model error, no drum error): linear in the sources' errors
    expected = stiffness[o, None] * (w[:, o].T @ (outside_pinv(w, stiffness, sources) @ (-w[:, sources]
                                                                                            @ response[sources])))
    excess = response[o] - expected                                     # (|o|, m): on the cables outside
    out[o] = excess[:, o].max(axis=0) / np.diag(response)[o]
    return out
