"""What a run looks like in Rerun: entity paths, cable colours and states, the blueprint it opens on.

Entity paths, cables numbered 1..m:
  world/frame, world/pulleys, world/cables/cable_i (coloured by state), world/platform
  (the plant's true pose), world/platform_desired, world/platform_measured (forward kinematics of the
  encoders), world/hand (the plant's ground truth);
  signals/dtau/cable_i and signals/dtau/threshold, signals/g/cable_i, signals/f_eq/{value,
  end_level, severe_level}, signals/tension/{measured,desired}/cable_i, signals/tau_max/
  cable_i, signals/corrector/cable_i, signals/motor_torque/cable_i; collided/{measured,
  desired, tau_max, corrector, contact_force} (the cable being handled, NaN otherwise);
  safety/state, timing/tick_us, timing/deadline_miss, tracking/position_error_mm (true - desired),
  tracking/measured_error_mm (measured - desired), truth/contact_force; events/<kind> (TextLog, one entity per
  kind of event).
Timelines: sim_time (every run), wall_time (real-time runs).
"""

from __future__ import annotations

import numpy as np
import rerun.blueprint as rrb

from hil.palette import HIGHLIGHT_RGB, RELEASED_RGB, SLACK_RGB

# The 3D view's cable states, in the order of cable_states' codes; "normal" is drawn in the cable's own colour
CABLE_COLOURS = {"normal": None, "collided": HIGHLIGHT_RGB, "released": RELEASED_RGB, "slack": SLACK_RGB}
SLACK_N = 0.5
EVENT_LEVELS = {"detected": "WARN", "protective_stop": "WARN", "fault": "ERROR", "infeasible": "WARN",
                "escalated": "WARN", "unrelieved": "WARN", "hand_felt": "WARN"}


def blueprint() -> rrb.Blueprint:
    """The layout a run opens on: the robot in 3D, dtau with its threshold, the collided cable
    in detail and the events; the other signals in tabs."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(origin="world", name="CRAFT (3D; platform and hand: plant truth)"),
                rrb.TextLogView(origin="events", name="events"),
                row_shares=[3, 1]),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="signals/dtau", name="dtau per cable, with T_h"),
                rrb.TimeSeriesView(origin="collided", name="collided cable"),
                rrb.Tabs(
                    rrb.TimeSeriesView(origin="signals/g", name="|g(x)|"),
                    rrb.TimeSeriesView(origin="signals/f_eq", name="|f_eq|"),
                    rrb.TimeSeriesView(origin="signals/tension", name="tensions"),
                    rrb.TimeSeriesView(origin="signals/corrector", name="joint corrector"),
                    rrb.TimeSeriesView(origin="signals/motor_torque", name="motor torques"),
                    rrb.TimeSeriesView(origin="timing", name="timing"),
                    rrb.TimeSeriesView(origin="tracking", name="tracking"),
                ),
                row_shares=[2, 2, 2]),
            column_shares=[1, 1]),
        rrb.TimePanel(state="collapsed", timeline="sim_time"), collapse_panels=False)


def cable_states(rec_slice: dict[str, np.ndarray]) -> np.ndarray:
    """Each cable's state per tick ((n, m), as tau_m): 0 normal, 1 collided and identified, 2 released, 3 slack."""
    state = np.zeros(rec_slice["tau_m"].shape, int)
    collided = rec_slice["collided"].astype(int)
    rows = np.flatnonzero(collided > 0)
    state[rows, collided[rows] - 1] = 1
    state[rec_slice["q_offset"] < -1e-6] = 2
    state[rec_slice["tau_m"] < SLACK_N] = 3
    return state
