"""Benchmark of the control stages per tick along the CRAFT trajectory.

    .venv/bin/python tools/bench_control.py [--ticks N]

Prints p50 / p99 (us) of IGEM, IDM, tension distribution and joint control, and the
tension distribution four ways in the same run: osqp on every tick (forced), the
compiled exact solver on every tick (forced), the uncompiled exact polygon solver of
hil/runtime/exact_tension.py, and the production path (the compiled exact solver only
when a bound is active). Runs once with nominal bounds and once with cable 8 held at
tau_min (the safety pipeline's Strategy 1), where osqp has active constraints; and the
least tension the pose allows cable 8 (hil.tension.min_feasible_tension), which the
controller computes for a lowered bound whenever the pose moves; and the measured pose (hil.runtime.forward:
the supervisor's forward kinematics, one Gauss-Newton step a tick from the last estimate) on the lengths and
tensions of each tick, with its error against the pose they came from; and the second-person check of the safety
pipeline (hil.safety.others, cable 8 managed): the pseudo-inverse it keeps while the pose is held (others_pinv,
recomputed every tick only when the trajectory goes on during management) and the others' expected errors.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time

import numpy as np

from hil.config import load_config
from hil.runtime.control import joint_reference
from hil.runtime.exact_tension import exact_min_norm
from hil.runtime.forward import PoseTracker
from hil.runtime.joint import JointState, PidGains, pid_step
from hil.runtime.model import build_robot, drum_angle, igem, inverse_dynamics, unstretched_length
from hil.runtime.tension import TensionDistributor, min_feasible_tension
from hil.runtime.trajectory import QuinticTrajectory
from hil.safety.others import expected_errors, outside_pinv


@contextlib.contextmanager
def quiet_stdout():
    """osqp's C code prints a line when polishing finds no active set: hide fd 1 meanwhile."""
    sys.stdout.flush()
    saved = os.dup(1)
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 1)
        try:
            yield
        finally:
            os.dup2(saved, 1)
            os.close(saved)


STAGES = ("igem", "idm", "osqp_forced", "exact_compiled_forced", "exact", "tension_production", "joint",
          "least_tension", "forward", "others_pinv", "others_expected")


def run(ticks: int, held_cable: int | None) -> dict[str, np.ndarray]:
    cfg = load_config()
    robot = build_robot(cfg)
    traj = QuinticTrajectory.from_config(cfg.trajectory)
    gains = PidGains.triple_pole(cfg.control.pid_bandwidth)
    tau_max = robot.tau_max.copy()
    if held_cable is not None:
        tau_max[held_cable - 1] = robot.tau_min[0]
    qp_forced, qp_prod = TensionDistributor(8, solver="osqp"), TensionDistributor(8)
    exact_forced = TensionDistributor(8, solver="exact")
    state, history = JointState.zeros(8), None
    tracker = PoseTracker(robot, cfg.period, filter_s=1e-12)   # noise-free lengths: no filter, the solver alone
    fk_error = np.zeros(ticks)
    times = {k: np.zeros(ticks) for k in STAGES}
    perf = time.perf_counter
    dt = cfg.period
    step = traj.duration / ticks
    worst = 0.0
    stiffness, zero6, zero8 = robot.stiffness, np.zeros(6), np.zeros(8)
    sources = np.zeros(8, bool)
    sources[(held_cable or 8) - 1] = True      # the safety pipeline's second-person check, that cable managed
    for k in range(ticks):
        t = k * step
        des = traj(t)
        t0 = perf()
        geo = igem(robot, des.position, des.rot)
        t1 = perf()
        w_ext = inverse_dynamics(robot, des.rot, des.accel, des.omega, des.omega_dot)
        t2 = perf()
        forced = qp_forced.solve(geo.w, w_ext, robot.tau_min, tau_max, force_qp=True)
        t3 = perf()
        exact_forced.solve(geo.w, w_ext, robot.tau_min, tau_max, force_qp=True)
        t3b = perf()
        lam = exact_min_norm(forced.null_basis, robot.tau_min - forced.particular, tau_max - forced.particular)
        t4 = perf()
        prod = qp_prod.solve(geo.w, w_ext, robot.tau_min, tau_max)
        t5 = perf()
        tau = prod.tau if prod.ok else robot.tau_min
        ref, history = joint_reference(robot, geo, np.concatenate((des.velocity, des.omega)), tau, history, dt)
        _, state = pid_step(state, gains, robot.winch_inertia, robot.friction_coulomb, robot.friction_viscous,
                            ref.q, ref.qd, ref.qdd, ref.q, dt, 0.3, 0.05)
        t6 = perf()
        min_feasible_tension(forced.particular, forced.null_basis, robot.tau_min, robot.tau_max, 7)
        t7 = perf()
        q = drum_angle(robot, unstretched_length(geo.length, tau, robot.stiffness))
        if k == 0:
            tracker.start(q, tau, des.position, des.angles)
        t8 = perf()
        est = tracker.update(q, tau)
        t9 = perf()
        fk_error[k] = np.linalg.norm(est.position - des.position)
        t10 = perf()
        pinv = outside_pinv(geo.w, stiffness / geo.length, sources)
        t11 = perf()
        expected_errors(geo.w, stiffness / geo.length, tau - robot.tau_min, sources, zero6, zero8, pinv)
        t12 = perf()
        for key, a, b in (("igem", t0, t1), ("idm", t1, t2), ("osqp_forced", t2, t3),
                          ("exact_compiled_forced", t3, t3b), ("exact", t3b, t4),
                          ("tension_production", t4, t5), ("joint", t5, t6), ("least_tension", t6, t7),
                          ("forward", t8, t9), ("others_pinv", t10, t11), ("others_expected", t11, t12)):
            times[key][k] = b - a
        if lam is not None and forced.ok:
            worst = max(worst, float(np.abs(forced.tau - (forced.particular + forced.null_basis @ lam)).max()))
    times["worst_diff"] = np.array([worst])
    times["fk_error_max_mm"] = np.array([1e3 * fk_error.max()])
    return times


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--ticks", type=int, default=6000, help="samples along the 60 s trajectory")
    args = ap.parse_args()
    results = {}
    for label, held in (("nominal bounds", None), ("cable 8 held at tau_min", 8)):
        with quiet_stdout():
            results[label] = run(args.ticks, held)
    print(f"control stages per tick, {args.ticks} ticks along the CRAFT trajectory (us, p50 / p99)")
    for label, tm in results.items():
        print(f"\n{label}:")
        for key in STAGES:
            us = tm[key] * 1e6
            print(f"  {key:<20} {np.percentile(us, 50):8.1f} / {np.percentile(us, 99):8.1f}")
        ratio = np.median(tm["osqp_forced"]) / np.median(tm["exact"])
        print(f"  osqp / exact solver (medians): {ratio:.3f}   max |osqp - exact| {tm['worst_diff'][0]:.1e} N")
        print(f"  forward kinematics: max error {tm['fk_error_max_mm'][0]:.2e} mm on exact lengths, one step a "
              f"tick from the last estimate, the pose moving {60.0 / args.ticks * 1e3:g} ms of trajectory a tick")


if __name__ == "__main__":
    main()
