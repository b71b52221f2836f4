"""Every class of config error names the file, the key and the reason; the CLI prints
that one line and exits 2, without a traceback."""

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from hil.config import DEFAULT_CONFIG, ConfigError, load_config
from hil.scenario import load_scenarios

BASE = yaml.safe_load(DEFAULT_CONFIG.read_text())


def write(tmp_path: Path, data) -> Path:
    p = tmp_path / "bad.yaml"
    p.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return p


def variant(**changes):
    import copy

    data = copy.deepcopy(BASE)
    for dotted, value in changes.items():
        keys = dotted.split("__")
        node = data
        for k in keys[:-1]:
            node = node[int(k) if isinstance(node, list) else k]
        if value is KeyError:
            del node[keys[-1]]
        else:
            node[keys[-1]] = value
    return data


CASES = [
    ("negative pulley radius", variant(pulleys__radius=-0.01), "pulleys.radius", "greater than or equal"),
    ("zero drum radius", variant(winch__drum_radius=0.0), "winch.drum_radius", "greater than 0"),
    ("negative mass", variant(robot__payload_mass=-10), "robot.payload_mass", "greater than 0"),
    ("tau_min >= tau_max", variant(tension__min=100.0, tension__max=50.0), "tension", "must be below max"),
    ("text for a number", variant(cable__axial_stiffness="stiff"), "cable.axial_stiffness", "valid number"),
    ("nan", variant(cable__axial_stiffness=float("nan")), "cable.axial_stiffness", "finite"),
    ("vector of 2", variant(pulleys__swivel_axis=[0, 1]), "pulleys.swivel_axis", "at least 3"),
    ("zero swivel axis", variant(pulleys__swivel_axis=[0, 0, 0]), "pulleys.swivel_axis", "must not be zero"),
    ("7 exit points, 8 anchors", variant(robot__exit_points={i: [i, 0, 2] for i in range(1, 8)}), "robot",
     "give both for every cable"),
    ("6 cables", variant(robot__exit_points={i: [i, 0, 2] for i in range(1, 7)},
                         robot__platform_anchors={i: [0.1 * i, 0, 0] for i in range(1, 7)}), "robot.exit_points",
     "needs 7 to 32 cables, got 6"),
    ("cable 9 without 8", variant(robot__exit_points={i: [i, 0, 2] for i in (*range(1, 8), 9)}), "robot.exit_points",
     "1..m once each"),
    ("coinciding exit points", variant(robot__exit_points={i: [0.1 * min(i, 7), 0, 2.7] for i in range(1, 9)}),
     "robot.exit_points", "cables 7 and 8 coincide"),
    ("unknown key", variant(winch__gear_ratio=10), "winch.gear_ratio", "Extra inputs"),
    ("missing section", variant(cable=KeyError), "cable", "Field required"),
    ("waypoints vs durations", variant(trajectory__durations=[7.5] * 7), "trajectory", "need 8 waypoints"),
    ("bad strategy", variant(safety__strategy="3"), "safety.strategy", "Input should be"),
    ("torque cannot hold tau_max", variant(winch__torque_max=1.0), "(top level)", "torque_max"),
    ("message on two channels", variant(can__channels__1__messages=["TORQUE_CMD_1_4"]), "can.channels",
     "two channels"),
    ("loop too slow for the PID", variant(control__rate_hz=50.0), "control", "decade"),
    ("sensor range upside down", variant(can__checks__tension_min=600.0), "can.checks", "below tension_max"),
    ("zero rejects to stop", variant(can__checks__rejects_to_stop=0), "can.checks.rejects_to_stop",
     "greater than or equal to 1"),
    ("unknown check", variant(can__checks__sixth_sense=True), "can.checks.sixth_sense", "Extra inputs"),
]


@pytest.mark.parametrize(("what", "data", "key", "reason"), CASES, ids=[c[0] for c in CASES])
def test_config_errors_name_file_key_reason(tmp_path, what, data, key, reason):
    path = write(tmp_path, data)
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert err.value.file == str(path)
    assert err.value.key == key, what
    assert reason in err.value.reason, err.value.reason


def test_missing_file_and_bad_yaml(tmp_path):
    with pytest.raises(ConfigError, match="no such file"):
        load_config(tmp_path / "nope.yaml")
    with pytest.raises(ConfigError, match=r"line \d+: not valid YAML"):
        load_config(write(tmp_path, "robot:\n  name: [unclosed\n"))
    with pytest.raises(ConfigError, match="mapping of sections"):
        load_config(write(tmp_path, "- a list\n"))


def test_the_shipped_configs_load():
    for name in ("craft.yaml", "two-process.yaml", "vcan.yaml", "craft-paper-literal.yaml",
                 "craft-auto.yaml"):
        cfg = load_config(DEFAULT_CONFIG.parent / name)
        assert len(cfg.can.channels) == 2
    assert load_config(DEFAULT_CONFIG.parent / "craft-auto.yaml").safety.strategy == "auto"
    assert load_config().safety.strategy == "2"
    literal, ours = load_config(DEFAULT_CONFIG.parent / "craft-paper-literal.yaml").safety, load_config().safety
    assert (literal.pause, literal.escalate, literal.release_ratchet, literal.end_rule, literal.both_within) == (
        False, False, False, "paper", 1.0)
    assert (ours.pause, ours.escalate, ours.release_ratchet, ours.end_rule) == (True, True, True, "ours")
    assert (literal.end_probe, literal.end_closure, ours.end_probe, ours.end_closure) == (False, False, True, True)
    assert literal.identify_window * 1000 == pytest.approx(1.0)
    assert literal.strategy == "auto"                 # the paper's classification decides, not ours


ASSUMED = ["radius", "swivel_axis", "post_length", "drum_radius", "inertia", "friction_coulomb",
           "friction_viscous", "torque_max", "axial_stiffness", "pid_bandwidth", "velocity_filter_hz",
           "integral_limit", "mass_factor", "stiffness_factor", "friction_factor", "gear_efficiency",
           "cable_damping", "mass_per_length", "hang_point", "tension_noise", "encoder_counts_per_rev", "stiffness"]


def test_every_value_the_public_geometry_does_not_give_is_marked_as_an_assumption():
    lines = DEFAULT_CONFIG.read_text().splitlines()
    for key in ASSUMED:
        found = [ln for ln in lines if ln.strip().startswith(f"{key}:")]
        assert found, key
        for ln in found:
            why = ln.split("# assumption:", 1)
            assert len(why) == 2 and len(why[1].strip()) > 10, f"{key} is not marked as an assumption with a why"


def test_scenario_errors(tmp_path):
    p = write(tmp_path, [{"name": "x", "seed": 1, "duration": 5,
                          "collisions": [{"cable": 9, "start": 1, "position": 0.5, "depth": 0.1,
                                          "ramp": 0.5, "hold": 1, "release": 0.5}]}])
    with pytest.raises(ConfigError) as err:
        load_scenarios(p, 8)
    assert err.value.key == "0.collisions.0.cable"
    c = {"cable": 1, "position": 0.5, "depth": 0.1, "ramp": 0.5, "hold": 1, "release": 0.5}
    p = write(tmp_path, [{"name": "x", "seed": 1, "duration": 5, "collisions": [{**c, "start": 1}, {**c, "start": 2}]}])
    with pytest.raises(ConfigError, match="two hands on cable 1 at once") as err:
        load_scenarios(p, 8)
    assert "\n" not in str(err.value)
    two_people = [{**c, "start": 1}, {**c, "cable": 5, "start": 1.5}]      # two cables at once: two people
    p = write(tmp_path, [{"name": "x", "seed": 1, "duration": 5, "collisions": two_people}])
    assert [k.cable for k in load_scenarios(p, 8)[0].collisions] == [1, 5]
    p = write(tmp_path, [{"name": "x", "seed": 1, "duration": 5, "faults": [{"kind": "meltdown", "start": 1}]}])
    with pytest.raises(ConfigError) as err:
        load_scenarios(p, 8)
    assert err.value.key == "0.faults.0.kind" and "drop" in str(err.value)
    p = write(tmp_path, [{"name": "x", "seed": 1, "duration": 5, "expect": {"mode": "asleep"}}])
    with pytest.raises(ConfigError) as err:
        load_scenarios(p, 8)
    assert err.value.key == "0.expect.mode"


def test_cli_prints_one_line_and_exits_2(tmp_path):
    path = write(tmp_path, variant(tension__min=100.0, tension__max=50.0))
    proc = subprocess.run([sys.executable, "-m", "hil.cli", "bus-load", "--config", str(path)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert lines[0].startswith(f"error: {path}: tension: ")


def test_a_variant_elsewhere_keeps_the_files_its_base_names_relative_to_the_base(tmp_path):
    """The DBC and the drives' EDS a base names stay the base's, wherever the variant that extends it lives; a file the
    variant names itself is relative to the variant."""
    base = load_config("config/craft-cia402.yaml")
    (tmp_path / "v").mkdir()
    variant = tmp_path / "v" / "variant.yaml"
    variant.write_text(f"extends: {base.source}\n")
    cfg = load_config(variant)
    assert cfg.resolve(cfg.can.dbc) == base.resolve(base.can.dbc)
    assert cfg.resolve(cfg.drives.eds) == base.resolve("cia402-drive.eds") and cfg.resolve(cfg.drives.eds).is_file()
    variant.write_text(f"extends: {base.source}\ndrives:\n  eds: mine.eds\n")
    assert load_config(variant).resolve("mine.eds") == tmp_path / "v" / "mine.eds"
    assert load_config(variant).drives.eds == "mine.eds"
