"""CAN: the DBC-derived codec against cantools, the bus-load budget, the layout checks,
and the endpoints' handling of frames they cannot use."""

import can
import cantools
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.config import DEFAULT_CONFIG, load_config
from hil.drivers.busload import bus_loads, check_loads, classic_frame_bits
from hil.drivers.codec import FrameError, load_layout
from hil.drivers.endpoints import PlantEndpoint, SupervisorEndpoint
from hil.drivers.errors import BusLoadError, LayoutError
from hil.run import layout_of


@pytest.fixture(scope="module")
def layout(cfg):
    return layout_of(cfg)


def test_every_message_has_the_fast_path(layout):
    assert all(m._struct is not None or m._bits is not None for m in layout.messages.values())
    assert {m.name for m in layout.messages.values() if m.e2e is not None} == {"TORQUE_CMD_1_4", "TORQUE_CMD_5_8"}


def crc8_bitwise(data: bytes) -> int:
    """CRC-8 SAE J1850 bit by bit, straight from its definition (poly 0x1D, init 0xFF, final XOR 0xFF)."""
    crc = 0xFF
    for byte in data:
        for bit in range(7, -1, -1):
            top = ((crc >> 7) ^ (byte >> bit)) & 1
            crc = ((crc << 1) & 0xFF) ^ (0x1D if top else 0)
    return crc ^ 0xFF


def test_the_crc_is_sae_j1850():
    from hil.drivers.codec import crc8_sae_j1850

    assert crc8_bitwise(b"123456789") == crc8_sae_j1850(b"123456789") == 0x4B       # the catalogued check value
    rng = np.random.default_rng(1)
    for n in (1, 2, 9, 64):
        data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        assert crc8_sae_j1850(data) == crc8_bitwise(data)


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_fast_codec_equals_cantools(layout, data):
    for m in layout.messages.values():
        sigs = {s.name: s for s in m.message.signals}
        values = [data.draw(st.floats(sigs[n].minimum, sigs[n].maximum, allow_nan=False)) for n in m.signal_names]
        counter = data.draw(st.integers(0, 15))
        fast = m.encode(values, counter)
        raw = np.clip(np.rint((np.array(values) - m.offset) / m.scale), m.raw_min, m.raw_max)
        fields = dict(zip(m.signal_names, raw * m.scale + m.offset, strict=True))
        if m.e2e is not None:
            fields |= {"CMD_COUNTER": counter, "CMD_CRC": 0}
            unsealed = m.message.encode(fields)
            fields["CMD_CRC"] = crc8_bitwise(m.frame_id.to_bytes(2, "little") + unsealed[:7])
            assert m.protection(fast) == (counter, True)
            got_counter, got_ok, got = m.unpack_protected(bytearray(fast))      # the loop's path: compiled
            assert (got_counter, got_ok) == (counter, True) and got == m.decode(fast).tolist()
            spoilt = bytearray(fast)
            spoilt[data.draw(st.integers(0, m.length - 1))] ^= 1 << data.draw(st.integers(0, 7))
            assert m.unpack_protected(spoilt)[1] is False and m.protection(spoilt)[1] is False   # any one bit
        ref = m.message.encode(fields)
        assert fast == ref
        decoded = m.message.decode(ref, decode_choices=False)
        assert np.allclose(m.decode(fast), [decoded[n] for n in m.signal_names], rtol=0, atol=1e-9)
        values, finite = m.decode_values(bytearray(fast))                  # the loop's path, on what python-can holds
        assert finite and values == m.decode(fast).tolist()


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_a_kind_packed_in_one_call_is_each_frame_encoded_and_cantools(layout, data):
    """KindPacker (the plant's sensor frames in one compiled call) against the per-frame codec and cantools, on
    values from each signal's range, past it (saturation), on half steps of the raw value (round half to even) and
    infinities; a NaN anywhere is None (the per-frame path then drops the frame that carries it)."""
    from hil.drivers.codec import KindPacker

    for kind in ("ENCODER", "TENSION"):
        codecs = layout.of_kind(kind)
        packer = KindPacker(codecs)
        m = sum(len(c.cables) for c in codecs)
        values = np.empty(m)
        for c in codecs:
            sigs = {s.name: s for s in c.message.signals}
            for i, name in zip(c.cables, c.signal_names, strict=True):
                s = sigs[name]
                half = (data.draw(st.integers(-(2**20), 2**20)) + 0.5) * s.scale + s.offset
                values[i] = data.draw(st.one_of(st.floats(s.minimum, s.maximum), st.just(half),
                                                st.floats(-1e12, 1e12), st.sampled_from([np.inf, -np.inf])))
        frames = packer.pack(values)
        for c, got in zip(codecs, frames, strict=True):
            carried = [float(values[i]) for i in c.cables]
            assert bytes(got) == c.encode(carried)
            raw = np.clip(np.rint((np.array(carried) - c.offset) / c.scale), c.raw_min, c.raw_max)
            assert bytes(got) == c.message.encode(dict(zip(c.signal_names, raw * c.scale + c.offset, strict=True)))
        values[data.draw(st.integers(0, m - 1))] = np.nan
        assert packer.pack(values) is None
    assert not KindPacker.fits(layout.of_kind("TORQUE"))                     # E2E frames: not this path
    with pytest.raises(ValueError, match="struct path"):
        KindPacker(layout.of_kind("TORQUE"))


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_the_torque_frames_packed_in_one_call_are_each_frame_encoded(layout, data):
    """E2EPacker (the supervisor's E2E torque frames in one compiled call) against each frame's own encode, with its
    counter and CRC: values from the signals' range, past it, half steps of the raw value, infinities; any counter
    (taken modulo its range); a NaN anywhere is None (the per-frame path then raises, as it always has)."""
    from hil.drivers.codec import E2EPacker

    codecs = layout.of_kind("TORQUE")
    packer = E2EPacker(codecs)
    values = np.empty(sum(len(c.cables) for c in codecs))
    for c in codecs:
        sigs = {s.name: s for s in c.message.signals}
        for i, name in zip(c.cables, c.signal_names, strict=True):
            s = sigs[name]
            half = (data.draw(st.integers(-(2**10), 2**10)) + 0.5) * s.scale + s.offset
            values[i] = data.draw(st.one_of(st.floats(s.minimum, s.maximum), st.just(half), st.floats(-1e9, 1e9),
                                            st.sampled_from([np.inf, -np.inf])))
    counters = [data.draw(st.integers(0, 40)) for _ in codecs]
    frames = packer.pack(values, counters)
    for c, got, n in zip(codecs, frames, counters, strict=True):
        assert bytes(got) == c.encode(values[list(c.cables)], n)
        assert c.protection(got) == (n % c.e2e.modulo, True)
    values[data.draw(st.integers(0, len(values) - 1))] = np.nan
    assert packer.pack(values, counters) is None
    assert not E2EPacker.fits(layout.of_kind("ENCODER"))
    with pytest.raises(ValueError, match="E2E"):
        E2EPacker(layout.of_kind("TENSION"))


def test_out_of_range_values_saturate(layout):
    m = layout.by_name("TORQUE_CMD_1_4")
    assert np.allclose(m.decode(m.encode([100.0, -100.0, 0.0, 1.0])), [8.19, -8.192, 0.0, 1.0])
    assert np.allclose(m.decode(m.encode([np.inf, -np.inf, 0.0, 1.0])), [8.19, -8.192, 0.0, 1.0])
    with pytest.raises(ValueError, match="TORQUE_CMD_1_4: NaN has no raw value"):
        m.encode([np.nan, 0.0, 0.0, 0.0])


def test_the_drives_take_only_torque_frames_in_sequence_with_a_good_crc(cfg, layout):
    """The plant's endpoint (the drives) against hand-made torque frames: a bad CRC, a repeated counter and one
    too far ahead are ignored and counted (the last good torque holds); 1..3 ahead (frames lost) is taken."""
    from hil.drivers.bus import open_buses

    buses = open_buses(cfg.can.channels)
    try:
        plant = PlantEndpoint(layout, buses)
        m = layout.by_name("TORQUE_CMD_1_4")
        talker = open_buses(cfg.can.channels)
        sent = []

        def send(torque: float, counter: int, tamper: bool = False) -> np.ndarray:
            data = bytearray(m.encode([torque] * 4, counter))
            if tamper:
                data[0] ^= 0x01
            talker["can0"].send(can.Message(arbitration_id=m.frame_id, data=bytes(data), is_extended_id=False))
            plant.read(len(sent) * 1e-3)
            sent.append(torque)
            return plant.torque.value[:4].copy()

        assert np.allclose(send(1.0, 5), 1.0)                     # the first frame: any counter
        assert np.allclose(send(2.0, 6), 2.0)
        assert np.allclose(send(3.0, 6), 2.0)                     # repeated
        assert np.allclose(send(3.0, 7, tamper=True), 2.0)        # corrupted
        assert np.allclose(send(4.0, 11), 2.0)                    # 5 ahead: out of sequence
        assert np.allclose(send(5.0, 9), 5.0)                     # 3 ahead: two frames lost, taken
        assert np.allclose(send(6.0, 10 + 16 * 3), 6.0)           # modulo 16
        unprotected = m.encode([7.0] * 4, 11, protect=False)
        talker["can0"].send(can.Message(arbitration_id=m.frame_id, data=unprotected, is_extended_id=False))
        plant.read(0.1)
        assert np.allclose(plant.torque.value[:4], 6.0)
        c = plant.counters
        assert (c.bad_crc, c.out_of_sequence) == (2, 2)
        for b in talker.values():
            b.shutdown()
    finally:
        for b in buses.values():
            b.shutdown()


def test_wrong_length_is_a_frame_error(layout):
    with pytest.raises(FrameError, match="7 bytes"):
        layout.by_name("TENSION_1_4").decode(bytes(7))


def test_layout_must_carry_every_cable_once(cfg):
    channels = {ch.name: ch.messages for ch in cfg.can.channels}
    channels["can1"] = [m for m in channels["can1"] if m != "ENCODER_7_8"]
    with pytest.raises(LayoutError, match=r"ENCODER for cables \[1, 2, 3, 4, 5, 6\]"):
        load_layout(cfg.resolve(cfg.can.dbc), channels)
    with pytest.raises(LayoutError, match=r"message \w+ is not in the DBC"):
        load_layout(cfg.resolve(cfg.can.dbc), {"can0": ["NO_SUCH_FRAME"]})


def test_bus_load_by_hand(cfg, layout):
    assert classic_frame_bits(8) == 135 and classic_frame_bits(0) == 55     # 47 + 8n + (34 + 8n - 1)//4
    loads = {c.channel: c for c in bus_loads(layout, cfg.can.channels, 1000.0)}
    # can0: four 8-byte frames per tick, two 8-byte status frames at 100 Hz, the 2-byte e-stop frame at 100 Hz.
    assert classic_frame_bits(2) == 75
    assert np.isclose(loads["can0"].bits_per_s, 4 * 135 * 1000 + 2 * 135 * 100 + 75 * 100)
    assert np.isclose(loads["can1"].load, 4 * 135 * 1000 / 1e6)
    assert check_loads(list(loads.values())) == []                            # the CRAFT layout fits


def test_one_classic_bus_cannot_carry_craft(tmp_path):
    """All 24 cable signals on one 1 Mbit/s channel: over 100%, refused; at 70..100% warned."""
    cfg = load_config(DEFAULT_CONFIG)
    one = [type(cfg.can.channels[0])(name="can0", interface="virtual", channel="x", bitrate=1_000_000,
                                     messages=[m for ch in cfg.can.channels for m in ch.messages])]
    layout = load_layout(cfg.resolve(cfg.can.dbc), {"can0": one[0].messages})
    loads = bus_loads(layout, one, 1000.0)
    assert loads[0].load > 1.0
    with pytest.raises(BusLoadError, match="does not fit"):
        check_loads(loads)
    # (8 x 700 + 2 x 100) x 135 bit, and the e-stop's 100 x 75 bit
    assert check_loads(bus_loads(layout, one, 700.0))[0].startswith("can0 at 79%")
    fd = [one[0].model_copy(update={"fd": True, "data_bitrate": 5_000_000})]
    assert bus_loads(layout, fd, 1000.0)[0].load < 0.6                        # CAN FD at 5 Mbit/s data fits


def test_endpoints_count_frames_they_cannot_use(cfg, layout):
    channels = {"can0": "t-ep-0", "can1": "t-ep-1"}
    sup_buses = {n: can.Bus(interface="virtual", channel=c) for n, c in channels.items()}
    raw = can.Bus(interface="virtual", channel="t-ep-0")
    plant_buses = {n: can.Bus(interface="virtual", channel=c) for n, c in channels.items()}
    try:
        sup = SupervisorEndpoint(layout, sup_buses)
        plant = PlantEndpoint(layout, plant_buses)
        plant.write(np.arange(8) * 0.1, np.arange(8) + 10.0, now=0.5, tick=0)
        raw.send(can.Message(arbitration_id=0x123, data=bytes(8), is_extended_id=False))       # unknown
        raw.send(can.Message(arbitration_id=0x030, data=bytes(5), is_extended_id=False))       # short
        raw.send(can.Message(arbitration_id=0x030, is_error_frame=True, is_extended_id=False))  # error frame
        sup.read(now=1.0)
        assert sup.counters.unknown_id == 1 and sup.counters.bad_length == 1 and sup.counters.error_frames == 1
        assert np.allclose(sup.encoder.value, np.arange(8) * 0.1, atol=1e-6)
        assert np.allclose(sup.tension.value, np.arange(8) + 10.0, atol=0.005)
        assert np.allclose(sup.encoder.age(1.25), 0.25)
        sup.write(np.linspace(-1, 1, 8), now=1.0, tick=3)
        plant.read(now=1.001)
        assert np.allclose(plant.torque.value, np.linspace(-1, 1, 8), atol=1e-3)
    finally:
        for b in (*sup_buses.values(), *plant_buses.values(), raw):
            b.shutdown()


@pytest.mark.parametrize("interface", ["inprocess", "virtual"])
def test_two_frames_of_a_cable_in_one_read_are_each_checked_against_the_one_before(layout, interface):
    """A second frame for cables already heard in this read closes the first one's batch: 0.05 then 0.1 rad within
    1 ms are two steps the drum can make (60 rad/s), 0.1 rad at once from 0 is not. Over the in-process bus's batch
    take and python-can's one-frame recv alike."""
    channels = {"can0": f"t-twice-{interface}-0", "can1": f"t-twice-{interface}-1"}
    sup_buses = {n: can.Bus(interface=interface, channel=c) for n, c in channels.items()}
    plant_buses = {n: can.Bus(interface=interface, channel=c) for n, c in channels.items()}
    try:
        sup, plant = SupervisorEndpoint(layout, sup_buses), PlantEndpoint(layout, plant_buses)
        tau = np.arange(8) + 10.0
        plant.write(np.zeros(8), tau, now=0.0, tick=1)
        sup.read(now=0.0)
        plant.write(np.full(8, 0.05), tau + 0.1, now=0.001, tick=2)
        plant.write(np.full(8, 0.1), tau + 0.2, now=0.001, tick=3)
        sup.read(now=0.001)
        assert sup.rejections.as_dict()["encoder"] == [0] * 8
        assert np.allclose(sup.encoder.value, 0.1, atol=1e-6) and np.allclose(sup.tension.value, tau + 0.2, atol=0.005)
        plant.write(np.full(8, 0.2), tau, now=0.002, tick=4)          # 0.1 rad in 1 ms: faster than the drum
        sup.read(now=0.002)
        assert sup.rejections.as_dict()["encoder"] == [1] * 8 and np.allclose(sup.encoder.value, 0.1, atol=1e-6)
    finally:
        for b in (*sup_buses.values(), *plant_buses.values()):
            b.shutdown()


def test_extended_remote_foreign_and_flooding_frames_are_counted_not_used(cfg):
    """An extended id 0x020 is not ENCODER_1_2; a remote frame carries no value; a frame on the supervisor's own
    torque id came from another sender; a flood is read in bounded bites."""
    from hil.drivers.endpoints import MAX_FRAMES_PER_READ

    layout = layout_of(cfg)
    channels = {"can0": "t-ext-0", "can1": "t-ext-1"}
    sup_buses = {n: can.Bus(interface="inprocess", channel=c) for n, c in channels.items()}
    raw = can.Bus(interface="inprocess", channel="t-ext-0")
    try:
        sup = SupervisorEndpoint(layout, sup_buses)
        raw.send(can.Message(arbitration_id=0x020, data=bytes(8), is_extended_id=True))
        raw.send(can.Message(arbitration_id=0x020, is_remote_frame=True, dlc=8, is_extended_id=False))
        raw.send(can.Message(arbitration_id=0x010, data=bytes(8), is_extended_id=False))    # TORQUE_CMD_1_4
        sup.read(now=0.1)
        c = sup.counters
        assert (c.extended_id, c.remote_frames, c.foreign_own_id) == (1, 1, 1)
        assert sup.foreign_last == (0x010, "can0") and np.all(np.isnan(sup.encoder.value))
        for _ in range(MAX_FRAMES_PER_READ + 50):
            raw.send(can.Message(arbitration_id=0x123, data=bytes(8), is_extended_id=False))
        sup.read(now=0.2)
        assert c.flooded_reads == 1 and c.unknown_id == MAX_FRAMES_PER_READ
        sup.read(now=0.3)                                   # the rest, next tick
        assert c.flooded_reads == 1 and c.unknown_id == MAX_FRAMES_PER_READ + 50
    finally:
        for b in (*sup_buses.values(), raw):
            b.shutdown()


def canopen_predefined_ids() -> set[int]:
    """CiA 301's predefined connection set for node ids 1..127, from its function codes: NMT 0x000, SYNC 0x080,
    EMCY 0x080 + node, TIME 0x100, TPDO1-4 and RPDO1-4 (0x180..0x500 + node), SDO 0x580/0x600 + node, heartbeat
    0x700 + node."""
    ids = {0x000, 0x080, 0x100}
    for node in range(1, 128):
        ids |= {0x080 + node, 0x700 + node, 0x580 + node, 0x600 + node}
        ids |= {base + node for base in (0x180, 0x200, 0x280, 0x300, 0x380, 0x400, 0x480, 0x500)}
    return ids


def test_the_default_layout_keeps_out_of_canopen_s_predefined_ids_and_torques_win_arbitration(cfg):
    """So that CANopen devices can share the bus: every frame id outside the predefined connection set (an
    independent list from the function codes), in 0x001-0x07F or 0x780-0x7DF; the torque frames have the lowest
    ids (they win arbitration), then encoders, tensions, status."""
    db = cantools.database.load_file(str(cfg.resolve(cfg.can.dbc)))
    ids = {m.name: m.frame_id for m in db.messages}
    assert not set(ids.values()) & canopen_predefined_ids()
    assert all(0x001 <= i <= 0x07F or 0x780 <= i <= 0x7DF for i in ids.values())
    by_kind = {k: [i for n, i in ids.items() if n.startswith(k)] for k in ("TORQUE", "ENCODER", "TENSION")}
    assert max(by_kind["TORQUE"]) < min(by_kind["ENCODER"]) and max(by_kind["ENCODER"]) < min(by_kind["TENSION"])
    assert max(by_kind["TENSION"]) < min(ids["SUPERVISOR_STATUS"], ids["PLANT_STATUS"])


@pytest.mark.parametrize("data", [b"", b"\x01\x02", bytearray(range(8))])
def test_a_sent_frame_is_the_message_python_can_s_constructor_makes(data):
    from hil.drivers.endpoints import sent_frame

    made = can.Message(arbitration_id=0x21, data=data, is_extended_id=False, timestamp=2.5, channel="can1",
                       is_rx=False)
    ours = sent_frame(0x21, data, 2.5, "can1")
    slots = [s for s in can.Message.__slots__ if s != "__weakref__"]
    assert [(getattr(ours, s), type(getattr(ours, s))) for s in slots] == [
        (getattr(made, s), type(getattr(made, s))) for s in slots]
    assert ours.equals(made) and repr(ours) == repr(made)


def test_the_supervisor_s_packed_torque_frames_keep_their_counters_and_a_nan_still_raises(layout):
    """Torque frames written tick after tick (one compiled call for both) reach the drives in sequence, every one
    taken; a NaN torque falls back to the per-frame path, which sends the frames before it and raises on its own."""
    channels = {"can0": "t-pack-0", "can1": "t-pack-1"}
    sup_buses = {n: can.Bus(interface="inprocess", channel=c) for n, c in channels.items()}
    plant_buses = {n: can.Bus(interface="inprocess", channel=c) for n, c in channels.items()}
    try:
        sup, plant = SupervisorEndpoint(layout, sup_buses), PlantEndpoint(layout, plant_buses)
        assert sup._torque_packer is not None
        for k in range(40):                                # past the 4-bit counter's wrap
            torque = np.linspace(-1.0, 1.0, 8) * (k % 5)
            sup.write(torque, now=k * 1e-3, tick=k)
            plant.read(now=k * 1e-3)
            assert np.allclose(plant.torque.value, torque, atol=1e-3)
        frames = plant.counters
        assert frames.out_of_sequence == 0 and frames.bad_crc == 0
        with pytest.raises(ValueError, match="TORQUE_CMD_5_8: NaN has no raw value"):
            sup.write(np.array([0.1, 0.2, 0.3, 0.4, np.nan, 0.0, 0.0, 0.0]), now=0.05, tick=50)
        plant.read(now=0.05)
        assert np.allclose(plant.torque.value[:4], [0.1, 0.2, 0.3, 0.4], atol=1e-3)      # the frame before it went
        assert frames.out_of_sequence == 0
    finally:
        for b in (*sup_buses.values(), *plant_buses.values()):
            b.shutdown()
