"""`hil home`: where the platform is, from the encoders and dynamometers alone, before anything moves.

The drives are sent nothing (on CRAFT's non-backdrivable winches a drive without torque holds its drum); the
supervisor's endpoint reads the sensors for the config's startup.home_s, their means give the cable lengths
(hil.runtime.forward.measured_lengths), and Gauss-Newton from the trajectory's first pose gives the pose, the RMS
residual and each cable's residual: residuals over a few tenths of a mm say a cable has slipped on its drum, has
a wrong drum radius or encoder zero, or is touched (the fit spreads one cable's error over the others, CRAFT's
twins most: docs/rig.md). With `calibrate`, the platform is taken to be at the trajectory's first pose
(a known pose: the homing position) and each encoder's offset is what it reads over the drum angle that pose and
the measured tensions give (winch.encoder_offsets, to put in the config).
"""

from __future__ import annotations

import time

import numpy as np

from hil.config import Config
from hil.drivers.bus import open_buses
from hil.drivers.endpoints import SupervisorEndpoint
from hil.errors import RunError
from hil.runtime.forward import MIN_TENSION_N, solve_pose
from hil.runtime.forward import measured_lengths as lengths_of
from hil.runtime.model import build_robot, drum_angle, igem, unstretched_length
from hil.runtime.pose import wrapped
from hil.scenario import Scenario
from hil.text import value_text

HOME_ITERATIONS = 50


def read_sensors(cfg: Config, scenario: Scenario, plant: str) -> tuple[np.ndarray, np.ndarray, int]:
    """The mean drum angles (rad) and tensions (N) over startup.home_s of readings, and how many readings: against
    the emulated plant stepped here (plant "inline", lock-step) or the rig's sensors on the configured buses
    ("none", in real time). RunError when a sensor is not heard within can.startup_timeout_s."""
    from hil.run import emulated_plant, layout_of

    rate = cfg.control.rate_hz
    layout = layout_of(cfg)
    buses = open_buses(cfg.can.channels)
    peer, plant_buses = emulated_plant(cfg, scenario, layout) if plant == "inline" else (None, [])
    endpoint = SupervisorEndpoint(layout, buses, None, rate)
    wanted, limit = max(1, round(cfg.startup.home_s * rate)), round(cfg.can.startup_timeout_s * rate)
    offsets = np.array(cfg.winch.encoder_offsets or np.zeros(cfg.n_cables), float)     # rad, taken off every reading
    qs, taus = [], []
    try:
        if peer is not None:
            peer.publish(0.0)
        t0 = time.perf_counter()
        for k in range(limit + wanted):
            now = k * cfg.period if peer is not None else time.perf_counter() - t0
            endpoint.read(now)
            q, tau = endpoint.encoder.value - offsets, endpoint.tension.value
            if np.all(np.isfinite(q)) and np.all(np.isfinite(tau)):
                qs.append(q.copy())
                taus.append(tau.copy())
                if len(qs) >= wanted:
                    break
            if peer is not None:
                peer.step(now)
            else:
                time.sleep(max(0.0, (k + 1) * cfg.period - (time.perf_counter() - t0)))
    finally:
        for b in (*buses.values(), *plant_buses):
            b.shutdown()
    if len(qs) < wanted:
        missing = [i + 1 for i in range(len(endpoint.encoder.value))
                   if not (np.isfinite(endpoint.encoder.value[i]) and np.isfinite(endpoint.tension.value[i]))]
        raise RunError(f"home: cables {missing} not heard within {cfg.can.startup_timeout_s:g} s (encoder or "
                       "dynamometer)")
    return np.mean(qs, axis=0), np.mean(taus, axis=0), len(qs)


def home(cfg: Config, scenario: Scenario, plant: str = "inline", calibrate: bool = False) -> dict:
    """The measured pose and its residuals (hil home --json): position (m), orientation_deg, residual_mm (RMS),
    cable_residual_mm {cable: mm} (None for a slack cable, left out), off_mm and off_deg from the trajectory's
    first pose, the tensions and the readings averaged; with `calibrate`, encoder_offsets_rad (the config's
    winch.encoder_offsets that make the readings the trajectory's first pose), the pose then solved with them."""
    from hil.run import trajectory_of

    robot = build_robot(cfg)
    q, tau, n = read_sensors(cfg, scenario, plant)
    first = trajectory_of(cfg, scenario)(0.0)
    offsets = None
    if calibrate:
        known = igem(robot, first.position, first.rot).length
        offset = q - drum_angle(robot, unstretched_length(known, np.maximum(tau, 0.0), robot.stiffness))
        offsets = np.array(cfg.winch.encoder_offsets or np.zeros(len(q)), float) + offset
        q = q - offset
    use = tau >= MIN_TENSION_N
    est = solve_pose(robot, lengths_of(robot, q, tau), first.position, first.angles, use, HOME_ITERATIONS)
    return {
        "position": [round(float(x), 6) for x in est.position],
        "orientation_deg": [round(float(x), 4) for x in np.degrees(est.angles)],
        "residual_mm": round(est.residual_mm, 4),
        "cable_residual_mm": {str(i + 1): (round(float(1e3 * r), 4) if np.isfinite(r) else None)
                              for i, r in enumerate(est.residual)},
        "cables_used": int(est.used.sum()),
        "off_mm": round(float(1e3 * np.linalg.norm(est.position - first.position)), 3),
        "off_deg": round(float(np.degrees(np.max(np.abs(wrapped(est.angles - first.angles))))), 4),
        "tension_n": [round(float(x), 2) for x in tau],
        "readings": n,
        "iterations": est.iterations,
        **({"encoder_offsets_rad": [round(float(x), 7) for x in offsets]} if offsets is not None else {}),
    }


def format_home(h: dict, cfg: Config) -> str:
    slack = [c for c, r in h["cable_residual_mm"].items() if r is None]
    lines = [f"measured pose: {value_text('position', h['position'])}, "
             f"{value_text('orientation_deg', h['orientation_deg'])} ({h['readings']} readings, "
             f"{h['cables_used']} cables)",
             f"  residual {h['residual_mm']} mm RMS; per cable (mm): "
             + ", ".join(f"{c}: {r}" for c, r in h["cable_residual_mm"].items() if r is not None)
             + (f"; slack, left out: {', '.join(slack)}" if slack else ""),
             f"  from the trajectory's start: {h['off_mm']} mm, {h['off_deg']} deg (a run refuses past "
             f"{cfg.startup.pose_tolerance_mm:g} mm or {cfg.startup.pose_tolerance_deg:g} deg)"]
    if "encoder_offsets_rad" in h:
        lines += ["  calibrated at the trajectory's first pose: put in the config",
                  f"    winch:\n      encoder_offsets: {h['encoder_offsets_rad']}   # rad, cables 1..{cfg.n_cables}"]
    return "\n".join(lines)
