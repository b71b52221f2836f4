"""The installed wheel: it runs from any folder, and its layering holds (import-linter on the installed tree)."""

from __future__ import annotations

import json
import os
import site
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def wheel_venv(tmp_path_factory) -> Path:
    """A fresh venv holding the project's wheel (not editable) on top of this venv's dependencies."""
    tmp = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp / "dist"), str(ROOT)],
                   check=True, capture_output=True)
    wheel = next((tmp / "dist").glob("cdpr_hil-*.whl"))
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    purelib = "import sysconfig; print(sysconfig.get_path('purelib'))"
    target = Path(subprocess.run([venv / "bin" / "python", "-c", purelib], check=True, capture_output=True,
                                 text=True).stdout.strip())
    # The dependencies come from this venv (a path line, so its editable finder is not loaded).
    (target / "deps.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"), "install", "--no-deps",
                    "-q", str(wheel)], check=True, capture_output=True)
    return venv


def _env() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}


def test_the_wheel_runs_from_another_folder(wheel_venv, tmp_path):
    where = subprocess.run([wheel_venv / "bin" / "python", "-c", "import hil, hil.drivers, hil.safety; "
                            "print(hil.__file__, hil.drivers.__file__, hil.safety.__file__)"],
                           cwd=tmp_path, env=_env(), check=True, capture_output=True, text=True).stdout.split()
    assert all(str(wheel_venv) in p for p in where), where        # the installed copy, not the checkout
    proc = subprocess.run([wheel_venv / "bin" / "hil", "run", "--duration", "2", "--rerun", "off", "--out", "out"],
                          cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["ticks"] == 2000 and summary["tension"]["qp_failures"] == 0
    assert summary["tracking"]["position_max_mm"] < 1.0
    # The packaged scenarios are found by name too.
    proc = subprocess.run([wheel_venv / "bin" / "hil", "run", "--scenario", "demo", "--duration", "0.5", "--rerun",
                           "off", "--out", "demo"], cwd=tmp_path, env=_env(), capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert json.loads((tmp_path / "demo" / "summary.json").read_text())["scenario"] == "demo-cable-8"


def test_the_layering_contracts_hold_on_the_installed_tree(wheel_venv, tmp_path):
    lint = "import sys; from importlinter.cli import lint_imports_command; sys.exit(lint_imports_command())"
    proc = subprocess.run([wheel_venv / "bin" / "python", "-c", lint, str(ROOT / "pyproject.toml"),
                           "--no-cache"],
                          cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "4 kept, 0 broken" in proc.stdout


def test_spawn_without_a_display_saves_instead_in_one_line(tmp_path):
    env = {k: v for k, v in _env().items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    proc = subprocess.run([sys.executable, "-m", "hil.cli", "run", "--duration", "0.3", "--rerun", "spawn", "--out",
                           str(tmp_path / "run")], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    said = "warning: --rerun spawn needs a display (no DISPLAY or WAYLAND_DISPLAY): saving the recording instead"
    assert said in proc.stderr
    assert (tmp_path / "run" / "recording.rrd").stat().st_size > 0


def test_the_environment_is_made_from_the_distributions_python_unless_told(tmp_path):
    """tools/python.sh (what tools/env.sh makes .venv from): $PYTHON when set; else the distribution's interpreter if
    it is 3.11+ and can make a venv; else python3 on PATH."""
    def chosen(**env: str) -> str:
        base = {k: v for k, v in _env().items() if k != "PYTHON"}
        return subprocess.run([ROOT / "tools" / "python.sh"], env={**base, **env}, check=True, capture_output=True,
                              text=True).stdout.strip()

    too_old = tmp_path / "python3.10"
    too_old.write_text("#!/bin/sh\nexit 1\n")            # what a 3.10, or one without venv, answers to the check
    too_old.chmod(0o755)
    assert chosen(PYTHON="/opt/mine/python3", CDPR_HIL_SYSTEM_PYTHON=sys.executable) == "/opt/mine/python3"
    assert chosen(CDPR_HIL_SYSTEM_PYTHON=sys.executable) == sys.executable
    assert chosen(CDPR_HIL_SYSTEM_PYTHON=str(too_old)) == "python3"
    assert chosen(CDPR_HIL_SYSTEM_PYTHON=str(tmp_path / "absent")) == "python3"
