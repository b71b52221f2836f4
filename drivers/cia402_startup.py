"""The CiA 402 drives' start-up with `canopen`, before the loop ticks: NMT pre-operational, the SDO configuration (cycle
and interpolation period, heartbeat producer and consumer, max torque, cyclic synchronous torque mode, the PDO
mapping of hil.drivers.cia402), NMT operational. The emulated drives answer it through canopen's own SDO server
(LocalNode), on their side of the buses, in lock-step too. The cyclic path never goes through canopen.

Errors are StartupError, one line naming the node, its bus and the object.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator
from dataclasses import dataclass

import can

from .cia402 import HEARTBEAT_LOST_PERIODS, RPDO1, SUPERVISOR_NODE, TPDO1
from .config import Drives

CYCLIC_SYNCHRONOUS_TORQUE = 10
SDO_TIMEOUT_S = 0.5


class StartupError(Exception):
    """A drive's start-up failed: one line naming the node, its bus and the object."""


@dataclass(frozen=True)
class Entry:
    index: int
    sub: int
    size: int            # bytes
    signed: bool
    value: int
    name: str

    def data(self) -> bytes:
        return self.value.to_bytes(self.size, "little", signed=self.signed)


def startup_objects(drives: Drives, node: int, rate_hz: float, max_torque_per_mille: int) -> list[Entry]:
    """What the supervisor writes into drive `node` (in this order), for a cycle of 1 / rate_hz s."""
    period_us = round(1e6 / rate_hz)
    consumer_ms = round(HEARTBEAT_LOST_PERIODS * drives.heartbeat_ms)
    return [
        Entry(0x1006, 0, 4, False, period_us, "communication cycle period (us)"),
        Entry(0x60C2, 1, 1, False, period_us // 1000 if period_us % 1000 == 0 else period_us, "interpolation time"),
        Entry(0x60C2, 2, 1, True, -3 if period_us % 1000 == 0 else -6, "interpolation time index"),
        Entry(0x1017, 0, 2, False, drives.heartbeat_ms, "producer heartbeat time (ms)"),
        Entry(0x1016, 1, 4, False, (SUPERVISOR_NODE << 16) | consumer_ms, "consumer heartbeat time"),
        Entry(0x6072, 0, 2, False, max_torque_per_mille, "max torque (per mille)"),
        Entry(0x6060, 0, 1, True, CYCLIC_SYNCHRONOUS_TORQUE, "modes of operation"),
        Entry(0x1400, 1, 4, False, RPDO1 + node, "RPDO1 COB-ID"),
        Entry(0x1400, 2, 1, False, 1, "RPDO1 transmission type (synchronous)"),
        Entry(0x1600, 0, 1, False, 0, "RPDO1 mapping off"),
        Entry(0x1600, 1, 4, False, 0x60400010, "RPDO1 mapping: controlword"),
        Entry(0x1600, 2, 4, False, 0x60710010, "RPDO1 mapping: target torque"),
        Entry(0x1600, 0, 1, False, 2, "RPDO1 mapping on"),
        Entry(0x1800, 1, 4, False, TPDO1 + node, "TPDO1 COB-ID"),
        Entry(0x1800, 2, 1, False, 1, "TPDO1 transmission type (every SYNC)"),
        Entry(0x1A00, 0, 1, False, 0, "TPDO1 mapping off"),
        Entry(0x1A00, 1, 4, False, 0x60410010, "TPDO1 mapping: statusword"),
        Entry(0x1A00, 2, 4, False, 0x60640020, "TPDO1 mapping: position actual"),
        Entry(0x1A00, 3, 4, False, 0x60770010, "TPDO1 mapping: torque actual"),
        Entry(0x1A00, 0, 1, False, 3, "TPDO1 mapping on"),
    ]


def expected_configuration(drives: Drives, node: int, rate_hz: float, max_torque_per_mille: int) -> dict:
    """{(index, sub): bytes} a drive holds once the start-up has written it (the last write of each object)."""
    return {(e.index, e.sub): e.data() for e in startup_objects(drives, node, rate_hz, max_torque_per_mille)}


def by_bus(drives: Drives) -> dict[str, list[int]]:
    out: dict[str, list[int]] = {}
    for node, bus in zip(drives.node_ids, drives.buses, strict=True):
        out.setdefault(bus, []).append(node)
    return out


class _Logged(can.Listener):
    """Every frame a start-up network receives, into the CAN log (stamped at loop time 0)."""

    def __init__(self, log, channel: str):
        self.log, self.channel = log, channel

    def on_message_received(self, msg: can.Message) -> None:
        self.log.add(can.Message(arbitration_id=msg.arbitration_id, data=bytes(msg.data), is_extended_id=False,
                                 timestamp=0.0, channel=self.channel, is_rx=True))


@contextlib.contextmanager
def _network(bus: can.BusABC, log=None, channel: str = "") -> Iterator:
    """A canopen Network on one of our buses, its listener thread stopped at the end (the bus left open: the
    cyclic path reads it then); with a CanLog, the frames it sends and receives logged."""
    import canopen

    net = canopen.Network(bus)
    if log is not None:
        send = net.send_message

        def logged_send(can_id: int, data: bytes, remote: bool = False) -> None:
            log.add(can.Message(arbitration_id=can_id, data=bytes(data), is_extended_id=False, timestamp=0.0,
                                channel=channel, is_rx=False))
            send(can_id, data, remote)

        net.send_message = logged_send
        net.listeners.append(_Logged(log, channel))
    net.connect()
    try:
        yield net
    finally:
        net.notifier.stop(1.0)


def configure(buses: dict[str, can.BusABC], drives: Drives, rate_hz: float, max_torque_per_mille: int,
              log=None) -> list[str]:
    """The supervisor's start-up of every drive: NMT pre-operational, each object of startup_objects by SDO
    download, NMT operational; a line said per drive. StartupError on the first failure."""
    import canopen

    said = []
    for bus_name, nodes in by_bus(drives).items():
        with _network(buses[bus_name], log, bus_name) as net:
            for node_id in nodes:
                node = canopen.RemoteNode(node_id, canopen.ObjectDictionary())
                node.sdo.RESPONSE_TIMEOUT = SDO_TIMEOUT_S
                net.add_node(node)
                node.nmt.send_command(0x80)                  # enter pre-operational
                for e in startup_objects(drives, node_id, rate_hz, max_torque_per_mille):
                    try:
                        node.sdo.download(e.index, e.sub, e.data())
                    except (canopen.SdoAbortedError, canopen.SdoCommunicationError) as exc:
                        raise StartupError(f"drive node {node_id} on {bus_name}: SDO download 0x{e.index:04X}:"
                                           f"{e.sub:02X} ({e.name}) failed: {exc}") from None
                node.nmt.send_command(0x01)                  # start: operational
                said.append(f"drive node {node_id} on {bus_name}: {len(startup_objects(drives, node_id, rate_hz, 0))} "
                            "objects written by SDO, operational")
    return said


class DriveServers:
    """The emulated drives' SDO servers (canopen LocalNode per drive) on the plant's buses while the start-up runs;
    `stop()` ends their listener threads and returns what each drive holds {(bus, node): {(index, sub): bytes}}."""

    def __init__(self, buses: dict[str, can.BusABC], drives: Drives):
        import canopen

        self._stacks = contextlib.ExitStack()
        self.nodes: dict[tuple[str, int], object] = {}
        self.nmt: dict[tuple[str, int], str] = {}
        self._lock = threading.Lock()
        for bus_name, nodes in by_bus(drives).items():
            net = self._stacks.enter_context(_network(buses[bus_name]))
            for node_id in nodes:
                local = canopen.LocalNode(node_id, drive_dictionary())
                # Its heartbeat is the emulated drive's own, sent in the loop's periods (hil.drivers.cia402):
                # canopen's would come from a thread of its own, on the wall clock, into a lock-step run.
                local.nmt.start_heartbeat = lambda _ms: None
                net.add_node(local)
                self.nodes[(bus_name, node_id)] = local

    def stop(self) -> dict[tuple[str, int], dict[tuple[int, int], bytes]]:
        self._stacks.close()
        held = {}
        for key, local in self.nodes.items():
            held[key] = {(i, s): bytes(v) for i, subs in local.data_store.items() for s, v in subs.items()}
            self.nmt[key] = local.nmt.state
        return held


def drive_dictionary():
    """The object dictionary of an emulated CiA 402 drive: the objects the start-up writes, writable."""
    from canopen import ObjectDictionary
    from canopen import objectdictionary as odm

    od = ObjectDictionary()
    types = {(1, False): odm.UNSIGNED8, (1, True): odm.INTEGER8, (2, False): odm.UNSIGNED16,
             (2, True): odm.INTEGER16, (4, False): odm.UNSIGNED32, (4, True): odm.INTEGER32}
    seen: dict[int, list[Entry]] = {}
    probe = Drives(profile="cia402", node_ids=[1], buses=["x"], rated_torque_mnm=1.0, encoder_counts_per_rev=1)
    for e in startup_objects(probe, 1, 1000.0, 0):
        seen.setdefault(e.index, [])
        if all(x.sub != e.sub for x in seen[e.index]):
            seen[e.index].append(e)
    for index, entries in seen.items():
        if len(entries) == 1 and entries[0].sub == 0:
            e = entries[0]
            var = odm.ODVariable(e.name, index, 0)
            var.data_type, var.access_type = types[(e.size, e.signed)], "rw"
            od.add_object(var)
            continue
        rec = odm.ODRecord(f"0x{index:04X}", index)
        for e in sorted(entries, key=lambda x: x.sub):
            var = odm.ODVariable(e.name, index, e.sub)
            var.data_type, var.access_type = types[(e.size, e.signed)], "rw"
            rec.add_member(var)
        od.add_object(rec)
    return od
