"""Is the collided cable in the measurements at all? The kinematic check, on the runs that
`tools/safety_report.py --records DIR` saved.

    .venv/bin/python tools/safety_report.py --records runs/records
    .venv/bin/python tools/parity_study.py runs/records

Each cable's measured length is its unstretched length from the encoder, stretched by its
measured tension: l_u (1 + tau_m / ES). A hand bending cable c lengthens its path; the
others stay straight lines to the platform. With 8 lengths and 6 pose coordinates, the
length errors against the desired pose, e = l_meas - L(x_d), split into a pose error
(W^T dx: W^T is d(lengths)/d(pose)) and a 2-D parity residual N^T e (N: a basis of the
left null space of W^T), which a pose error cannot produce. A hand on cable c leaves
s N^T e_c there (s > 0, the extra path). The cable whose signature N^T e_c points along
the residual, with s > 0, is the kinematic pick. Printed: each cable's signature angle
in the parity plane at the first detection of each run, the pick, and the truth.

The forces give one more view, and the one difference they hold between the two cables
of a pair: the bent cable pulls its anchor towards the hand, not along its straight line, so
the platform's six-row balance W dtau changes by a wrench [F; b_c x F] with F
perpendicular to u_c, applied at cable c's own anchor b_c. Against W dtau 1 s earlier
(which holds what the model gets wrong: mass, hanging cable, bias), the cable of the pair
whose anchor explains that change best is the wrench pick. Printed: the change at
detection, the same change along collision-free stretches (its noise floor), and how often
the wrench pick names the right cable of the pair.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from hil.config import load_config
from hil.runtime.model import build_robot, igem, unstretched_from_angle
from hil.runtime.pose import rotation


def detections(state: np.ndarray) -> np.ndarray:
    """Rows where the pipeline left monitoring (state 0)."""
    return np.flatnonzero((state[1:] != 0) & (state[:-1] == 0)) + 1


def parity(robot, r: dict, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Parity residual (2,) and the cables' signatures (2, 8) at row k."""
    geo = igem(robot, r["p_des"][k], rotation(r["angles_des"][k]))
    measured = unstretched_from_angle(robot, r["q"][k]) * (1.0 + r["tau_m"][k] / robot.stiffness)
    q, _ = np.linalg.qr(geo.w.T, mode="complete")
    basis = q[:, 6:]
    return basis.T @ (measured - geo.length), basis.T


def kinematic_pick(residual: np.ndarray, signatures: np.ndarray) -> int:
    """The cable whose signature, scaled by s > 0, leaves the least of the residual."""
    s = np.maximum(signatures.T @ residual / np.sum(signatures**2, axis=0), 0.0)
    left = np.linalg.norm(residual[:, None] - signatures * s, axis=0)
    return int(np.argmin(left))


def balance_change(robot, r: dict, k: int, lookback_s: float = 1.0, window: int = 20) -> np.ndarray:
    """W dtau (6,), mean of the last `window` rows up to k, minus the same lookback_s earlier."""
    def balance(j: int) -> np.ndarray:
        geo = igem(robot, r["p_des"][j], rotation(r["angles_des"][j]))
        return geo.w @ (r["tau_m"][j] - r["tau_d"][j])

    back = round(lookback_s / (r["t"][1] - r["t"][0]))
    now = np.mean([balance(j) for j in range(k - window + 1, k + 1)], axis=0)
    before = np.mean([balance(j) for j in range(k - back - window + 1, k - back + 1)], axis=0)
    return now - before


def bend_misfit(robot, r: dict, k: int, change: np.ndarray, cable: int) -> float:
    """How badly a bend of `cable` (F perpendicular to u_c, at anchor b_c) explains the change."""
    geo = igem(robot, r["p_des"][k], rotation(r["angles_des"][k]))
    u, lever = geo.u[cable], geo.anchors[cable] - r["p_des"][k]
    e1 = np.cross(u, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    basis = np.column_stack((e1, np.cross(u, e1)))                 # the plane F lies in
    a = np.vstack((basis, np.cross(lever, basis.T).T))             # [F; b x F] for F = basis @ s
    s, *_ = np.linalg.lstsq(a, change, rcond=None)
    return float(np.linalg.norm(a @ s - change))


def main() -> None:
    robot = build_robot(load_config())
    right = total = wrench_right = 0
    at_detection, floor = [], []
    for f in sorted(Path(sys.argv[1]).glob("*.npz")):
        r = dict(np.load(f))
        for k in detections(r["safety_state"])[:1]:
            touching = r["contact_cable"][max(0, k - 300):k + 1]
            if not (touching > 0).any():
                continue
            true = int(touching[touching > 0][-1])
            res, sig = parity(robot, r, k)
            pick = kinematic_pick(res, sig) + 1
            angles = np.round(np.degrees(np.arctan2(sig[1], sig[0]))).astype(int)
            change = balance_change(robot, r, k)
            partner = (true - 1 + 4) % 8                                  # 1-5, 2-6, 3-7, 4-8
            wrench_ok = bend_misfit(robot, r, k, change, true - 1) < bend_misfit(robot, r, k, change, partner)
            right += pick == true
            wrench_right += wrench_ok
            total += 1
            at_detection.append(np.linalg.norm(change[3:]))
            print(f"{f.stem:<24} true {true} kinematic {pick}  |residual| {1e3 * np.linalg.norm(res):.2f} mm  "
                  f"signature angles (deg, cables 1-8) {angles.tolist()}  balance change: force "
                  f"{np.linalg.norm(change[:3]):.2f} N, moment {np.linalg.norm(change[3:]):.3f} N m, "
                  f"wrench pick {'right' if wrench_ok else 'partner'}")
        onset = int(np.argmax(r["contact_cable"] > 0)) if (r["contact_cable"] > 0).any() else len(r["t"])
        for j in range(1100, onset - 100, 500):                           # before any contact
            floor.append(np.linalg.norm(balance_change(robot, r, j)[3:]))
    print(f"kinematic pick right {right}/{total}; wrench pick right within the pair {wrench_right}/{total}")
    print(f"moment change of W dtau over 1 s: at detection p50 {np.median(at_detection):.3f} N m, "
          f"max {np.max(at_detection):.3f}; without contact p50 {np.median(floor):.3f}, "
          f"p90 {np.percentile(floor, 90):.3f} N m ({len(floor)} samples)")


if __name__ == "__main__":
    main()
