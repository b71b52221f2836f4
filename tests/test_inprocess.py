"""The in-process bus (hil.drivers.inprocess): a wire between parties of one process, and a lock-step run over
it the same as over python-can's virtual bus."""

from __future__ import annotations

import json

import can
import numpy as np
import pytest

from hil.config import load_config
from hil.drivers.canlog import CanLog
from hil.drivers.endpoints import PlantEndpoint, SupervisorEndpoint
from hil.drivers.inprocess import InProcessBus
from hil.evaluation.summary import TIMING_KEYS
from hil.run import layout_of, run
from hil.scenario import Collision, Scenario


def test_frames_reach_every_other_party_in_order_and_a_second_receiver_gets_a_copy():
    a, b, c = (InProcessBus("t-wire") for _ in range(3))
    try:
        sent = [can.Message(arbitration_id=i, data=[i], is_extended_id=False) for i in range(5)]
        for m in sent:
            a.send(m)
        got_b = [b.recv(timeout=0) for _ in range(5)]
        got_c = [c.recv(timeout=0) for _ in range(5)]
        assert [m.arbitration_id for m in got_b] == [m.arbitration_id for m in got_c] == list(range(5))
        assert got_b[0] is sent[0] and got_c[0] is not sent[0] and got_c[0].equals(sent[0])
        assert a.recv(timeout=0) is None and b.recv(timeout=0) is None        # not its own; nothing more
        got_c[1].timestamp = 99.0
        assert got_b[1].timestamp == 0.0                                      # receivers do not share
    finally:
        for bus in (a, b, c):
            bus.shutdown()
    assert "t-wire" not in InProcessBus._wires


def test_a_full_queue_is_counted_and_raised():
    a, b = InProcessBus("t-full"), InProcessBus("t-full", queue_limit=3)
    try:
        for i in range(3):
            a.send(can.Message(arbitration_id=i, is_extended_id=False))
        with pytest.raises(can.CanOperationError, match="receive queue"):
            a.send(can.Message(arbitration_id=9, is_extended_id=False))
        assert b.queue_full == 1 and [b.recv(timeout=0).arbitration_id for _ in range(3)] == [0, 1, 2]
    finally:
        a.shutdown()
        b.shutdown()


def test_take_gives_at_most_so_many_frames_oldest_first_and_the_rest_stay():
    a, b = InProcessBus("t-take"), InProcessBus("t-take")
    try:
        for i in range(5):
            a.send(can.Message(arbitration_id=i, is_extended_id=False))
        assert [m.arbitration_id for m in b.take(3)] == [0, 1, 2]
        assert [m.arbitration_id for m in b.take(10)] == [3, 4] and b.take(10) == []
    finally:
        a.shutdown()
        b.shutdown()


def test_a_party_that_joins_or_leaves_is_heard_from_then_on():
    """The peers a frame reaches are kept as parties join and leave, and a party with receive_own_messages hears
    itself (python-can's meaning)."""
    a, b = InProcessBus("t-join"), InProcessBus("t-join")
    try:
        a.send(can.Message(arbitration_id=1, is_extended_id=False))
        c = InProcessBus("t-join", receive_own_messages=True)
        a.send(can.Message(arbitration_id=2, is_extended_id=False))
        c.send(can.Message(arbitration_id=3, is_extended_id=False))
        b.shutdown()
        a.send(can.Message(arbitration_id=4, is_extended_id=False))
        assert [m.arbitration_id for m in b.take(9)] == [1, 2, 3]
        assert [m.arbitration_id for m in c.take(9)] == [2, 3, 4]
        assert [m.arbitration_id for m in a.take(9)] == [3]
    finally:
        for bus in (a, b, c):
            bus.shutdown()
    assert "t-join" not in InProcessBus._wires


@pytest.mark.slow
def test_a_frame_a_full_queue_refuses_is_a_send_error_not_sent_nor_logged_and_the_drives_take_the_next(tmp_path):
    """Both endpoints' tick writes (their frames packed in one call, sent in one): a frame a full receive queue refuses
    is counted as a send error, not as sent, and is not in the CAN log; its E2E counter has moved on all the same, so
    that the drives take the next torque frames (a counter two ahead is in sequence) with their values."""
    layout = layout_of(load_config())
    names = [f"t-send-{i}" for i in range(2)]
    sup_buses = {f"can{i}": InProcessBus(n) for i, n in enumerate(names)}
    plant_buses = {f"can{i}": InProcessBus(n, queue_limit=1) for i, n in enumerate(names)}
    log = CanLog(tmp_path / "can.log", 10**6, 2)
    sup = SupervisorEndpoint(layout, sup_buses, log)
    plant = PlantEndpoint(layout, plant_buses)
    try:
        sup.write(np.full(8, 1.0), 0.001, tick=1)                  # one torque frame per bus: each queue full
        assert (sup.counters.sent, sup.counters.send_errors) == (2, 0)
        sup.write(np.full(8, 2.0), 0.002, tick=2)                  # refused on both buses
        assert (sup.counters.sent, sup.counters.send_errors) == (2, 2)
        plant.read(0.002)
        assert plant.torque.value.tolist() == [1.0] * 8
        sup.write(np.full(8, 3.0), 0.003, tick=3)
        plant.read(0.003)
        assert plant.torque.value.tolist() == [3.0] * 8 and plant.counters.out_of_sequence == 0
        q, tau = np.linspace(0.1, 0.8, 8), np.full(8, 100.0)
        for i in range(2):                                          # the supervisor's side: no limit
            sup_buses[f"can{i}"].queue_limit = 2
        plant.write(q, tau, 0.004, tick=4)                          # 6 sensor frames, 3 on each bus: one refused each
        assert (plant.counters.sent, plant.counters.send_errors) == (4, 2)
        sup.read(0.004)
        log.close()
        lines = (tmp_path / "can.log").read_text().splitlines()
        assert len(lines) == sup.counters.sent + sup.counters.received == 4 + 4
        assert sum(line.endswith(" T") for line in lines) == 4
    finally:
        for bus in (*sup_buses.values(), *plant_buses.values()):
            bus.shutdown()


def test_a_lock_step_run_is_the_same_over_the_virtual_bus(tmp_path):
    """Summary (but for wall time and timing) and CAN log identical, frame for frame."""
    sc = Scenario(name="same", seed=3, duration=4.0,
                  collisions=[Collision(cable=8, start=1.0, position=0.5, depth=0.12, ramp=0.3, hold=1.0, release=0.3)])
    base = load_config()
    outs = {}
    for interface in ("inprocess", "virtual"):
        chans = [ch.model_copy(update={"interface": interface, "channel": f"same-{interface}-{ch.name}"})
                 for ch in base.can.channels]
        cfg = base.model_copy(update={"can": base.can.model_copy(update={"channels": chans})})
        run(cfg, sc, tmp_path / interface, rerun_mode="off")
        s = json.loads((tmp_path / interface / "summary.json").read_text())
        # The log's stamps are absolute (the run's start plus its time, to 1 us): compared in run time.
        with can.LogReader(str(tmp_path / interface / "can.log")) as reader:
            frames = [(round(m.timestamp - s["started_unix_s"], 4), m.arbitration_id, bytes(m.data), m.channel,
                       m.is_rx) for m in reader]
        outs[interface] = ({k: v for k, v in s.items() if k not in TIMING_KEYS}, frames)
    assert outs["inprocess"][0] == outs["virtual"][0]
    assert outs["inprocess"][0]["events"], "the press was detected: the comparison covers the pipeline"
    assert len(outs["inprocess"][1]) > 4000 and outs["inprocess"][1] == outs["virtual"][1]
