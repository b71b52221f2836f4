"""The measured pose: forward kinematics from the drums' encoders and the measured tensions (Gauss-Newton on the IGEM).

A cable's measured length is its unstretched length from the encoder, stretched by its measured tension:
L_i = l_u,i (1 + tau_i / ES_i) with l_u = l_ref - r_d q (hil.runtime.model). The pose (p, roll-pitch-yaw angles) whose
IGEM lengths match them best in least squares is found by Gauss-Newton from a start (the last estimate), with the
Jacobian d(lengths)/d[p; angles] = W^T blockdiag(I, E(angles)) (W^T maps twists to length rates; E maps angle rates
to the angular velocity). A cable that does not run straight is left out: slack (its tension under `min_tension`),
or, tracking, longer than the straight line at the last estimate by more than STRAIGHT_M (slack, or bent around a
hand: either way its length is not the distance it spans).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hil.runtime.forward_kernel import gauss_newton_into, track_into
from hil.runtime.model import CableRobot, igem
from hil.runtime.pose import rate_matrix, rotation

MIN_TENSION_N = 0.3      # N: a cable reading less hangs slack: left out of the fit (a taut cable at tau_min, 1 N,
#                          reads 1 +- 0.15 N through the tracker's filter; a slack one about 0.25 N, and is left out
#                          tracking by its length anyway: STRAIGHT_M)
STRAIGHT_M = 2e-3        # m: tracking, a cable this much longer than the straight line is not straight (left out)
ITERATIONS = 1           # Gauss-Newton steps a tick from the last tick's estimate (quadratic convergence: the pose
#                          moves under 1 mm a tick, one step leaves about 1e-7 m)


@dataclass(slots=True)
class PoseEstimate:
    """A pose fitted to measured lengths: position (m, (3,)), angles (rad, (3,)), residual (m, (m,): measured
    length - IGEM length at the estimate; NaN for a cable left out), the cables used and the steps taken."""

    position: np.ndarray
    angles: np.ndarray
    residual: np.ndarray
    used: np.ndarray
    iterations: int
    residual_mm: float = float("nan")    # RMS of the used cables' residuals (mm)


def measured_lengths(robot: CableRobot, q: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Cable lengths (m, (m,)) from drum angles q (rad) and tensions tau (N, negative read as 0)."""
    return (robot.l_ref - robot.drum_radius * q) * (1.0 + np.maximum(tau, 0.0) / robot.stiffness)


def length_jacobian(robot: CableRobot, position: np.ndarray, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """IGEM lengths (m, (m,)) at the pose and their derivative (m, 6) in [p (m); angles (rad)]."""
    geo = igem(robot, position, rotation(angles))
    jac = geo.w.T.copy()
    jac[:, 3:] = jac[:, 3:] @ rate_matrix(angles)
    return geo.length, jac


def solve_pose(robot: CableRobot, lengths: np.ndarray, position: np.ndarray, angles: np.ndarray,
               use: np.ndarray | None = None, iterations: int = ITERATIONS, tol_m: float = 1e-10,
               straight_m: float | None = None) -> PoseEstimate:
    """solve_pose_reference compiled (hil.runtime.forward_kernel): the same contract, for every tick."""
    use = np.isfinite(lengths) if use is None else use & np.isfinite(lengths)
    p, a = np.array(position, float), np.array(angles, float)
    pose = np.concatenate((p, a))
    residual = np.full(len(lengths), np.nan)
    if not np.all(np.isfinite(pose)):
        return PoseEstimate(p, a, residual, np.zeros(len(lengths), bool), 0)
    steps, rms = gauss_newton_into(robot.swivel_points, robot.swivel_axes, robot.pulley_radius, robot.post_length,
                                   robot.anchors, np.where(use, lengths, 0.0), use, -1.0 if straight_m is None
                                   else straight_m, iterations, tol_m, pose, residual)
    if steps < 0:
        return PoseEstimate(p, a, np.full(len(lengths), np.nan), np.zeros(len(lengths), bool), 0)
    return PoseEstimate(pose[:3].copy(), pose[3:].copy(), residual, use, steps, rms)


def solve_pose_reference(robot: CableRobot, lengths: np.ndarray, position: np.ndarray, angles: np.ndarray,
                         use: np.ndarray | None = None, iterations: int = ITERATIONS, tol_m: float = 1e-10,
                         straight_m: float | None = None) -> PoseEstimate:
    """The pose whose IGEM lengths fit `lengths` (m, (m,)) over the cables `use` (bool (m,), default all), by at most
    `iterations` Gauss-Newton steps from (position, angles); stops once a step is under tol_m. With straight_m, a
    cable longer than the IGEM's at the start by more than that is left out too (a start near the pose: tracking),
    unless that leaves fewer than 6. Fewer than 6 cables used, a singular set, or non-finite inputs: the start
    returned with NaN residuals and no cable used."""
    use = np.isfinite(lengths) if use is None else use & np.isfinite(lengths)
    p, a = np.array(position, float), np.array(angles, float)
    nan = np.full(len(lengths), np.nan)
    if use.sum() < 6 or not (np.all(np.isfinite(p)) and np.all(np.isfinite(a))):
        return PoseEstimate(p, a, nan, np.zeros(len(lengths), bool), 0)
    steps, residual = 0, nan
    while steps < iterations:
        steps += 1
        model, jac = length_jacobian(robot, p, a)
        if straight_m is not None and steps == 1:
            straight = use & (lengths - model <= straight_m)
            use = straight if straight.sum() >= 6 else use
        j = jac[use]
        error = (lengths - model)[use]
        try:
            step = np.linalg.solve(j.T @ j, j.T @ error)    # 6 x 6 normal equations: W^T of >= 6 cables
        except np.linalg.LinAlgError:                       # a singular set of cables: the start, nothing fitted
            return PoseEstimate(np.array(position, float), np.array(angles, float), nan, np.zeros(len(lengths), bool),
                                steps)
        p, a = p + step[:3], a + step[3:]
        residual = lengths - model - jac @ step             # to first order at the new estimate (no IGEM more)
        if np.linalg.norm(step) < tol_m:
            break
    r = residual[use]
    return PoseEstimate(p, a, np.where(use, residual, np.nan), use, steps, float(1e3 * np.sqrt(np.mean(r * r))))


def measured_pose(robot: CableRobot, q: np.ndarray, tau: np.ndarray, position: np.ndarray, angles: np.ndarray,
                  iterations: int = ITERATIONS, min_tension: float = MIN_TENSION_N,
                  straight_m: float | None = None) -> PoseEstimate:
    """The pose the encoders and dynamometers say (solve_pose on measured_lengths), the slack cables left out."""
    return solve_pose(robot, measured_lengths(robot, q, tau), position, angles, tau >= min_tension, iterations,
                      straight_m=straight_m)


class PoseTracker:
    """The measured pose tick by tick: the tensions low-passed (first order, time constant filter_s) before they
    stretch the encoder lengths (the dynamometers' noise is most of the estimate's: 0.6 N is 0.1 mm of stretch on
    3 m, 10 ms of filter a fifth of it, for 0.03 mm of lag at 20 N/s), then Gauss-Newton from the last estimate."""

    def __init__(self, robot: CableRobot, dt: float, filter_s: float = 0.01):
        self.robot = robot
        self.alpha = dt / (filter_s + dt)
        self.tau: np.ndarray | None = None
        self.estimate: PoseEstimate | None = None
        m = len(robot.l_ref)
        # update()'s work arrays (the compiled step writes into them; each estimate gets copies)
        self._pose, self._lengths = np.empty(6), np.empty(m)
        self._use, self._residual = np.empty(m, bool), np.empty(m)

    def start(self, q: np.ndarray, tau: np.ndarray, position: np.ndarray, angles: np.ndarray,
              iterations: int = 30) -> PoseEstimate:
        """The first estimate, from a guess (the trajectory's start) with `iterations` steps; the filter set to tau."""
        self.tau = np.array(tau, float)
        self.estimate = measured_pose(self.robot, q, self.tau, position, angles, iterations)
        return self.estimate

    def update(self, q: np.ndarray, tau: np.ndarray) -> PoseEstimate:
        """This tick's estimate (drum angles q rad, tensions tau N): measured_pose with one step and STRAIGHT_M, in
        one compiled call (hil.runtime.forward_kernel.track_into); `start` first."""
        self.tau += self.alpha * (tau - self.tau)
        e, r, pose = self.estimate, self.robot, self._pose
        pose[:3], pose[3:] = e.position, e.angles
        steps, rms = track_into(r.swivel_points, r.swivel_axes, r.pulley_radius, r.post_length, r.anchors, r.l_ref,
                                r.drum_radius, r.stiffness, q, self.tau, MIN_TENSION_N, STRAIGHT_M, pose,
                                self._lengths, self._use, self._residual)
        if steps < 0:
            self.estimate = PoseEstimate(e.position, e.angles, np.full(len(q), np.nan), np.zeros(len(q), bool), 0)
        else:
            self.estimate = PoseEstimate(pose[:3].copy(), pose[3:].copy(), self._residual.copy(), self._use.copy(),
                                         steps, rms)
        return self.estimate
