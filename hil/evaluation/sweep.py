"""`hil evaluate`: every scenario of a file in lock-step, in parallel over the machine's
cores, reduced to the metrics of hil.evaluation.metrics (per scenario and in aggregate), with
the paper-style plots and an optional threshold sweep.

Each scenario is one job in a worker, through a concurrent.futures executor: the local process pool (spawn), or
Dask distributed (`executor="dask"`, a running scheduler's address or `local:N` for a cluster of N workers on this
machine, its scheduler and dashboard on 127.0.0.1 only). A job carries its config and DBC as text, not paths, so
that a worker on another machine runs it; identical jobs are never merged (Dask's pure=False); results come back as
data, plots are drawn in the worker into --plots (a path every worker must see). A job is a run against the
emulated plant (its CAN log and summary in a temporary directory, or under --keep-runs), its plot if asked,
and, for the threshold sweep, a second run of the same scenario with the pipeline
watching but never firing (T_h out of reach), so that the unmanaged dtau can be cut at
any threshold afterwards (metrics.threshold_sweep). A scenario that fails is reported
with its error; the others go on.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import json
import multiprocessing
import os
import tempfile
import time
import traceback
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from hil.config import ConfigError, load_config, read_config_data
from hil.evaluation import metrics
from hil.evaluation.terms import windows_of, wrapped_difference
from hil.scenario import Scenario, load_scenarios

UNREACHABLE_THRESHOLD_N = 1e9
# Off its track, for the threshold sweep's unmanaged pass. Without contact, tracking is
# within 0.58 mm (60 s, docs/performance.md) and 0.03 degrees (threshold-003's unmanaged
# pass before its first press, 1 to 9.8 s: 0.024 degrees, 0.51 mm); these bounds are far
# outside both, and far inside a tumbled platform (0.1 m and more, docs/paper-reproduction.md).
OFF_TRACK_M = 0.02
OFF_TRACK_RAD = np.radians(5.0)
RECORD_KEYS = ("scenario", "seed", "duration_s", "false_alarms", "collisions", "events", "tracking",
               "supervisor_mode", "stopped_by", "tension")


@dataclass(frozen=True)
class Job:
    config: str                          # the config's file name (in `files`), or a path when `files` is empty
    scenario: dict
    identifier: str | None = None        # manage with this one (None: the scenario's or the config's)
    plots: str | None = None             # directory for the run's PNG
    thresholds: tuple[float, ...] = ()   # the sweep's thresholds (empty: no sweep run)
    keep: str | None = None              # keep the run's directory here
    files: tuple[tuple[str, str], ...] = ()   # (name, text): the config (extends merged) and its DBC, written by
    #                                           the worker into a folder of its own


def logged_frames(out_dir: Path, can_summary: dict) -> int:
    """Frames in a run's CAN log files, read back by python-can: the rotated parts kept, then the current file."""
    import can

    total = 0
    for name in [*can_summary.get("log_parts", []), can_summary.get("log", "can.log")]:
        with can.LogReader(str(out_dir / name)) as reader:
            total += sum(1 for _ in reader)
    return total


def run_job(job: Job) -> dict:
    """One scenario, in a worker: its summary's records (and sweep rows), or its error."""
    from hil.evaluation.plots import paper_figures, run_figure
    from hil.run import run

    name = job.scenario.get("name", "?")
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for file_name, text in job.files:
                (Path(tmp) / file_name).write_text(text)
            cfg = load_config(Path(tmp) / job.config if job.files else job.config)
            sc = Scenario(**job.scenario)
            out_dir = Path(job.keep) / sc.name if job.keep else Path(tmp) / "run"
            out = run(cfg, sc, out_dir, rerun_mode="off", identifier=job.identifier)
            record = {k: out.summary[k] for k in RECORD_KEYS}
            s = cfg.safety
            if job.plots:
                arrays = {k: out.recorder[k] for k in ("t", "tau_m", "tau_d", "tau_max", "g", "f_eq", "gamma_c",
                                                     "contact_force", "contact_cable")}
                record["plot"] = str(run_figure(Path(job.plots) / f"{sc.name}.png", arrays, out.summary,
                                                s.threshold, s.severe_force, s.end_force))
                if sc.figures:
                    record["paper_plots"] = [str(p) for p in paper_figures(
                        Path(job.plots), sc.figures, arrays, out.summary, s.threshold, s.severe_force, s.end_force)]
            if sc.faults or sc.expect:
                record["fault_check"] = fault_check(sc, out.summary, out_dir, cfg.control.rate_hz)
            if job.thresholds:
                record["sweep"] = _sweep_run(cfg, sc, Path(tmp) / "sweep", job.thresholds)
        return record
    except Exception as exc:        # reported with the scenario's name; the other jobs go on
        return {"scenario": name, "error": f"{type(exc).__name__}: {exc}",
                "traceback": traceback.format_exc(limit=4)}


def fault_check(sc: Scenario, summary: dict, out_dir: Path, rate_hz: float) -> dict:
    """Did the run end as the scenario expects (mode, event, reason), and is nothing lost: the
    summary covers every tick, and the CAN log reads back with python-can, frame for frame."""
    exp = sc.expect
    events = summary["events"]
    why = []
    if exp is not None:
        if summary["supervisor_mode"] != exp.mode:
            why.append(f"ended in {summary['supervisor_mode']}, expected {exp.mode}")
        if exp.event and not any(e["kind"] == exp.event and (exp.reason or "") in e.get("reason", "")
                                 for e in events):
            why.append(f"no {exp.event} event" + (f" with reason '{exp.reason}'" if exp.reason else ""))
    frames = logged_frames(out_dir, summary["can"])
    ticks_expected = round(sc.duration * rate_hz)
    lost = []
    if frames != summary["can"]["frames_logged"] or summary["can"].get("frames_lost"):
        lost.append(f"the CAN log has {frames} frames, {summary['can']['frames_logged']} were logged, "
                    f"{summary['can'].get('frames_lost', 0)} lost")
    if summary["ticks"] != ticks_expected and summary["stopped_by"] is None:
        lost.append(f"{summary['ticks']} ticks recorded of {ticks_expected}")
    return {"expected": exp.model_dump() if exp else None, "mode": summary["supervisor_mode"],
            "as_expected": not why, "why": why, "nothing_lost": not lost, "lost": lost, "can_frames": frames,
            "events": [f"{e['t']} {e['kind']}: {e.get('reason', '')}" for e in events
                       if e["kind"] in ("protective_stop", "fault", "running", "detected")][:6]}


def _sweep_run(cfg, sc: Scenario, out_dir: Path, thresholds: Sequence[float]) -> dict:
    from hil.run import run

    s = cfg.safety
    quiet = cfg.model_copy(update={"safety": s.model_copy(update={"threshold": UNREACHABLE_THRESHOLD_N})})
    out = run(quiet, sc, out_dir, rerun_mode="off")
    rec = out.recorder
    t = rec["t"]
    dtau_max = np.max(rec["tau_m"] - rec["tau_d"], axis=1)
    cols = out.summary["collisions"]
    off = off_track(rec["p_true"], rec["p_des"], rec["angles_true"], rec["angles_des"])
    lost = metrics.lost_track_at(t, off, windows_of(cols))
    duration = out.summary["duration_s"]
    if lost is not None:            # the run is cut where the unmanaged platform was lost
        keep = t < lost
        t, dtau_max, duration = t[keep], dtau_max[keep], lost
        cols = [c for c in cols if c["t_onset"] < lost]      # their windows end before `lost`
    windows = windows_of(cols)
    refractory = s.management_duration + s.end_hold + s.recovery_duration
    return {"collision_free_s": metrics.collision_free_s(duration, cols), "lost_track_at_s": lost,
            "collisions_cut": len(out.summary["collisions"]) - len(cols),
            "rows": metrics.threshold_sweep(t, dtau_max, windows, thresholds, refractory)}


def off_track(p_true: np.ndarray, p_des: np.ndarray, angles_true: np.ndarray, angles_des: np.ndarray) -> np.ndarray:
    """Ticks where the platform is further from the desired pose than OFF_TRACK_M or
    OFF_TRACK_RAD (in any Euler angle, wrapped)."""
    dang = wrapped_difference(angles_true, angles_des)
    return (np.linalg.norm(p_true - p_des, axis=1) > OFF_TRACK_M) | (np.abs(dang).max(axis=1) > OFF_TRACK_RAD)


def job_files(config: str | Path) -> tuple[str, tuple[tuple[str, str], ...]]:
    """The config as a job carries it: its YAML with the extends chain merged and the files it names (the DBC, the
    drives' EDS) named by file name, and their texts: (config file name, ((name, text), ...)). ConfigError as
    load_config raises it."""
    import yaml

    cfg = load_config(config)
    data = read_config_data(config)
    dbc = Path(cfg.resolve(cfg.can.dbc))
    data.setdefault("can", {})["dbc"] = dbc.name
    files = [(dbc.name, dbc.read_text())]
    if cfg.drives.eds is not None:
        eds = Path(cfg.resolve(cfg.drives.eds))
        if eds.is_file():
            data["drives"]["eds"] = eds.name
            files.append((eds.name, eds.read_text()))
        else:                       # each job then says so, naming the file where the config put it
            data["drives"]["eds"] = str(eds)
    return "config.yaml", (("config.yaml", yaml.safe_dump(data, sort_keys=False)), *files)


@contextlib.contextmanager
def executor_for(kind: str, jobs: int, scheduler: str | None, insecure: bool = False):
    """A concurrent.futures executor and the number of jobs it runs at once: kind "process" (a spawn pool of `jobs`),
    or "dask" on `scheduler` (an address, or "local:N": a LocalCluster of N single-threaded worker processes,
    scheduler and dashboard on 127.0.0.1, over TLS with temporary credentials: a scheduler runs whatever a connected
    client sends, and another user of this machine could otherwise connect). A remote scheduler must be tls:// (its
    credentials from dask's config, distributed.comm.tls) unless `insecure`. ValueError for another kind, a malformed
    scheduler or one without TLS."""
    if kind == "process":
        # spawn: no fork of a parent holding numba's and osqp's state, the same on every OS.
        with concurrent.futures.ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn")) as ex:
            yield ex, jobs
        return
    if kind != "dask":
        raise ValueError(f"unknown executor {kind!r}: process or dask")
    from dask.distributed import Client, LocalCluster

    if scheduler is None:
        raise ValueError("--executor dask needs --scheduler ADDRESS or local:N")
    cluster = None
    if scheduler.startswith("local:"):
        n = int(scheduler.removeprefix("local:") or 0)
        if n < 1:
            raise ValueError(f"--scheduler {scheduler}: local:N with N >= 1 workers")
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address="127.0.0.1:0", security=True)
        client = Client(cluster)
    else:
        if not scheduler.startswith("tls://") and not insecure:
            raise ValueError(f"--scheduler {scheduler}: not TLS; a scheduler runs the code of whoever connects: give "
                             "tls://host:port (credentials in dask's config, distributed.comm.tls), or --insecure")
        client = Client(scheduler)
    try:
        workers = max(1, len(client.scheduler_info().get("workers", {})))
        yield client.get_executor(pure=False), workers
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def default_jobs() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1)


def evaluate(config: str | Path, scenarios_path: str | Path, identifier: str = "all", jobs: int | None = None,
             plots: Path | None = None, thresholds: Sequence[float] = (), keep: Path | None = None,
             progress: bool = True, executor: str = "process", scheduler: str | None = None,
             insecure: bool = False) -> dict:
    from hil.safety.identification import IDENTIFIERS

    cfg = load_config(config)
    scenarios = load_scenarios(scenarios_path, cfg.n_cables)
    if not scenarios:
        raise ConfigError(scenarios_path, "(top level)", "no scenario in the file")
    names = [s.name for s in scenarios]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ConfigError(scenarios_path, "name", f"scenario names must be unique: {', '.join(dupes)}")
    if identifier != "all" and identifier not in IDENTIFIERS:
        raise ConfigError(scenarios_path, "--identifier", f"unknown identifier {identifier!r}; choose one of "
                          f"{', '.join(IDENTIFIERS)} or all")
    for d in (plots, keep):
        if d is not None:
            d.mkdir(parents=True, exist_ok=True)
    # Longest first: the pool's last jobs are then short ones.
    order = sorted(scenarios, key=lambda s: -s.duration)
    name, files = job_files(config)
    work = [Job(name, s.model_dump(), None if identifier == "all" else identifier, str(plots) if plots else None,
                tuple(thresholds), str(keep) if keep else None, files) for s in order]
    jobs = jobs or default_jobs()
    t0 = time.perf_counter()
    results: list[dict] = []
    bar = tqdm(total=len(work), desc="scenarios", unit="run", disable=not progress)
    if jobs == 1 and executor == "process":
        for j in work:
            results.append(run_job(j))
            bar.update()
    else:
        with executor_for(executor, jobs, scheduler, insecure) as (ex, jobs):
            futures = {ex.submit(run_job, j): j.scenario.get("name", "?") for j in work}
            for f in concurrent.futures.as_completed(futures):
                try:
                    results.append(f.result())
                except Exception as exc:          # the worker itself failed (killed, lost): named, the rest go on
                    results.append({"scenario": futures[f], "error": f"{type(exc).__name__}: {exc}"})
                bar.update()
    bar.close()
    wall = time.perf_counter() - t0
    by_name = {r["scenario"]: r for r in results}
    results = [by_name[n] for n in names]
    ok = [r for r in results if "error" not in r]
    identifiers = list(IDENTIFIERS) if identifier == "all" else [identifier]
    report = {
        "scenarios_file": str(scenarios_path), "config": cfg.source, "identifier": identifier,
        "jobs": jobs, "wall_s": round(wall, 1),
        "errors": [{"scenario": r["scenario"], "error": r["error"]} for r in results if "error" in r],
        "aggregate": metrics.aggregate(ok, identifiers),
        "scenarios": [scenario_row(r, identifiers) for r in results],
    }
    checked = [r for r in ok if "fault_check" in r]
    if checked:
        report["faults"] = {
            "scenarios": len(checked),
            "as_expected": sum(r["fault_check"]["as_expected"] for r in checked),
            "nothing_lost": sum(r["fault_check"]["nothing_lost"] for r in checked),
            "survived": sum(r["fault_check"]["as_expected"] and r["fault_check"]["nothing_lost"] for r in checked),
            "runs": {r["scenario"]: r["fault_check"] for r in checked},
        }
    if thresholds:
        report["threshold_sweep"] = metrics.sweep_table([(r["sweep"]["collision_free_s"], r["sweep"]["rows"])
                                                         for r in ok])
        report["threshold_sweep_lost_track"] = [
            {"scenario": r["scenario"], "at_s": r["sweep"]["lost_track_at_s"],
             "collisions_cut": r["sweep"]["collisions_cut"]} for r in ok if r["sweep"]["lost_track_at_s"] is not None]
    if plots:
        from hil.evaluation.plots import confusion_figure, threshold_figure

        report["plots"] = [r["plot"] for r in ok if "plot" in r] + [p for r in ok for p in r.get("paper_plots", [])]
        matrices = {k: v["confusion"] for k, v in report["aggregate"]["identification"].items()}
        report["plots"].append(str(confusion_figure(plots / "confusion.png", matrices)))
        if thresholds:
            report["plots"].append(str(threshold_figure(plots / "threshold-sweep.png", report["threshold_sweep"],
                                                        cfg.safety.threshold)))
    return report


def scenario_row(r: dict, identifiers: Sequence[str]) -> dict:
    if "error" in r:
        return {"scenario": r["scenario"], "error": r["error"]}
    cols = r["collisions"]
    return {
        "scenario": r["scenario"], "seed": r["seed"], "duration_s": r["duration_s"],
        "collisions": len(cols), "detected": sum(c["t_detected"] is not None for c in cols),
        "false_alarms": r["false_alarms"],
        "identified": {name: sum(metrics.identified_by(c, name) == c["cable_true"] for c in cols)
                       for name in identifiers},
        "latency_s": metrics.stats(c["detection_latency_s"] for c in cols)["max"],
        "mode": r["supervisor_mode"],
        "cases": [{k: c.get(k) for k in ("cable_true", "t_onset", "cable_identified", "cables_managed", "severity",
                                         "strategy", "detection_latency_s", "detected_after_5n_s",
                                         "peak_contact_force_n", "time_to_relief_s", "t_end_detected",
                                         "end_detection_delay_s", "tracking_max_mm_managing", "infeasible",
                                         "contact_at_end_n",
                                         "peak_contact_recovering_n", "redetected_in_recovery", "probes",
                                         "hands_felt", "bends_felt", "peak_contact_probing_n")} for c in cols],
    }


# -- the printed report -------------------------------------------------------------------

def _s(st: dict, unit: str = "s") -> str:
    if not st or st["n"] == 0:
        return "-"
    return f"p50 {st['p50']} / p90 {st['p90']} / max {st['max']} {unit} (n {st['n']})"


def format_report(rep: dict) -> str:
    lines = []
    ids = list(rep["aggregate"]["identification"])
    head = f"{'scenario':<28} {'cols':>4} {'det':>4} {'false':>5}  " + " ".join(f"{n[:9]:>9}" for n in ids)
    lines += [head, "-" * len(head)]
    for row in rep["scenarios"]:
        if "error" in row:
            lines.append(f"{row['scenario']:<28} ERROR {row['error']}")
            continue
        lines.append(f"{row['scenario']:<28} {row['collisions']:>4} {row['detected']:>4} {row['false_alarms']:>5}  "
                     + " ".join(f"{row['identified'][n]:>9}" for n in ids))
    a = rep["aggregate"]
    d = a["detection"]
    lines += ["", f"{a['runs']} runs, {a['simulated_s']} s simulated, {rep['wall_s']} s wall on {rep['jobs']} jobs"
              + (f", {len(rep['errors'])} failed" if rep["errors"] else ""),
              f"detection: {d['detected']}/{d['collisions']} (rate {d['detection_rate']}), false alarms "
              f"{d['false_alarms']} in {d['collision_free_hours']} collision-free h "
              f"({d['false_alarms_per_hour']} per h)",
              f"detection latency from contact onset: {_s(d['latency_s'])}",
              "identification (all on the same runs):"]
    for name, m in a["identification"].items():
        lines.append(f"  {name:<10} {m['right']}/{m['of']} ({m['accuracy']})  wrong: {', '.join(m['wrong']) or '-'}")
    mg = a["management"]
    lines += [f"the touched cable managed: {mg['touched_managed']}/{mg['detected']} of the detected, both of a twin "
              f"pair in {mg['managed_both']}",
              f"reaching 5 N of contact: {mg['reached_5n']}; detected within {mg['detected_within_s']} s of it "
              f"{mg['detected_in_time']} (detection - 5 N: {_s(mg['detected_after_5n_s'])}); relieved within "
              f"{mg['relief_within_s']} s of detection: {mg['relieved_feasible']}/{mg['feasible']} where the pose "
              f"can do without the cable, {mg['relieved_infeasible']}/{mg['infeasible']} where it cannot; "
              f"never relieved {mg['not_relieved']}",
              f"tracking error while managed: {_s(mg['tracking_max_mm_managing'], 'mm')}",
              f"ends detected {mg['ends']}: before the hand left {mg['ended_before_hand_left']}, touching it "
              f"{mg['ended_touching']}; recovered into the hand (contact over {mg['touch_force_n']} N while "
              f"recovering) {mg['recovered_into_hand']}, detected again in recovery {mg['redetected_in_recovery']}; "
              f"contact while recovering {_s(mg['peak_contact_recovering_n'], 'N')}",
              f"probes of released cables before the end {mg['probes']}, the hand felt {mg['hands_felt']} (of them "
              f"by a managed cable's length not closing {mg['bends_felt']}); "
              f"contact while probing {_s(mg['peak_contact_probing_n'], 'N')}",
              f"never worse: of the {mg.get('wrong_managed', 0)} detected with the touched cable not managed, its "
              f"contact rose over 1 N and was not under 5 N 1.5 s after detection in {mg.get('made_worse', 0)}"]
    sp = a.get("second_person")
    if sp and sp["collisions"]:
        lines.append(f"a second person (a hand arriving while another collision was handled): {sp['collisions']} "
                     f"({sp['while_managing']} while managing, {sp['while_recovering']} while recovering), detected "
                     f"{sp['detected']}; reaching 5 N {sp['reached_5n']}, detected within "
                     f"{mg['detected_within_s']} s of it {sp['detected_in_time']} (detection - 5 N: "
                     f"{_s(sp['detected_after_5n_s'])}); of the detected, the touched cable managed "
                     f"{sp['touched_managed']}; false joins {sp.get('false_joins', 0)}")
        for split in ("by_phase", "by_class"):
            for name, g in sp.get(split, {}).items():
                lines.append(f"  {name:>11}: {g['collisions']} hands, detected {g['detected']}, reaching 5 N "
                             f"{g['reached_5n']}, in time {g['detected_in_time']}, touched cable managed "
                             f"{g['touched_managed']}")
    sv = a["severity"]
    lines.append(f"severity against the truth (severe: peak contact >= {sv['truth_threshold_n']} N): "
                 f"{sv['right']}/{sv['of']} ({sv['accuracy']}); "
                 + "; ".join(f"truly {truth}: " + ", ".join(f"{n} {'undetected' if col == 'none' else col}"
                                                             for col, n in zip(sv["columns"], row, strict=True))
                             for truth, row in zip(sv["rows"], sv["counts"], strict=True)))
    for name, m in a["strategies"].items():
        lines += [f"strategy {name}: {m['collisions']} collisions",
                  f"  peak contact force  {_s(m['peak_contact_force_n'], 'N')}",
                  f"  peak tension        {_s(m['peak_tension_n'], 'N')}",
                  f"  tension 5 s after detection {_s(m['tension_after_5s_n'], 'N')}",
                  f"  time to relief, of the {m['reached_5n']} reaching 5 N of contact "
                  f"({m['collisions'] - m['reached_5n']} never did): {_s(m['time_to_relief_s'])}, not relieved "
                  f"{m['not_relieved']}",
                  f"  end-detection delay {_s(m['end_detection_delay_s'])}, end not detected "
                  f"{m['end_not_detected']}",
                  f"  tracking error while managed {_s(m['tracking_max_mm_managing'], 'mm')}"]
    if "threshold_sweep" in rep:
        lines += ["threshold sweep (pipeline not acting; the first crossing in each collision window):",
                  f"  {'T_h (N)':>8} {'detected':>9} {'latency p50':>12} {'p90':>7} {'max':>7} {'false/h':>8}"]
        for r in rep["threshold_sweep"]:
            la = r["latency_s"]
            lines.append(f"  {r['threshold_n']:>8g} {r['detected']:>4}/{r['collisions']:<4} {la['p50']!s:>12} "
                         f"{la['p90']!s:>7} {la['max']!s:>7} {r['false_alarms_per_hour']!s:>8}")
        for r in rep.get("threshold_sweep_lost_track", []):
            lines.append(f"  {r['scenario']}: the unmanaged platform was off its track at {r['at_s']} s, outside "
                         f"the collision windows; cut there ({r['collisions_cut']} later collisions not counted)")
    if "faults" in rep:
        f = rep["faults"]
        lines += [f"faults: {f['survived']}/{f['scenarios']} survived (ended as expected, with its event and "
                  f"reason, and nothing lost); as expected {f['as_expected']}, nothing lost {f['nothing_lost']}"]
        for name, c in f["runs"].items():
            verdict = "ok" if c["as_expected"] and c["nothing_lost"] else "NOT AS EXPECTED"
            lines.append(f"  {name:<32} {c['mode']:<16} {verdict:<15} {'; '.join(c['why'] + c['lost'])}")
            lines += [f"      {e}" for e in c["events"][:3]]
    for e in rep["errors"]:
        lines.append(f"FAILED {e['scenario']}: {e['error']}")
    return "\n".join(lines)


def write_json(path: Path, rep: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(rep, indent=1))
