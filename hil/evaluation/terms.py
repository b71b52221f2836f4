"""The evaluation's vocabulary, one meaning each: collision windows, relief, true severity, wrapped angles.

A collision's window runs from its onset to its true end + MATCH_GRACE_S (s): a detection in it belongs
to the collision, any other is a false alarm, and collision-free time is the run minus its windows.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hil.runtime.pose import wrapped

MATCH_GRACE_S = 3.0            # s: a detection this long after a collision's true end still belongs to it
RELIEF_FORCE_N = 5.0           # N: contact force under which the person counts as relieved
TRUE_SEVERE_CONTACT_N = 5.0    # N: peak contact force from which a press is severe by the plant's truth
PRESSED_FORCE_N = 5.0          # N: a press whose peak contact force reaches this counts in the relief figures
TOUCH_FORCE_N = 0.2            # N: a true contact force over this is the hand on the cable (the plant's truth)
TENSION_AFTER_S = 5.0          # s after detection: the collided cable's tension then (Fig. 9 against Fig. 11)

Window = tuple[float, float]


def collision_window(t_onset: float, t_end_true: float) -> Window:
    """(start, end) in s of the window a detection must fall in to belong to this collision."""
    return (t_onset, t_end_true + MATCH_GRACE_S)


def windows_of(collisions: Sequence[dict]) -> list[Window]:
    """The windows of summary.json collision records (`t_onset`, `t_end_true`)."""
    return [collision_window(c["t_onset"], c["t_end_true"]) for c in collisions]


def in_any_window(t: float, windows: Sequence[Window]) -> bool:
    """True if time t (s) falls in one of the windows (ends included)."""
    return any(a <= t <= b for a, b in windows)


def wrapped_difference(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a - b for angles (rad), wrapped into (-pi, pi]; any shape."""
    return wrapped(np.asarray(a) - np.asarray(b))
