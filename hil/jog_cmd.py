"""`hil jog CABLE MM`: one drum paid out (MM > 0) or wound in (MM < 0) slowly, the trajectory held at its start and
the cable's tension kept within limits, against the emulated plant (lock-step) or the rig (real time); what the
encoder and the dynamometer saw, so that a lab checks each drive's direction, scale and sensor at bring-up.

The run is a normal run (hil.run.run) with a hil.runtime.jog.Jog: its folder holds the summary, the record and
the CAN log as any run's.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hil.config import Config
from hil.run import run
from hil.runtime.jog import Jog
from hil.scenario import Scenario

HOLD_S = 0.5     # s: the drum held at its offset after the move, before the run ends


def check_jog(cfg: Config, cable: int) -> str | None:
    """Why cable (1..m) cannot be jogged on this robot, in one line, or None."""
    m = cfg.n_cables
    return None if 1 <= cable <= m else f"cable {cable}: the robot has cables 1..{m}"


def jog(cfg: Config, scenario: Scenario, cable: int, mm: float, speed_mm_s: float, out_dir: Path,
        tension_max: float | None = None, plant: str = "inline") -> dict:
    """Move cable (1..m) by mm at speed_mm_s; the report: commanded and measured travel (mm, the encoder's angle
    times the drum radius), the cable's tension before and after (N), the largest change of another cable's (N),
    why the move ended (reached, or a tension limit), and the run's folder. ValueError for what check_jog refuses, or
    a length that is 0 or not finite or a speed not above 0."""
    if (bad := check_jog(cfg, cable)) is not None:
        raise ValueError(bad)
    if not (np.isfinite(mm) and mm != 0 and np.isfinite(speed_mm_s) and speed_mm_s > 0):
        raise ValueError("jog: a finite length other than 0 mm and a finite speed above 0 mm/s")
    move = Jog(cable - 1, mm * 1e-3, speed_mm_s * 1e-3, cfg.tension.min,
               cfg.tension.max if tension_max is None else tension_max)
    duration = abs(mm) / speed_mm_s + HOLD_S + 0.1
    sc = scenario.model_copy(update={"duration": duration, "collisions": [], "name": f"jog-{cable}"})
    out = run(cfg, sc, out_dir, clock="lockstep" if plant == "inline" else "realtime", rerun_mode="off",
              plant=plant, jog=move)
    rec, i = out.recorder, cable - 1
    q, tau = rec["q"], rec["tau_m"]
    r_d = cfg.winch.drum_radius
    others = np.delete(np.abs(tau[-1] - tau[0]), i)
    return {"cable": cable, "commanded_mm": round(-move.offset * r_d * 1e3, 3), "asked_mm": mm,
            "measured_mm": round(float(-(q[-1, i] - q[0, i]) * r_d * 1e3), 3),
            "tension_before_n": round(float(tau[0, i]), 2), "tension_after_n": round(float(tau[-1, i]), 2),
            "others_change_max_n": round(float(others.max()), 2), "ended": move.stopped or "run ended",
            "t_ended_s": move.t_stopped, "supervisor_mode": out.summary["supervisor_mode"], "out": str(out_dir)}


def format_jog(r: dict) -> str:
    return (f"jog cable {r['cable']}: asked {r['asked_mm']:g} mm, commanded {r['commanded_mm']:g} mm, the encoder "
            f"saw {r['measured_mm']:g} mm ({r['ended']}"
            + (f" at {r['t_ended_s']:.2f} s" if r["t_ended_s"] is not None else "") + ")\n"
            f"  tension {r['tension_before_n']:g} -> {r['tension_after_n']:g} N; the others moved by at most "
            f"{r['others_change_max_n']:g} N; supervisor {r['supervisor_mode']}; the run in {r['out']}")
