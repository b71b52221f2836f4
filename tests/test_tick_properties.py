"""Whatever comes in, the torque commands stay finite and within saturation (hypothesis),
and the decoders never raise on frames they cannot use."""

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil.drivers.endpoints import SupervisorEndpoint
from hil.run import layout_of
from hil.runtime.supervisor import Measurement, Supervisor

ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True, width=64)
PLAUSIBLE = st.floats(-50.0, 50.0)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(q=st.lists(st.one_of(ANY_FLOAT, PLAUSIBLE), min_size=8, max_size=8),
       tau=st.lists(st.one_of(ANY_FLOAT, st.floats(0.0, 600.0)), min_size=8, max_size=8),
       t=st.floats(0.0, 60.0))
def test_the_whole_update_keeps_torques_finite_and_saturated(cfg, q, tau, t):
    sup = _supervisor(cfg)
    meas = Measurement(np.array(q), np.array(tau), np.zeros(8), np.zeros(8))
    for _ in range(3):                                       # state carried over ticks too
        sup.update(t, meas)
        assert np.all(np.isfinite(sup.torque))
        assert np.all(np.abs(sup.torque) <= cfg.winch.torque_max)


_SUP = {}


@pytest.fixture(autouse=True, scope="module")
def _shut_the_shared_buses():
    """The module's one supervisor keeps its buses open across tests: shut them once the module is done."""
    yield
    if "s" in _SUP:
        for bus in _SUP.pop("s").endpoint.buses.values():
            bus.shutdown()


def _supervisor(cfg):
    # One supervisor per test process (building osqp and numba kernels per example is slow);
    # its state is reset by making a fresh controller state each time.
    if "s" not in _SUP:
        buses = {name: can.Bus(interface="virtual", channel=f"prop-tick-{name}") for name in ("can0", "can1")}
        _SUP["s"] = Supervisor(cfg, SupervisorEndpoint(layout_of(cfg), buses))
    sup = _SUP["s"]
    sup.__init__(cfg, sup.endpoint, sup.trajectory)
    return sup


@settings(max_examples=400, deadline=None)
@given(frames=st.lists(st.tuples(st.sampled_from([0x10, 0x11, 0x20, 0x21, 0x22, 0x23, 0x30, 0x31,
                                                  0x780, 0x781, 0x123, 0x7FF]),
                                 st.binary(min_size=0, max_size=8)), min_size=1, max_size=30))
def test_decoders_never_raise_and_count_what_they_reject(cfg, frames):
    layout = layout_of(cfg)
    bus = can.Bus(interface="virtual", channel="prop-dec", receive_own_messages=False)
    other = can.Bus(interface="virtual", channel="prop-dec-1")
    tx = can.Bus(interface="virtual", channel="prop-dec")
    try:
        ep = SupervisorEndpoint(layout, {"can0": bus, "can1": other})
        for fid, data in frames:
            tx.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False))
        ep.read(0.0)
        c = ep.counters
        own = {0x10, 0x11, 0x780}                         # the supervisor's own ids: another sender's frames
        known = [(f, d) for f, d in frames if f in layout.messages and f not in own]
        assert c.received == len(frames)
        assert c.foreign_own_id == sum(f in own for f, _ in frames)
        assert c.unknown_id == len(frames) - len(known) - c.foreign_own_id
        assert c.bad_length == sum(len(d) != layout.messages[f].length for f, d in known)
        # A value is either never heard (NaN) or a finite decoded one: nothing else gets in.
        heard = ~np.isnan(ep.encoder.value)
        assert np.all(np.isfinite(ep.encoder.value[heard]))
        assert np.array_equal(heard, np.isfinite(ep.encoder.stamp))
    finally:
        for b in (bus, other, tx):
            b.shutdown()
