"""Collision cases shared by the end-to-end tests and tools/safety_report.py."""

from __future__ import annotations

from hil.scenario import Collision, Scenario

# Two trajectory times per cable where the pose stays feasible with the cable at tau_min
# (hil check-trajectory), cable 3 excepted: it never is, and its cases exercise the
# infeasible path (BRIEF, point 4).
MINOR_TIMES = {1: (20.0, 40.0), 2: (15.0, 25.0), 3: (6.0, 33.0), 4: (28.0, 44.0),
               5: (5.0, 52.0), 6: (5.0, 52.0), 7: (5.0, 20.0), 8: (5.0, 20.0)}


def minor_case(cable: int, start: float, seed: int = 0) -> Scenario:
    """A 10 cm press held 4 s, then let go; the run lasts until well after the recovery."""
    col = Collision(cable=cable, start=start, position=0.5, depth=0.10, ramp=0.5, hold=4.0, release=0.5)
    return Scenario(name=f"minor-c{cable}-t{start:g}", seed=seed, duration=start + 12.0, collisions=[col])
