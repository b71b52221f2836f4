"""Trajectory check: the desired tensions within [tau_min, tau_max] with the config's margin at every
sampled time, and where each cable can be held at tau_min (the workspace in which Strategy 1 can work)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hil.config import Config
from hil.runtime.model import CableRobot, igem, inverse_dynamics
from hil.runtime.tension import TensionDistributor
from hil.runtime.trajectory import QuinticTrajectory


@dataclass(frozen=True)
class TrajectoryCheck:
    times: np.ndarray
    tau: np.ndarray                 # (n, m) desired tensions, NaN where infeasible
    feasible: np.ndarray            # (n,) nominal QP feasible
    held_feasible: np.ndarray       # (n, m) feasible with cable i held at tau_min
    margin: float
    tau_min: float
    tau_max: float

    @property
    def within_margin(self) -> bool:
        lo, hi = self.tau_min + self.margin, self.tau_max - self.margin
        return bool(self.feasible.all() and np.all(self.tau >= lo) and np.all(self.tau <= hi))

    def intervals(self, cable: int) -> list[tuple[float, float]]:
        """Time spans (s) where cable (1..m) can be held at tau_min."""
        ok = self.held_feasible[:, cable - 1]
        spans, start = [], None
        for t, f in zip(self.times, ok, strict=True):
            if f and start is None:
                start = t
            if not f and start is not None:
                spans.append((start, t))
                start = None
        if start is not None:
            spans.append((start, float(self.times[-1])))
        return spans


def check_trajectory(cfg: Config, robot: CableRobot, traj: QuinticTrajectory, step: float = 0.01) -> TrajectoryCheck:
    times = np.arange(0.0, traj.duration + 1e-9, step)
    n = len(robot.l_ref)
    qp, qp_held = TensionDistributor(n), TensionDistributor(n)
    tau = np.full((len(times), n), np.nan)
    feasible = np.zeros(len(times), bool)
    held = np.zeros((len(times), n), bool)
    for k, t in enumerate(times):
        des = traj(float(t))
        geo = igem(robot, des.position, des.rot)
        w_ext = inverse_dynamics(robot, des.rot, des.accel, des.omega, des.omega_dot)
        res = qp.solve(geo.w, w_ext, robot.tau_min, robot.tau_max)
        feasible[k] = res.ok
        if res.ok:
            tau[k] = res.tau
        for i in range(n):
            tmax = robot.tau_max.copy()
            tmax[i] = robot.tau_min[i]
            held[k, i] = qp_held.solve(geo.w, w_ext, robot.tau_min, tmax).ok
    return TrajectoryCheck(times, tau, feasible, held, cfg.tension.margin, cfg.tension.min, cfg.tension.max)


def first_infeasible(robot: CableRobot, traj: QuinticTrajectory, step: float = 0.05) -> float | None:
    """The first trajectory time (s, sampled every `step`) at which no tension distribution within
    [tau_min, tau_max] holds the desired motion (or the model is not finite); None if there is none."""
    qp = TensionDistributor(n_cables=len(robot.l_ref))
    for t in np.arange(0.0, traj.duration + 1e-9, step):
        des = traj(float(t))
        geo = igem(robot, des.position, des.rot)
        w_ext = inverse_dynamics(robot, des.rot, des.accel, des.omega, des.omega_dot)
        try:
            ok = qp.solve(geo.w, w_ext, robot.tau_min, robot.tau_max).ok
        except np.linalg.LinAlgError:
            ok = False
        if not ok:
            return float(t)
    return None


def format_check(chk: TrajectoryCheck) -> str:
    lines = [
        f"desired tensions over {chk.times[-1]:.1f} s (every {1000 * (chk.times[1] - chk.times[0]):.0f} ms): "
        f"min {np.nanmin(chk.tau):.2f} N, max {np.nanmax(chk.tau):.2f} N; bounds [{chk.tau_min:g}, {chk.tau_max:g}] N "
        f"with margin {chk.margin:g} N: {'OK' if chk.within_margin else 'VIOLATED'}",
        f"QP infeasible at {int((~chk.feasible).sum())} of {len(chk.times)} samples",
        "cable held at tau_min (Strategy 1 workspace):",
    ]
    for c in range(1, chk.held_feasible.shape[1] + 1):
        frac = chk.held_feasible[:, c - 1].mean()
        spans = chk.intervals(c)
        shown = ", ".join(f"{a:.2f}-{b:.2f} s" for a, b in spans[:6]) + (" ..." if len(spans) > 6 else "")
        lines.append(f"  cable {c}: feasible {100 * frac:5.1f}% of the trajectory  [{shown or 'nowhere'}]")
    return "\n".join(lines)
