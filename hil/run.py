"""One run, composed: config + scenario -> buses, endpoints, CAN log, supervisor,
(emulated plant), loop -> summary.json, CAN log and Rerun recording in the run's
directory. Whatever ends the run (its duration, Ctrl-C, SIGTERM, an exception),
everything recorded until then is written."""

from __future__ import annotations

import contextlib
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote

import numpy as np

from hil.config import Config
from hil.drivers.bus import open_buses
from hil.drivers.busload import bus_loads, check_loads
from hil.drivers.canlog import CanLog
from hil.drivers.codec import load_layout
from hil.drivers.endpoints import PlantEndpoint, SupervisorEndpoint
from hil.evaluation.records import Recorder
from hil.evaluation.summary import RunFacts, build_summary, write_summary
from hil.plant.emulated import EmulatedPlant
from hil.plant.faults import FaultInjector
from hil.plant.physics import Plant
from hil.runtime.loop import LoopResult, run_loop
from hil.runtime.supervisor import Supervisor
from hil.runtime.trajectory import QuinticTrajectory
from hil.scenario import Scenario
from hil.telemetry.flusher import TelemetryProcess
from hil.telemetry.server import SERVE_GRPC_PORT, SERVE_WEB_PORT, start_server, stop_server


@dataclass
class RunOutput:
    summary: dict
    recorder: Recorder
    out_dir: Path
    warnings: list[str]


def layout_of(cfg: Config):
    return load_layout(cfg.resolve(cfg.can.dbc), {ch.name: ch.messages for ch in cfg.can.channels})


def trajectory_of(cfg: Config, scenario: Scenario) -> QuinticTrajectory:
    return QuinticTrajectory.from_config(scenario.trajectory or cfg.trajectory)


class _Signals:
    """SIGTERM (and SIGINT) end the loop at the next tick, so that the run writes everything;
    SIGUSR1 is the operator's reset out of a protective stop or a fault."""

    def __init__(self, on_reset=lambda: None) -> None:
        self.received: str | None = None
        self.on_reset = on_reset
        self._old: dict[int, object] = {}

    def __enter__(self) -> _Signals:
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1):
            with contextlib.suppress(ValueError):   # not the main thread: leave the handlers alone
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, _frame: object) -> None:
        if signum == signal.SIGUSR1:
            self.on_reset()
        else:
            self.received = signal.Signals(signum).name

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


def run(cfg: Config, scenario: Scenario, out_dir: Path, clock: str = "lockstep", duration: float | None = None,
        rerun_mode: str = "save", emulate: bool = True, identifier: str | None = None,
        on_start: Callable[[], None] = lambda: None) -> RunOutput:
    """`on_start` is called once everything is built, just before the first tick."""
    out_dir.mkdir(parents=True, exist_ok=True)
    cfg = with_scenario_safety(cfg, scenario, identifier)
    layout = layout_of(cfg)
    warnings = check_loads(bus_loads(layout, cfg.can.channels, cfg.control.rate_hz))
    for w in warnings:
        print(f"warning: {w}", file=sys.stderr)
    duration = scenario.duration if duration is None else duration
    n_ticks = round(duration * cfg.control.rate_hz)
    rec = Recorder(n_ticks, shared=rerun_mode != "off")
    log = CanLog(out_dir / "can.log")
    sup_buses = open_buses(cfg.can.channels)
    plant_buses = open_buses(cfg.can.channels) if emulate else {}
    rate = cfg.control.rate_hz
    sup = Supervisor(cfg, SupervisorEndpoint(layout, sup_buses, log, rate), trajectory_of(cfg, scenario))
    faults = FaultInjector(scenario.faults, cfg.period, scenario.seed) if scenario.faults else None
    plant = (EmulatedPlant(Plant(cfg, scenario), PlantEndpoint(layout, plant_buses, rate_hz=rate), faults)
             if emulate else None)
    result = LoopResult(0, 0.0, 0, None)
    server, server_url = None, None
    if rerun_mode == "serve":
        server = start_server(SERVE_GRPC_PORT, SERVE_WEB_PORT)
        server_url = f"rerun+http://127.0.0.1:{SERVE_GRPC_PORT}/proxy"
        print(f"rerun: web viewer at http://127.0.0.1:{SERVE_WEB_PORT}/?url=" + quote(server_url, safe=""))
    telemetry = None
    if rerun_mode != "off":
        telemetry = TelemetryProcess(rec, cfg, rerun_mode, out_dir, scenario.name, [sup.safety.events, sup.events],
                                     realtime=clock == "realtime", server_url=server_url).start()
    batches = 0
    started = time.perf_counter()
    try:
        with _Signals(on_reset=sup.request_reset) as sigs:
            on_start()
            result = run_loop(sup, plant, n_ticks, clock, recording(rec, plant), should_stop=lambda: sigs.received)
    except BaseException as exc:       # written below, then re-raised
        result = LoopResult(rec.count, time.perf_counter() - started, int(np.nansum(rec["late"])),
                            f"exception: {type(exc).__name__}: {exc}")
        raise
    finally:
        sup.finalize()
        log.close()
        for b in (*sup_buses.values(), *plant_buses.values()):
            b.shutdown()
        if telemetry is not None:
            batches = telemetry.close()  # the last batch: the recording is complete up to the stop
        rec.release()
        summary = build_summary(rec, result, clock, scenario, RunFacts(
            cfg.period, sup.controller.qp_failures, sup.missing_measurements,
            sorted(sup.safety.events + sup.events, key=lambda e: e["t"]), sup.mode,
            {"frames_logged": log.count, "supervisor": sup.endpoint.counters.as_dict(),
             "rejected": sup.endpoint.rejections.as_dict(), "log": "can.log"},
            {"mode": rerun_mode, "batches": batches}))
        write_summary(out_dir / "summary.json", summary)
        if server is not None:
            stop_server(server)
    return RunOutput(summary, rec, out_dir, warnings)
