"""Every code a record or a frame carries has one source: the supervisor's modes and end-of-run command are the DBC's
SUP_STATE table (drivers.endpoints.SUP_STATE_CODES, tied here to every DBC the package ships), the safety states
are safety.state.STATE_CODES, and every copy reads those."""

from pathlib import Path

import cantools
import pytest

from hil.drivers.endpoints import HOLD_STATE, RUNNING_STATE, SUP_STATE_CODES
from hil.evaluation.export import SAFETY_STATES
from hil.evaluation.summary import STATE_NAMES
from hil.runtime.supervisor import Mode
from hil.safety.state import STATE_CODES, SafetyState

CONFIG = Path(__file__).resolve().parents[1] / "config"


@pytest.mark.parametrize("dbc", sorted(CONFIG.glob("*.dbc")), ids=lambda p: p.name)
def test_every_dbc_s_sup_state_table_is_the_one_the_code_uses(dbc):
    db = cantools.database.load_file(str(dbc))
    signal = next(s for m in db.messages for s in m.signals if s.name == "SUP_STATE")
    assert {str(name): int(code) for code, name in signal.choices.items()} == SUP_STATE_CODES


def test_the_modes_and_the_hold_are_sup_state_codes():
    assert {mode.value: mode.code for mode in Mode} == {k: v for k, v in SUP_STATE_CODES.items() if k != "hold"}
    assert (SUP_STATE_CODES["running"], SUP_STATE_CODES["hold"]) == (RUNNING_STATE, HOLD_STATE)
    assert len(set(SUP_STATE_CODES.values())) == len(SUP_STATE_CODES)


def test_the_safety_state_codes_are_one_table_read_by_every_copy():
    assert set(STATE_CODES) == set(SafetyState) and len(set(STATE_CODES.values())) == len(SafetyState)
    assert {s: s.code for s in SafetyState} == STATE_CODES
    assert SAFETY_STATES == STATE_NAMES == {code: str(s) for s, code in STATE_CODES.items()}
