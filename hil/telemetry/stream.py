"""What the telemetry process sends to Rerun, batch by batch, from the run's record (and the stream it sends on).

The tick only writes its row into the Recorder's ring (hil.evaluation.records), which lives in shared
memory when telemetry is on; rows the ring overwrote before a batch took them are skipped (DIR/record has them).
A flusher in its own process (`TelemetryProcess`, running `Telemetry`) wakes every `period_s` of wall time, takes the
rows written since its last batch and sends them with `rr.send_columns` (one call per
entity per batch); the 3D scene is sent decimated (every `decimate_3d` ticks). In its own
process, its Python work and Rerun's encoding never hold the loop's GIL (a thread did:
measured in docs/performance.md). The state machine's events reach it through a queue
and go out as a text log at their own time. When the run ends, a last flush sends what
is left, so a recording is complete up to the stop.

Entity paths and timelines: hil.telemetry.layout.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import rerun as rr

from hil.evaluation.records import Recorder
from hil.palette import cable_rgb
from hil.runtime.model import CableRobot, igem_reference
from hil.runtime.pose import quaternions_xyzw, rotation
from hil.telemetry.layout import CABLE_COLOURS, EVENT_LEVELS, blueprint, cable_states
from hil.text import event_words

PER_CABLE_SERIES = ("dtau", "g", "tension/measured", "corrector", "motor_torque")   # named "cable i", its colour


def open_stream(mode: str, out_dir: Path, name: str, server_url: str | None = None,
                path: Path | None = None) -> rr.RecordingStream | None:
    """The recording stream of a run: save (to `path`, default out_dir/recording.rrd), spawn (a local viewer),
    serve (to the Rerun server of `start_server`, on 127.0.0.1 only, and saved to `path` as with save: what was
    watched live is kept), off."""
    if mode == "off":
        return None
    stream = rr.RecordingStream("cdpr-hil", recording_id=name)
    file = str(path or out_dir / "recording.rrd")
    if mode == "save":
        stream.save(file, default_blueprint=blueprint())
    elif mode == "spawn":
        stream.spawn(default_blueprint=blueprint())
    elif mode == "serve":
        stream.set_sinks(rr.GrpcSink(server_url), rr.FileSink(file), default_blueprint=blueprint())
    else:
        raise ValueError(f"unknown rerun mode {mode!r}")
    return stream


class Telemetry:
    """What the flusher sends, batch by batch, from a run's record (in the telemetry process)."""

    def __init__(self, stream: rr.RecordingStream, rec: Recorder, robot: CableRobot, cfg, events: list[list[dict]],
                 realtime: bool, period_s: float = 0.2, decimate_3d: int = 40):
        self.stream, self.rec, self.robot = stream, rec, robot
        self.threshold = cfg.safety.threshold
        self.levels = (cfg.safety.end_force, cfg.safety.severe_force)
        self.box = np.array(cfg.robot.platform_box) / 2.0
        self.frame = (np.array(cfg.robot.frame_box.min), np.array(cfg.robot.frame_box.max))
        self.events = events
        self.realtime = realtime
        self.period_s, self.decimate = period_s, decimate_3d
        self.sent = 0
        self.events_sent = [0] * len(events)
        self.wall0 = time.time()
        self.batches = 0
        self.rows_skipped = 0

    # -- static scene -------------------------------------------------------------------

    def log_static(self) -> None:
        s, lo, hi = self.stream, *self.frame
        s.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        wire = rr.components.FillMode.MajorWireframe
        s.log("world/frame", rr.Boxes3D(mins=[lo], sizes=[hi - lo], colors=[(90, 90, 90)], radii=0.01,
                                         fill_mode=wire), static=True)
        s.log("world/pulleys", rr.Points3D(self.robot.swivel_points, radii=0.04, colors=[(40, 40, 40)],
                                           labels=[str(i + 1) for i in range(self.rec.m)]), static=True)
        s.log("world/platform/box", rr.Boxes3D(half_sizes=[self.box], colors=[(60, 160, 60)],
                                               fill_mode=rr.components.FillMode.Solid), static=True)
        s.log("world/platform_desired/box", rr.Boxes3D(half_sizes=[self.box], colors=[(60, 160, 60, 90)],
                                                       fill_mode=wire), static=True)
        end, severe = self.levels
        s.log("signals/f_eq/end_level", rr.SeriesLines(colors=[(40, 160, 40)], names=[f"end {end:g} N"]), static=True)
        s.log("signals/f_eq/severe_level", rr.SeriesLines(colors=[(220, 40, 40)], names=[f"severe {severe:g} N"]),
              static=True)
        s.log("signals/dtau/threshold", rr.SeriesLines(colors=[(0, 0, 0)], names=["T_h"]), static=True)
        for i in range(self.rec.m):           # every cable in its colour, named, in every per-cable view
            colour, name = cable_rgb(i), f"cable {i + 1}"
            for path in PER_CABLE_SERIES:
                s.log(f"signals/{path}/cable_{i + 1}", rr.SeriesLines(colors=[colour], names=[name]), static=True)
            s.log(f"signals/tension/desired/cable_{i + 1}",
                  rr.SeriesLines(colors=[colour], names=[f"{name} desired"], widths=[0.75]), static=True)
            s.log(f"signals/tau_max/cable_{i + 1}",
                  rr.SeriesLines(colors=[(120, 120, 120)], names=[f"{name} tau_max"], widths=[0.75]), static=True)

    # -- batches ------------------------------------------------------------------------

    def flush(self) -> None:
        n = self.rec.count
        if self.sent < self.rec.oldest:       # the ring went round before this batch: those rows are not sent
            self.rows_skipped += self.rec.oldest - self.sent
            self.sent = self.rec.oldest
        k0 = self.sent
        if n > k0:
            self._send_rows(k0, n)
            self.sent = n
            self.batches += 1
        self._send_events()

    def _indexes(self, sl: dict[str, np.ndarray], rows: slice | np.ndarray) -> list[rr.TimeColumn]:
        idx = [rr.TimeColumn("sim_time", duration=sl["t"][rows])]
        if self.realtime:
            idx.append(rr.TimeColumn("wall_time", timestamp=self.wall0 + sl["stamp"][rows]))
        return idx

    def _scalars(self, path: str, sl: dict[str, np.ndarray], values: np.ndarray) -> None:
        self.stream.send_columns(path, indexes=self._indexes(sl, slice(None)),
                                 columns=rr.Scalars.columns(scalars=values))

    def _send_rows(self, k0: int, k1: int) -> None:
        sl = self.rec.rows(k0, k1)
        dtau = sl["tau_m"] - sl["tau_d"]
        for i in range(self.rec.m):
            c = f"cable_{i + 1}"
            self._scalars(f"signals/dtau/{c}", sl, dtau[:, i])
            self._scalars(f"signals/g/{c}", sl, sl["g"][:, i])
            self._scalars(f"signals/tension/measured/{c}", sl, sl["tau_m"][:, i])
            self._scalars(f"signals/tension/desired/{c}", sl, sl["tau_d"][:, i])
            self._scalars(f"signals/tau_max/{c}", sl, sl["tau_max"][:, i])
            self._scalars(f"signals/corrector/{c}", sl, sl["gamma_c"][:, i])
            self._scalars(f"signals/motor_torque/{c}", sl, sl["torque"][:, i])
        ones = np.ones(k1 - k0)
        self._scalars("signals/dtau/threshold", sl, self.threshold * ones)
        self._scalars("signals/f_eq/value", sl, sl["f_eq"])
        self._scalars("signals/f_eq/end_level", sl, self.levels[0] * ones)
        self._scalars("signals/f_eq/severe_level", sl, self.levels[1] * ones)
        cable = sl["collided"].astype(int)
        on = cable > 0
        pick = np.where(on, cable - 1, 0)
        rows = np.arange(k1 - k0)
        for name, key in (("measured", "tau_m"), ("desired", "tau_d"), ("tau_max", "tau_max"),
                          ("corrector", "gamma_c")):
            self._scalars(f"collided/{name}", sl, np.where(on, sl[key][rows, pick], np.nan))
        self._scalars("collided/contact_force", sl, np.where(on, sl["contact_force"], np.nan))
        self._scalars("safety/state", sl, sl["safety_state"])
        self._scalars("timing/tick_us", sl, sl["stage_s"][:, :3].sum(axis=1) * 1e6)
        self._scalars("timing/deadline_miss", sl, sl["late"])
        self._scalars("tracking/position_error_mm", sl, np.linalg.norm(sl["p_true"] - sl["p_des"], axis=1) * 1e3)
        self._scalars("tracking/measured_error_mm", sl, np.linalg.norm(sl["p_meas"] - sl["p_des"], axis=1) * 1e3)
        self._scalars("truth/contact_force", sl, sl["contact_force"])
        self._send_3d(sl, k0)

    def _send_3d(self, sl: dict[str, np.ndarray], k0: int) -> None:
        first = (-k0) % self.decimate
        rows = np.arange(first, sl["t"].shape[0], self.decimate)
        rows = rows[np.isfinite(sl["p_true"][rows, 0])]
        if rows.size == 0:
            return
        s = self.stream
        idx = self._indexes(sl, rows)
        s.send_columns("world/platform", indexes=idx,
                       columns=rr.Transform3D.columns(translation=sl["p_true"][rows],
                                                      quaternion=quaternions_xyzw(sl["angles_true"][rows])))
        ok = np.isfinite(sl["p_des"][rows, 0])
        if ok.any():
            s.send_columns("world/platform_desired", indexes=self._indexes(sl, rows[ok]),
                           columns=rr.Transform3D.columns(translation=sl["p_des"][rows[ok]],
                                                          quaternion=quaternions_xyzw(sl["angles_des"][rows[ok]])))
        ok = np.isfinite(sl["p_meas"][rows, 0])
        if ok.any():
            s.send_columns("world/platform_measured", indexes=self._indexes(sl, rows[ok]),
                           columns=rr.Transform3D.columns(translation=sl["p_meas"][rows[ok]],
                                                          quaternion=quaternions_xyzw(sl["angles_meas"][rows[ok]])))
        states = cable_states(sl)
        names = list(CABLE_COLOURS)
        for r in rows:
            self._set_time(sl, r)
            g = igem_reference(self.robot, sl["p_true"][r], rotation(sl["angles_true"][r]))
            contact = int(sl["contact_cable"][r]) if np.isfinite(sl["contact_cable"][r]) else 0
            for i in range(self.rec.m):
                pts = [g.exits[i], g.anchors[i]]
                if contact == i + 1 and np.isfinite(sl["contact_point"][r, 0]):
                    pts.insert(1, sl["contact_point"][r])
                state = names[states[r, i]]
                colour = CABLE_COLOURS[state] or cable_rgb(i)
                s.log(f"world/cables/cable_{i + 1}", rr.LineStrips3D([pts], colors=[colour],
                                                                    radii=0.008 if state == "normal" else 0.016,
                                                                    labels=[f"{i + 1} {state}"], show_labels=False))
            force = float(sl["contact_force"][r])
            if contact and np.isfinite(sl["contact_point"][r, 0]) and force > 0:
                d = sl["contact_dir"][r]
                arrow = d * 0.02 * force               # 2 cm per newton, ending at the contact point
                s.log("world/hand", rr.Arrows3D(vectors=[arrow], origins=[sl["contact_point"][r] - arrow],
                                                colors=[(255, 120, 0)], labels=[f"hand {force:.1f} N (plant truth)"]))
            else:
                s.log("world/hand", rr.Clear(recursive=False))

    def _set_time(self, sl: dict[str, np.ndarray], r: int) -> None:
        self.stream.set_time("sim_time", duration=float(sl["t"][r]))
        if self.realtime:
            self.stream.set_time("wall_time", timestamp=self.wall0 + float(sl["stamp"][r]))

    def _send_events(self) -> None:
        for j, lst in enumerate(self.events):
            new = lst[self.events_sent[j]:]
            self.events_sent[j] += len(new)
            for ev in new:
                self.stream.set_time("sim_time", duration=float(ev["t"]))
                level = EVENT_LEVELS.get(ev["kind"], "INFO")
                self.stream.log(f"events/{ev['kind']}", rr.TextLog(event_words(ev), level=level))
