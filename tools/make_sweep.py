"""Write config/scenarios/sweep.yaml (and the smaller threshold.yaml): randomised
collisions for `hil evaluate`, reproducible from the seed.

    .venv/bin/python tools/make_sweep.py [--seed 2026] [--runs 50] [--quiet 12]

sweep.yaml: `runs` runs of four collisions each (every cable equally often, in shuffled
order), 16 s apart so that each one's management, end and recovery are over before the
next (about 10 s), from a random first onset, so that they fall at many trajectory
times; contact positions uniform in 0.2..0.8 of the free cable, depths from a barely
felt 4 cm (under the threshold at some poses) to a firm 18 cm, press 0.3..1 s, held
1..4 s; each run its own seed (sensor noise); plus `quiet` collision-free runs of the
whole trajectory with other seeds. threshold.yaml: an eighth of the collision runs and a
sixth of the quiet ones, other seeds, for the threshold sweep (which runs every scenario
twice). presses-tuning.yaml and presses-heldout.yaml: presses of every kind (`presses`), each set
with seeds of its own: choices are made on the tuning set, figures reported from the held-out one.
holds-tuning.yaml and holds-heldout.yaml: the same kinds of press held 4..12 s, three a run 30 s apart, for the
end of a collision and the recovery (the hand still there when the management's ramp is over).
seconds-tuning.yaml and seconds-heldout.yaml: a second person (issue 16, item 5): runs of three pairs 30 s apart, a
press of every kind and then, 0.3..8 s after its hand left (while its collision is managed or recovering), a press on
another cable.
overlaps-tuning.yaml and overlaps-heldout.yaml: two people at once (issue 41): runs of three pairs 30 s apart, a press
held 3..5 s and, 0.2..3 s after its onset, while that hand still presses, a press on another cable.
light-tuning.yaml and light-heldout.yaml: light touches (issue 41), as presses-* with depths 3..8 cm and press times
0.2..1.5 s (peak contact about 1-5 N).
quiet-heldout.yaml: collision-free runs of the whole trajectory with seeds of their own, for the held-out false
alarm figure (30 of 60 s: half an hour).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parent.parent
PER_RUN = 4
SPACING_S = 16.0
QUIET_S = 60.0
LONG_HOLD_S = (4.0, 12.0)     # held past the management's ramp (5 s): the end is judged with the hand perhaps there


def balanced(values: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """n of `values`, each as often as n allows, in an order shuffled by rng."""
    out = np.tile(values, -(-n // len(values)))[:n]
    rng.shuffle(out)
    return out


def sweep(seed: int, runs: int, quiet: int, name: str) -> list[dict]:
    rng = np.random.default_rng(seed)
    cables = balanced(np.arange(1, 9), runs * PER_RUN, rng)
    out = []
    for r in range(runs):
        first = float(rng.uniform(3.0, 13.0))
        cols = []
        for k in range(PER_RUN):
            cols.append({
                "cable": int(cables[r * PER_RUN + k]),
                "start": round(first + k * SPACING_S, 3),
                "position": round(float(rng.uniform(0.2, 0.8)), 3),
                "depth": round(float(rng.uniform(0.04, 0.18)), 4),
                "ramp": round(float(rng.uniform(0.3, 1.0)), 3),
                "hold": round(float(rng.uniform(1.0, 4.0)), 3),
                "release": 0.5,
            })
        out.append({"name": f"{name}-{r:03d}", "seed": seed + r, "duration": round(cols[-1]["start"] + 14.0, 3),
                    "collisions": cols})
    out += [{"name": f"{name}-quiet-{q:02d}", "seed": seed + 1000 + q, "duration": QUIET_S} for q in range(quiet)]
    return out


AROUND_DEG = (0.0, 45.0, 90.0, 135.0, 180.0, -135.0, -90.0, -45.0)   # across, diagonal up, up, ... (hil.scenario)


FIRM_DEPTH_M = (0.08, 0.18)    # m: firm enough to pass 5 N without the sensor noise's help at most poses
FIRM_RAMP_S = (0.1, 1.0)       # s, log-uniform


def press_of_every_kind(rng: np.random.Generator, cable: int, start: float, around: float,
                        hold: tuple[float, float], depth: tuple[float, float] = FIRM_DEPTH_M,
                        ramp: tuple[float, float] = FIRM_RAMP_S) -> dict:
    """One press of `presses`: on `cable` at `start` s, pushed `around` deg about the cable; its contact position
    (0.15..0.85 of the free cable), depth (uniform in `depth`, m), press time (log-uniform in `ramp`, s) and hold
    (uniform in `hold`, s) drawn from rng, in that order."""
    return {"cable": cable, "start": round(start, 3), "position": round(float(rng.uniform(0.15, 0.85)), 3),
            "depth": round(float(rng.uniform(*depth)), 4),
            "ramp": round(float(np.exp(rng.uniform(np.log(ramp[0]), np.log(ramp[1])))), 3),
            "hold": round(float(rng.uniform(*hold)), 3), "release": 0.5, "around": around}


def presses(seed: int, runs: int, name: str, hold: tuple[float, float] = (0.5, 3.0), per_run: int = PER_RUN,
            spacing: float = SPACING_S, cables: int = 8, depth: tuple[float, float] = FIRM_DEPTH_M,
            ramp: tuple[float, float] = FIRM_RAMP_S) -> list[dict]:
    """Presses of every kind (docs/safety.md, "Presses of every kind"): `runs` runs of `per_run`, every cable and
    every push direction about the cable (AROUND_DEG) equally often in shuffled order, press times 0.1..1 s
    (log-uniform), held `hold` s (uniform), contact positions 0.15..0.85 of the free cable, depths 8..18 cm (firm
    enough to pass 5 N without the sensor noise's help at most poses; the summary's peak contact force tells),
    `spacing` s apart from a random first onset; each run its own seed; on cables 1..`cables`."""
    rng = np.random.default_rng(seed)
    n = runs * per_run
    cables = balanced(np.arange(1, cables + 1), n, rng)
    around = balanced(np.array(AROUND_DEG), n, rng)
    out = []
    for r in range(runs):
        first = float(rng.uniform(3.0, 13.0))
        cols = []
        for k in range(per_run):
            j = r * per_run + k
            cols.append(press_of_every_kind(rng, int(cables[j]), first + k * spacing, float(around[j]), hold, depth,
                                            ramp))
        tail = 14.0 + max(0.0, hold[1] - 3.0)            # the last one's management, end and recovery
        out.append({"name": f"{name}-{r:03d}", "seed": seed + r, "duration": round(cols[-1]["start"] + tail, 3),
                    "collisions": cols})
    return out


SECOND_AFTER_S = (0.3, 8.0)   # s after the first hand left: the first collision managed (5 s ramp, end) or recovering


def pairs(seed: int, runs: int, name: str, first_hold: tuple[float, float], after: tuple[float, float],
          after_it_left: bool, per_run: int = 3, spacing: float = 30.0) -> list[dict]:
    """`runs` runs of `per_run` pairs `spacing` s apart. Each pair: a press of every kind (as `presses`) held
    `first_hold` s, then a press of every kind on another cable (every other cable equally likely, the twin
    included), held 0.5..3 s, `after` s (uniform) after the first hand left (`after_it_left`) or after its onset."""
    rng = np.random.default_rng(seed)
    n = runs * per_run
    firsts = balanced(np.arange(1, 9), n, rng)
    around = balanced(np.array(AROUND_DEG), 2 * n, rng)
    out = []
    for r in range(runs):
        t = float(rng.uniform(3.0, 13.0))
        cols = []
        for k in range(per_run):
            j = r * per_run + k
            a = press_of_every_kind(rng, int(firsts[j]), t + k * spacing, float(around[2 * j]), first_hold)
            second = int(rng.choice([c for c in range(1, 9) if c != a["cable"]]))
            since = a["start"] + (a["ramp"] + a["hold"] + a["release"] if after_it_left else 0.0)
            cols += [a, press_of_every_kind(rng, second, since + float(rng.uniform(*after)),
                                            float(around[2 * j + 1]), (0.5, 3.0))]
        out.append({"name": f"{name}-{r:03d}", "seed": seed + r, "duration": round(cols[-1]["start"] + 20.0, 3),
                    "collisions": cols})
    return out


def seconds(seed: int, runs: int, name: str) -> list[dict]:
    """A second person during a collision's management or recovery: the first press held 0.5..2 s, the second
    SECOND_AFTER_S after the first hand left."""
    return pairs(seed, runs, name, (0.5, 2.0), SECOND_AFTER_S, after_it_left=True)


LIGHT_DEPTH_M = (0.03, 0.08)   # m: from about the least that is detected to 8 cm (peak contact about 1-5 N)
LIGHT_RAMP_S = (0.2, 1.5)      # s: slow presses as well as quick ones


OVERLAP_AFTER_S = (0.2, 3.0)   # s after the first hand's onset: it is still pressing (held 3..5 s)
OVERLAP_HOLD_S = (3.0, 5.0)


def overlaps(seed: int, runs: int, name: str) -> list[dict]:
    """Two people at once: the first press held OVERLAP_HOLD_S, the second OVERLAP_AFTER_S after its onset, while
    that hand still presses."""
    return pairs(seed, runs, name, OVERLAP_HOLD_S, OVERLAP_AFTER_S, after_it_left=False)


def write(path: Path, scenarios: list[dict], command: str) -> None:
    n = sum(len(s.get("collisions", [])) for s in scenarios)
    head = (f"# Generated by {command}: {len(scenarios)} scenarios, {n} collisions.\n"
            "# Do not edit by hand; change tools/make_sweep.py and run it again.\n")
    path.write_text(head + yaml.safe_dump(scenarios, sort_keys=False, default_flow_style=None, width=120))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--runs", type=int, default=50)
    ap.add_argument("--quiet", type=int, default=12)
    ap.add_argument("--presses", type=int, default=24, help="runs of four presses in each of presses-tuning.yaml "
                                                              "and presses-heldout.yaml")
    ap.add_argument("--holds", type=int, default=12, help="runs of three presses held 4..12 s in each of "
                                                            "holds-tuning.yaml and holds-heldout.yaml")
    ap.add_argument("--seconds", type=int, default=12, help="runs of three press pairs (a second person) in each of "
                                                              "seconds-tuning.yaml and seconds-heldout.yaml")
    ap.add_argument("--quiet-heldout", type=int, default=30, help="collision-free runs in quiet-heldout.yaml")
    ap.add_argument("--presses-7", type=int, default=7, help="runs of four presses in craft-7-presses.yaml (the "
                                                               "7-cable robot, config/craft-7.yaml)")
    args = ap.parse_args()
    d = ROOT / "config" / "scenarios"
    for name, offset in (("tuning", 3000), ("heldout", 4000)):     # their own seeds: nothing shared
        write(d / f"presses-{name}.yaml", presses(args.seed + offset, args.presses, f"presses-{name}"),
              f"tools/make_sweep.py --seed {args.seed} --presses {args.presses} (presses-{name}.yaml: seed "
              f"{args.seed + offset})")
    for name, offset in (("tuning", 8000), ("heldout", 9000)):     # held long: the end and the recovery
        write(d / f"holds-{name}.yaml", presses(args.seed + offset, args.holds, f"holds-{name}", hold=LONG_HOLD_S,
                                                per_run=3, spacing=30.0),
              f"tools/make_sweep.py --seed {args.seed} --holds {args.holds} (holds-{name}.yaml: seed "
              f"{args.seed + offset})")
    for name, offset in (("tuning", 11000), ("heldout", 12000)):    # a second person
        write(d / f"seconds-{name}.yaml", seconds(args.seed + offset, args.seconds, f"seconds-{name}"),
              f"tools/make_sweep.py --seed {args.seed} --seconds {args.seconds} (seconds-{name}.yaml: seed "
              f"{args.seed + offset})")
    for name, offset in (("tuning", 13000), ("heldout", 14000)):    # two people at once
        write(d / f"overlaps-{name}.yaml", overlaps(args.seed + offset, args.seconds, f"overlaps-{name}"),
              f"tools/make_sweep.py --seed {args.seed} --seconds {args.seconds} (overlaps-{name}.yaml: seed "
              f"{args.seed + offset})")
    for name, offset in (("tuning", 15000), ("heldout", 16000)):    # light touches
        write(d / f"light-{name}.yaml", presses(args.seed + offset, args.presses, f"light-{name}",
                                                depth=LIGHT_DEPTH_M, ramp=LIGHT_RAMP_S),
              f"tools/make_sweep.py --seed {args.seed} --presses {args.presses} (light-{name}.yaml: seed "
              f"{args.seed + offset})")
    write(d / "craft-7-presses.yaml", presses(args.seed + 10000, args.presses_7, "craft7-presses", cables=7),
          f"tools/make_sweep.py --seed {args.seed} --presses-7 {args.presses_7} (craft-7-presses.yaml: seed "
          f"{args.seed + 10000}; for config/craft-7.yaml)")
    quiet = [{"name": f"quiet-heldout-{q:02d}", "seed": args.seed + 5000 + q, "duration": QUIET_S}
             for q in range(args.quiet_heldout)]
    write(d / "quiet-heldout.yaml", quiet, f"tools/make_sweep.py --seed {args.seed} --quiet-heldout "
          f"{args.quiet_heldout} (quiet-heldout.yaml: seeds {args.seed + 5000}..)")
    write(d / "sweep.yaml", sweep(args.seed, args.runs, args.quiet, "sweep"),
          f"tools/make_sweep.py --seed {args.seed} --runs {args.runs} --quiet {args.quiet}")
    write(d / "threshold.yaml", sweep(args.seed + 7, max(1, args.runs // 8), max(1, args.quiet // 6), "threshold"),
          f"tools/make_sweep.py --seed {args.seed} (threshold.yaml: seed {args.seed + 7})")


if __name__ == "__main__":
    main()
