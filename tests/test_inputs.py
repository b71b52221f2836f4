"""Bad input of every kind ends in one line and exit 2, naming the file and key, or the option; nothing is read
that should not be (issue: reliability, point 8)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import yaml

from hil.cli import main
from hil.config import DEFAULT_CONFIG, MAX_YAML_BYTES, read_config_data


def hil(*args: str, capsys) -> tuple[int, list[str]]:
    code = main(list(args))
    return code, capsys.readouterr().err.strip().splitlines()


def config_variant(tmp_path, **changes) -> str:
    """craft.yaml with `section__key: value` changes, written next to a copy of its DBC."""
    data = read_config_data(DEFAULT_CONFIG)
    for dotted, value in changes.items():
        *path, last = dotted.split("__")
        node = data
        for p in path:
            node = node[p]
        node[last] = value
    out = tmp_path / "variant.yaml"
    out.write_text(yaml.safe_dump(data))
    return str(out)


@pytest.mark.parametrize(("option", "value", "said"), [
    ("--duration", "nan", "--duration: nan s: must be above 0"), ("--duration", "inf", "--duration: inf s"),
    ("--duration", "-1", "--duration: -1 s"), ("--duration", "0", "--duration: 0 s"),
    ("--duration", "1e7", "at most 604800 s"), ("--duration", "soon", "not a number of seconds"),
])
def test_bad_run_options(capsys, option, value, said):
    with pytest.raises(SystemExit) as exit_:
        main(["run", option, value, "--rerun", "off"])
    err = capsys.readouterr().err.strip().splitlines()
    assert exit_.value.code == 2 and len(err) == 1 and err[0].startswith("error: --duration: ") and said in err[0]


@pytest.mark.parametrize("plant", ["none", "process"])
def test_a_plant_elsewhere_runs_on_the_wall_clock_only(capsys, tmp_path, plant):
    """A plant in another process or the rig lives on the wall clock: lock-step against it would send torques as
    fast as the CPU allows. Asked for, it is one line, exit 2, before anything is written."""
    code = main(["run", "--clock", "lockstep", "--plant", plant, "--duration", "1", "--rerun", "off", "--out",
                 str(tmp_path / "r")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err == ["error: --clock: lockstep cannot run with --rt, --plant process or --plant none: "
                                 "they need the wall clock"]
    assert not (tmp_path / "r").exists()


def test_bad_evaluate_options(capsys):
    for args, said in ((["--jobs", "-1"], "--jobs: -1: at least 1 worker"),
                       (["--thresholds", "nan,-5"], "--thresholds: thresholds must be finite newtons above 0"),
                       (["--thresholds", "1:1e9:1e-9"], "--thresholds: not a list of thresholds")):
        with pytest.raises(SystemExit) as exit_:
            main(["evaluate", "--scenarios", "demo", *args])
        err = capsys.readouterr().err.strip().splitlines()
        assert (exit_.value.code == 2 and err == [f"error: {said}"]) or err[0].startswith(f"error: {said}"), err


def test_files_that_are_not_configs(tmp_path, capsys):
    dup = tmp_path / "dup.yaml"
    dup.write_text(DEFAULT_CONFIG.read_text() + "\nsafety:\n  threshold: 50\n")
    big = tmp_path / "big.yaml"
    big.write_bytes(b"# " + b"x" * (MAX_YAML_BYTES + 10) + b"\n")
    latin = tmp_path / "latin.yaml"
    latin.write_bytes(b"robot: caf\xe9\n")
    for path, said in ((dup, "key 'safety' given twice"), (big, "refused unread"), (latin, "not UTF-8"),
                       (tmp_path, "not a regular file"), ("/dev/zero", "not a regular file"),
                       (tmp_path / "none.yaml", "no such file")):
        code, err = hil("bus-load", "--config", str(path), capsys=capsys)
        assert code == 2 and len(err) == 1 and err[0].startswith(f"error: {path}: ") and said in err[0], err


@pytest.mark.parametrize(("change", "key", "said"), [
    ({"can__checks__tension_min": float("nan")}, "can.checks.tension_min", "finite"),
    ({"can__startup_timeout_s": float("inf")}, "can.startup_timeout_s", "finite"),
    ({"can__sensor_grace_ticks": 10**9}, "can.sensor_grace_ticks", "less than or equal to 1000"),
    ({"can__fault_after_ticks": 10**9}, "can.fault_after_ticks", "less than or equal to 10000"),
])
def test_numbers_that_would_switch_a_check_off(tmp_path, capsys, change, key, said):
    path = config_variant(tmp_path, **change)
    code, err = hil("bus-load", "--config", path, capsys=capsys)
    assert code == 2 and len(err) == 1 and err[0].startswith(f"error: {path}: {key}: ") and said in err[0], err


def test_dbc_errors_are_one_line(tmp_path, capsys):
    dbc = DEFAULT_CONFIG.with_name("craft.dbc").read_text()
    cases = {"garbage.dbc": ("this is not a DBC\n", "not a usable DBC"),
             "zero.dbc": (dbc.replace("(0.01,0)", "(0,0)", 1), "has scale 0"),
             "short.dbc": (dbc.replace("BO_ 49 TENSION_5_8", "BO_ 49 TENSION_X"), "TENSION_5_8 is not in the DBC")}
    for name, (text, said) in cases.items():
        (tmp_path / name).write_text(text)
        path = config_variant(tmp_path, can__dbc=str(tmp_path / name))
        code, err = hil("bus-load", "--config", path, capsys=capsys)
        assert code == 2 and len(err) == 1 and said in err[0] and err[0].startswith(f"error: {tmp_path / name}: "), \
            (name, err)
    path = config_variant(tmp_path, can__dbc=str(tmp_path / "missing.dbc"))
    code, err = hil("bus-load", "--config", path, capsys=capsys)
    assert code == 2 and err[0].endswith("(file): no such file")


def test_scenarios_that_cannot_be_run(tmp_path, capsys):
    for name, scenario, key, said in (
            ("late.yaml", {"name": "late", "seed": 1, "duration": 5, "collisions": [
                {"cable": 2, "start": 6.0, "position": 0.5, "depth": 0.1, "ramp": 0.3, "hold": 0.5, "release": 0.3}]},
             "0", "a collision at 6 s starts after the run's end (duration 5 s)"),
            ("path.yaml", {"name": "../../x", "seed": 1, "duration": 5}, "0.name", "should match pattern"),
            ("fault.yaml", {"name": "f", "seed": 1, "duration": 5, "faults": [{"kind": "crash", "start": 9}]},
             "0", "a fault at 9 s starts after")):
        path = tmp_path / name
        path.write_text(yaml.safe_dump([scenario]))
        code, err = hil("run", "--scenario", str(path), "--rerun", "off", capsys=capsys)
        assert code == 2 and len(err) == 1 and err[0].startswith(f"error: {path}: {key}: ") and said in err[0], err


def test_an_earlier_run_is_not_overwritten_without_force(tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "hil.cli", "run", "--duration", "0.2", "--rerun", "off", "--out", str(out)]
    assert subprocess.run(cmd, capture_output=True, timeout=300).returncode == 0
    first = json.loads((out / "summary.json").read_text())
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert again.returncode == 2 and again.stderr.strip().splitlines() == [
        f"error: --out: {out} holds an earlier run (summary.json, can.log, record): give another folder, or --force to "
        "replace it"]
    assert json.loads((out / "summary.json").read_text()) == first           # untouched
    assert subprocess.run([*cmd, "--force"], capture_output=True, timeout=300).returncode == 0


def test_serve_with_a_port_taken_says_which_and_writes_nothing(tmp_path, capsys):
    import socket

    from hil.telemetry.server import SERVE_GRPC_PORT

    with socket.socket() as holder:
        holder.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            holder.bind(("127.0.0.1", SERVE_GRPC_PORT))
        except OSError:
            pytest.skip(f"127.0.0.1:{SERVE_GRPC_PORT} is already taken by another program")
        holder.listen(1)
        code, err = hil("run", "--rerun", "serve", "--duration", "0.1", "--out", str(tmp_path / "run"), capsys=capsys)
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith("error: --rerun: serve needs 127.0.0.1 ports 9877 (gRPC) and 9090") and \
        f"taken: {SERVE_GRPC_PORT}" in err[0]
    assert not (tmp_path / "run").exists()
