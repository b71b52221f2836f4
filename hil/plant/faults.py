"""Fault injection on the plant's side of the bus (scenario `faults:`): what the
supervisor receives, and what the winches apply, made wrong on purpose.

- drop:  the frames carrying that sensor's value are not sent (motor: the plant gets no
         new torque for that winch and applies the last one);
- delay: the value sent is the one of `magnitude` s earlier (default 20 ms);
- stuck: the value sent stays the one at the fault's start;
- noise: Gaussian noise of std `magnitude` is added (20 N, 0.01 rad, 1 N m by default);
- crash: the plant stops publishing and listening for good (its process died); its
         physics go on with the last torques, as a rig's would with a dead link;
- on sensor estop (the safety controller's ESTOP_STATUS): estop, the button pressed; drop, no frame; stuck,
         the heartbeat counter frozen;
- on sensor drive (CiA 402 drives): emcy, the drive faults (an EMCY with the fault's `code`, then the Fault state,
         zero torque); drop, its heartbeat stops while its PDOs go on;
- foreign_talker: a third party on the bus sends torque frames on the supervisor's own ids,
         `magnitude` N m on every drum (3 by default), every tick; the emulated drives, like
         drives without a rolling counter or a checksum, obey the last frame they got.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from hil.scenario import Fault

DEFAULT_MAGNITUDE = {"delay": 0.02, "noise": {"dynamometer": 20.0, "encoder": 0.01, "motor": 1.0},
                     "foreign_talker": 3.0}


def magnitude(f: Fault) -> float:
    if f.magnitude is not None:
        return f.magnitude
    d = DEFAULT_MAGNITUDE.get(f.kind)
    return d[f.sensor] if isinstance(d, dict) else (d or 0.0)


class FaultInjector:
    def __init__(self, faults: list[Fault], dt: float, seed: int):
        self.faults, self.dt = list(faults), dt
        self.rng = np.random.default_rng(seed + 7919)
        longest = max([magnitude(f) for f in faults if f.kind == "delay"], default=0.0)
        keep = round(longest / dt) + 1
        self.history: dict[str, deque[np.ndarray]] = {k: deque(maxlen=keep) for k in ("encoder", "dynamometer",
                                                                                      "motor")}
        self.frozen: dict[int, float] = {}          # fault index -> the value it is stuck at

    def crashed(self, t: float) -> bool:
        return any(f.kind == "crash" and t >= f.start for f in self.faults)

    def foreign_torque(self, t: float) -> float | None:
        """The torque (N m, every drum) a foreign talker sends at time t, or None when none is active."""
        return next((magnitude(f) for f in self.faults if f.kind == "foreign_talker" and f.active(t)), None)

    def estop(self, t: float) -> tuple[bool, bool, bool]:
        """The safety controller at time t: (the button pressed, its frame sent, its counter moving on)."""
        on = {f.kind for f in self.faults if f.sensor == "estop" and f.active(t)}
        return "estop" in on, "drop" not in on, "stuck" not in on

    def drives(self, t: float) -> tuple[dict[int, int], set[int]]:
        """CiA 402 drives at time t: {cable 0-based: EMCY code} of the drives faulted, and the cables whose drive's
        heartbeat is silent."""
        emcy = {f.cable - 1: f.code for f in self.faults if f.kind == "emcy" and f.active(t)}
        silent = {f.cable - 1 for f in self.faults if f.sensor == "drive" and f.kind == "drop" and f.active(t)}
        return emcy, silent

    @property
    def has_foreign_talker(self) -> bool:
        return any(f.kind == "foreign_talker" for f in self.faults)

    def _apply(self, t: float, values: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The faulted copy of {sensor: values}; dropped cables come back as NaN."""
        for k, v in values.items():
            self.history[k].append(v.copy())
        out = {k: v.copy() for k, v in values.items()}
        for n, f in enumerate(self.faults):
            if f.sensor not in out or f.kind in ("crash", "foreign_talker", "estop"):
                continue
            i = f.cable - 1
            if not f.active(t):
                self.frozen.pop(n, None)
                continue
            if f.kind == "drop":
                out[f.sensor][i] = np.nan
            elif f.kind == "stuck":
                out[f.sensor][i] = self.frozen.setdefault(n, float(values[f.sensor][i]))
            elif f.kind == "delay":
                past = self.history[f.sensor]
                out[f.sensor][i] = past[max(0, len(past) - 1 - round(magnitude(f) / self.dt))][i]
            elif f.kind == "noise":
                out[f.sensor][i] += magnitude(f) * self.rng.standard_normal()
        return out

    def sensors(self, t: float, q: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        out = self._apply(t, {"encoder": q, "dynamometer": tau})
        return out["encoder"], out["dynamometer"]

    def torque(self, t: float, received: np.ndarray, applied: np.ndarray) -> np.ndarray:
        """The torque the winches apply: the received one, faulted (a dropped command keeps the
        last applied torque)."""
        out = self._apply(t, {"motor": received})["motor"]
        return np.where(np.isnan(out), applied, out)
