"""End to end in lock-step against the emulated plant: the safety pipeline on the
collisions of the paper (issue: safety pipeline, 'must show')."""

import json

import numpy as np
import pytest

from hil.config import DATA, DEFAULT_CONFIG, load_config
from hil.run import run
from hil.scenario import Collision, Scenario, load_scenarios

# Measured misidentifications by the default (largest dtau, the first of two twins to rise deciding between them;
# docs/safety.md, "The first to rise"): the diagonal pairs the paper warns about. In the first two the twins rose
# within 15 ms of each other and alike, and both are managed (safety.both_within); in KNOWN_MISSED they rose 4 ms
# and 1.13 times apart, and only the twin is managed (a 2.6 N press: the twin's release lowers the pressed cable's
# tension too). Strict: if one of them starts to pass, the doc and these lists must change.
KNOWN_MISIDENTIFIED = {(3, 33.0): 7, (4, 28.0): 8}
KNOWN_MISSED = {(3, 6.0): 7}

PRESSES = {(s.collisions[0].cable, s.collisions[0].start): s
           for s in load_scenarios(DATA / "scenarios" / "presses.yaml", 8)}
CASES = sorted(PRESSES)


def run_case(cfg, tmp_path, scenario, **kw):
    out = run(cfg, scenario, tmp_path, rerun_mode="off", **kw)
    return out, json.loads((tmp_path / "summary.json").read_text())


@pytest.mark.slow
@pytest.mark.parametrize(("cable", "start"), CASES, ids=[f"cable{c}-t{t:g}" for c, t in CASES])
def test_minor_collision(cfg, tmp_path, cable, start):
    out, s = run_case(cfg, tmp_path, PRESSES[cable, start])
    rec = out.recorder
    (col,) = s["collisions"]
    kinds = [e["kind"] for e in s["events"]]
    assert col["t_detected"] is not None and 0.0 < col["detection_latency_s"] < 0.8
    if (cable, start) in KNOWN_MISSED:
        twin = KNOWN_MISSED[cable, start]
        assert col["cable_identified"] == twin and col["cables_managed"] == [twin]
        assert col["peak_contact_force_n"] < 5.0
    elif (cable, start) in KNOWN_MISIDENTIFIED:
        # The measured failure of the identifier, kept as it is; the pair rule manages the touched cable too.
        assert col["cable_identified"] == KNOWN_MISIDENTIFIED[cable, start]
        assert "managing_both" in kinds and len(col["cables_managed"]) == 2
    else:
        assert col["cable_identified"] == cable and cable in col["cables_managed"]
    assert col["strategy"] == cfg.safety.strategy == "2"          # the default releases every collision
    # The collided cable's measured tension is brought under 10 N while it is managed.
    managed = rec["safety_state"] == 1
    tau_c = np.convolve(rec["tau_m"][managed, cable - 1], np.ones(20) / 20, "valid")
    assert tau_c.min() < 10.0
    assert col["t_end_detected"] is not None and "recovered" in kinds
    assert s["false_alarms"] == 0
    # Still tracking after the recovery: the last second within 2 mm, bounds nominal again.
    last = rec["t"] > rec["t"][-1] - 1.0
    err = np.linalg.norm(rec["p_true"][last] - rec["p_des"][last], axis=1)
    assert err.max() < 2e-3 and np.all(rec["tau_max"][-1] == cfg.tension.max)


@pytest.mark.slow
def test_severe_collision_strategy_1_against_strategy_2(cfg, tmp_path):
    """Fig. 9 against Fig. 11: with Strategy 1 the tension stays high after 5 s (the winch
    cannot be back-driven); with Strategy 2 it is relieved."""
    rows = {}
    paper = {s.name: s for s in load_scenarios(cfg.resolve("scenarios/paper.yaml"), 8)}
    for strategy, name in (("1", "fig9-severe-strategy1"), ("2", "fig11-severe-strategy2")):
        d = tmp_path / strategy
        _, s = run_case(cfg, d, paper[name])
        (col,) = s["collisions"]
        assert col["cable_identified"] == 8 and col["strategy"] == strategy
        rows[strategy] = col
    # Strategy 1 lets the press grow into a severe one (escalated); Strategy 2, forced from the
    # detection, releases the cable before |f_eq| reaches 10 N: it stays classified minor,
    # though the press is as deep (the truth: peak contact over 5 N in both, less with Strategy 2).
    assert rows["1"]["severity"] == "severe" and rows["2"]["severity"] == "minor"
    assert min(rows[k]["peak_contact_force_n"] for k in rows) >= 5.0
    assert rows["2"]["peak_contact_force_n"] < rows["1"]["peak_contact_force_n"] - 1.0
    print("\nstrategy  peak contact force (N)  time to relief (s)  tension 5 s after detection (N)  peak tension (N)")
    for k, c in rows.items():
        print(f"   {k}      {c['peak_contact_force_n']:>8}              {c['time_to_relief_s']!s:>6}"
              f"              {c['tension_after_5s_n']:>6}                      {c['peak_tension_n']}")
    assert rows["1"]["tension_after_5s_n"] > 15.0
    assert rows["2"]["tension_after_5s_n"] < 10.0
    assert rows["2"]["tension_after_5s_n"] < 0.5 * rows["1"]["tension_after_5s_n"]
    # Fig. 11's hand stays 7 s on the released, slack cable: the probe winds it back before the end is declared,
    # which comes after the hand has left (without the probe: 1.79 s before, and the recovery felt the hand again).
    assert rows["2"]["probes"] >= 1 and rows["2"]["end_detection_delay_s"] > 0
    assert rows["2"]["redetected_in_recovery"] == 0 and rows["2"]["peak_contact_recovering_n"] == 0.0


# The run's end for the identifications: the third press is detected at 70.49 s and managed at once (all three
# identifiers); the scenario's last 11 of 86 s (its recovery) check nothing here, 3 x 11 s of simulation.
FIG5_CHECKED_S = 75.0


@pytest.mark.slow
def test_fig5_largest_against_composite(cfg, tmp_path):
    """The paper's Fig. 5 / Table I: pushes on cable 8, then 4, then 7. The paper's two identifiers as printed (no
    first-to-rise rule): the largest-dtau heuristic misidentifies the diagonal pair, the composite criterion gets
    all three. The default (largest dtau, the first of two twins to rise deciding between them) gets all three,
    each managed alone."""
    sc = next(s for s in load_scenarios(cfg.resolve("scenarios/paper.yaml"), 8) if s.name == "fig5-sequence-8-4-7")
    sc = sc.model_copy(update={"duration": FIG5_CHECKED_S})
    as_printed = load_config(overrides={"safety": {"twin_lead": 0.0}})
    got, managed = {}, {}
    for name, c, ident in (("largest", as_printed, "largest"), ("composite", as_printed, "composite"),
                           ("default", cfg, None)):
        _, s = run_case(c, tmp_path / name, sc, identifier=ident)
        got[name] = [c["cable_identified"] for c in s["collisions"]]
        managed[name] = [c["cables_managed"] for c in s["collisions"]]
    print("\ncollided  largest  composite  default")
    for true, a, b, d in zip((8, 4, 7), got["largest"], got["composite"], got["default"], strict=True):
        print(f"   {true}        {a}        {b}        {d}")
    assert got["composite"] == [8, 4, 7]
    assert got["largest"] != [8, 4, 7]
    assert got["largest"][0] == 4 or got["largest"][1] == 8          # the diagonal pair 4-8
    assert cfg.safety.identifier == "largest" and cfg.safety.twin_lead > 0
    assert got["default"] == [8, 4, 7] and managed["default"] == [[8], [4], [7]]


QUIET_MARGIN_N = 0.5     # N: how far under T_h the largest dtau of a collision-free run stays


def assert_quiet(cfg, s: dict, rec) -> None:
    """A run without a hand raised nothing, and every dtau (after the first second) stayed QUIET_MARGIN_N under
    T_h, so that a noisier controller fails here before it raises false alarms."""
    assert s["false_alarms"] == 0 and [e["kind"] for e in s["events"]] == ["start_pose", "drives_holding"]
    dtau = (rec["tau_m"] - rec["tau_d"])[rec["t"] > 1.0]
    assert np.nanmax(dtau) < cfg.safety.threshold - QUIET_MARGIN_N, np.nanmax(dtau)


# Seed 1's 60 s run is test_run.py's test_the_60s_trajectory_without_collision, which checks it with assert_quiet.
QUIET_SEEDS = (0, 2, 3, 4)


@pytest.mark.slow
@pytest.mark.parametrize("seed", QUIET_SEEDS)
def test_no_false_alarm_along_the_whole_trajectory(cfg, tmp_path, seed):
    """The 60 s trajectory without a hand, seeds 0-4 (1 in test_run.py): assert_quiet. On 2026-12-20 seeds 0-4
    peaked at 3.47-3.83 N of dtau against T_h = 5 N and seeds 5-9 at 3.50-3.92 N: the five after the first add no
    case nearer T_h than the margin checks, so five are run. The false-alarm rate itself is the held-out sets'
    (quiet-heldout.yaml, docs/safety.md)."""
    out, s = run_case(cfg, tmp_path, Scenario(name=f"quiet-{seed}", seed=seed, duration=60.0))
    assert_quiet(cfg, s, out.recorder)


SEEDS = range(5)
KINDS = {"across": 0.0, "up": 90.0, "down": -90.0}


def press_of(kind: str, seed: int) -> Scenario:
    """A firm press (15 cm, 0.3 s) on cable 2 at 10 s, pushed `kind` about the cable; seed: the sensor noise."""
    return Scenario(name=f"press-{kind}-{seed}", seed=seed, duration=22.0, collisions=[
        Collision(cable=2, start=10.0, position=0.5, depth=0.15, ramp=0.3, hold=1.5, release=0.5,
                  around=KINDS[kind])])


@pytest.mark.slow
@pytest.mark.parametrize("kind", sorted(KINDS))
def test_one_press_over_five_seeds_and_without_noise(cfg, tmp_path, kind):
    """The same press with five noise seeds, and once with almost no sensor noise (0.05 N: with none at all the
    dynamometers read frozen and the supervisor stops, as it should): detected every time (the press is deep enough
    without noise's help), within 0.5 s of its contact reaching 5 N, the touched cable managed, relieved within
    1.5 s; the spread is printed."""
    quiet = load_config(DEFAULT_CONFIG, overrides={"plant": {"tension_noise": 0.05}})
    rows = []
    for seed, config in [(s, cfg) for s in SEEDS] + [("no noise", quiet)]:
        _, s = run_case(config, tmp_path / str(seed), press_of(kind, 0 if seed == "no noise" else seed))
        (col,) = s["collisions"]
        rows.append((seed, col))
        assert col["t_detected"] is not None and col["peak_contact_force_n"] >= 5.0, (seed, col)
        assert col["detected_after_5n_s"] <= 0.5
        assert 2 in col["cables_managed"], (seed, col["cables_managed"])
        assert col["time_to_relief_s"] is not None and col["time_to_relief_s"] <= 1.5
        assert s["false_alarms"] == 0
    lat = [c["detection_latency_s"] for _, c in rows]
    relief = [c["time_to_relief_s"] for _, c in rows]
    print(f"\n{kind}: latency {min(lat)}..{max(lat)} s, relief {min(relief)}..{max(relief)} s, managed "
          f"{[c['cables_managed'] for _, c in rows]} (seeds {list(SEEDS)} and no noise)")


@pytest.mark.slow
def test_a_second_person_on_another_cable_during_the_management_is_detected_within_half_a_second(cfg, tmp_path):
    """seconds-tuning-008's second pair (the set the rule was tuned on): cable 3 pressed at 35.9 s and managed with
    Strategy 2; its hand gone, cable 2 pressed at 41.5 s, after the management's ramp and before any probe. Cable 2 is
    detected while cable 3 is managed (`another cable's management`), within 0.5 s of its contact force reaching
    5 N, joins the collision with its twin 6 (their excesses within join_both_within) and is relieved; one end and
    one recovery for both, no false alarm; it arrived armed (the ramp over) and was detected so (`during`)."""
    (sc,) = [s for s in load_scenarios(DATA / "scenarios" / "seconds-tuning.yaml", 8) if s.name == "seconds-tuning-008"]
    pair = [c for c in sc.collisions if 35.0 < c.start < 45.0]
    assert [c.cable for c in pair] == [3, 2]
    _, s = run_case(cfg, tmp_path, sc.model_copy(update={"collisions": pair, "duration": 60.0}))
    first, second = s["collisions"]
    assert first["cable_identified"] == 3 and first["state_at_onset"] == "monitoring"
    assert second["state_at_onset"] == "managing" and second["cables_managed"] == [2, 6]
    assert second["phase_at_onset"] == "armed" and second["during"] == "armed" and second["managed_at_onset"] == [3]
    assert second["visible"] is True and second["made_worse"] is False
    assert second["detected_after_5n_s"] is not None and second["detected_after_5n_s"] <= 0.5
    joined = [e for e in s["events"] if e["kind"] == "detected" and e["during"] == "another cable's management"]
    assert [e["cable"] for e in joined] == [2]
    assert second["time_to_relief_s"] is not None and second["time_to_relief_s"] <= 1.5
    kinds = [e["kind"] for e in s["events"]]
    assert kinds.count("end_detected") == 1 and kinds.count("recovered") == 1
    assert s["false_alarms"] == 0
