"""hil.runtime.jit_watch: the compilations made inside a block, by name, once per call from Python."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from numba import njit

from hil.runtime.jit_watch import compiles_watched

ROOT = Path(__file__).resolve().parents[1]


def _fresh_kernels():
    """Two kernels never compiled before (made here, no cache): outer calls inner."""

    @njit
    def inner(a):
        return a.sum()

    @njit
    def outer(a):
        return inner(a) * 2.0

    return inner, outer


def test_a_first_call_inside_the_block_is_named_once_and_its_callees_are_not():
    _inner, outer = _fresh_kernels()
    with compiles_watched() as names:
        assert outer(np.ones(3)) == 6.0
        outer(np.ones(4))                                  # the same types: no compilation
    assert names == ["_fresh_kernels.<locals>.outer"]


def test_new_argument_types_compile_again_named_once_and_nothing_is_heard_after_the_block():
    inner, outer = _fresh_kernels()
    outer(np.ones(3))
    with compiles_watched() as names:
        outer(np.ones(3))                                  # warmed: nothing
        outer(np.ones(3, np.int32))                        # another signature: compiled here
        outer(np.ones(3, np.int64))                        # and a third: the same name, not listed again
        inner(np.ones(3, np.int16))                        # another function called from Python: listed
    outer(np.ones(3, np.float32))                          # outside: not recorded
    assert names == ["_fresh_kernels.<locals>.outer", "_fresh_kernels.<locals>.inner"]
    assert len(outer.signatures) == 4


@pytest.mark.realtime
def test_a_fresh_real_time_run_compiles_nothing_inside_its_loop(tmp_path):
    """A new process (numba's caches as a clean checkout's first run leaves them, or warm): every kernel the loop
    calls, the inline plant's and the supervisor's checks included, was called by a warm-up before the first tick."""
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "hil.cli", "run", "--clock", "realtime", "--duration", "1",
                           "--scenario", str(ROOT / "config" / "scenarios" / "demo.yaml"), "--rerun", "off",
                           "--out", str(out)], capture_output=True, text=True, timeout=600)
    s = json.loads((out / "summary.json").read_text())
    assert s["timing"]["compiled_in_loop"] == [], s["timing"]
    # The loop ran (how many of its 1000 periods ticked is the host's: 581 in a clean clone's CI on a slow hour).
    assert s["ticks"] + s["timing"]["skipped_periods"] >= 990 and s["ticks"] > 100, (proc.stderr, s["timing"])
    assert "compiled inside the loop" not in proc.stdout
