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
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hil.config import load_config  # noqa: E402
from hil.model import build_robot, igem, unstretched_from_angle  # noqa: E402
from hil.pose import rotation  # noqa: E402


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


def main() -> None:
    robot = build_robot(load_config())
    right = total = 0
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
            right += pick == true
            total += 1
            print(f"{f.stem:<24} true {true} kinematic {pick}  |residual| {1e3 * np.linalg.norm(res):.2f} mm  "
                  f"signature angles (deg, cables 1-8) {angles.tolist()}")
    print(f"kinematic pick right {right}/{total}")


if __name__ == "__main__":
    main()
