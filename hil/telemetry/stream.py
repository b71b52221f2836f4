"""Rerun telemetry, off the 1 kHz path.

The tick only writes its row into the Recorder's preallocated arrays (hil.evaluation.records), which
live in shared memory when telemetry is on. A flusher in its own process
(`TelemetryProcess`, running `Telemetry`) wakes every `period_s` of wall time, takes the
rows written since its last batch and sends them with `rr.send_columns` (one call per
entity per batch); the 3D scene is sent decimated (every `decimate_3d` ticks). In its own
process, its Python work and Rerun's encoding never hold the loop's GIL (a thread did:
measured in docs/performance.md). The state machine's events reach it through a queue
and go out as a text log at their own time. When the run ends, a last flush sends what
is left, so a recording is complete up to the stop.

Entity paths, cables numbered 1..8:
  world/frame, world/pulleys, world/cables/cable_i (coloured by state), world/platform
  (the plant's true pose), world/platform_desired, world/hand (the plant's ground truth);
  signals/dtau/cable_i and signals/dtau/threshold, signals/g/cable_i, signals/f_eq/{value,
  end_level, severe_level}, signals/tension/{measured,desired}/cable_i, signals/tau_max/
  cable_i, signals/corrector/cable_i, signals/motor_torque/cable_i; collided/{measured,
  desired, tau_max, corrector, contact_force} (the cable being handled, NaN otherwise);
  safety/state, timing/tick_us, timing/deadline_miss, tracking/position_error_mm,
  truth/contact_force; events/<kind> (TextLog, one entity per kind of event).
Timelines: sim_time (every run), wall_time (real-time runs).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from hil.evaluation.records import Recorder
from hil.runtime.model import CableRobot, igem_reference
from hil.runtime.pose import quaternions_xyzw, rotation

CABLE_COLOURS = {"normal": (170, 170, 170), "collided": (230, 40, 40), "released": (255, 150, 0),
                 "slack": (60, 120, 255)}
SLACK_N = 0.5
EVENT_LEVELS = {"detected": "WARN", "protective_stop": "WARN", "fault": "ERROR", "infeasible": "WARN",
                "escalated": "WARN"}
SERVE_GRPC_PORT, SERVE_WEB_PORT = 9877, 9090


def blueprint() -> rrb.Blueprint:
    """The layout a run opens on: the robot in 3D, dtau with its threshold, the collided cable
    in detail and the events; the other signals in tabs."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(origin="world", name="CRAFT (3D; platform and hand: plant truth)"),
                rrb.TextLogView(origin="events", name="events"),
                row_shares=[3, 1]),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="signals/dtau", name="dtau per cable, with T_h"),
                rrb.TimeSeriesView(origin="collided", name="collided cable"),
                rrb.Tabs(
                    rrb.TimeSeriesView(origin="signals/g", name="|g(x)|"),
                    rrb.TimeSeriesView(origin="signals/f_eq", name="|f_eq|"),
                    rrb.TimeSeriesView(origin="signals/tension", name="tensions"),
                    rrb.TimeSeriesView(origin="signals/corrector", name="joint corrector"),
                    rrb.TimeSeriesView(origin="signals/motor_torque", name="motor torques"),
                    rrb.TimeSeriesView(origin="timing", name="timing"),
                    rrb.TimeSeriesView(origin="tracking", name="tracking"),
                ),
                row_shares=[2, 2, 2]),
            column_shares=[1, 1]),
        rrb.TimePanel(state="collapsed"), collapse_panels=False)


def open_stream(mode: str, out_dir: Path, name: str, server_url: str | None = None) -> rr.RecordingStream | None:
    """The recording stream of a run: save (out_dir/recording.rrd), spawn (a local viewer),
    serve (to the Rerun server of `start_server`, on 127.0.0.1 only), off."""
    if mode == "off":
        return None
    stream = rr.RecordingStream("cdpr-hil", recording_id=name)
    if mode == "save":
        stream.save(str(out_dir / "recording.rrd"), default_blueprint=blueprint())
    elif mode == "spawn":
        stream.spawn(default_blueprint=blueprint())
    elif mode == "serve":
        stream.connect_grpc(server_url, default_blueprint=blueprint())
    else:
        raise ValueError(f"unknown rerun mode {mode!r}")
    return stream


def start_server(grpc_port: int, web_port: int, *files: str) -> subprocess.Popen:
    """`rerun --serve-web` bound to 127.0.0.1 (gRPC proxy and web viewer), optionally with files;
    the CLI's usage analytics switched off first (no traffic leaves 127.0.0.1)."""
    exe = str(Path(sys.executable).with_name("rerun"))
    if not Path(exe).exists():
        exe = shutil.which("rerun") or "rerun"
    subprocess.run([exe, "analytics", "disable"], capture_output=True, check=False)
    proc = subprocess.Popen([exe, "--serve-web", "--bind", "127.0.0.1", "--port", str(grpc_port),
                             "--web-viewer-port", str(web_port), *files],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", grpc_port)) == 0:
                return proc
        if proc.poll() is not None:
            raise RuntimeError(f"rerun server exited with {proc.returncode}")
        time.sleep(0.1)
    proc.kill()
    raise RuntimeError(f"rerun server did not listen on 127.0.0.1:{grpc_port} within 20 s")


def stop_server(proc: subprocess.Popen) -> None:
    """The server and its children (the `rerun` entry point runs the real binary as a child, in
    the same process group): SIGTERM, then SIGKILL for whatever is left after 5 s."""
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGTERM)
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=5.0)
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        try:
            os.killpg(proc.pid, 0)            # anyone left in the group?
        except ProcessLookupError:
            return
        time.sleep(0.05)
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)


def cable_states(rec_slice: dict[str, np.ndarray]) -> np.ndarray:
    """Each cable's state per tick: 0 normal, 1 collided and identified, 2 being released, 3 slack."""
    n = rec_slice["tau_m"].shape[0]
    state = np.zeros((n, 8), int)
    collided = rec_slice["collided"].astype(int)
    rows = np.flatnonzero(collided > 0)
    state[rows, collided[rows] - 1] = 1
    state[rec_slice["q_offset"] < -1e-6] = 2
    state[rec_slice["tau_m"] < SLACK_N] = 3
    return state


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

    # -- static scene -------------------------------------------------------------------

    def log_static(self) -> None:
        s, lo, hi = self.stream, *self.frame
        s.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        wire = rr.components.FillMode.MajorWireframe
        s.log("world/frame", rr.Boxes3D(mins=[lo], sizes=[hi - lo], colors=[(90, 90, 90)], radii=0.01,
                                         fill_mode=wire), static=True)
        s.log("world/pulleys", rr.Points3D(self.robot.swivel_points, radii=0.04, colors=[(40, 40, 40)],
                                           labels=[str(i + 1) for i in range(8)]), static=True)
        s.log("world/platform/box", rr.Boxes3D(half_sizes=[self.box], colors=[(60, 160, 60)],
                                               fill_mode=rr.components.FillMode.Solid), static=True)
        s.log("world/platform_desired/box", rr.Boxes3D(half_sizes=[self.box], colors=[(60, 160, 60, 90)],
                                                       fill_mode=wire), static=True)
        end, severe = self.levels
        s.log("signals/f_eq/end_level", rr.SeriesLines(colors=[(40, 160, 40)], names=[f"end {end:g} N"]), static=True)
        s.log("signals/f_eq/severe_level", rr.SeriesLines(colors=[(220, 40, 40)], names=[f"severe {severe:g} N"]),
              static=True)
        s.log("signals/dtau/threshold", rr.SeriesLines(colors=[(0, 0, 0)], names=["T_h"]), static=True)
        for i in range(8):
            s.log(f"signals/dtau/cable_{i + 1}", rr.SeriesLines(names=[f"cable {i + 1}"]), static=True)

    # -- batches ------------------------------------------------------------------------

    def flush(self) -> None:
        n = self.rec.count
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
        sl = {k: a[k0:k1] for k, a in self.rec.arrays.items()}
        dtau = sl["tau_m"] - sl["tau_d"]
        for i in range(8):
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
        states = cable_states(sl)
        names = list(CABLE_COLOURS)
        for r in rows:
            self._set_time(sl, r)
            g = igem_reference(self.robot, sl["p_true"][r], rotation(sl["angles_true"][r]))
            contact = int(sl["contact_cable"][r]) if np.isfinite(sl["contact_cable"][r]) else 0
            for i in range(8):
                pts = [g.exits[i], g.anchors[i]]
                if contact == i + 1 and np.isfinite(sl["contact_point"][r, 0]):
                    pts.insert(1, sl["contact_point"][r])
                state = names[states[r, i]]
                s.log(f"world/cables/cable_{i + 1}", rr.LineStrips3D([pts], colors=[CABLE_COLOURS[state]],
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
                detail = ", ".join(f"{k} {v}" for k, v in ev.items() if k not in ("t", "kind"))
                level = EVENT_LEVELS.get(ev["kind"], "INFO")
                self.stream.log(f"events/{ev['kind']}", rr.TextLog(f"{ev['kind']}: {detail}", level=level))



def read_recording(path: str | Path, contents: list[str], index: str = "sim_time"):
    """The recording's rows for the entity patterns (e.g. "/signals/dtau/**"), as a pyarrow
    table with one column per entity and component, read back through a Rerun server on
    127.0.0.1 (rerun-sdk 0.41: the catalog API; the old rerun.dataframe is gone)."""
    with rr.server.Server(host="127.0.0.1", datasets={"run": [str(path)]}) as server:
        ds = server.client().get_dataset("run")
        return ds.filter_contents(contents).reader(index=index).to_arrow_table()


def _flusher_main(shm_name: str, n: int, cfg, mode: str, out_dir: str, name: str, server_url: str | None,
                  realtime: bool, events, stop, batches) -> None:
    """The telemetry process: attach to the run's shared record, stream it until told to stop."""
    import queue

    from hil.runtime.model import build_robot

    # Ctrl-C reaches the whole process group: the run decides when the flusher stops (it sends
    # the rest first); if the run's process dies, the flusher flushes and ends by itself.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    parent = os.getppid()
    rec = Recorder(n, attach_to=shm_name)
    stream = open_stream(mode, Path(out_dir), name, server_url)
    received: list[dict] = []
    tel = Telemetry(stream, rec, build_robot(cfg), cfg, [received], realtime)
    tel.log_static()

    def drain() -> None:
        while True:
            try:
                received.append(events.get_nowait())
            except queue.Empty:
                return

    while not stop.wait(tel.period_s) and os.getppid() == parent:
        drain()
        tel.flush()
    drain()
    tel.flush()
    stream.flush()
    stream.disconnect()
    batches.value = tel.batches


class TelemetryProcess:
    """The run's side of the telemetry process: starts it, hands it the events (a light thread
    that looks at the event lists every 0.2 s), stops it and waits for its last batch."""

    def __init__(self, rec: Recorder, cfg, mode: str, out_dir: Path, name: str, event_lists: list[list[dict]],
                 realtime: bool, server_url: str | None = None):
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        self.events, self.stop, self.batches = ctx.Queue(), ctx.Event(), ctx.Value("i", 0)
        self.event_lists, self.sent = event_lists, [0] * len(event_lists)
        self.proc = ctx.Process(target=_flusher_main, name="telemetry", daemon=True,
                                args=(rec.shared_name, rec.n, cfg, mode, str(out_dir), name, server_url, realtime,
                                      self.events, self.stop, self.batches))
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._forward_loop, name="telemetry-events", daemon=True)

    def start(self) -> TelemetryProcess:
        self.proc.start()
        self._thread.start()
        return self

    def _forward(self) -> None:
        for j, lst in enumerate(self.event_lists):
            for ev in lst[self.sent[j]:]:
                self.events.put(ev)
                self.sent[j] += 1

    def _forward_loop(self) -> None:
        while not self._done.wait(0.2):
            self._forward()

    def close(self, timeout: float = 120.0) -> int:
        """Last events, then stop and wait for the last batch; the number of batches sent."""
        self._done.set()
        self._thread.join()
        self._forward()
        self.stop.set()
        self.proc.join(timeout)
        if self.proc.is_alive():
            self.proc.terminate()
        return self.batches.value
