"""The CiA 402 drives' start-up with `canopen`, before the loop ticks: NMT pre-operational, the SDO configuration (cycle
and interpolation period, heartbeat producer and consumer, max torque, cyclic synchronous torque mode, the PDO
mapping of hil.drivers.cia402), the motor's rated torque read back (0x6076, against drives.rated_torque_mnm: the
torques' scale), NMT operational. The emulated drives answer it through canopen's own SDO server (LocalNode), on
their side of the buses, in lock-step too. The cyclic path never goes through canopen.

With an EDS (drives.eds, CiA 306, read by canopen's import_od), every object the start-up writes is checked against
it before any frame is sent (present, writable, of the size written; the PDOs' objects mappable and of the mapped
length), and the emulated drives take their dictionary from it.

Errors are StartupError, one line naming the node, its bus and the object (EdsError for an EDS that cannot be read).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import can

from .cia402 import (
    NMT_PRE_OPERATIONAL,
    NMT_START,
    RPDO1,
    RPDO_MAPPING,
    SUPERVISOR_NODE,
    TPDO1,
    TPDO_MAPPING,
    heartbeat_lost_s,
)
from .config import Drives

CYCLIC_SYNCHRONOUS_TORQUE = 10
SDO_TIMEOUT_S = 0.5


class StartupError(Exception):
    """A drive's start-up failed: one line naming the node, its bus and the object."""


class EdsError(ValueError):
    """An EDS that cannot be read: one line naming the file and why."""


RATED_TORQUE = 0x6076         # motor rated torque, mN m (u32): the unit of 0x6071 and 0x6077 (per mille of it)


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


def interpolation_period(period_us: int) -> tuple[int, int]:
    """0x60C2's (time units, index): the cycle as mantissa (u8) x 10^index s, the coarsest index that holds it
    exactly. ValueError for a cycle no such pair holds (not a whole number of us, or too many digits)."""
    for index in (-3, -4, -5, -6):
        step_us = 10 ** (6 + index)                      # 10^index s in us
        if period_us % step_us == 0 and 1 <= period_us // step_us <= 255:
            return period_us // step_us, index
    raise ValueError(f"a cycle of {period_us} us is not n x 10^k s with n <= 255 (0x60C2 cannot hold it)")


def _pdo_entries(name: str, comm: int, mapping_index: int, cob_id: int, transmission: int, transmission_name: str,
                 mapping: tuple[tuple[int, int], ...]) -> list[Entry]:
    """A PDO's communication (COB-ID, transmission type) and its mapping, written off, object by object, then on."""
    return [Entry(comm, 1, 4, False, cob_id, f"{name} COB-ID"),
            Entry(comm, 2, 1, False, transmission, f"{name} transmission type ({transmission_name})"),
            Entry(mapping_index, 0, 1, False, 0, f"{name} mapping off"),
            *[Entry(mapping_index, k + 1, 4, False, (index << 16) | bits, f"{name} mapping: 0x{index:04X}")
              for k, (index, bits) in enumerate(mapping)],
            Entry(mapping_index, 0, 1, False, len(mapping), f"{name} mapping on")]


def startup_objects(drives: Drives, node: int, rate_hz: float, max_torque_per_mille: int) -> list[Entry]:
    """What the supervisor writes into drive `node` (in this order), for a cycle of 1 / rate_hz s. ValueError for a
    cycle 0x60C2 cannot hold."""
    period_us = round(1e6 / rate_hz)
    units, index = interpolation_period(period_us)
    consumer_ms = round(1e3 * heartbeat_lost_s(drives))
    return [
        Entry(0x1006, 0, 4, False, period_us, "communication cycle period (us)"),
        Entry(0x60C2, 1, 1, False, units, "interpolation time"),
        Entry(0x60C2, 2, 1, True, index, "interpolation time index"),
        Entry(0x1017, 0, 2, False, drives.heartbeat_ms, "producer heartbeat time (ms)"),
        Entry(0x1016, 1, 4, False, (SUPERVISOR_NODE << 16) | consumer_ms, "consumer heartbeat time"),
        Entry(0x6072, 0, 2, False, max_torque_per_mille, "max torque (per mille)"),
        Entry(0x6060, 0, 1, True, CYCLIC_SYNCHRONOUS_TORQUE, "modes of operation"),
        *_pdo_entries("RPDO1", 0x1400, 0x1600, RPDO1 + node, 1, "synchronous", RPDO_MAPPING),
        *_pdo_entries("TPDO1", 0x1800, 0x1A00, TPDO1 + node, 1, "every SYNC", TPDO_MAPPING),
    ]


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


def load_eds(path: Path, node_id: int | None = None):
    """The object dictionary of an EDS (canopen's import_od; $NODEID resolved for node_id). EdsError when the file is
    missing or not an EDS canopen reads."""
    import canopen

    if not path.is_file():
        raise EdsError(f"{path}: no such EDS file (drives.eds)")
    try:
        return canopen.import_od(str(path), node_id)
    except Exception as exc:          # canopen raises what its parsers raise (configparser's, ValueError, ...)
        raise EdsError(f"{path}: not an EDS canopen can read: {type(exc).__name__}: {exc}") from None


def _entry_of(od, index: int, sub: int):
    """The dictionary's variable at index:sub, or None."""
    from canopen.objectdictionary import ODVariable

    if index not in od:
        return None
    obj = od[index]
    if isinstance(obj, ODVariable):
        return obj if sub == 0 else None
    return obj.get(sub)


def eds_problems(od, objects: list[Entry], eds_name: str) -> list[str]:
    """What the EDS says against a start-up (startup_objects): each object written that it lacks, holds read-only or
    at another size, and each PDO-mapped object it lacks, does not let be mapped or holds at another length. One
    line each, naming the object; [] when the drive takes it all."""
    out = []
    for e in objects:
        where = f"0x{e.index:04X}:{e.sub:02X} ({e.name})"
        var = _entry_of(od, e.index, e.sub)
        if var is None:
            out.append(f"{where} is not in {eds_name}")
        elif not var.writable:
            out.append(f"{where} is {var.access_type} in {eds_name}: the start-up writes it")
        elif var.fixed_size and len(var) != 8 * e.size:
            out.append(f"{where} is {len(var)} bits in {eds_name}, the start-up writes {8 * e.size}")
    for name, mapping in (("RPDO1", RPDO_MAPPING), ("TPDO1", TPDO_MAPPING)):
        for index, bits in mapping:
            where = f"0x{index:04X}:00 ({name} maps it)"
            var = _entry_of(od, index, 0)
            if var is None:
                out.append(f"{where} is not in {eds_name}")
            elif not var.pdo_mappable:
                out.append(f"{where} cannot be mapped into a PDO in {eds_name} (PDOMapping=0)")
            elif len(var) != bits:
                out.append(f"{where} is {len(var)} bits in {eds_name}, the mapping has {bits}")
    return out


def check_eds(drives: Drives, eds: Path, rate_hz: float, max_torque_per_mille: int) -> list[str]:
    """eds_problems for every drive (its node id resolved in the EDS), each line naming the node and its bus; EdsError
    for an EDS that cannot be read."""
    out = []
    for bus_name, nodes in by_bus(drives).items():
        for node_id in nodes:
            od = load_eds(eds, node_id)
            objects = startup_objects(drives, node_id, rate_hz, max_torque_per_mille)
            out += [f"drive node {node_id} on {bus_name}: {p}" for p in eds_problems(od, objects, eds.name)]
    return out


def first_of(problems: list[str]) -> str:
    """The first of check_eds's lines, with how many more there are."""
    return problems[0] + (f" (and {len(problems) - 1} more)" if len(problems) > 1 else "")


def configure(buses: dict[str, can.BusABC], drives: Drives, rate_hz: float, max_torque_per_mille: int,
              log=None, eds: Path | None = None) -> list[str]:
    """The supervisor's start-up of every drive: with an EDS, every drive's objects checked against it first (no
    start-up frame sent when one is not taken); then per drive NMT pre-operational, each object of startup_objects by
    SDO download, 0x6076 read back against drives.rated_torque_mnm, NMT operational; a line said per drive.
    StartupError on the first failure (EdsError turned into one)."""
    import canopen

    if eds is not None:
        try:
            problems = check_eds(drives, eds, rate_hz, max_torque_per_mille)
        except EdsError as exc:
            raise StartupError(str(exc)) from None
        if problems:
            raise StartupError(f"{first_of(problems)}: no start-up frame sent")
    said = []
    for bus_name, nodes in by_bus(drives).items():
        with _network(buses[bus_name], log, bus_name) as net:
            for node_id in nodes:
                node = canopen.RemoteNode(node_id, canopen.ObjectDictionary())
                node.sdo.RESPONSE_TIMEOUT = SDO_TIMEOUT_S
                net.add_node(node)
                node.nmt.send_command(NMT_PRE_OPERATIONAL)
                objects = startup_objects(drives, node_id, rate_hz, max_torque_per_mille)
                for e in objects:
                    try:
                        node.sdo.download(e.index, e.sub, e.data())
                    except (canopen.SdoAbortedError, canopen.SdoCommunicationError) as exc:
                        raise StartupError(f"drive node {node_id} on {bus_name}: SDO download 0x{e.index:04X}:"
                                           f"{e.sub:02X} ({e.name}) failed: {exc}") from None
                _check_rated_torque(node, node_id, bus_name, drives)
                node.nmt.send_command(NMT_START)
                said.append(f"drive node {node_id} on {bus_name}: {len(objects)} objects written by SDO, rated torque "
                            f"{drives.rated_torque_mnm:g} mN m read back, operational")
    return said


def _check_rated_torque(node, node_id: int, bus_name: str, drives: Drives) -> None:
    """0x6076 read from the drive: StartupError unless it is drives.rated_torque_mnm (to the mN m), which scales every
    torque the supervisor sends and reads."""
    import canopen

    try:
        data = node.sdo.upload(RATED_TORQUE, 0)
    except (canopen.SdoAbortedError, canopen.SdoCommunicationError) as exc:
        raise StartupError(f"drive node {node_id} on {bus_name}: SDO upload 0x{RATED_TORQUE:04X}:00 (motor rated "
                           f"torque) failed: {exc}") from None
    rated = int.from_bytes(data, "little")
    if rated != round(drives.rated_torque_mnm):
        raise StartupError(f"drive node {node_id} on {bus_name}: motor rated torque 0x{RATED_TORQUE:04X} reads {rated} "
                           f"mN m, drives.rated_torque_mnm says {drives.rated_torque_mnm:g}: every torque would be "
                           "scaled wrong")


class DriveServers:
    """The emulated drives' SDO servers (canopen LocalNode per drive) on the plant's buses while the start-up runs;
    `stop()` ends their listener threads and says what the start-up made of each drive."""

    def __init__(self, buses: dict[str, can.BusABC], drives: Drives, rate_hz: float, max_torque_per_mille: int,
                 eds: Path | None = None):
        """eds: the drives' dictionary from this EDS (drives.eds); None: the start-up's objects and 0x6076, built in
        code (drive_dictionary)."""
        import canopen

        self._stacks = contextlib.ExitStack()
        self.nodes: dict[tuple[str, int], object] = {}
        self.expected: dict[tuple[str, int], dict[tuple[int, int], bytes]] = {}
        for bus_name, nodes in by_bus(drives).items():
            net = self._stacks.enter_context(_network(buses[bus_name]))
            for node_id in nodes:
                objects = startup_objects(drives, node_id, rate_hz, max_torque_per_mille)
                local = canopen.LocalNode(node_id, emulated_dictionary(drives, objects, node_id, eds))
                # Its heartbeat is the emulated drive's own, sent in the loop's periods (hil.drivers.cia402):
                # canopen's would come from a thread of its own, on the wall clock, into a lock-step run.
                local.nmt.start_heartbeat = lambda _ms: None
                net.add_node(local)
                self.nodes[(bus_name, node_id)] = local
                self.expected[(bus_name, node_id)] = {(e.index, e.sub): e.data() for e in objects}   # last writes

    def all_operational(self) -> bool:
        """Every drive told NMT start (the supervisor's start-up is over)."""
        return all(local.nmt.state == "OPERATIONAL" for local in self.nodes.values())

    def stop(self) -> dict[tuple[str, int], tuple[bool, bool]]:
        """{(bus, node): (operational, configured)}: in NMT operational, and holding every object as the start-up
        wrote it last (cyclic synchronous torque, the PDO mapping, the periods)."""
        self._stacks.close()
        out = {}
        for key, local in self.nodes.items():
            held = {(i, sub): bytes(v) for i, subs in local.data_store.items() for sub, v in subs.items()}
            out[key] = (local.nmt.state == "OPERATIONAL", held == self.expected[key])
        return out


def emulated_dictionary(drives: Drives, objects: list[Entry], node_id: int, eds: Path | None):
    """An emulated drive's object dictionary: from the EDS when there is one, else drive_dictionary."""
    if eds is not None:
        return load_eds(eds, node_id)
    return drive_dictionary(objects, round(drives.rated_torque_mnm))


def drive_dictionary(objects: list[Entry], rated_torque_mnm: int):
    """The object dictionary of an emulated CiA 402 drive: the objects of a start-up (startup_objects), writable, and
    0x6076 (motor rated torque, mN m) read-only at rated_torque_mnm."""
    from canopen import ObjectDictionary
    from canopen import objectdictionary as odm

    od = ObjectDictionary()
    types = {(1, False): odm.UNSIGNED8, (1, True): odm.INTEGER8, (2, False): odm.UNSIGNED16,
             (2, True): odm.INTEGER16, (4, False): odm.UNSIGNED32, (4, True): odm.INTEGER32}
    by_index: dict[int, dict[int, Entry]] = {}
    for e in objects:
        by_index.setdefault(e.index, {}).setdefault(e.sub, e)

    def variable(e: Entry):
        var = odm.ODVariable(e.name, e.index, e.sub)
        var.data_type, var.access_type = types[(e.size, e.signed)], "rw"
        return var

    rated = odm.ODVariable("motor rated torque", RATED_TORQUE, 0)
    rated.data_type, rated.access_type, rated.default = odm.UNSIGNED32, "ro", rated_torque_mnm
    od.add_object(rated)
    for index, subs in by_index.items():
        if list(subs) == [0]:
            od.add_object(variable(subs[0]))
            continue
        rec = odm.ODRecord(f"0x{index:04X}", index)
        for sub in sorted(subs):
            rec.add_member(variable(subs[sub]))
        od.add_object(rec)
    return od
