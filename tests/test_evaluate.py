"""`hil evaluate` end to end on a small file: parallel workers, the report, the JSON,
the plots, the threshold sweep, and a failing scenario that does not stop the others."""

import json

import numpy as np
import pytest
import yaml

from hil.cli import main
from hil.config import DEFAULT_CONFIG
from hil.evaluation import sweep as ev

SCENARIOS = [
    {"name": "press-c8", "seed": 1, "duration": 15.0,
     "collisions": [{"cable": 8, "start": 5.0, "position": 0.5, "depth": 0.10, "ramp": 0.5, "hold": 2.0,
                     "release": 0.5}]},
    {"name": "quiet", "seed": 2, "duration": 6.0},
]


@pytest.fixture
def scenario_file(tmp_path):
    p = tmp_path / "small.yaml"
    p.write_text(yaml.safe_dump(SCENARIOS))
    return p


@pytest.mark.slow
def test_evaluate_cli_report_json_plots_and_sweep(scenario_file, tmp_path, capsys):
    out, plots = tmp_path / "eval.json", tmp_path / "plots"
    rc = main(["evaluate", "--scenarios", str(scenario_file), "--json", str(out), "--plots", str(plots),
               "--jobs", "2", "--thresholds", "4,5,8", "--no-progress"])
    printed = capsys.readouterr().out
    assert rc == 0, printed
    rep = json.loads(out.read_text())
    assert [s["scenario"] for s in rep["scenarios"]] == ["press-c8", "quiet"]
    d = rep["aggregate"]["detection"]
    assert (d["collisions"], d["detected"], d["false_alarms"]) == (1, 1, 0)
    assert 0.0 < d["latency_s"]["max"] < 0.8
    ident = rep["aggregate"]["identification"]
    assert set(ident) == {"largest", "gx", "composite", "wrench"}
    assert ident["composite"]["right"] == 1
    assert rep["aggregate"]["strategies"]["2"]["collisions"] == 1        # the default releases every collision
    # The sweep: a lower threshold never detects later, a higher one never earlier.
    sweep = rep["threshold_sweep"]
    assert [r["threshold_n"] for r in sweep] == [4.0, 5.0, 8.0]
    lat = [r["latency_s"]["p50"] for r in sweep]
    assert lat[0] <= lat[1] <= lat[2]
    # The sweep at the configured 5 N sees the crossing at the same tick as the pipeline did.
    assert lat[1] == pytest.approx(d["latency_s"]["p50"], abs=1.5e-3)
    names = sorted(p.name for p in plots.iterdir())
    assert names == ["confusion.png", "press-c8.png", "quiet.png", "threshold-sweep.png"]
    assert all((plots / n).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for n in names)
    assert "detection: 1/1" in printed and "composite" in printed


def test_a_failing_scenario_is_reported_and_the_others_go_on(scenario_file, monkeypatch):
    import hil.run

    real = hil.run.run

    def flaky(cfg, scenario, out_dir, **kw):
        if scenario.name == "quiet":
            raise RuntimeError("plant crashed")
        return real(cfg, scenario, out_dir, **kw)

    monkeypatch.setattr(hil.run, "run", flaky)
    short = [dict(SCENARIOS[0], duration=2.0, collisions=[]), SCENARIOS[1]]
    scenario_file.write_text(yaml.safe_dump(short))
    rep = ev.evaluate(DEFAULT_CONFIG, scenario_file, jobs=1, progress=False)
    assert rep["errors"] == [{"scenario": "quiet", "error": "RuntimeError: plant crashed"}]
    assert rep["aggregate"]["runs"] == 1 and rep["scenarios"][0]["scenario"] == "press-c8"
    assert "FAILED quiet: RuntimeError: plant crashed" in ev.format_report(rep)


def test_bad_inputs_are_one_line_errors(scenario_file, tmp_path, capsys):
    dup = tmp_path / "dup.yaml"
    dup.write_text(yaml.safe_dump([SCENARIOS[1], SCENARIOS[1]]))
    assert main(["evaluate", "--scenarios", str(dup)]) == 2
    assert "scenario names must be unique: quiet" in capsys.readouterr().err
    assert main(["evaluate", "--scenarios", str(scenario_file), "--identifier", "psychic"]) == 2
    assert "unknown identifier 'psychic'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["evaluate", "--scenarios", str(scenario_file), "--thresholds", "5:2:1"])


def test_threshold_lists_parse():
    from hil.cli import _floats

    assert _floats("3,4.5") == [3.0, 4.5]
    np.testing.assert_allclose(_floats("2:4:0.5"), [2.0, 2.5, 3.0, 3.5, 4.0])


def test_sweep_file_covers_what_it_says_and_is_what_the_generator_writes(tmp_path):
    from hil.scenario import load_scenarios
    from tools.make_sweep import sweep, write

    root = DEFAULT_CONFIG.parent / "scenarios"
    scenarios = load_scenarios(root / "sweep.yaml", 8)
    cols = [c for s in scenarios for c in s.collisions]
    assert len(cols) >= 200
    assert sorted({c.cable for c in cols}) == list(range(1, 9))
    assert min(sum(c.cable == k for c in cols) for k in range(1, 9)) >= 25
    assert all(0.2 <= c.position <= 0.8 for c in cols)
    assert min(c.depth for c in cols) < 0.05 and max(c.depth for c in cols) > 0.17
    assert sum(not s.collisions for s in scenarios) >= 10                     # collision-free runs
    assert len({s.seed for s in scenarios}) == len(scenarios)
    # Generated, not edited by hand: the generator's output is the file.
    again = tmp_path / "sweep.yaml"
    write(again, sweep(2026, 50, 12, "sweep"), "tools/make_sweep.py --seed 2026 --runs 50 --quiet 12")
    assert again.read_text() == (root / "sweep.yaml").read_text()
    # The recheck file holds some of its runs, unchanged.
    recheck = load_scenarios(root / "sweep-recheck.yaml", 8)
    by_name = {s.name: s for s in scenarios}
    assert recheck and all(s == by_name[s.name] for s in recheck)


@pytest.mark.parametrize("name, offset", [("tuning", 8000), ("heldout", 9000)])
def test_the_long_holds_are_what_the_generator_writes_and_are_held_past_the_ramp(tmp_path, name, offset):
    """holds-*.yaml: presses of every kind held 4..12 s (past the management's 5 s ramp, so that the end is judged
    with the hand perhaps still there), every cable and direction, seeds of their own."""
    from hil.scenario import load_scenarios
    from tools.make_sweep import LONG_HOLD_S, presses, write

    path = DEFAULT_CONFIG.parent / "scenarios" / f"holds-{name}.yaml"
    scenarios = load_scenarios(path, 8)
    cols = [c for s in scenarios for c in s.collisions]
    assert len(cols) == 36 and sorted({c.cable for c in cols}) == list(range(1, 9))
    assert all(LONG_HOLD_S[0] <= c.hold <= LONG_HOLD_S[1] for c in cols) and max(c.hold for c in cols) > 10.0
    assert len({c.around for c in cols}) == 8
    again = tmp_path / path.name
    write(again, presses(2026 + offset, 12, f"holds-{name}", hold=LONG_HOLD_S, per_run=3, spacing=30.0),
          f"tools/make_sweep.py --seed 2026 --holds 12 (holds-{name}.yaml: seed {2026 + offset})")
    assert again.read_text() == path.read_text()


@pytest.mark.parametrize("name, offset", [("tuning", 11000), ("heldout", 12000)])
def test_the_second_persons_are_what_the_generator_writes_and_come_while_the_first_is_handled(tmp_path, name, offset):
    """seconds-*.yaml: pairs of presses of every kind, the second on another cable SECOND_AFTER_S after the first
    hand left (while its collision is managed or recovering), seeds of their own."""
    from hil.scenario import load_scenarios
    from tools.make_sweep import SECOND_AFTER_S, seconds, write

    path = DEFAULT_CONFIG.parent / "scenarios" / f"seconds-{name}.yaml"
    scenarios = load_scenarios(path, 8)
    pairs = [(a, b) for s in scenarios for a, b in zip(s.collisions[::2], s.collisions[1::2], strict=True)]
    assert len(pairs) == 36 and all(a.cable != b.cable for a, b in pairs)
    assert all(SECOND_AFTER_S[0] - 1e-3 <= b.start - a.end <= SECOND_AFTER_S[1] + 1e-3 for a, b in pairs)
    assert sorted({a.cable for a, _ in pairs}) == list(range(1, 9))
    again = tmp_path / path.name
    write(again, seconds(2026 + offset, 12, f"seconds-{name}"),
          f"tools/make_sweep.py --seed 2026 --seconds 12 (seconds-{name}.yaml: seed {2026 + offset})")
    assert again.read_text() == path.read_text()


# threshold-003's first press: 15.6 cm, near the platform (0.8 of the way), on cable 4.
DEEP_NEAR_PLATFORM = {"name": "deep-near-platform", "seed": 2036, "duration": 20.0,
                      "collisions": [{"cable": 4, "start": 9.869, "position": 0.798, "depth": 0.1557,
                                      "ramp": 0.964, "hold": 3.563, "release": 0.5}]}


@pytest.mark.slow
def test_an_unmanaged_deep_press_loses_the_platform_and_the_sweep_cuts_the_run_there(cfg, tmp_path):
    """Unmanaged, the press slackens three cables and tumbles the platform into a pose it
    never leaves: the sweep's unmanaged pass is cut at the first off-track tick after the
    collision window. Managed (the same press), the platform is back on track once the end's probe has wound the
    paid-out cables back (the longest release / probe speed after the probe began; the run made 30 s long for it):
    until then the pose, which needs that cable, sags by up to 3 cm."""
    from hil.evaluation.terms import MATCH_GRACE_S
    from hil.run import run
    from hil.scenario import Scenario

    sc = Scenario(**DEEP_NEAR_PLATFORM)
    c = sc.collisions[0]
    window_end = c.start + c.ramp + c.hold + c.release + MATCH_GRACE_S   # the hand leaves during the release
    sweep = ev._sweep_run(cfg, sc, tmp_path / "unmanaged", [5.0])
    assert window_end - c.release < sweep["lost_track_at_s"] <= window_end
    assert sweep["rows"][0]["latencies_s"][0] is not None and sweep["rows"][0]["false_alarms"] == 0
    out = run(cfg, sc.model_copy(update={"duration": 30.0}), tmp_path / "managed", rerun_mode="off")
    rec = out.recorder
    off = ev.off_track(rec["p_true"], rec["p_des"], rec["angles_true"], rec["angles_des"])
    assert off[rec["t"] < window_end].any()              # the press itself moves it off track
    # No second person: with the former default (Strategy 1 first, released on escalation) cable 7 read 8.5 N over
    # what the released cable 4 made it carry, 0.4 s after the hand left, and joined (docs/safety.md, "A second
    # person"); released at once, the platform's sag stays within what the others' model expects.
    joins = [e for e in out.summary["events"] if e.get("during") == "another cable's management"]
    assert joins == [] and out.summary["false_alarms"] == 0
    probe = next(e for e in out.summary["events"] if e["kind"] == "probe_started")
    wound = probe["t"] + max(probe["released_m"]) / cfg.safety.probe_speed     # all in proportion, the longest
    assert wound < 30.0 and not off[rec["t"] > wound].any()
