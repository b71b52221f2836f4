"""The `hil` command: run, evaluate, emulate, rt-check, bus-load, check-config, check-trajectory, home, jog, export
(contracts: docs/decisions.md).

Exit codes: 0 done; 1 a run or check that failed (one line of why); 2 bad input, printed as the one
line `error: FILE: KEY: REASON` (config, scenario, DBC, bus load) or `error: --OPTION: REASON`;
`hil run` also 3 (it ended in a protective stop or a fault) and 128 + N when signal N ended it."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import sys
import time
from pathlib import Path
from typing import NoReturn

import numpy as np

from hil import __version__
from hil.config import DATA, DEFAULT_CONFIG, load_config
from hil.errors import INPUT_ERRORS, ConfigError, OptionError, RunError
from hil.scenario import Scenario, default_scenario, load_scenarios
from hil.text import collision_line, event_line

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


def _checked(cast: type, kind: str, unit: str, ok, rule: str):
    """An argparse type: `cast(text)` for which ok(value) holds (NaN and inf fail the comparisons), else the one
    line `TEXT UNIT: RULE`, or `not KIND: 'TEXT'` for text that is no number at all."""
    def parse(text: str):
        try:
            value = cast(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not {kind}: {text!r}") from None
        if not ok(value):
            raise argparse.ArgumentTypeError(f"{text}{unit}: {rule}")
        return value

    return parse


_duration = _checked(float, "a number of seconds", " s", lambda v: 0.0 < v <= MAX_DURATION_S,
                     f"must be above 0 and at most {MAX_DURATION_S:g} s (a week)")
_rate = _checked(float, "a rate in Hz", " Hz", lambda v: 1.0 <= v <= 20000.0, "must be from 1 to 20000 Hz")
_jobs = _checked(int, "a whole number", "", lambda v: v >= 1, "at least 1 worker")
_jog_mm = _checked(float, "a length in mm", " mm", lambda v: v != 0 and abs(v) <= 1000.0, "not 0, at most 1000 mm")
_jog_speed = _checked(float, "a speed in mm/s", " mm/s", lambda v: 0.0 < v <= 100.0, "above 0, at most 100 mm/s")
_tension = _checked(float, "a tension in N", " N", lambda v: 0.0 < v <= 1e4, "above 0, at most 10000 N")


def _scheduler(text: str) -> str:
    """--scheduler: local:N (N >= 1 workers here) or a scheduler's address (tcp://host:port, host:port)."""
    if text.startswith("local:"):
        n = text.removeprefix("local:")
        if not n.isdigit() or int(n) < 1:
            raise argparse.ArgumentTypeError(f"{text}: local:N with N a whole number of workers, at least 1")
        return text
    if ":" not in text:
        raise argparse.ArgumentTypeError(f"{text}: a scheduler's address (tcp://host:8786) or local:N")
    return text


def _scenario(args: argparse.Namespace, cfg) -> Scenario:
    """The scenario the options name, with --trajectory's file (checked here: a bad file is one line)."""
    sc = _named_scenario(args, cfg)
    path = getattr(args, "trajectory", None)
    if path is None:
        return sc
    from hil.trajectory_file import load_trajectory

    traj = load_trajectory(path, cfg.trajectory.limits)
    changes: dict = {"trajectory_file": str(Path(path).resolve()), "trajectory": None}
    if args.scenario is None and not args.duration:
        changes["duration"] = traj.duration
    return sc.model_copy(update=changes)


def _named_scenario(args: argparse.Namespace, cfg) -> Scenario:
    if args.scenario is None:
        return default_scenario(args.duration or sum(cfg.trajectory.durations))
    args.scenario = str(packaged(args.scenario, DATA / "scenarios"))
    scenarios = load_scenarios(args.scenario, cfg.n_cables)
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
    if args.keep_serving and args.rerun != "serve":
        raise OptionError("--keep-serving", f"only with --rerun serve (not {args.rerun})")
    if args.rerun == "serve":
        from hil.telemetry.server import SERVE_GRPC_PORT, SERVE_WEB_PORT, taken_ports

        if taken := taken_ports(SERVE_GRPC_PORT, SERVE_WEB_PORT):
            raise OptionError("--rerun", f"serve needs 127.0.0.1 ports {SERVE_GRPC_PORT} (gRPC) and {SERVE_WEB_PORT} "
                                         f"(web viewer); taken: {', '.join(map(str, taken))} (another viewer or run?)")
    wall = args.rt or args.plant in ("process", "none")       # a plant elsewhere lives on the wall clock
    clock = args.clock or ("realtime" if wall else "lockstep")
    if clock == "lockstep" and wall:
        raise OptionError("--clock", "lockstep cannot run with --rt, --plant process or --plant none: they need the "
                                     "wall clock")
    args.clock = clock
    out = Path(args.out) if args.out else Path("runs") / f"{scenario.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    earlier = [n for n in ("summary.json", "can.log", "recording.rrd", "record") if (out / n).exists()]
    if earlier and not args.force:
        raise OptionError("--out", f"{out} holds an earlier run ({', '.join(earlier)}): give another folder, "
                                   "or --force to replace it")
    if earlier:
        for path in earlier_run_files(out):
            shutil.rmtree(path) if path.is_dir() else path.unlink(missing_ok=True)
    # The line on stderr says the loop starts now (a harness waits for it, tools/two_process.py).
    result = run(cfg, scenario, out, clock=args.clock, duration=args.duration, rerun_mode=args.rerun,
                 plant=args.plant, rt=args.rt, keep_serving=args.keep_serving,
                 on_start=lambda: print(f"started: {scenario.name}, {args.clock}", file=sys.stderr, flush=True))
    s = result.summary
    tr, tm, te = s["tracking"], s["timing"], s["tension"]
    print(f"{s['scenario']}: {s['ticks']} ticks ({s['duration_s']} s simulated) in {s['wall_s']} s wall, "
          f"{s['realtime_factor']}x real time, clock {s['clock']}")
    print(f"  tracking: rms {tr['position_rms_mm']} mm, max {tr['position_max_mm']} mm, "
          f"orientation max {tr['orientation_max_deg']} deg")
    ms = tr["measured"]
    print(f"  measured pose (forward kinematics): tracking rms {ms['position_rms_mm']} mm, max "
          f"{ms['position_max_mm']} mm; its error against the truth max {ms['estimate_error_max_mm']} mm, "
          f"{ms['estimate_error_max_deg']} deg")
    print(f"  desired tension {te['desired_min_n']}..{te['desired_max_n']} N, QP failures {te['qp_failures']}")
    print(f"  tick p50 {tm['tick_p50_us']} us, p99 {tm['tick_p99_us']} us, deadline misses {tm['deadline_misses']}")
    if tm.get("compiled_in_loop"):
        print(f"  compiled inside the loop (each a stall; the warm-up missed it): {', '.join(tm['compiled_in_loop'])}")
    for ev in s["events"]:
        print(f"  {event_line(ev)}")
    for c in s["collisions"]:
        print(f"  {collision_line(c, managed_note(c))}")
    print(f"  false alarms: {s['false_alarms']}")
    for warning in collision_warnings(s):
        print(f"warning: {warning}", file=sys.stderr)
    for error in record_errors(s):
        print(f"warning: the run's record is incomplete: {error}", file=sys.stderr)
    saved = args.rerun in ("save", "serve")
    print(f"  wrote {out}/summary.json, {out}/can.log" + (f", {out}/recording.rrd" if saved else ""))
    if (s.get("stopped_by") or "").startswith("refused:"):
        print(f"error: {s['stopped_by']}", file=sys.stderr)
    return run_exit_code(s)


def earlier_run_files(out: Path) -> list[Path]:
    """What a run leaves in its folder (docs/decisions.md, "A run's folder"), as far as it is there."""
    from hil.run import RUN_FILES, RUN_PATTERNS

    return [out / n for n in RUN_FILES if (out / n).exists()] + [p for pattern in RUN_PATTERNS
                                                                 for p in sorted(out.glob(pattern))]


STOPPED_EXIT = 3      # the run went to its end but finished in a protective stop or a fault, or lost some of its record
REFUSED_EXIT = 4      # the run was refused before anything moved (the start pose: hil.runtime.supervisor)


def managed_note(c: dict) -> str:
    """ ' (cables 2 and 6 managed)' when a collision's management covered more than the identified cable."""
    cables = c.get("cables_managed") or []
    return f" (cables {' and '.join(map(str, cables))} managed)" if len(cables) > 1 else ""


def collision_warnings(s: dict) -> list[str]:
    """What the plant's truth says went wrong with a collision: the touched cable not managed, a press that
    reached 5 N of contact and was never relieved."""
    out = []
    for c in s["collisions"]:
        managed = c.get("cables_managed") or []
        if c["t_detected"] is not None and c["cable_true"] not in managed:
            out.append(f"collision on cable {c['cable_true']} at {c['t_onset']} s: cable {c['cable_true']} was not "
                       f"managed (managed: {', '.join(map(str, managed)) or 'none'}); the person kept the load")
        if (c["peak_contact_force_n"] or 0.0) >= 5.0 and c["time_to_relief_s"] is None:
            out.append(f"collision on cable {c['cable_true']} at {c['t_onset']} s: the contact force reached "
                       f"{c['peak_contact_force_n']} N and was never brought under 5 N")
    return out


def record_errors(summary: dict) -> list[str]:
    """What could not be kept of the run's record: the CAN log's, the record writer's, the telemetry's error."""
    found = [(summary.get("can") or {}).get("log_error"), (summary.get("record") or {}).get("error"),
             (summary.get("telemetry") or {}).get("error")]
    return [e for e in found if e]


def run_exit_code(summary: dict) -> int:
    """0 complete and running; 128 + the signal's number when a signal ended it (130 SIGINT, 143 SIGTERM,
    129 SIGHUP); STOPPED_EXIT when it ended in a protective stop or a fault, or lost part of its record;
    REFUSED_EXIT when it was refused at the start."""
    by = summary.get("stopped_by") or ""
    if by.startswith("refused:"):
        return REFUSED_EXIT
    if by.startswith("SIG"):
        return 128 + int(getattr(signal.Signals, by, signal.SIGTERM))
    stopped = summary.get("supervisor_mode") in ("protective_stop", "fault")
    return STOPPED_EXIT if stopped or record_errors(summary) else 0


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
    if args.executor == "dask" and args.scheduler is None:
        print("error: --scheduler: --executor dask needs a scheduler's address or local:N", file=sys.stderr)
        return 2
    if (args.executor == "dask" and not args.scheduler.startswith(("local:", "tls://")) and not args.insecure):
        print(f"error: --scheduler: {args.scheduler} is not TLS, and a scheduler runs the code of whoever connects: "
              "tls://host:port (credentials in dask's config), or --insecure", file=sys.stderr)
        return 2
    rep = evaluate(args.config, args.scenarios, identifier=args.identifier, jobs=args.jobs,
                   plots=Path(args.plots) if args.plots else None, thresholds=args.thresholds or (),
                   keep=Path(args.keep_runs) if args.keep_runs else None, progress=not args.no_progress,
                   executor=args.executor, scheduler=args.scheduler, insecure=args.insecure)
    print(format_report(rep))
    if args.json:
        write_json(Path(args.json), rep)
        print(f"wrote {args.json}")
    if args.plots:
        print(f"wrote {len(rep['plots'])} plots in {args.plots}")
    return 1 if rep["errors"] else 0


def cmd_home(args: argparse.Namespace) -> int:
    """The measured pose before anything moves (hil.home)."""
    from hil.home import format_home, home

    cfg = load_config(args.config)
    h = home(cfg, _scenario(args, cfg), args.plant, calibrate=args.calibrate)
    print(json.dumps(h) if args.json else format_home(h, cfg))
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    """A run's record for MATLAB, pandas or a spreadsheet (hil.evaluation.export)."""
    from hil.evaluation.export import export

    for path in export(Path(args.run_dir), args.format, Path(args.out) if args.out else None):
        print(f"wrote {path}")
    return 0


def cmd_emulate(args: argparse.Namespace) -> int:
    """The emulated plant alone, in real time on the configured buses."""
    from hil.run import emulate_alone

    cfg = load_config(args.config)
    scenario = _scenario(args, cfg)
    report = emulate_alone(cfg, scenario, args.duration or scenario.duration, rt=args.rt,
                           wait_for_supervisor=args.wait_for_supervisor,
                           truth=Path(args.truth) if args.truth else None)
    print(json.dumps(report), flush=True)
    return 0


def cmd_rt_check(args: argparse.Namespace) -> int:
    """Wake-up latency of the real-time clock on this machine, with the loop's settings; what limits it."""
    from hil.runtime import realtime, rtcheck

    cfg = load_config(args.config)
    rate = args.rate or cfg.control.rate_hz
    state = realtime.enter(cfg.realtime) if args.rt else None
    try:
        late = rtcheck.measure(rate, args.duration, cfg.realtime.spin_us * 1e-6)
    finally:
        if state is not None:
            realtime.leave(state)
    fig = rtcheck.latency_figures(late, 1.0 / rate)
    n_stop = cfg.realtime.missed_deadlines_to_stop
    sched = "; ".join(state.applied + state.warnings) if state else "default scheduling (no --rt)"
    print(f"wake-up latency at {rate:g} Hz over {args.duration:g} s ({fig['wakeups']} wake-ups), {sched}:")
    print(f"  p50 {fig['p50_us']} us, p99 {fig['p99_us']} us, p99.9 {fig['p99_9_us']} us, max {fig['max_us']} us")
    print(f"  overruns (woke more than a period late): {fig['overruns']} ({100 * fig['overrun_rate']:.3f} %), "
          f"longest run {fig['longest_overrun_run']}")
    print(f"  verdict for {rate:g} Hz: {rtcheck.verdict(fig, 1.0 / rate, n_stop)} "
          f"(the loop stops after {n_stop} missed deadlines in a row)")
    print("this machine:")
    findings = rtcheck.machine()
    for f in findings:
        print(f"  {'ok ' if f.ok else 'fix'}  {f.what}: {f.value}" + (f"\n       -> {f.fix}" if f.fix else ""))
    if args.json:
        Path(args.json).write_text(json.dumps({"rate_hz": rate, "duration_s": args.duration, "rt": bool(args.rt),
                                               "scheduling": sched, **fig,
                                               "verdict": rtcheck.verdict(fig, 1.0 / rate, n_stop),
                                               "machine": [f.__dict__ for f in findings]}, indent=2))
    return 0


def cmd_bus_load(args: argparse.Namespace) -> int:
    from hil.drivers.busload import bus_loads, check_loads, format_loads
    from hil.run import layout_of

    cfg = load_config(args.config)
    if args.rate is not None and not (0 < args.rate <= 100_000):
        print(f"error: --rate: {args.rate:g} Hz: must be over 0 and at most 100000", file=sys.stderr)
        return 2
    layout, rate, drives = layout_of(cfg), args.rate or cfg.control.rate_hz, cfg.drives
    if drives.profile == "cia402":
        from hil.drivers.busload import cia402_advice, cia402_loads

        loads = cia402_loads(layout, cfg.can.channels, rate, drives)
        print(f"bus load at {rate:g} Hz with CiA 402 drives (SYNC, PDOs, heartbeats, SDO), worst-case bit stuffing:")
        print(format_loads(loads))
        print(cia402_advice(layout, cfg.can.channels, rate, drives))
        over = [f"{c.channel} at {100 * c.load:.0f}%" for c in loads if c.load > drives.ceiling]
        sys.stdout.flush()
        for o in over:
            print(f"error: {cfg.source}: drives: {o} of its bitrate, over the {100 * drives.ceiling:.0f} % ceiling",
                  file=sys.stderr)
        return 1 if over else 0
    loads = bus_loads(layout, cfg.can.channels, rate)
    print(f"bus load at {rate:g} Hz, worst-case bit stuffing:")
    print(format_loads(loads))
    for w in check_loads(loads, cfg.source):
        print(f"warning: {w}")
    return 0


def cmd_jog(args: argparse.Namespace) -> int:
    """One drum moved slowly on its own, for bring-up."""
    from hil.jog_cmd import check_jog, format_jog, jog

    cfg = load_config(args.config)
    scenario = _scenario(args, cfg)
    out = Path(args.out) if args.out else Path("runs") / f"jog-{args.cable}"
    if (bad := check_jog(cfg, args.cable)) is not None:
        print(f"error: {bad}", file=sys.stderr)
        return 2
    report = jog(cfg, scenario, args.cable, args.mm, args.speed, out, args.tension_max, args.plant)
    print(json.dumps(report) if args.json else format_jog(report))
    return 0 if report["supervisor_mode"] == "running" else 3


def cmd_check_config(args: argparse.Namespace) -> int:
    from hil.check_config import check, format_findings
    from hil.run import layout_of

    cfg = load_config(args.config)
    findings = check(cfg, layout_of(cfg))
    print(f"{cfg.source} with {cfg.resolve(cfg.can.dbc)}:")
    print(format_findings(findings))
    bad = [f.what for f in findings if not f.ok]
    print(f"{len(findings) - len(bad)} of {len(findings)} ok" + (f"; to fix: {', '.join(bad)}" if bad else ""))
    return 1 if bad else 0


def cmd_check_trajectory(args: argparse.Namespace) -> int:
    from hil.runtime.feasibility import check_trajectory, format_check
    from hil.runtime.model import build_robot
    from hil.runtime.trajectory import QuinticTrajectory

    cfg = load_config(args.config)
    if args.trajectory:
        from hil.trajectory_file import load_trajectory

        traj = load_trajectory(args.trajectory, cfg.trajectory.limits)
    else:
        traj = QuinticTrajectory.from_config(cfg.trajectory)
    chk = check_trajectory(cfg, build_robot(cfg), traj, args.step)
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
            sp.add_argument("--trajectory", metavar="FILE.csv",
                            help="the trajectory from a CSV file: t,x,y,z,roll,pitch,yaw (s, m, deg), checked before "
                                 "anything moves (default: the scenario's or the config's)")
            sp.add_argument("--name", help="which scenario of the file (default: the first)")
            sp.add_argument("--duration", type=_duration, metavar="S",
                            help="seconds to run, above 0 (default: the scenario's)")

    r = sub.add_parser("run", help="the supervisor against the emulated plant (or the rig)")
    common(r)
    r.add_argument("--clock", choices=("lockstep", "realtime"),
                   help="lockstep: simulated time, as fast as the CPU allows (the default); realtime: the wall clock "
                        "(the default, and the only one, with --rt, --plant process or --plant none)")
    r.add_argument("--rerun", choices=("off", "spawn", "serve", "save"), default="save",
                   help="Rerun recording: save to DIR/recording.rrd (default), spawn a local viewer, serve a web "
                        "viewer on 127.0.0.1, or off")
    r.add_argument("--keep-serving", action="store_true",
                   help="with --rerun serve: keep the web viewer serving after the run, until Ctrl-C")
    r.add_argument("--out", metavar="DIR", help="where the run's files go (default: runs/<scenario>-<time>)")
    r.add_argument("--force", action="store_true", help="replace an earlier run in --out (refused without it)")
    r.add_argument("--plant", choices=("inline", "process", "none"), default="inline",
                   help="inline: the emulated plant in this process (default); process: started here as its own "
                        "`hil emulate` process on the configured buses; none: the plant is elsewhere (the rig)")
    r.add_argument("--rt", action="store_true",
                   help="real-time scheduling: SCHED_FIFO, a CPU pin, locked memory (the config's realtime section)")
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
    v.add_argument("--executor", choices=("process", "dask"), default="process",
                   help="process: a pool on this machine (default); dask: Dask distributed on --scheduler")
    v.add_argument("--scheduler", type=_scheduler, metavar="ADDRESS",
                   help="with --executor dask: a running scheduler (tls://host:8786), or local:N for N workers here "
                        "(over TLS, temporary credentials)")
    v.add_argument("--insecure", action="store_true",
                   help="with --scheduler ADDRESS: accept a scheduler without TLS (anyone who reaches it runs code)")
    v.set_defaults(func=cmd_evaluate)
    e = sub.add_parser("emulate", help="the emulated plant alone on the configured buses, in real time")
    common(e)
    e.add_argument("--rt", action="store_true", help="real-time scheduling (the config's realtime section; the plant "
                                                     "takes realtime.plant_cpu, one priority under the supervisor)")
    e.add_argument("--wait-for-supervisor", action="store_true",
                   help="time 0 is the first torque frame: until then only publish the measurements")
    e.add_argument("--truth", metavar="PATH", help="write the plant's truth per tick here at the end (.npz)")
    e.set_defaults(func=cmd_emulate)
    b = sub.add_parser("bus-load", help="load of every CAN channel at the loop rate")
    common(b, scenario=False)
    b.add_argument("--rate", type=float, help="Hz instead of the config's control.rate_hz (a plan for another rate)")
    b.set_defaults(func=cmd_bus_load)
    k = sub.add_parser("rt-check", help="wake-up latency of the real-time clock here, and what limits it")
    common(k, scenario=False)
    k.add_argument("--duration", type=_duration, default=10.0, metavar="S", help="seconds to measure (default 10)")
    k.add_argument("--rate", type=_rate, metavar="HZ", help="loop rate (default: the config's)")
    k.add_argument("--rt", action="store_true", help="with the config's real-time settings (SCHED_FIFO, CPU pin, "
                                                     "locked memory)")
    k.add_argument("--json", metavar="PATH", help="write the figures here")
    k.set_defaults(func=cmd_rt_check)
    h = sub.add_parser("home", help="the platform's pose from the encoders and dynamometers, and each cable's residual")
    common(h)
    h.add_argument("--plant", choices=("inline", "none"), default="inline",
                   help="inline: the emulated plant in this process (default); none: the rig's sensors on the "
                        "configured buses")
    h.add_argument("--json", action="store_true", help="print the figures as JSON")
    h.add_argument("--calibrate", action="store_true",
                   help="the platform is at the trajectory's first pose (the homing position): find each encoder's "
                        "offset (winch.encoder_offsets)")
    h.set_defaults(func=cmd_home)
    x = sub.add_parser("export", help="a run's record as one table (csv, parquet or mat), its events beside it")
    x.add_argument("run_dir", metavar="RUN_DIR", help="a run's folder (hil run --out)")
    x.add_argument("--format", choices=("csv", "parquet", "mat"), default="csv", help="the file's format (csv)")
    x.add_argument("--out", metavar="PATH", help="the file (default: RUN_DIR/record.FORMAT)")
    x.set_defaults(func=cmd_export)
    j = sub.add_parser("jog", help="one drum paid out (MM > 0) or wound in slowly, the trajectory held, under a "
                                   "tension limit: what its encoder and dynamometer saw (bring-up)")
    common(j)
    j.add_argument("cable", type=int, metavar="CABLE", help="the cable, 1..m")
    j.add_argument("mm", type=_jog_mm, metavar="MM", help="mm to pay out (> 0) or wind in (< 0), at most 1000")
    j.add_argument("--speed", type=_jog_speed, default=2.0, metavar="MM_S", help="mm/s, above 0, at most 100 (2)")
    j.add_argument("--tension-max", type=_tension, metavar="N", help="stop winding in past this (default tension.max)")
    j.add_argument("--plant", choices=("inline", "none"), default="inline",
                   help="inline: the emulated plant, lock-step (default); none: the rig, real time")
    j.add_argument("--out", metavar="DIR", help="the run's folder (default runs/jog-CABLE)")
    j.add_argument("--json", action="store_true", help="print the report as JSON")
    j.set_defaults(func=cmd_jog)
    g = sub.add_parser("check-config", help="a config and its DBC together: signal ranges and steps, cycle times, "
                                            "CANopen ids, bus load (exit 1 if anything is to fix)")
    common(g, scenario=False)
    g.set_defaults(func=cmd_check_config)
    c = sub.add_parser("check-trajectory", help="desired tensions within bounds; Strategy 1 workspace per cable")
    common(c, scenario=False)
    c.add_argument("--step", type=_duration, default=0.01, metavar="S", help="sampling step, seconds (default 0.01)")
    c.add_argument("--trajectory", metavar="FILE.csv", help="check this trajectory file instead of the config's")
    c.set_defaults(func=cmd_check_trajectory)
    return p


def main(argv: list[str] | None = None) -> int:
    """Parse, run one command, and turn every error of hil.errors into its one line and exit code."""
    if signal.getsignal(signal.SIGUSR1) is signal.SIG_DFL:        # `python -m hil.cli`: not through hil.entry
        from hil.entry import reset_before_the_loop

        signal.signal(signal.SIGUSR1, reset_before_the_loop)
    args = parser().parse_args(argv)
    if getattr(args, "config", None) is not None:
        args.config = str(packaged(args.config, DATA))
    try:
        return args.func(args)
    except BrokenPipeError:                  # the reader went away (| head): nothing more to say
        sys.stderr.close()
        return 0
    except INPUT_ERRORS as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except RunError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
