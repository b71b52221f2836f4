"""One drum moved slowly on its own, for bring-up (`hil jog`): the action that pays a cable out (or winds it in) by
a length at a speed, with the trajectory held at its start, stopping early at a tension limit.

The offset is the drum-angle offset of Strategy 2's release (hil.safety.action.Action.q_offset, rad, negative: paid
out), so the joint loop tracks it as it tracks a release; the collision pipeline is off meanwhile (the jog's own
tension change is not a person), the supervisor's other checks stay on.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from hil.safety.action import Action


@dataclass
class Jog:
    """cable 0-based; length_m > 0 pays out, < 0 winds in; speed_m_s > 0; the cable's measured tension kept within
    [tension_min, tension_max] N (past one, the drum stops where it is: `stopped` says why)."""

    cable: int
    length_m: float
    speed_m_s: float
    tension_min: float
    tension_max: float
    filter_s: float = 0.02              # s: the tension is low-passed over this before it is held to the limits
    offset: float = 0.0                 # rad, the drum offset applied
    stopped: str | None = None
    t_stopped: float | None = None
    tension: float | None = None        # N, the filtered tension

    def action(self, base: Action, t: float, tension: float, drum_radius: float, dt: float) -> Action:
        """The action of tick t (s): base with the trajectory held and this cable's offset one step further, unless
        the target is reached or the measured tension (N; low-passed over filter_s, the dynamometer's noise is 0.6 N)
        is past its limit in the direction of travel."""
        target = -self.length_m / drum_radius
        rate = 0.0
        if np.isfinite(tension):
            a = dt / (dt + self.filter_s)
            self.tension = tension if self.tension is None else self.tension + a * (tension - self.tension)
        tension = self.tension if self.tension is not None else tension
        if self.stopped is None:
            winding_in = target > self.offset
            if winding_in and tension > self.tension_max:
                self._stop(t, f"tension {tension:.1f} N over {self.tension_max:g} N")
            elif not winding_in and tension < self.tension_min:
                self._stop(t, f"tension {tension:.1f} N under {self.tension_min:g} N: slack")
            else:
                step = float(np.clip(target - self.offset, -self.speed_m_s / drum_radius * dt,
                                     self.speed_m_s / drum_radius * dt))
                self.offset += step
                rate = step / dt
                if abs(target - self.offset) < 1e-12:
                    self._stop(t, "reached")
        offset, offset_rate = base.q_offset.copy(), base.q_offset_rate.copy()
        offset[self.cable], offset_rate[self.cable] = self.offset, rate
        return replace(base, q_offset=offset, q_offset_rate=offset_rate, time_scale=0.0)

    def _stop(self, t: float, why: str) -> None:
        self.stopped, self.t_stopped = why, t
