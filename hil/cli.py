"""The `hil` command: run, evaluate, emulate, hub, bus-load, check-trajectory (docs/decisions.md has the contracts).

Exit codes: 0 done; 1 a run or check that failed (one line of why); 2 bad input, printed as the one
line `error: FILE: KEY: REASON` (config, scenario, DBC, bus load) or `error: --OPTION: REASON`."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import NoReturn

import numpy as np

from hil import __version__
from hil.config import DATA, DEFAULT_CONFIG, load_config
from hil.errors import INPUT_ERRORS, ConfigError, RunError
from hil.scenario import Scenario, default_scenario, load_scenarios

MAX_DURATION_S = 7 * 24 * 3600.0     # a week: longer is a typing error, not a run


def packaged(path: str, folder: Path) -> Path:
    """`path` itself if it exists, else the packaged file of that name (`demo` -> scenarios/demo.yaml)."""
    given = Path(path)
    if given.exists() or given.parent != Path("."):
        return given
    for candidate in (folder / path, folder / f"{path}.yaml"):
        if candidate.is_file():
            return candidate
    return given


def _duration(text: str) -> float:
    """A run length in seconds: finite, above 0, at most a week."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number of seconds: {text!r}") from None
    if not (0.0 < value <= MAX_DURATION_S):
        raise argparse.ArgumentTypeError(f"{text} s: must be above 0 and at most {MAX_DURATION_S:g} s (a week)")
    return value


def _jobs(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value}: at least 1 worker")
    return value


def _scenario(args: argparse.Namespace, cfg) -> Scenario:
    if args.scenario is None:
        return default_scenario(args.duration or sum(cfg.trajectory.durations))
    args.scenario = str(packaged(args.scenario, DATA / "scenarios"))
    scenarios = load_scenarios(args.scenario)
    if not scenarios:
        raise ConfigError(args.scenario, "(top level)", "no scenario in the file")
    if args.name:
        named = [s for s in scenarios if s.name == args.name]
        if not named:
            raise ConfigError(args.scenario, "name", f"no scenario named {args.name!r}")
        return named[0]
    return scenarios[0]


def cmd_run(args: argparse.Namespace) -> int:
    from hil.run import run

    cfg = load_config(args.config)
    if args.rerun == "spawn" and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        print("warning: --rerun spawn needs a display (no DISPLAY or WAYLAND_DISPLAY): saving the recording "
              "instead", file=sys.stderr)
        args.rerun = "save"
    scenario = _scenario(args, cfg)
    out = Path(args.out) if args.out else Path("runs") / f"{scenario.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    # The line on stderr says the loop starts now (a harness waits for it, tools/two_process.py).
    result = run(cfg, scenario, out, clock=args.clock, duration=args.duration, rerun_mode=args.rerun,
                 emulate=args.plant == "inline",
                 on_start=lambda: print(f"started: {scenario.name}, {args.clock}", file=sys.stderr, flush=True))
    s = result.summary
    tr, tm, te = s["tracking"], s["timing"], s["tension"]
    print(f"{s['scenario']}: {s['ticks']} ticks ({s['duration_s']} s simulated) in {s['wall_s']} s wall, "
          f"{s['realtime_factor']}x real time, clock {s['clock']}")
    print(f"  tracking: rms {tr['position_rms_mm']} mm, max {tr['position_max_mm']} mm, "
          f"orientation max {tr['orientation_max_deg']} deg")
    print(f"  desired tension {te['desired_min_n']}..{te['desired_max_n']} N, QP failures {te['qp_failures']}")
    print(f"  tick p50 {tm['tick_p50_us']} us, p99 {tm['tick_p99_us']} us, deadline misses {tm['deadline_misses']}")
    for ev in s["events"]:
        extra = ", ".join(f"{k} {v}" for k, v in ev.items() if k not in ("t", "kind", "cable", "detail"))
        print(f"  {ev['t']:8.3f} s  {ev['kind']:<16} cable {ev.get('cable', '-')}  {extra}")
    for c in s["collisions"]:
        print(f"  collision on cable {c['cable_true']} at {c['t_onset']} s: detected {c['t_detected']} s "
              f"(latency {c['detection_latency_s']} s), identified cable {c['cable_identified']}, {c['severity']}, "
              f"strategy {c['strategy']}; peak contact {c['peak_contact_force_n']} N, peak tension "
              f"{c['peak_tension_n']} N, relief after {c['time_to_relief_s']} s; end detected "
              f"{c['t_end_detected']} s (true end {c['t_end_true']} s)")
    print(f"  false alarms: {s['false_alarms']}")
    print(f"  wrote {out}/summary.json, {out}/can.log" + (f", {out}/recording.rrd" if args.rerun == "save" else ""))
    return 0


def _floats(text: str) -> list[float]:
    """"3,4,5" or "2:10:0.5" (start:stop:step, stop included)."""
    try:
        if ":" in text:
            a, b, step = (float(x) for x in text.split(":"))
            if step <= 0 or b < a:
                raise ValueError
            if not all(np.isfinite((a, b, step))) or (b - a) / step > 1000:
                raise ValueError
            values = [round(float(x), 6) for x in np.arange(a, b + step / 2, step)]
        else:
            values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a list of thresholds: {text!r} (say 3,4,5 or 2:10:0.5)") from None
    bad = [x for x in values if not (0.0 < x < 1e3)]
    if bad:
        raise argparse.ArgumentTypeError(f"thresholds must be finite newtons above 0 and under 1000, got {bad}")
    return values


def cmd_evaluate(args: argparse.Namespace) -> int:
    from hil.evaluation.sweep import evaluate, format_report, write_json

    args.scenarios = str(packaged(args.scenarios, DATA / "scenarios"))
    rep = evaluate(args.config, args.scenarios, identifier=args.identifier, jobs=args.jobs,
                   plots=Path(args.plots) if args.plots else None, thresholds=args.thresholds or (),
                   keep=Path(args.keep_runs) if args.keep_runs else None, progress=not args.no_progress)
    print(format_report(rep))
    if args.json:
        write_json(Path(args.json), rep)
        print(f"wrote {args.json}")
    if args.plots:
        print(f"wrote {len(rep['plots'])} plots in {args.plots}")
    return 1 if rep["errors"] else 0


def cmd_emulate(args: argparse.Namespace) -> int:
    """The emulated plant alone, in real time on the configured buses."""
    from hil.drivers.bus import open_buses
    from hil.drivers.endpoints import PlantEndpoint
    from hil.plant.emulated import EmulatedPlant
    from hil.plant.faults import FaultInjector
    from hil.plant.physics import Plant
    from hil.run import layout_of
    from hil.runtime.clock import RealtimeClock

    cfg = load_config(args.config)
    scenario = _scenario(args, cfg)
    buses = open_buses(cfg.can.channels)
    faults = FaultInjector(scenario.faults, cfg.period, scenario.seed) if scenario.faults else None
    plant = EmulatedPlant(Plant(cfg, scenario), PlantEndpoint(layout_of(cfg), buses, rate_hz=cfg.control.rate_hz),
                          faults)
    n = round((args.duration or scenario.duration) * cfg.control.rate_hz)
    late = 0
    print(f"emulating {scenario.name} for {n} ticks on {[c.channel for c in cfg.can.channels]}", flush=True)
    clock = RealtimeClock(cfg.period)
    t0 = time.perf_counter()
    clock.start()
    plant.publish(0.0)
    try:
        for k in range(n):
            tick = clock.wait(k + 1)
            plant.step(tick.stamp)
            late += clock.late(tick, 0.0, time.perf_counter())
    except KeyboardInterrupt:
        pass
    finally:
        for b in buses.values():
            b.shutdown()
    wall = time.perf_counter() - t0
    print(json.dumps({"ticks": plant.tick, "wall_s": round(wall, 3), "late_ticks": late,
                      "frames": plant.endpoint.counters.as_dict()}))
    return 0


def cmd_hub(args: argparse.Namespace) -> int:
    """A python-can-remote hub on 127.0.0.1: one port per channel, each a virtual bus."""
    import threading

    from can_remote.server import RemoteServer

    cfg = load_config(args.config)
    servers = []
    for ch in cfg.can.channels:
        url = str(ch.channel)
        if ch.interface != "remote" or not url.startswith("ws://127.0.0.1:"):
            raise ConfigError(cfg.source, "can.channels", "the hub serves remote channels on ws://127.0.0.1:PORT/")
        port = int(url.rsplit(":", 1)[1].strip("/"))
        srv = RemoteServer("127.0.0.1", port, channel=f"hub-{ch.name}", interface="virtual",
                           receive_own_messages=False)
        servers.append(srv)
        threading.Thread(target=srv.serve_forever, daemon=True).start()
        print(f"hub: {ch.name} on {url}", flush=True)
    try:
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        return 0
    finally:
        for s in servers:
            s.shutdown()


def cmd_bus_load(args: argparse.Namespace) -> int:
    from hil.drivers.busload import bus_loads, check_loads, format_loads
    from hil.run import layout_of

    cfg = load_config(args.config)
    loads = bus_loads(layout_of(cfg), cfg.can.channels, cfg.control.rate_hz)
    print(f"bus load at {cfg.control.rate_hz:g} Hz, worst-case bit stuffing:")
    print(format_loads(loads))
    for w in check_loads(loads, cfg.source):
        print(f"warning: {w}")
    return 0


def cmd_check_trajectory(args: argparse.Namespace) -> int:
    from hil.runtime.feasibility import check_trajectory, format_check
    from hil.runtime.model import build_robot
    from hil.runtime.trajectory import QuinticTrajectory

    cfg = load_config(args.config)
    chk = check_trajectory(cfg, build_robot(cfg), QuinticTrajectory.from_config(cfg.trajectory), args.step)
    print(format_check(chk))
    return 0 if chk.within_margin else 1


class _Parser(argparse.ArgumentParser):
    """argparse with its errors as the one line `error: --OPTION: REASON` (exit 2), not usage and a message."""

    def error(self, message: str) -> NoReturn:
        print(f"error: {message.removeprefix('argument ')}", file=sys.stderr)
        raise SystemExit(2)


def parser() -> argparse.ArgumentParser:
    p = _Parser(prog="hil", description=__doc__.splitlines()[0],
                epilog="A file option also takes a packaged file's name: --config two-process, --scenario demo.")
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def common(sp: argparse.ArgumentParser, scenario: bool = True) -> None:
        sp.add_argument("--config", default=str(DEFAULT_CONFIG), metavar="PATH",
                        help="the robot's config, YAML (default: CRAFT, craft.yaml)")
        if scenario:
            sp.add_argument("--scenario", metavar="PATH",
                            help="scenario file, YAML: presses and faults (default: the trajectory, no collision)")
            sp.add_argument("--name", help="which scenario of the file (default: the first)")
            sp.add_argument("--duration", type=_duration, metavar="S",
                            help="seconds to run, above 0 (default: the scenario's)")

    r = sub.add_parser("run", help="the supervisor against the emulated plant (or the rig)")
    common(r)
    r.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep",
                   help="lockstep: simulated time, as fast as the CPU allows (default); realtime: the wall clock")
    r.add_argument("--rerun", choices=("off", "spawn", "serve", "save"), default="save",
                   help="Rerun recording: save to DIR/recording.rrd (default), spawn a local viewer, serve a web "
                        "viewer on 127.0.0.1, or off")
    r.add_argument("--out", metavar="DIR", help="where the run's files go (default: runs/<scenario>-<time>)")
    r.add_argument("--plant", choices=("inline", "none"), default="inline",
                   help="inline: the emulated plant in this process (default); none: the plant is elsewhere "
                        "(hil emulate, or the rig)")
    r.add_argument("--no-plant", dest="plant", action="store_const", const="none", help="the same as --plant none")
    r.set_defaults(func=cmd_run)
    v = sub.add_parser("evaluate", help="every scenario of a file in lock-step, in parallel: metrics and plots")
    v.add_argument("--config", default=str(DEFAULT_CONFIG), metavar="PATH",
                   help="the robot's config, YAML (default: CRAFT, craft.yaml)")
    v.add_argument("--scenarios", required=True, metavar="PATH", help="scenario file, YAML")
    v.add_argument("--identifier", default="all",
                   help="manage with this identifier (largest, gx, composite, wrench), or all: manage with the "
                        "configured one and score every identifier on the same runs (default)")
    v.add_argument("--json", metavar="PATH", help="write the whole report here")
    v.add_argument("--plots", metavar="DIR", help="folder for the PNG figures")
    v.add_argument("--jobs", type=_jobs, metavar="N", help="runs at once, 1 or more (default: the cores)")
    v.add_argument("--thresholds", type=_floats, metavar="LIST",
                   help="detection thresholds to sweep, N: 3,4,5 or 2:10:0.5 (start:stop:step); one more run each")
    v.add_argument("--keep-runs", metavar="DIR", help="keep every run's folder (summary.json, can.log) here")
    v.add_argument("--no-progress", action="store_true", help="no progress bar")
    v.set_defaults(func=cmd_evaluate)
    e = sub.add_parser("emulate", help="the emulated plant alone on the configured buses, in real time")
    common(e)
    e.set_defaults(func=cmd_emulate)
    h = sub.add_parser("hub", help="serve the configured remote channels on 127.0.0.1 (two-process runs)")
    common(h, scenario=False)
    h.set_defaults(func=cmd_hub)
    b = sub.add_parser("bus-load", help="load of every CAN channel at the loop rate")
    common(b, scenario=False)
    b.set_defaults(func=cmd_bus_load)
    c = sub.add_parser("check-trajectory", help="desired tensions within bounds; Strategy 1 workspace per cable")
    common(c, scenario=False)
    c.add_argument("--step", type=_duration, default=0.01, metavar="S", help="sampling step, seconds (default 0.01)")
    c.set_defaults(func=cmd_check_trajectory)
    return p


def main(argv: list[str] | None = None) -> int:
    """Parse, run one command, and turn every error of hil.errors into its one line and exit code."""
    args = parser().parse_args(argv)
    if getattr(args, "config", None) is not None:
        args.config = str(packaged(args.config, DATA))
    try:
        return args.func(args)
    except INPUT_ERRORS as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except RunError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
