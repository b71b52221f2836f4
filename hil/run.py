"""One run, composed: config + scenario -> buses, endpoints, CAN log, supervisor,
(emulated plant), loop -> summary.json, CAN log and Rerun recording in the run's
directory. Whatever ends the run (its duration, Ctrl-C, SIGTERM, an exception),
everything recorded until then is written."""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import errno
import fcntl
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote

import numpy as np
import yaml

from hil.config import NAMED_FILES, Config
from hil.drivers.bus import open_buses
from hil.drivers.busload import bus_loads, check_loads
from hil.drivers.canlog import CanLog
from hil.drivers.codec import Layout, load_layout
from hil.drivers.endpoints import Endpoint, PlantEndpoint, SupervisorEndpoint
from hil.entry import reset_before_the_loop
from hil.errors import ConfigError, RunError
from hil.evaluation.chunks import FOLDER, ChunkWriter, RunRecord, RunRows, WriterProcess, rewrite_parts
from hil.evaluation.records import Recorder
from hil.evaluation.summary import RunFacts, RunStats, build_summary, write_summary
from hil.plant.emulated import EmulatedPlant, TruthLog, emulate
from hil.plant.faults import FaultInjector
from hil.plant.physics import Plant
from hil.runtime import realtime
from hil.runtime.feasibility import first_infeasible
from hil.runtime.jog import Jog
from hil.runtime.loop import LoopResult, run_loop
from hil.runtime.model import build_robot
from hil.runtime.supervisor import Supervisor
from hil.runtime.trajectory import QuinticTrajectory, SampledTrajectory
from hil.scenario import Scenario, for_robot
from hil.telemetry.flusher import TelemetryProcess
from hil.telemetry.server import SERVE_GRPC_PORT, SERVE_WEB_PORT, start_server, stop_server
from hil.trajectory_file import load_trajectory


@dataclass
class RunOutput:
    summary: dict
    recorder: RunRows         # every row of the run (from DIR/record, then the ring)
    out_dir: Path
    warnings: list[str]


def layout_of(cfg: Config):
    return load_layout(cfg.resolve(cfg.can.dbc), {ch.name: ch.messages for ch in cfg.can.channels}, cfg.n_cables)


def trajectory_of(cfg: Config, scenario: Scenario) -> QuinticTrajectory | SampledTrajectory:
    """The scenario's trajectory: its file (checked: hil.trajectory_file), its waypoints, or the config's."""
    if scenario.trajectory_file is not None:
        return load_trajectory(scenario.trajectory_file, cfg.trajectory.limits)
    return QuinticTrajectory.from_config(scenario.trajectory or cfg.trajectory)


class _Signals:
    """SIGTERM, SIGINT and SIGHUP end the loop at the next tick, so that the run writes everything; SIGXCPU
    (the real-time CPU-time bound) too, after leaving SCHED_FIFO; SIGUSR1 is the operator's reset out of a
    protective stop or a fault."""

    def __init__(self) -> None:
        self.received: str | None = None
        self.count = 0                    # ending signals received: a second one while finishing means hurry
        self.on_reset: Callable[[], None] = self.ignore_reset
        self._old: dict[int, object] = {}

    def __enter__(self) -> _Signals:
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1, signal.SIGHUP, signal.SIGXCPU):
            with contextlib.suppress(ValueError):   # not the main thread: leave the handlers alone
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    @staticmethod
    def ignore_reset() -> None:
        reset_before_the_loop()

    def _handle(self, signum: int, _frame: object) -> None:
        if signum == signal.SIGUSR1:
            self.on_reset()
            return
        self.count += 1
        if signum == signal.SIGXCPU:
            # The kernel's RLIMIT_RTTIME: a FIFO loop ran that long without sleeping. Leave SCHED_FIFO at
            # once (before the hard limit kills the process) and end the run with everything written.
            with contextlib.suppress(OSError):
                os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        self.received = self.received or signal.Signals(signum).name

    def wait(self, poll_s: float = 0.2) -> str:
        """Block until an ending signal comes (SIGUSR1 resets do not end it); its name."""
        while self.received is None:
            time.sleep(poll_s)
        return self.received

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


def recording(rec: Recorder, plant: EmulatedPlant | None):
    """The loop's on_tick: the tick's row, with the plant's truth beside it when the plant is here."""
    if plant is None:
        return rec.record

    def on_tick(k, t, stamp, meas, tick, stages, jitter, late) -> None:
        rec.record_truth(k, plant.plant.state, plant.plant.truth)
        rec.record(k, t, stamp, meas, tick, stages, jitter, late)

    return on_tick


def with_scenario_safety(cfg: Config, scenario: Scenario, identifier: str | None = None) -> Config:
    """The config with the scenario's (or the caller's) strategy and identifier, if it names them."""
    changes = {k: v for k, v in (("strategy", scenario.strategy),
                                 ("identifier", identifier or scenario.identifier)) if v is not None}
    return cfg.model_copy(update={"safety": cfg.safety.model_copy(update=changes)}) if changes else cfg


PR_SET_PDEATHSIG = 1
HURRIED_CLOSE_S = 5.0             # s: the telemetry's last batch, when a second signal asks to finish fast
PLANT_READY_TIMEOUT_S = 180.0     # s: a plant process compiling its kernel cold on a busy machine
PLANT_STDERR = "plant-stderr.log"  # the plant process's stderr, in the run's folder
PLANT_STOP_TIMEOUT_S = 20.0


def scenario_file(scenario: Scenario, path: Path) -> Path:
    """The scenario as a one-scenario file (what a plant process is given)."""
    path.write_text(yaml.safe_dump([scenario.model_dump(mode="json", exclude_none=True)], sort_keys=False))
    return path


def config_file(cfg: Config, path: Path) -> Path:
    """The config as a file that stands alone (its DBC and the drives' EDS by absolute path)."""
    data = cfg.model_dump(mode="json", exclude={"source"})
    for section, key in NAMED_FILES:
        if (named := data[section].get(key)) is not None:
            data[section][key] = str(cfg.resolve(named))
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@dataclass
class PlantProcess:
    """`hil emulate` in a process of its own, for one run: started, waited for, stopped, its truth read back."""

    proc: subprocess.Popen
    truth: Path

    @classmethod
    def start(cls, cfg: Config, scenario: Scenario, out_dir: Path, duration: float, rt: bool) -> PlantProcess:
        """Started on the config's buses; returns once it publishes (RunError if it dies or never does)."""
        truth = out_dir / "plant-truth.npz"
        config = config_file(cfg, out_dir / "plant-config.yaml")
        cmd = [sys.executable, "-m", "hil.cli", "emulate", "--config", str(config),
               "--scenario", str(scenario_file(scenario, out_dir / "plant-scenario.yaml")),
               "--duration", f"{duration + 60.0:g}", "--wait-for-supervisor", "--truth", str(truth)]
        # Its stderr to a file in the run's folder: a pipe nobody reads would block the plant once full.
        with open(out_dir / PLANT_STDERR, "w") as err:
            proc = subprocess.Popen([*cmd, *(["--rt"] if rt else [])], stdout=subprocess.PIPE, stderr=err,
                                    text=True, start_new_session=True, preexec_fn=_end_with_parent)
        deadline = time.monotonic() + PLANT_READY_TIMEOUT_S
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if line.startswith("emulating"):
                print(f"plant process: pid {proc.pid}", file=sys.stderr, flush=True)
                return cls(proc, truth)
            if not line and proc.poll() is not None:
                said = (out_dir / PLANT_STDERR).read_text().strip().splitlines()[-1:]
                raise RunError(f"the plant process exited with {proc.returncode} before it ticked: {said or ''}")
        proc.kill()
        raise RunError(f"the plant process did not start within {PLANT_READY_TIMEOUT_S:g} s")

    def stop(self) -> dict:
        """SIGINT, wait, and its report (empty if it gave none); killed if it does not end."""
        with contextlib.suppress(ProcessLookupError):
            self.proc.send_signal(signal.SIGINT)
        try:
            out, _err = self.proc.communicate(timeout=PLANT_STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, _err = self.proc.communicate()
        lines = [ln for ln in out.splitlines() if ln.startswith("{")]
        return json.loads(lines[-1]) if lines else {}


def hold_drives(sup: Supervisor, peer: EmulatedPlant | None) -> dict:
    """After the last tick: the drives commanded to their holding state (Supervisor.hold_drives), and an inline
    plant stepped once to take it. What the plant report adds: drives_holding (inline), or the plant's error when
    stepping it failed (a plant that raised during the run may raise again: the run's own exception is the one
    that counts)."""
    sup.hold_drives()
    if peer is None:
        return {}
    try:
        peer.step(sup.events[-1]["t"])
    except Exception as exc:          # reported, never raised over the run's own outcome
        return {"drives_holding": False, "hold_error": f"{type(exc).__name__}: {exc}"}
    return {"drives_holding": peer.holding}


HOLD_SETTLE_S = 0.02      # s: given to the plant process after the hold command, before it is told to stop


def _end_with_parent() -> None:
    """In the plant process, before it runs: SIGTERM when the process that started it dies (no orphan plant
    left publishing on the bus)."""
    ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6").prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


BUS_FOLDER_PREFIX = "cdpr-hil-bus-"     # a run's private unix-datagram buses: tempfile's folder of this prefix


@contextlib.contextmanager
def private_buses(cfg: Config) -> Iterator[Config]:
    """The config with every unix_datagram channel in a new folder of its own, removed (with its sockets) on leaving:
    a run and its plant process share a bus that no other run is on, and leave nothing behind."""
    if not any(ch.interface == "unix_datagram" for ch in cfg.can.channels):
        yield cfg
        return
    folder = Path(tempfile.mkdtemp(prefix=BUS_FOLDER_PREFIX))
    chans = [ch.model_copy(update={"channel": str(folder / ch.name)}) if ch.interface == "unix_datagram" else ch
             for ch in cfg.can.channels]
    try:
        yield cfg.model_copy(update={"can": cfg.can.model_copy(update={"channels": chans})})
    finally:
        shutil.rmtree(folder, ignore_errors=True)


TRUTH_KEYS = ("p_true", "angles_true", "tension_true", "contact_force", "contact_cable", "contact_point",
              "contact_dir", "contact_forces")


def merge_truth(record: RunRecord, truth_file: Path, period: float) -> int:
    """The plant process's truth into the record's parts on disk (row at loop time t: the plant's row after its tick
    at t); the number of rows merged."""
    if not truth_file.exists():
        return 0
    truth = np.load(truth_file)
    merged = 0

    def with_truth(rows):
        nonlocal merged
        k = np.rint(rows["t"] / period).astype(int)
        ok = k < len(truth["t"])
        for key in TRUTH_KEYS:
            if key in truth:
                rows[key][ok] = truth[key][k[ok]]
        merged += int(ok.sum())
        return rows

    rewrite_parts(record, with_truth)
    return merged


def plant_endpoint(cfg: Config, layout, buses: dict) -> PlantEndpoint:
    """The emulated plant's side of the buses: the DBC's frames, or emulated CiA 402 drives (drives.profile)."""
    if cfg.drives.profile == "cia402":
        from hil.drivers.cia402 import Cia402PlantEndpoint

        return Cia402PlantEndpoint(layout, buses, cfg.drives, rate_hz=cfg.control.rate_hz)
    return PlantEndpoint(layout, buses, rate_hz=cfg.control.rate_hz)


def supervisor_endpoint(cfg: Config, layout, buses: dict, log: CanLog) -> SupervisorEndpoint:
    """The supervisor's side of the buses: the DBC's frames, or CiA 402 drives (drives.profile)."""
    if cfg.drives.profile == "cia402":
        from hil.drivers.cia402 import Cia402SupervisorEndpoint

        return Cia402SupervisorEndpoint(layout, buses, cfg.drives, log, cfg.control.rate_hz)
    return SupervisorEndpoint(layout, buses, log, cfg.control.rate_hz)


def start_drives(cfg: Config, sup: Supervisor, peer: EmulatedPlant | None, log: CanLog) -> None:
    """CiA 402 drives (drives.profile): their canopen start-up before the first tick (hil.drivers.cia402_startup),
    answered by the emulated drives' SDO servers when the plant is inline; said in a `drives_started` event.
    RunError (one line naming the node, its bus and the object) when a drive does not take it."""
    from hil.drivers.cia402 import Scaling
    from hil.drivers.cia402_startup import StartupError, configure

    d, rate = cfg.drives, cfg.control.rate_hz
    top = Scaling(d).torque_per_mille(cfg.winch.torque_max)
    eds = cfg.resolve(d.eds) if d.eds else None
    servers = drive_servers(cfg, peer) if peer is not None else None
    try:
        said = configure(sup.endpoint.buses, d, rate, top, log, eds)
    except StartupError as exc:
        raise RunError(f"CiA 402 start-up: {exc}") from None
    finally:
        if servers is not None:
            peer.endpoint.apply_startup(servers.stop())
    sup.events.append({"t": 0.0, "kind": "drives_started", "detail": "; ".join(said)})


def emulated_plant(cfg: Config, scenario: Scenario, layout) -> tuple[EmulatedPlant, list]:
    """The emulated plant with the scenario's faults on buses of its own (and a third party's, for a
    foreign_talker fault); the buses to shut down at the end."""
    rate = cfg.control.rate_hz
    faults = FaultInjector(scenario.faults, cfg.period, scenario.seed) if scenario.faults else None
    buses = open_buses(cfg.can.channels)
    intruder = open_buses(cfg.can.channels) if faults is not None and faults.has_foreign_talker else {}
    plant = EmulatedPlant(Plant(cfg, scenario), plant_endpoint(cfg, layout, buses), faults,
                          Endpoint(layout, intruder, rate_hz=rate) if intruder else None)
    return plant, [*buses.values(), *intruder.values()]


STARTUP_WAIT_S = 60.0     # s: how long a plant process's CiA 402 drives wait for their supervisor's start-up


def drive_servers(cfg: Config, plant: EmulatedPlant):
    """The emulated CiA 402 drives' SDO servers on the plant's buses (hil.drivers.cia402_startup.DriveServers);
    RunError (one line) for an EDS that cannot be read."""
    from hil.drivers.cia402 import Scaling
    from hil.drivers.cia402_startup import DriveServers, EdsError

    d = cfg.drives
    try:
        return DriveServers(plant.endpoint.buses, d, cfg.control.rate_hz,
                            Scaling(d).torque_per_mille(cfg.winch.torque_max), cfg.resolve(d.eds) if d.eds else None)
    except EdsError as exc:
        raise RunError(f"CiA 402 start-up: {exc}") from None


def serve_startup(servers, plant: EmulatedPlant, should_stop: Callable[[], bool],
                  timeout: float = STARTUP_WAIT_S) -> dict:
    """A plant process's drives answer the supervisor's start-up (in its own process) until every one is in NMT
    operational (or should_stop, or `timeout` s); then the servers stop and the drives take what it made of them.
    Returns {"operational": n, "configured": n, "drives": m}."""
    deadline = time.monotonic() + timeout
    while not should_stop() and time.monotonic() < deadline and not servers.all_operational():
        time.sleep(0.005)
    outcome = servers.stop()
    plant.endpoint.apply_startup(outcome)
    return {"operational": sum(op for op, _ in outcome.values()), "configured": sum(c for _, c in outcome.values()),
            "drives": len(outcome)}


def emulate_alone(cfg: Config, scenario: Scenario, duration: float, rt: bool = False,
                  wait_for_supervisor: bool = False, truth: Path | None = None) -> dict:
    """`hil emulate`: the plant on the configured buses in real time until its duration or SIGINT / SIGTERM."""
    scenario = for_robot(scenario, cfg.n_cables)
    plant, buses = emulated_plant(cfg, scenario, layout_of(cfg))
    n = round(duration * cfg.control.rate_hz)
    log = TruthLog(n, cfg.n_cables) if truth else None
    state = None
    if rt:
        settings = cfg.realtime.model_copy(update={"cpu": cfg.realtime.plant_cpu,
                                                   "priority": max(1, cfg.realtime.priority - 1)})
        state = realtime.enter(settings)
        for w in state.warnings:
            print(f"warning: real time: {w}", file=sys.stderr)
    report: dict = {}
    try:
        servers = drive_servers(cfg, plant) if cfg.drives.profile == "cia402" else None
        print(f"emulating {scenario.name} for {n} ticks on {[c.channel for c in cfg.can.channels]}", flush=True)
        with _Signals() as sigs:
            if servers is not None:
                report["drives_started"] = serve_startup(servers, plant, lambda: sigs.received is not None)
            report |= emulate(plant, cfg.period, n, wait_for_supervisor, log, lambda: sigs.received is not None,
                              cfg.realtime.spin_us * 1e-6)
    finally:
        if state is not None:
            realtime.leave(state)
        for b in buses:
            b.shutdown()
        if log is not None:
            log.save(truth)
    return report


SUMMARY_RESERVE = ".summary-reserve"
SUMMARY_RESERVE_BYTES = 1 << 20      # room for summary.json (the demo's: 4.5 kB) should the disk fill up
OUT_LOCK = ".lock"                   # held (flock) by the run writing in the folder
RUN_FILES = ("summary.json", "can.log", "recording.rrd", FOLDER, "plant-truth.npz", "plant-config.yaml",
             "plant-scenario.yaml")                     # what a run leaves in its folder (docs/decisions.md)
RUN_PATTERNS = ("can-[0-9]*.log", "recording-[0-9]*.rrd")   # its rotated parts
OWN_NAMES = (*RUN_FILES, "summary.tmp", SUMMARY_RESERVE)     # and what it writes on the way
OWN_PATTERNS = (*RUN_PATTERNS, ".recording*.optimized")


def claim_out_dir(out_dir: Path) -> int:
    """The run's hold on its folder: an exclusive lock on DIR/.lock (its descriptor, closed by the caller), after
    refusing (RunError, one line) a folder any user may write in (no sticky bit), a second run writing there, and
    any of the run's own file names there as a symbolic link (a run never writes through one)."""
    st = os.stat(out_dir)
    if st.st_mode & 0o002 and not st.st_mode & 0o1000:
        raise RunError(f"--out: {out_dir} is writable by every user (mode {st.st_mode & 0o7777:o}): another could "
                       "put links to their files in it; chmod o-w it, or give another folder")
    try:
        fd = os.open(out_dir / OUT_LOCK, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600)
    except OSError as exc:
        raise RunError(f"--out: {out_dir / OUT_LOCK}: {exc.strerror} (a symbolic link?)") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise RunError(f"--out: {out_dir}: another run is writing there; give another folder") from None
    links = [out_dir / n for n in OWN_NAMES if (out_dir / n).is_symlink()]
    links += [p for pattern in OWN_PATTERNS for p in sorted(out_dir.glob(pattern)) if p.is_symlink()]
    if links:
        os.close(fd)
        raise RunError(f"--out: {links[0]} is a symbolic link: refused (a run writes only files of its own)")
    return fd


def reserve_space(path: Path, size: int) -> Path:
    """Allocate `size` bytes at path (freed before the summary is written); RunError if the disk has not that much."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW, 0o644)
        try:
            os.posix_fallocate(fd, 0, size)
        finally:
            os.close(fd)
    except OSError as exc:
        with contextlib.suppress(OSError):
            path.unlink(missing_ok=True)
        what = "no room for the run's summary" if exc.errno == errno.ENOSPC else "cannot be written"
        raise RunError(f"--out: {path.parent}: {what} ({exc.strerror})") from None
    return path


def run(cfg: Config, scenario: Scenario, out_dir: Path, clock: str = "lockstep", duration: float | None = None,
        rerun_mode: str = "save", plant: str = "inline", identifier: str | None = None,
        on_start: Callable[[], None] = lambda: None, rt: bool = False, jog: Jog | None = None,
        keep_serving: bool = False) -> RunOutput:
    """One run into out_dir. plant: inline (the emulated plant in this process, stepped by the loop),
    process (a `hil emulate` process on the configured buses, its truth merged afterwards) or none (the rig).
    rt: real-time scheduling for the loop (hil.runtime.realtime; RealtimeError if refused).
    `on_start` is called once everything is built, just before the first tick; `jog` (hil jog) moves one drum on
    its own instead of the trajectory; `keep_serving` (rerun_mode serve) keeps the Rerun server up after the run
    until SIGINT or SIGTERM."""
    scenario = for_robot(scenario, cfg.n_cables)
    cfg = with_scenario_safety(cfg, scenario, identifier)
    duration = scenario.duration if duration is None else duration
    # A run and its plant process on buses of their own, removed afterwards (the config as it is otherwise).
    with private_buses(cfg) if plant == "process" else contextlib.nullcontext(cfg) as cfg:
        layout, warnings = _checked(cfg, scenario, plant)
        try:
            out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RunError(f"--out: {out_dir}: cannot be made ({exc.strerror})") from None
        lock = claim_out_dir(out_dir)
        try:
            reserve = reserve_space(out_dir / SUMMARY_RESERVE, SUMMARY_RESERVE_BYTES)
            try:
                with _Signals() as sigs:          # installed until the last file is closed
                    return _run(cfg, scenario, out_dir, clock, duration, rerun_mode, plant, on_start, rt, layout,
                                warnings, sigs, jog, keep_serving)
            finally:
                reserve.unlink(missing_ok=True)
        finally:
            os.close(lock)


def _checked(cfg: Config, scenario: Scenario, plant: str) -> tuple[Layout, list[str]]:
    """The checks before anything is written or moves (ConfigError, one line, for what a run cannot do); the frame
    layout and the bus-load warnings (printed)."""
    if cfg.drives.profile != "cia402" and any(f.sensor == "drive" for f in scenario.faults):
        raise ConfigError(f"scenario {scenario.name}", "faults", "a fault on sensor drive needs CiA 402 drives "
                                                              f"(drives.profile cia402 in {cfg.source})")
    if cfg.drives.profile == "cia402" and plant == "none" and not cfg.drives.try_drives_elsewhere:
        raise ConfigError(cfg.source, "drives.profile", "cia402 with --plant none: not tried on real drives yet (the "
                                                        "start-up and the cyclic path are tested against emulated "
                                                        "drives, inline and in a process of their own); "
                                                        "drives.try_drives_elsewhere: true to try (docs/rig.md)")
    layout = layout_of(cfg)
    warnings = check_loads(bus_loads(layout, cfg.can.channels, cfg.control.rate_hz))
    for w in warnings:
        print(f"warning: {w}", file=sys.stderr)
    bad = first_infeasible(build_robot(cfg), trajectory_of(cfg, scenario))
    if bad is not None:
        where = scenario.trajectory_file or (f"scenario {scenario.name}" if scenario.trajectory else cfg.source)
        raise ConfigError(where, "trajectory", f"no tension distribution within [{cfg.tension.min:g}, "
                                               f"{cfg.tension.max:g}] N holds the platform at t = {bad:.2f} s "
                                               "(hil check-trajectory tells more)")
    return layout, warnings


def _run(cfg: Config, scenario: Scenario, out_dir: Path, clock: str, duration: float, rerun_mode: str, plant: str,
         on_start: Callable[[], None], rt: bool, layout, warnings: list[str], sigs: _Signals,
         jog: Jog | None = None, keep_serving: bool = False) -> RunOutput:
    rate = cfg.control.rate_hz
    n_ticks = round(duration * rate)
    realtime_clock = clock == "realtime"
    rec = Recorder(max(2, round(cfg.record.ring_s * rate)), cfg.n_cables, shared=rerun_mode != "off" or realtime_clock)
    # The whole run's figures as the chunks go by; with the plant's truth in another process they come after it.
    # In real time the writer is a process of its own (a thread's Python work would hold the loop's GIL).
    chunk = min(round(cfg.record.chunk_s * rate), rec.capacity // 2)
    with_stats = plant != "process"
    loop_cpu = realtime.pick_cpu(cfg.realtime.cpu) if rt else None
    writer = (WriterProcess(rec, out_dir / FOLDER, chunk, with_stats, loop_cpu)
              if realtime_clock else ChunkWriter(rec, out_dir / FOLDER, chunk, RunStats() if with_stats else None))
    log = CanLog(out_dir / "can.log", round(cfg.can.log_max_mb * 1e6), cfg.can.log_keep)
    sup_buses = open_buses(cfg.can.channels)
    peer, plant_buses = emulated_plant(cfg, scenario, layout) if plant == "inline" else (None, [])
    sup = Supervisor(cfg, supervisor_endpoint(cfg, layout, sup_buses, log), trajectory_of(cfg, scenario))
    sup.jog = jog
    sup.end_t = n_ticks * cfg.period
    sup.watch("the run's record", writer.start())
    plant_process = PlantProcess.start(cfg, scenario, out_dir, duration, rt) if plant == "process" else None
    result = LoopResult(0, 0.0, 0, None)
    server, server_url = None, None
    if rerun_mode == "serve":
        server = start_server(SERVE_GRPC_PORT, SERVE_WEB_PORT, avoid_cpu=loop_cpu)
        server_url = f"rerun+http://127.0.0.1:{SERVE_GRPC_PORT}/proxy"
        print(f"rerun: web viewer at http://127.0.0.1:{SERVE_WEB_PORT}/?url=" + quote(server_url, safe=""))
    telemetry = None
    if rerun_mode != "off":
        telemetry = TelemetryProcess(rec, cfg, rerun_mode, out_dir, scenario.name, [sup.safety.events, sup.events],
                                     realtime=clock == "realtime", server_url=server_url, avoid_cpu=loop_cpu).start()
        sup.watch("telemetry", telemetry)
    telemetry_report = {"batches": 0}
    plant_report: dict = {}
    rt_state = None
    started = time.perf_counter()
    try:
        if clock == "realtime":
            sup.warm_up(collision=True)
        if rt:
            rt_state = realtime.enter(cfg.realtime)
            for w in rt_state.warnings:
                print(f"warning: real time: {w}", file=sys.stderr)
        sigs.on_reset = sup.request_reset
        if cfg.drives.profile == "cia402":
            start_drives(cfg, sup, peer, log)
        on_start()
        log.epoch = time.time()                  # the CAN log's timestamps: this instant plus the loop's time
        result = run_loop(sup, peer, n_ticks, clock, recording(rec, peer),
                          should_stop=lambda: sigs.received or sup.refusal)
    except BaseException as exc:       # written below, then re-raised
        result = LoopResult(rec.count, time.perf_counter() - started, rec.late_ticks,
                            f"exception: {type(exc).__name__}: {exc}")
        raise
    finally:
        if rt_state is not None:
            realtime.leave(rt_state)
        if cfg.shutdown.hold_drives:
            plant_report.update(hold_drives(sup, peer))
        sup.finalize()
        writer.close()
        if plant_process is not None:
            if cfg.shutdown.hold_drives:
                time.sleep(HOLD_SETTLE_S)                # the plant process's drives take the hold command
            plant_report = plant_process.stop()
            merge_truth(RunRecord(out_dir / FOLDER), plant_process.truth, cfg.period)
        log.close()
        for b in (*sup_buses.values(), *plant_buses):
            b.shutdown()
        sigs.on_reset = sigs.ignore_reset
        if telemetry is not None:
            # The last batch: the recording is complete up to the stop (a second signal: hurry).
            telemetry.close(timeout=HURRIED_CLOSE_S if sigs.count > 1 else 120.0)
            telemetry_report = telemetry.as_dict()
        rec.release()
        rows = RunRows(RunRecord(out_dir / FOLDER), rec, writer.written)
        summary = build_summary(rows, result, clock, scenario, RunFacts(
            cfg.period, sup.controller.qp_failures, sup.missing_measurements,
            sorted(sup.safety.events + sup.events, key=lambda e: e["t"]), sup.mode,
            {**log.as_dict(), "supervisor": sup.endpoint.counters.as_dict(),
             **({"plant": peer.endpoint.counters.as_dict()} if peer is not None else {}),
             "rejected": sup.endpoint.rejections.as_dict()},
            {"mode": rerun_mode, **telemetry_report},
            {"mode": plant, **({"process": plant_report} if plant_process is not None else plant_report)},
            {"applied": rt_state.applied, "warnings": rt_state.warnings} if rt_state is not None else None,
            writer.as_dict(), log.epoch or None, sup.robot, cfg.safety.slack_tension), writer.stats)
        (out_dir / SUMMARY_RESERVE).unlink(missing_ok=True)     # the room kept for the summary, should the disk be full
        write_summary(out_dir / "summary.json", summary)
        if server is not None:
            if keep_serving and sigs.received is None:
                print("rerun: the run is over, the viewer still serves it; Ctrl-C to stop", file=sys.stderr,
                      flush=True)
                sigs.wait()
            stop_server(server)
    return RunOutput(summary, rows, out_dir, warnings)
