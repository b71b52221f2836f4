"""The end of a run: the drives commanded to their holding state (shutdown.hold_drives): zero torque frames, then
SUPERVISOR_STATUS with HOLD_STATE; the emulated drives then apply zero torque whatever the torque frames say and
flag DRIVES_HOLDING, until a status frame says running again."""

from __future__ import annotations

import json

import can
import numpy as np

from hil.drivers.endpoints import DRIVES_HOLDING, HOLD_STATE, SupervisorEndpoint
from hil.run import emulated_plant, layout_of, open_buses, run
from hil.scenario import Scenario


def test_a_run_ends_with_the_hold_command_on_the_bus_and_the_drives_holding(cfg, tmp_path):
    out = run(cfg, Scenario(name="hold", seed=0, duration=0.5), tmp_path, rerun_mode="off")
    s = out.summary
    (ev,) = [e for e in s["events"] if e["kind"] == "drives_holding"]
    assert ev["commanded"] and ev["t"] == 0.5 and s["plant"]["drives_holding"]
    layout = layout_of(cfg)
    status = layout.by_name("SUPERVISOR_STATUS")
    torque_ids = {c.frame_id for c in layout.of_kind("TORQUE")}
    sent = [m for m in can.LogReader(str(tmp_path / "can.log")) if not m.is_rx]
    states = [int(status.decode_values(m.data)[0][1]) for m in sent if m.arbitration_id == status.frame_id]
    assert states[-1] == HOLD_STATE and set(states[:-1]) == {0}         # running all along, then the hold
    last_torques = [m for m in sent if m.arbitration_id in torque_ids][-len(torque_ids):]
    for m in last_torques:                                               # the frames just before it: zero
        assert np.allclose(layout.messages[m.arbitration_id].decode_values(m.data)[0][:4], 0.0)


def test_held_drives_ignore_torque_until_told_to_run(cfg):
    layout = layout_of(cfg)
    plant, buses = emulated_plant(cfg, Scenario(name="h", seed=0, duration=1.0), layout)
    sup_buses = open_buses(cfg.can.channels)
    try:
        sup = SupervisorEndpoint(layout, sup_buses)
        push = np.full(8, 2.0)
        sup.write(push, 0.0, 0, 0)
        plant.step(0.0)
        assert np.allclose(plant.applied, 2.0) and not plant.flags & DRIVES_HOLDING
        assert sup.write_hold(0.001, 1)
        plant.step(0.001)
        assert plant.holding and plant.flags & DRIVES_HOLDING and np.allclose(plant.applied, 0.0)
        for k in range(2, 30):                   # torque frames, a status frame saying stop at 10 and 20: held
            sup.write(push, k * 1e-3, k, 0 if k % 10 else 1)
            plant.step(k * 1e-3)
            assert np.allclose(plant.applied, 0.0), k
        sup.write(push, 0.03, 30, 0)             # tick 30: a status frame, running
        plant.step(0.03)
        assert not plant.holding and np.allclose(plant.applied, 2.0)
    finally:
        for b in (*buses, *sup_buses.values()):
            b.shutdown()


def test_without_the_setting_nothing_is_sent_after_the_last_tick(cfg, tmp_path):
    quiet = cfg.model_copy(update={"shutdown": cfg.shutdown.model_copy(update={"hold_drives": False})})
    s = run(quiet, Scenario(name="nohold", seed=0, duration=0.3), tmp_path, rerun_mode="off").summary
    assert not [e for e in s["events"] if e["kind"] == "drives_holding"] and "drives_holding" not in s["plant"]
    assert json.loads((tmp_path / "summary.json").read_text())["plant"] == {"mode": "inline"}
