"""`hil check-config`: a config and its DBC checked together before a rig is powered, each finding with its fix.

What is checked (one Finding each, `ok` or not, with the value seen and what to change):
- the layout: the DBC compiles and the channels carry every cable's torque, encoder and tension once (else the
  LayoutError of hil.drivers.codec, one line);
- each sensor signal's range and resolution against what the controller needs: torques covering +-winch.torque_max
  with a step under a tenth of a newton of cable tension at the drum; tensions covering the dynamometer's full scale
  (can.checks.tension_max) and tau_max + T_h, in steps under T_h / 100; encoders covering every drum angle the frame
  allows (its longest diagonal wound on or off the drum), in steps under the encoder's own count;
- cycle times: every cable frame at the loop's period (the DBC's GenMsgCycleTime);
- frame ids outside CANopen's predefined connection set (NMT, SYNC, EMCY, TIME, PDOs, SDOs, heartbeat of node ids
  1-127), so that CANopen drives can share the bus;
- the bus load of every channel (hil.drivers.busload: over 70 % warned, over 100 % refused);
- the optional frames present or not (SUPERVISOR_STATUS, PLANT_STATUS, ESTOP_STATUS), and what their absence means;
- with CiA 402 drives, their EDS (drives.eds) against the objects their start-up writes and maps.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from hil.config import Config
from hil.drivers.busload import MAX_LOAD, WARN_LOAD, bus_loads
from hil.drivers.codec import Layout, MessageCodec

# CANopen's predefined connection set for node ids 1-127 (CiA 301): (first id, last id, what).
CANOPEN_RANGES = ((0x000, 0x000, "NMT"), (0x080, 0x080, "SYNC"), (0x081, 0x0FF, "EMCY"), (0x100, 0x100, "TIME"),
                  (0x181, 0x57F, "PDO"), (0x581, 0x67F, "SDO"), (0x701, 0x77F, "heartbeat"))
OPTIONAL = {"SUPERVISOR_STATUS": "the plant (or the drives' gateway) hears no supervisor heartbeat",
            "PLANT_STATUS": "no plant heartbeat, and the drives cannot say they timed out (PLANT_FLAGS)",
            "ESTOP_STATUS": "no e-stop input: the supervisor does not hear the safety controller (docs/rig.md)"}


@dataclass(frozen=True)
class Finding:
    what: str
    value: str
    ok: bool
    fix: str = ""


def canopen_clash(frame_id: int) -> str | None:
    """The CANopen object whose predefined id range holds frame_id, or None."""
    return next((what for lo, hi, what in CANOPEN_RANGES if lo <= frame_id <= hi), None)


def signal_span(codec: MessageCodec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(lowest, highest, step) of each value signal of a frame, in physical units."""
    a = codec.raw_min * codec.scale + codec.offset
    b = codec.raw_max * codec.scale + codec.offset
    return np.minimum(a, b), np.maximum(a, b), np.abs(codec.scale)


def frame_diagonal(cfg: Config) -> float:
    """m: the longest distance between two exit points (no cable inside the frame is longer)."""
    pts = [np.asarray(p, float) for p in cfg.robot.exit_points.values()]
    return max(float(np.linalg.norm(a - b)) for a, b in itertools.combinations(pts, 2))


def _range_finding(kind: str, codecs: list[MessageCodec], need_lo: float, need_hi: float, step_max: float,
                   unit: str, why: str) -> Finding:
    lo = min(float(signal_span(c)[0].min()) for c in codecs)
    hi = max(float(signal_span(c)[1].max()) for c in codecs)
    step = max(float(signal_span(c)[2].max()) for c in codecs)
    ok = lo <= need_lo and hi >= need_hi and step <= step_max
    value = f"{lo:g}..{hi:g} {unit} in steps of {step:g} (needs {need_lo:g}..{need_hi:g}, steps <= {step_max:.3g})"
    fix = "" if ok else f"widen or refine the {kind} signals' scale and length in the DBC ({why})"
    return Finding(f"{kind} signals", value, ok, fix)


def check(cfg: Config, layout: Layout) -> list[Finding]:
    """Every finding for this config and its compiled layout (see the module docstring)."""
    out: list[Finding] = []
    kinds = {k: layout.of_kind(k) for k in ("TORQUE", "ENCODER", "TENSION")}
    out.append(Finding("layout", f"{len(layout.messages)} frames on {len(cfg.can.channels)} channel(s), every "
                                 "cable's torque, encoder and tension carried once", True))
    w, t, s = cfg.winch, cfg.tension, cfg.safety
    out.append(_range_finding("torque", kinds["TORQUE"], -w.torque_max, w.torque_max, 0.1 * w.drum_radius, "N m",
                              "winch.torque_max, and a tenth of a newton of tension at the drum"))
    full_scale = max(cfg.can.checks.tension_max, t.max + s.threshold)
    out.append(_range_finding("tension", kinds["TENSION"], 0.0, full_scale, s.threshold / 100, "N",
                              "the dynamometer's full scale, tau_max + T_h, and T_h / 100"))
    # q = (l_ref - l_u) / r_d with both lengths within the frame's diagonal, plus the encoders' own zeros
    q_max = frame_diagonal(cfg) / w.drum_radius + max((abs(o) for o in w.encoder_offsets or ()), default=0.0)
    count = 2 * math.pi / cfg.plant.encoder_counts_per_rev
    out.append(_range_finding("encoder", kinds["ENCODER"], -q_max, q_max, count, "rad",
                              "every drum angle of the frame's longest diagonal, and the encoder's count"))
    period_ms = 1e3 / cfg.control.rate_hz
    slow = [f"{c.name} {c.cycle_time_ms} ms" for k in kinds.values() for c in k
            if c.cycle_time_ms is not None and c.cycle_time_ms > period_ms + 1e-9]
    out.append(Finding("cycle times", ", ".join(slow) or f"every cable frame at the loop's {period_ms:g} ms",
                       not slow, "" if not slow else "the cable frames' GenMsgCycleTime at the loop period"))
    clashes = [f"0x{c.frame_id:03X} {c.name} ({canopen_clash(c.frame_id)})" for c in layout.messages.values()
               if canopen_clash(c.frame_id)]
    out.append(Finding("frame ids and CANopen", ", ".join(clashes) or "none in CANopen's predefined connection set",
                       not clashes, "" if not clashes else "move them to 0x001-0x07F or 0x780-0x7DF"))
    if cfg.drives.profile == "cia402":
        out.extend(cia402_findings(cfg, layout))
        loads = []
    else:
        loads = bus_loads(layout, cfg.can.channels, cfg.control.rate_hz)
    for load in loads:
        ok = load.load <= WARN_LOAD
        fix = "" if ok else ("does not fit: fewer frames or another channel" if load.load > MAX_LOAD
                             else "over 70 %: little room for retransmissions and other nodes")
        out.append(Finding(f"bus load {load.channel}", f"{100 * load.load:.1f} % of {load.bitrate / 1e6:g} Mbit/s",
                           ok, fix))
    names = {c.name for c in layout.messages.values()}
    for name, absent in OPTIONAL.items():
        out.append(Finding(name, "present" if name in names else f"absent: {absent}", True))
    return out


def cia402_findings(cfg: Config, layout: Layout) -> list[Finding]:
    """The drives' EDS against their start-up (hil.drivers.cia402_startup.check_eds), and the buses of CiA 402 drives
    against drives.ceiling at the loop rate, with what fits when they do not."""
    from hil.drivers.busload import cia402_advice, cia402_loads

    d, out = cfg.drives, [eds_finding(cfg)]
    advice = cia402_advice(layout, cfg.can.channels, cfg.control.rate_hz, d)
    for load in cia402_loads(layout, cfg.can.channels, cfg.control.rate_hz, d):
        ok = load.load <= d.ceiling
        out.append(Finding(f"bus load {load.channel} (CiA 402)", f"{100 * load.load:.1f} % of "
                           f"{load.bitrate / 1e6:g} Mbit/s", ok, "" if ok else advice))
    return out


def eds_finding(cfg: Config) -> Finding:
    """Whether every drive takes its start-up's objects, by the EDS drives.eds names (none named: said, not refused)."""
    from hil.drivers.cia402 import Scaling
    from hil.drivers.cia402_startup import EdsError, check_eds, first_of

    d = cfg.drives
    if d.eds is None:
        return Finding("drives' EDS", "none (drives.eds): the start-up's objects are not checked before it runs", True)
    eds = cfg.resolve(d.eds)
    try:
        problems = check_eds(d, eds, cfg.control.rate_hz, Scaling(d).torque_per_mille(cfg.winch.torque_max))
    except EdsError as exc:
        return Finding("drives' EDS", str(exc), False, "drives.eds: the drives' EDS file, relative to the config")
    if problems:
        return Finding("drives' EDS", first_of(problems), False,
                       "a drive that lacks an object cannot run cyclic synchronous torque as configured: "
                       "its manual's equivalent, or another drive")
    return Finding("drives' EDS", f"{eds.name}: every drive takes its start-up's objects and PDO mappings", True)


def format_findings(findings: list[Finding]) -> str:
    lines = []
    for f in findings:
        lines.append(f"  {'ok ' if f.ok else 'fix'}  {f.what}: {f.value}" + (f"\n       -> {f.fix}" if f.fix else ""))
    return "\n".join(lines)
