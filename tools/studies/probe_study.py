"""The active probe between twins, measured on the emulated CRAFT: does a pressed cable answer a pay-out of its drum
differently from its twin?

    python tools/studies/probe_study.py config/scenarios/presses-tuning.yaml [--pay-mm 3] [--limit N] [--json OUT]

Every press of the file is replayed on the plant alone, from rest at the trajectory's pose at the press's start
(the trajectory held, as the pipeline holds it on detection), the drums held (zero motor torque: the
non-backdrivable gears lock them). When the true contact force reaches 5 N (or at the end of the press ramp if
it never does), the plant is copied into three branches: nothing, the pressed cable's drum paid out by --pay-mm,
the twin's drum paid out by the same. A cable's answer is its tension 50 ms later (mean of the noisy dynamometer
over the 20 ms the pipeline windows; --after-ms), minus the no-probe branch's at the same tick: the hand's own motion is
taken out exactly, which no probe on the rig can do (an upper bound on what a probe tells). The probe's rule: of
the two, the cable answering more softly relative to what the press response K - K W^T (W K W^T)^-1 W K
(K = ES / l) predicts for it is the touched one. Printed: the right picks with noise, and the noise-free margin
(the pressed cable's relative answer over its twin's) per press.
"""

from __future__ import annotations

import argparse
import copy
import json
from pathlib import Path

import numpy as np

from hil.config import DEFAULT_CONFIG, Pose, load_config
from hil.plant.physics import Plant
from hil.runtime.model import igem
from hil.runtime.trajectory import QuinticTrajectory
from hil.safety.identification import twins
from hil.scenario import Scenario, load_scenarios

WINDOW_TICKS = 20     # averaged over this many ticks, as the pipeline windows dtau
CONTACT_N = 5.0


def press_response(w: np.ndarray, k: np.ndarray) -> np.ndarray:
    """(m, m) N/m: the tensions' change per metre of each drum's unstretched length, the platform in balance."""
    kk = np.diag(k)
    return kk - kk @ w.T @ np.linalg.solve(w @ kk @ w.T, w @ kk)


def answers(plant: Plant, cables: tuple[int, int], pay_m: float, after: int) -> dict[str, np.ndarray]:
    """Per branch ("none", then one per paid cable), `after` ticks after the step: the tensions measured (noisy,
    (m,), N) and true, windowed; each branch draws its own noise."""
    zero = np.zeros(len(plant.torque))
    out = {}
    for k_branch, (name, paid) in enumerate((("none", None), (f"pay {cables[0]}", cables[0]),
                                             (f"pay {cables[1]}", cables[1]))):
        branch = copy.deepcopy(plant)
        branch.rng = np.random.default_rng([int(plant.rng.integers(2**31)), k_branch])   # noise of its own
        if paid is not None:
            branch.state.q[paid] -= pay_m / branch.robot.drum_radius[paid]
        meas, true = [], []
        for k in range(after):
            branch.advance(zero)
            if k >= after - WINDOW_TICKS:
                meas.append(branch.measure()[1])
                true.append(branch.truth.tension.copy())
        out[name] = np.mean(meas, axis=0)
        out[name + " true"] = np.mean(true, axis=0)
    return out


def study_press(cfg, trajectory: QuinticTrajectory, scenario: Scenario, k_col: int, pay_m: float, after: int) -> dict:
    col = scenario.collisions[k_col]
    x, _, _ = trajectory.coordinates(col.start)
    start = Pose(position=[float(v) for v in x[:3]], orientation_deg=[float(v) for v in np.degrees(x[3:])])
    onset = 0.3
    single = col.model_copy(update={"start": onset, "hold": 5.0})
    sc = scenario.model_copy(update={"collisions": [single], "faults": [], "plant_start": start,
                                     "duration": onset + single.end + 1.0})
    plant = Plant(cfg, sc)
    zero = np.zeros(len(plant.torque))
    while plant.state.t < onset + single.ramp and plant.truth.contact_force < CONTACT_N:
        plant.advance(zero)
    geo = igem(plant.robot, plant.state.position, plant.state.rot)
    a = col.cable - 1
    b = int(twins(geo.w)[a])
    predicted = -press_response(geo.w, plant.robot.stiffness / geo.length) * pay_m
    ans = answers(plant, (a, b), pay_m, after)
    rel = {}
    for suffix in ("", " true"):
        own_a = (ans[f"pay {a}{suffix}"] - ans[f"none{suffix}"])[a] / predicted[a, a]
        own_b = (ans[f"pay {b}{suffix}"] - ans[f"none{suffix}"])[b] / predicted[b, b]
        rel[suffix.strip() or "measured"] = (float(own_a), float(own_b))
    return {"scenario": scenario.name, "cable": col.cable, "twin": b + 1, "around": col.around, "ramp": col.ramp,
            "contact": float(plant.truth.contact_force), "relative answers": rel,
            "right": rel["measured"][0] < rel["measured"][1],
            "margin": rel["true"][1] - rel["true"][0]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", type=Path)
    ap.add_argument("--pay-mm", type=float, default=3.0)
    ap.add_argument("--after-ms", type=int, default=50, help="the answer read this long after the step")
    ap.add_argument("--limit", type=int, default=None, help="only the first N presses")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    cfg = load_config(DEFAULT_CONFIG)
    trajectory = QuinticTrajectory.from_config(cfg.trajectory)
    rows = []
    for sc in load_scenarios(args.scenarios, cfg.n_cables):
        for k in range(len(sc.collisions)):
            if args.limit is not None and len(rows) >= args.limit:
                break
            r = study_press(cfg, trajectory, sc, k, args.pay_mm * 1e-3, round(args.after_ms * 1e-3 / cfg.period))
            rows.append(r)
            ra, rb = r["relative answers"]["true"]
            print(f"{r['scenario']} cable {r['cable']} (twin {r['twin']}) around {r['around']:+.0f} ramp "
                  f"{r['ramp']:.2f} s, contact {r['contact']:.1f} N: answer / predicted, true {ra:.3f} / {rb:.3f}, "
                  f"{'right' if r['right'] else 'wrong'} with noise")
    margins = np.array([r["margin"] for r in rows])
    print(f"\n{sum(r['right'] for r in rows)}/{len(rows)} right with noise; noise-free margin (twin's relative "
          f"answer minus the pressed one's) p10 {np.percentile(margins, 10):+.4f}, p50 {np.median(margins):+.4f}, "
          f"p90 {np.percentile(margins, 90):+.4f}; positive on {int((margins > 0).sum())}/{len(rows)}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
