"""Compiled sensor checks of a whole tick (the supervisor endpoint's 1 kHz case): every value of one sensor kind
checked, and kept only if none is rejected; the same tests as endpoints.check_encoder and check_tension make cable
by cable (held to them by tests/test_faults.py)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def encoders_kept(values, latest, stamps, now, min_dt, speed_max, slack) -> bool:
    """values (m,) rad, the tick's encoder angles: True, with latest (m,) <- values and stamps (m,) <- now, if no
    step from the latest accepted angle is faster than speed_max rad/s over the time since its stamp (at least
    min_dt s), plus slack rad (no latest angle: any step); False, with nothing changed, otherwise."""
    for i in range(values.shape[0]):
        since = now - stamps[i]
        if abs(values[i] - latest[i]) > speed_max * (since if since > min_dt else min_dt) + slack \
                and math.isfinite(latest[i]):
            return False
    for i in range(values.shape[0]):
        latest[i], stamps[i] = values[i], now
    return True


@njit(cache=True)
def tensions_kept(values, last, same, lo, hi, frozen, latest, stamps, now) -> bool:
    """values (m,) N, the tick's tensions: True, with same (m,) int64 <- same + 1 where a value equals last (m,) (0
    elsewhere), last <- values, latest (m,) <- values and stamps (m,) <- now, if every value is within [lo, hi]
    and none has stood for `frozen` frames; False, with nothing changed, otherwise."""
    for i in range(values.shape[0]):
        n = same[i] + 1 if values[i] == last[i] else 0
        if not lo <= values[i] <= hi or n >= frozen:
            return False
    for i in range(values.shape[0]):
        same[i] = same[i] + 1 if values[i] == last[i] else 0
        last[i] = latest[i] = values[i]
        stamps[i] = now
    return True


def warm() -> None:
    """Each kernel called once on the endpoint's argument types (compiled or loaded from numba's cache here)."""
    f8 = np.zeros(1)
    encoders_kept(f8, f8.copy(), f8.copy(), 0.0, 1e-3, 60.0, 1e-4)
    tensions_kept(f8, f8.copy(), np.zeros(1, np.int64), -10.0, 500.0, 50, f8.copy(), f8.copy(), 0.0)
