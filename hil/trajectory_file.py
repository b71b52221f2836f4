"""Trajectories from a file (`hil run --trajectory FILE.csv`): read, checked before anything moves, splined.

The file: CSV with the header `t,x,y,z,roll,pitch,yaw` (s; m; deg, the config's roll-pitch-yaw convention), one
sample a row, t from 0 and increasing, at most trajectory.limits.sample_step_max_s apart; the platform at rest at
the first and the last sample (the spline is clamped there). Checked: every value a finite number, the sampling,
the rest at both ends (the first and last intervals no faster than the acceleration limits allow from rest),
and the spline's speed, acceleration, angular speed and angular acceleration against trajectory.limits (sampled
at 1 kHz). A bad file is one ConfigError naming its row (the header is row 1) and the reason. The tension
feasibility along it is the run's own check (hil.runtime.feasibility), as for any trajectory.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from hil.config import TrajectoryLimits
from hil.errors import ConfigError
from hil.runtime.trajectory import SampledTrajectory

COLUMNS = ("t", "x", "y", "z", "roll", "pitch", "yaw")
CHECK_STEP_S = 1e-3
REST_SLACK = 1e-3            # m/s and deg/s over what the acceleration limits allow from rest (rounding of the file)


def end_rates(t: np.ndarray, poses: np.ndarray) -> list[tuple[float, float]]:
    """The mean speed (m/s) and fastest mean angle rate (deg/s) over the first and over the last sample interval."""
    out = []
    for a, b in ((0, 1), (-2, -1)):
        rate = (poses[b] - poses[a]) / (t[b] - t[a])
        out.append((float(np.linalg.norm(rate[:3])), float(np.degrees(np.abs(rate[3:]).max()))))
    return out


def read_samples(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Times (n,) s and poses (n, 6) (angles in rad) of a trajectory CSV; ConfigError on the first bad row."""
    try:
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
    except OSError as exc:
        raise ConfigError(path, "(file)", f"cannot be read ({exc.strerror})") from None
    except (UnicodeDecodeError, csv.Error) as exc:
        raise ConfigError(path, "(file)", f"not a CSV text file ({exc})") from None
    if not rows or [c.strip() for c in rows[0]] != list(COLUMNS):
        raise ConfigError(path, "row 1", f"the header must be {','.join(COLUMNS)}")
    values = []
    for n, row in enumerate(rows[1:], start=2):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(COLUMNS):
            raise ConfigError(path, f"row {n}", f"{len(row)} values, {len(COLUMNS)} expected ({','.join(COLUMNS)})")
        try:
            v = [float(c) for c in row]
        except ValueError:
            raise ConfigError(path, f"row {n}", f"not a number: {','.join(row)}") from None
        if not all(np.isfinite(v)):
            raise ConfigError(path, f"row {n}", "a value is not finite")
        values.append((n, v))
    if len(values) < 2:
        raise ConfigError(path, "(file)", "at least two samples are needed")
    a = np.array([v for _, v in values])
    t = a[:, 0]
    if t[0] != 0.0:
        raise ConfigError(path, f"row {values[0][0]}", f"the first sample must be at t = 0, not {t[0]:g} s")
    steps = np.diff(t)
    if (bad := np.flatnonzero(steps <= 0.0)).size:
        k = bad[0] + 1
        raise ConfigError(path, f"row {values[k][0]}", f"t = {t[k]:g} s does not follow {t[k - 1]:g} s")
    return t, np.column_stack((a[:, 1:4], np.radians(a[:, 4:7])))


def check_samples(path: Path, t: np.ndarray, poses: np.ndarray, limits: TrajectoryLimits,
                  rows: np.ndarray | None = None) -> SampledTrajectory:
    """The spline through the samples, once it keeps within `limits`; ConfigError naming the row that ends the
    interval where it exceeds a limit most (rows: each sample's row in the file, default header + 1 + index)."""
    rows = np.arange(2, len(t) + 2) if rows is None else rows
    if (gap := np.flatnonzero(np.diff(t) > limits.sample_step_max_s + 1e-12)).size:
        k = gap[0] + 1
        raise ConfigError(path, f"row {rows[k]}", f"{t[k] - t[k - 1]:g} s after the sample before: samples at most "
                                                  f"{limits.sample_step_max_s:g} s apart (trajectory.limits)")
    # From rest, within the acceleration limits, the first (and last) interval's mean speed is at most a h / 2.
    for end, (speed, turn), h in zip(("first", "last"), end_rates(t, poses), (t[1] - t[0], t[-1] - t[-2]),
                                     strict=True):
        fast = speed > 0.5 * limits.accel_max * h + REST_SLACK
        if fast or turn > 0.5 * limits.angular_accel_max_deg * h + REST_SLACK:
            row = rows[1] if end == "first" else rows[-1]
            raise ConfigError(path, f"row {row}", f"the platform must be at rest at the {end} sample: the samples "
                                                  f"move at {speed:.3g} m/s and {turn:.3g} deg/s over that interval, "
                                                  "more than the acceleration limits allow from rest")
    traj = SampledTrajectory.from_samples(t, poses)
    checks = (("speed", 0, slice(0, 3), limits.speed_max, "m/s", 1.0),
              ("acceleration", 1, slice(0, 3), limits.accel_max, "m/s^2", 1.0),
              ("angular speed", 0, slice(3, 6), limits.angular_speed_max_deg, "deg/s", np.degrees(1.0)),
              ("angular acceleration", 1, slice(3, 6), limits.angular_accel_max_deg, "deg/s^2", np.degrees(1.0)))
    from scipy.interpolate import PPoly

    pp = PPoly(traj.coeffs, traj.times)
    times = np.arange(0.0, traj.duration, CHECK_STEP_S)
    rates = {0: pp.derivative(1)(times), 1: pp.derivative(2)(times)}
    for name, order, part, limit, unit, scale in checks:
        v = rates[order][:, part]
        value = (np.linalg.norm(v, axis=1) if part.start == 0 else np.abs(v).max(axis=1)) * scale
        if value.max() > limit:
            j = int(np.argmax(value))                     # the worst of it: where the file asks too much
            k = max(0, int(np.searchsorted(t, times[j], side="right")) - 1)
            nxt = min(k + 1, len(t) - 1)
            raise ConfigError(path, f"row {rows[nxt]}", f"the {name} reaches {value[j]:.3g} {unit} between t = "
                                                       f"{t[k]:g} and {t[nxt]:g} s, over the limit of {limit:g} "
                                                       "(trajectory.limits)")
    return traj


def load_trajectory(path: str | Path, limits: TrajectoryLimits) -> SampledTrajectory:
    """A trajectory CSV read and checked (see the module's doc); ConfigError naming the row of the first fault."""
    path = Path(path)
    t, poses = read_samples(path)
    return check_samples(path, t, poses, limits)


def write_samples(path: Path, traj, step: float) -> None:
    """Any trajectory sampled every `step` s into a trajectory CSV (the end included)."""
    times = np.append(np.arange(0.0, traj.duration, step), traj.duration)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for time in times:
            x, _, _ = traj.coordinates(float(time))
            w.writerow([f"{time:.6f}", *(f"{v:.9f}" for v in x[:3]), *(f"{v:.9f}" for v in np.degrees(x[3:]))])
