"""CiA 402 drives in cyclic synchronous torque mode on the bus: the PDO frames (a fast struct codec, and the same
mapping written out as a DBC for any CAN tool), the drive's state machine, and the two endpoints that speak it: the
supervisor's (SYNC and RPDOs out, TPDOs in as the drums' angles) and the emulated drives' (RPDOs in as torques, TPDOs
out on SYNC).

Per drive (node n on its bus): RPDO1 0x200 + n = controlword 0x6040 (u16) + target torque 0x6071 (i16, per mille of the
rated torque 0x6076); TPDO1 0x180 + n = statusword 0x6041 (u16) + position actual 0x6064 (i32, counts of the motor) +
torque actual 0x6077 (i16, per mille); SYNC 0x080 (no data) once a cycle on every bus with drives. An RPDO is taken
at the SYNC after it (the standard one-cycle delay: the supervisor writes its RPDOs, then the SYNC); TPDOs answer the
SYNC. Torques at the drum (N m) are the motor's times drives.gear_ratio; an angle of the drum (rad) is the motor's
counts / (encoder_counts_per_rev * gear_ratio) turns.
"""

from __future__ import annotations

import math
import struct

import can
import numpy as np

from .codec import Layout
from .config import Drives
from .endpoints import HOLD_STATE, RUNNING_STATE, PlantEndpoint, SupervisorEndpoint

SYNC_ID = 0x080
RPDO1, TPDO1 = 0x200, 0x180
EMCY, HEARTBEAT = 0x080, 0x700           # + node id
NMT_ID, SDO_TX, SDO_RX = 0x000, 0x580, 0x600     # NMT commands; SDO from and to a node (+ node id)
NMT_START, NMT_STOP, NMT_PRE_OPERATIONAL = 0x01, 0x02, 0x80
NMT_FRAME = struct.Struct("<BB")         # command, node (0: every node)
SUPERVISOR_NODE = 127                    # the supervisor's own heartbeat: 0x700 + 127 on every bus with drives
OPERATIONAL = 0x05                       # the NMT state a heartbeat carries
HEARTBEAT_LOST_PERIODS = 2.5             # a heartbeat missing this many of its periods is lost (consumer time)
HEARTBEAT_ERROR = 0x8130                 # the EMCY a drive sends when the supervisor's heartbeat is lost
ENABLE_TIMEOUT_S = 0.2                   # s after the start: a drive not yet in Operation enabled is a fault
EMCY_FRAME = struct.Struct("<HB5x")      # error code, error register, manufacturer bytes
ERROR_CODES = {                          # CiA 301 / 402 emergency error codes (the drive's manual has its own)
    0x0000: "error reset", 0x1000: "generic error", 0x2310: "continuous over-current", 0x3210: "DC link over-voltage",
    0x3220: "DC link under-voltage", 0x4210: "excess temperature device", 0x4310: "excess temperature drive",
    0x5530: "data storage error", 0x7121: "motor blocked", 0x7305: "incremental sensor 1 fault",
    0x8110: "CAN overrun", 0x8130: "life guard or heartbeat error", 0x8611: "following error",
    0xFF00: "manufacturer specific"}
RPDO = struct.Struct("<Hh")          # controlword, target torque (per mille)
TPDO = struct.Struct("<Hih")         # statusword, position actual (counts), torque actual (per mille)
# The objects the PDOs carry, in frame order, (index, bits): what the start-up maps (hil.drivers.cia402_startup).
RPDO_MAPPING = ((0x6040, 16), (0x6071, 16))
TPDO_MAPPING = ((0x6041, 16), (0x6064, 32), (0x6077, 16))

# Controlword commands (CiA 402, 6.4.1) and the statusword's states (its bits 0-3, 5, 6).
SHUTDOWN, SWITCH_ON, ENABLE_OPERATION, QUICK_STOP, DISABLE_VOLTAGE = 0x06, 0x07, 0x0F, 0x02, 0x00
SWITCH_ON_DISABLED, READY_TO_SWITCH_ON, SWITCHED_ON, OPERATION_ENABLED, QUICK_STOP_ACTIVE, FAULT = (
    0x40, 0x21, 0x23, 0x27, 0x07, 0x08)
STATE_MASK = 0x6F


def state_of(statusword: int) -> int:
    """The 402 state of a statusword (one of the *_ENABLED / *_ON / ... codes above)."""
    if statusword & 0x4F == FAULT:
        return FAULT
    if statusword & 0x4F == SWITCH_ON_DISABLED:
        return SWITCH_ON_DISABLED
    return statusword & STATE_MASK


def next_state(state: int, controlword: int) -> int:
    """The device side of the 402 state machine: the state after controlword in `state` (the transitions a drive
    makes on its own, from not ready to switch on disabled, are not modelled; a fault stays until fault reset)."""
    if state == FAULT:
        return SWITCH_ON_DISABLED if controlword & 0x80 else FAULT
    if controlword & 0x02 == 0:                              # disable voltage (bit 1 low)
        return SWITCH_ON_DISABLED
    if controlword & 0x04 == 0:                              # quick stop (bit 2 low)
        return QUICK_STOP_ACTIVE if state in (OPERATION_ENABLED, QUICK_STOP_ACTIVE) else SWITCH_ON_DISABLED
    command = controlword & 0x0F
    if command == SHUTDOWN:
        return READY_TO_SWITCH_ON
    if command == SWITCH_ON:
        return SWITCHED_ON if state in (READY_TO_SWITCH_ON, SWITCHED_ON, OPERATION_ENABLED) else state
    if command == ENABLE_OPERATION:
        return OPERATION_ENABLED if state in (SWITCHED_ON, OPERATION_ENABLED, QUICK_STOP_ACTIVE) else \
            (SWITCHED_ON if state == READY_TO_SWITCH_ON else state)
    return state


_WALK = {READY_TO_SWITCH_ON: SWITCH_ON, SWITCHED_ON: ENABLE_OPERATION, OPERATION_ENABLED: ENABLE_OPERATION,
         QUICK_STOP_ACTIVE: ENABLE_OPERATION}


def controlword_for(state: int) -> int:
    """The supervisor's walk to Operation enabled: the command that takes a drive in `state` one step on (Shutdown,
    the walk's first, for a drive not heard yet or in a state the walk does not start from)."""
    return _WALK.get(state, SHUTDOWN)


def heartbeat_ticks(drives: Drives, rate_hz: float) -> int:
    """Loop periods between two heartbeats (drives.heartbeat_ms at rate_hz), at least 1."""
    return max(1, round(drives.heartbeat_ms * rate_hz / 1000.0))


def heartbeat_lost_s(drives: Drives) -> float:
    """s without a heartbeat after which it is lost: HEARTBEAT_LOST_PERIODS of its period (the consumer time)."""
    return HEARTBEAT_LOST_PERIODS * drives.heartbeat_ms / 1000.0


class Scaling:
    """Drum units against the drives' own: N m at the drum <-> per mille of the rated motor torque, rad of the drum <->
    counts of the motor's encoder."""

    def __init__(self, drives: Drives):
        self.per_mille_per_nm = 1000.0 / (drives.rated_torque_mnm * 1e-3 * drives.gear_ratio)
        self.counts_per_rad = drives.encoder_counts_per_rev * drives.gear_ratio / (2 * math.pi)

    def torque_per_mille(self, drum_nm: float) -> int:
        return max(-32768, min(32767, round(drum_nm * self.per_mille_per_nm)))

    def drum_torque(self, per_mille: int) -> float:
        return per_mille / self.per_mille_per_nm

    def counts(self, drum_rad: float) -> int:
        return max(-(2**31), min(2**31 - 1, round(drum_rad * self.counts_per_rad)))

    def drum_angle(self, counts: int) -> float:
        return counts / self.counts_per_rad


def mapping_dbc(drives: Drives, bus: str) -> str:
    """The PDO mapping of the drives on `bus` as DBC text (cantools), so that any CAN tool decodes its traffic."""
    import cantools.database as db
    from cantools.database.can import Message, Signal

    messages = [Message(frame_id=SYNC_ID, name="SYNC", length=0, signals=[]),
                Message(frame_id=NMT_ID, name="NMT", length=2, signals=[
                    Signal("command", 0, 8, is_signed=False), Signal("node", 8, 8, is_signed=False)]),
                Message(frame_id=HEARTBEAT + SUPERVISOR_NODE, name="HEARTBEAT_SUPERVISOR", length=1,
                        signals=[Signal("nmt_state", 0, 7, is_signed=False)])]
    for node, on in zip(drives.node_ids, drives.buses, strict=True):
        if on != bus:
            continue
        for base, name in ((SDO_RX, "SDO_RX"), (SDO_TX, "SDO_TX")):
            messages.append(Message(frame_id=base + node, name=f"{name}_NODE_{node}", length=8, signals=[
                Signal("command", 0, 8, is_signed=False), Signal("index", 8, 16, is_signed=False),
                Signal("subindex", 24, 8, is_signed=False), Signal("data", 32, 32, is_signed=False)]))
        messages.append(Message(frame_id=HEARTBEAT + node, name=f"HEARTBEAT_NODE_{node}", length=1,
                                signals=[Signal("nmt_state", 0, 7, is_signed=False)]))
        messages.append(Message(frame_id=EMCY + node, name=f"EMCY_NODE_{node}", length=8, signals=[
            Signal("error_code", 0, 16, is_signed=False), Signal("error_register", 16, 8, is_signed=False)]))
        messages.append(Message(frame_id=RPDO1 + node, name=f"RPDO1_NODE_{node}", length=4, signals=[
            Signal("controlword", 0, 16, is_signed=False),
            Signal("target_torque", 16, 16, is_signed=True, unit="per mille")]))
        messages.append(Message(frame_id=TPDO1 + node, name=f"TPDO1_NODE_{node}", length=8, signals=[
            Signal("statusword", 0, 16, is_signed=False),
            Signal("position_actual", 16, 32, is_signed=True, unit="counts"),
            Signal("torque_actual", 48, 16, is_signed=True, unit="per mille")]))
    return db.Database(messages=messages).as_dbc_string()


def _by_bus(drives: Drives) -> dict[str, list[tuple[int, int]]]:
    """{bus: [(cable 0-based, node)]}."""
    out: dict[str, list[tuple[int, int]]] = {}
    for cable, (node, bus) in enumerate(zip(drives.node_ids, drives.buses, strict=True)):
        out.setdefault(bus, []).append((cable, node))
    return out


class Cia402SupervisorEndpoint(SupervisorEndpoint):
    """The supervisor's side with CiA 402 drives: the drums' angles from the TPDOs (checked as encoder values), the
    torques as RPDOs with the controlword of the walk to Operation enabled (Quick stop when the drives are told to
    hold), then a SYNC on every bus; the DBC's other frames (tensions, status, e-stop) as with the DBC profile."""

    def __init__(self, layout: Layout, buses: dict[str, can.BusABC], drives: Drives, log=None,
                 rate_hz: float = 1000.0, checks=None):
        super().__init__(layout, buses, log, rate_hz, checks)
        self.drives, self.scale = drives, Scaling(drives)
        self._torque = []                                   # the DBC's torque frames are not sent
        self._torque_index = []
        self._torque_packer = None
        self._drives = _by_bus(drives)
        self.statusword = [0] * len(drives.node_ids)        # each drive's last statusword (0: not heard)
        self.heartbeat_heard: list[float | None] = [None] * len(drives.node_ids)    # s, each drive's last heartbeat
        self._heartbeat_every = heartbeat_ticks(drives, rate_hz)
        self._lost_after = heartbeat_lost_s(drives)
        self._started: float | None = None
        self._enabled_once = [False] * len(drives.node_ids)
        for bus, members in self._drives.items():
            for cable, node in members:
                self._extra_rx[(bus, TPDO1 + node)] = self._tpdo_handler(cable)
                self._extra_rx[(bus, EMCY + node)] = self._emcy_handler(cable, node, bus)
                self._extra_rx[(bus, HEARTBEAT + node)] = self._heartbeat_handler(cable)
        self._tx_ids = self._tx_ids | {SYNC_ID, HEARTBEAT + SUPERVISOR_NODE} | {RPDO1 + n for n in drives.node_ids}

    def _emcy_handler(self, cable: int, node: int, bus: str):
        def take(data: bytes, _now: float) -> None:
            code, register = EMCY_FRAME.unpack(data)
            if code != 0 and self.drive_fault is None:
                meaning = ERROR_CODES.get(code, ERROR_CODES.get(code & 0xFF00, "see the drive's manual"))
                self.drive_fault = (f"EMCY from drive node {node} on {bus} (cable {cable + 1}): 0x{code:04X} "
                                    f"{meaning}, error register 0x{register:02X}")
        return take

    def _heartbeat_handler(self, cable: int):
        def take(_data: bytes, now: float) -> None:
            self.heartbeat_heard[cable] = now
        return take

    def read(self, now: float) -> None:
        super().read(now)
        if self._started is None:
            self._started = now
        if self.drive_fault is not None:
            return
        for bus, members in self._drives.items():
            for cable, node in members:
                heard = self.heartbeat_heard[cable]
                since = now - (self._started if heard is None else heard)
                if since > self._lost_after:
                    self.drive_fault = (f"no heartbeat from drive node {node} on {bus} (cable {cable + 1}) for "
                                        f"{1e3 * since:.0f} ms (lost after {1e3 * self._lost_after:.0f} ms)")
                    return
                state = state_of(self.statusword[cable])
                self._enabled_once[cable] = self._enabled_once[cable] or state == OPERATION_ENABLED
                if not self._enabled_once[cable] and now - self._started > ENABLE_TIMEOUT_S:
                    self.drive_fault = (f"drive node {node} on {bus} (cable {cable + 1}) not in Operation enabled "
                                        f"{1e3 * ENABLE_TIMEOUT_S:.0f} ms after the start (statusword "
                                        f"0x{self.statusword[cable]:04X}): not configured for cyclic synchronous "
                                        "torque, or not operational?")
                    return
                if state == FAULT:
                    self.drive_fault = (f"drive node {node} on {bus} (cable {cable + 1}) reports Fault (statusword "
                                        f"0x{self.statusword[cable]:04X})")
                    return

    def _tpdo_handler(self, cable: int):
        def take(data: bytes, now: float) -> None:
            status, counts, _torque_actual = TPDO.unpack(data)
            self.statusword[cable] = status
            batch = self._batch["ENCODER"]
            vals, new = batch
            if new[cable]:
                self._check("ENCODER", batch, now)
            vals[cable], new[cable] = self.scale.drum_angle(counts), True
            self._sensed = True
        return take

    def write(self, torque: np.ndarray, now: float, tick: int, state: int = 0) -> None:
        """RPDOs and SYNC (Quick stop with zero torque in a protective stop or a fault: the non-backdrivable winches
        hold their drums), the supervisor's heartbeat every drives.heartbeat_ms, SUPERVISOR_STATUS every cycle."""
        self._write_drives(torque, now, hold=state != RUNNING_STATE)
        if tick % self._heartbeat_every == 0:
            for bus in self._drives:
                self._send_raw(bus, HEARTBEAT + SUPERVISOR_NODE, bytes([OPERATIONAL]), now)
        if self._status is not None and tick % self._every(self._status) == 0:
            self._send(self._status, np.array([tick, state], float), now)

    def write_hold(self, now: float, tick: int) -> bool:
        """Quick stop and zero torque to every drive, then SUPERVISOR_STATUS with HOLD_STATE (if in the layout)."""
        self._write_drives(np.zeros(len(self.drives.node_ids)), now, hold=True)
        for bus, members in self._drives.items():            # the reverse of the start-up: pre-operational
            for _, node in members:
                self._send_raw(bus, NMT_ID, bytes([NMT_PRE_OPERATIONAL, node]), now)
        if self._status is None:
            return True
        self._send(self._status, np.array([tick, HOLD_STATE], float), now)
        return True

    def _write_drives(self, torque: np.ndarray, now: float, hold: bool) -> None:
        values = torque.tolist()
        for bus, members in self._drives.items():
            for cable, node in members:
                word = QUICK_STOP if hold else controlword_for(state_of(self.statusword[cable]))
                target = 0 if hold or word != ENABLE_OPERATION else self.scale.torque_per_mille(values[cable])
                self._send_raw(bus, RPDO1 + node, RPDO.pack(word, target), now)
            self._send_raw(bus, SYNC_ID, b"", now)


class Cia402PlantEndpoint(PlantEndpoint):
    """The emulated drives' side: each RPDO's controlword steps its drive's 402 state machine and its target torque
    is the drive's torque (applied only in Operation enabled); on each SYNC every drive answers with its TPDO (its
    statusword, the drum's angle in motor counts, the torque it applies). The DBC's encoder frames are not sent."""

    def __init__(self, layout: Layout, buses: dict[str, can.BusABC], drives: Drives, log=None,
                 rate_hz: float = 1000.0):
        super().__init__(layout, buses, log, rate_hz)
        self.drives, self.scale = drives, Scaling(drives)
        self._encoder = []
        self._drives = _by_bus(drives)
        m = len(drives.node_ids)
        self.state = [SWITCH_ON_DISABLED] * m
        self._target = [0] * m
        self._synced: set[str] = set()                      # buses whose SYNC came since the last TPDOs
        self._heartbeat_every = heartbeat_ticks(drives, rate_hz)
        self._lost_after = heartbeat_lost_s(drives)
        self._node_of = {cable: (bus, node) for bus, members in self._drives.items() for cable, node in members}
        self.supervisor_heard: float | None = None          # s, the supervisor's last heartbeat
        self._emcy_sent: set[int] = set()                   # drives whose fault has been said (EMCY)
        self._pending_emcy: list[tuple[int, int]] = []      # (cable, code) to send with the next write
        self._silent: set[int] = set()                      # drives whose heartbeat is silent (a fault scenario)
        # What the start-up made of each drive (configure()): operational (NMT) and set for cyclic synchronous torque.
        # Without a start-up (a test of the cyclic path alone) every drive is taken as configured and operational.
        self.operational = [True] * m
        self.configured = [True] * m
        for bus, members in self._drives.items():
            self._extra_rx[(bus, SYNC_ID)] = self._sync_handler(bus)
            self._extra_rx[(bus, HEARTBEAT + SUPERVISOR_NODE)] = self._supervisor_heartbeat
            self._extra_rx[(bus, NMT_ID)] = self._nmt_handler(bus)
            for cable, node in members:
                self._extra_rx[(bus, RPDO1 + node)] = self._rpdo_handler(cable)
        self._tx_ids = self._tx_ids | {TPDO1 + n for n in drives.node_ids} | {EMCY + n for n in drives.node_ids} \
            | {HEARTBEAT + n for n in drives.node_ids}

    def _nmt_handler(self, bus: str):
        nodes = dict((node, cable) for cable, node in self._drives[bus])

        def take(data: bytes, _now: float) -> None:
            command, node = NMT_FRAME.unpack(data)
            for n, cable in nodes.items():
                if node in (0, n):
                    self.operational[cable] = command == NMT_START or (self.operational[cable] and command not in (
                        NMT_PRE_OPERATIONAL, NMT_STOP))
        return take

    def apply_startup(self, outcome: dict[tuple[str, int], tuple[bool, bool]]) -> None:
        """What the start-up made of each drive, {(bus, node): (operational, configured)} (DriveServers.stop); a
        drive it does not name is neither."""
        for bus, members in self._drives.items():
            for cable, node in members:
                self.operational[cable], self.configured[cable] = outcome.get((bus, node), (False, False))

    def _supervisor_heartbeat(self, _data: bytes, now: float) -> None:
        self.supervisor_heard = now

    def _fault(self, cable: int, code: int) -> None:
        """The drive of `cable` to Fault (zero torque: the winch holds), its EMCY sent once with the next frames."""
        self.state[cable] = FAULT
        self.torque.value[cable] = 0.0
        if cable not in self._emcy_sent:
            self._emcy_sent.add(cable)
            self._pending_emcy.append((cable, code))

    def drive_faults(self, emcy: dict[int, int], silent: set[int]) -> None:
        for cable, code in emcy.items():
            self._fault(cable, code)
        self._silent = silent

    def read(self, now: float) -> None:
        """The frames waiting; then the heartbeat consumer: the supervisor's heartbeat lost, every drive faults."""
        super().read(now)
        if self.supervisor_heard is not None and now - self.supervisor_heard > self._lost_after:
            for cable in range(len(self.state)):
                self._fault(cable, HEARTBEAT_ERROR)

    def _sync_handler(self, bus: str):
        value, stamp = self.torque.value, self.torque.stamp

        def take(_data: bytes, now: float) -> None:
            self._synced.add(bus)
            for cable, _ in self._drives[bus]:               # the RPDO taken at the SYNC
                enabled = self.state[cable] == OPERATION_ENABLED and self.operational[cable]
                value[cable] = self.scale.drum_torque(self._target[cable]) if enabled else 0.0
                stamp[cable] = now
        return take

    def _rpdo_handler(self, cable: int):
        def take(data: bytes, _now: float) -> None:
            word, target = RPDO.unpack(data)
            if not self.operational[cable]:                 # PDOs are taken in NMT operational only
                return
            state = next_state(self.state[cable], word)
            # A drive not set for cyclic synchronous torque does not switch on (its statusword says so).
            self.state[cable] = state if self.configured[cable] or state == SWITCH_ON_DISABLED else self.state[cable]
            self._target[cable] = target
        return take

    @property
    def all_enabled(self) -> bool:
        return all(s == OPERATION_ENABLED for s in self.state)

    def write(self, q: np.ndarray, tau: np.ndarray, now: float, tick: int, flags: int = 0) -> None:
        """The DBC's frames (tensions, status), the EMCYs of drives just faulted, the TPDOs answering this period's
        SYNC, and every drive's heartbeat every drives.heartbeat_ms (but those a fault silences)."""
        super().write(q, tau, now, tick, flags)
        nodes = self._node_of
        for cable, code in self._pending_emcy:
            bus, node = nodes[cable]
            self._send_raw(bus, EMCY + node, EMCY_FRAME.pack(code, 0x01), now)
        self._pending_emcy.clear()
        if tick % self._heartbeat_every == 0:
            for cable, (bus, node) in nodes.items():
                if cable not in self._silent:
                    self._send_raw(bus, HEARTBEAT + node, bytes([OPERATIONAL]), now)
        applied = self.torque.value.tolist()
        angles = q.tolist()
        for bus in sorted(self._synced):
            for cable, node in self._drives[bus]:
                if angles[cable] != angles[cable] or not self.operational[cable]:   # a dropped sensor; NMT not
                    continue                                                         # operational: no TPDO
                data = TPDO.pack(self.state[cable], self.scale.counts(angles[cable]),
                                 self.scale.torque_per_mille(applied[cable]))
                self._send_raw(bus, TPDO1 + node, data, now)
        self._synced.clear()
