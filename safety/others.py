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

