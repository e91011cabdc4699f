"""Simulated CANopen sensors on the sensor bus: ``canopen.LocalNode`` slaves from shipped EDS.

:class:`CanopenInclinometer` (CiA 410: two 16-bit slopes) and :class:`CanopenDistanceSensor`
(CiA 404 style: one distance in mm) are the sensors ``fieldgridd`` masters (docs/gateway.md,
"Simulated CANopen sensors"). Built on the ``canopen`` library, they are a peer of the
firmware independent of its own CANopen code:

- the object dictionary is the EDS in ``fieldgrid/sim/eds/`` (:func:`eds_path`), with the
  constructor's heartbeat and event timer as its parameter values (what a DCF would set, so a
  reset restores them); the library's SDO server answers it;
- NMT: the library's ``NmtSlave`` keeps the state and the heartbeat (1017h). Reset node /
  reset communication are taken here (2.4.1 goes to INITIALISING and stays there, sending
  state 0 as heartbeat): boot-up, 1000h..1FFFh back to their parameter values, pre-operational;
- TPDO1: the library's TPDO map of the node, read from the dictionary at each boot-up, sent
  every event-timer period by a thread of this class while the node is operational, filled
  from the dictionary just before (python-can's cyclic task knows no NMT state and counts
  nothing).

Each sensor owns a ``canopen.Network`` on the bus it is given (one bus per sensor, as each
real sensor has its own controller; the network shuts it in :meth:`CanopenSensor.close`).
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import ClassVar, Self

import can
import canopen
from canopen.objectdictionary import ObjectDictionary, ODVariable

from fieldgrid.errors import InvalidValueError

INCLINOMETER_NODE_ID = 32
DISTANCE_NODE_ID = 33
"""The first distance sensor's node id; further sensors count up."""
NO_ECHO = 0x7FFFFFFF
"""9130h sub 1 when no echo came back within range."""
OFF = "OFF"
"""``nmt_state`` before :meth:`CanopenSensor.start` and after :meth:`CanopenSensor.power_off`."""

_NMT_COB_ID = 0x000
_RESET_COMMANDS = (0x81, 0x82)  # reset node, reset communication
_SLOPE_LONG, _SLOPE_LAT, _RESOLUTION = 0x6010, 0x6020, 0x6000
_AI_INPUT_PV = 0x9130


def eds_path(name: str) -> Path:
    """The shipped EDS ``name`` (``inclinometer.eds``, ``distance.eds``). Cost: none."""
    return Path(__file__).with_name("eds") / name


def _variable(od: ObjectDictionary, index: int, subindex: int = 0) -> ODVariable:
    obj = od[index]
    return obj if isinstance(obj, ODVariable) else obj[subindex]


class CanopenSensor:
    """A CANopen slave with one event-timer TPDO: NMT, heartbeat, SDO server, TPDO1.

    Not powered until :meth:`start` (no frame sent, none answered); :meth:`power_off` makes it
    silent again, a later :meth:`start` boots it anew. Context manager: ``with`` closes.
    """

    EDS: ClassVar[str]

    def __init__(self, bus: can.BusABC, node_id: int, heartbeat_ms: int, period_ms: int) -> None:
        """Raises InvalidValueError for a node id outside 1..127 or times outside their fields."""
        if not 1 <= node_id <= 127:
            raise InvalidValueError(f"CANopen node id {node_id} not in 1..127")
        if not 0 <= heartbeat_ms <= 0xFFFF or not 1 <= period_ms <= 0xFFFF:
            raise InvalidValueError(
                f"heartbeat {heartbeat_ms} ms not in 0..65535 or period {period_ms} ms not in "
                "1..65535"
            )
        od = canopen.import_od(str(eds_path(self.EDS)), node_id)
        _variable(od, 0x1017).value = heartbeat_ms
        _variable(od, 0x1800, 5).value = period_ms
        self.node = canopen.LocalNode(node_id, od)
        self.network = canopen.Network(bus)
        self.network.NOTIFIER_CYCLE = 0.1  # power_off / close wait for it (default 1 s)
        self.network.add_node(self.node)
        # NMT commands go through _on_nmt, which hands all but the resets to the library
        self.network.unsubscribe(_NMT_COB_ID, self.node.nmt.on_command)
        self.network.subscribe(_NMT_COB_ID, self._on_nmt)
        self.node_id = node_id
        self._tpdo = self.node.tpdo[1]
        self._lock = threading.Lock()  # the dictionary's process values and TPDO1's data
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.powered = False
        self.pdos_sent = 0
        self.boot_ups_sent = 0
        self.send_errors = 0

    @property
    def nmt_state(self) -> str:
        """The library's NMT state name (``PRE-OPERATIONAL``, ``OPERATIONAL``, ...) or ``OFF``."""
        return self.node.nmt.state if self.powered else OFF

    def start(self) -> None:
        """Power on: boot-up, heartbeat, pre-operational; TPDO1 once an NMT start came."""
        if self.powered:
            return
        bus = self.network.bus
        while bus is not None and bus.recv(0.0) is not None:
            pass  # what came while off was never received
        self.network.connect()  # the notifier on the given bus
        self.powered = True
        self._boot()
        self._stop.clear()
        self._thread = threading.Thread(
            target=self._run, name=f"canopen-node-{self.node_id}", daemon=True
        )
        self._thread.start()

    def power_off(self) -> None:
        """Silent at once: no heartbeat, TPDO, SDO or NMT answer (the master sees a loss)."""
        if not self.powered:
            return
        with self._lock:  # not while a reset boots (that would start the heartbeat again)
            self.powered = False
            self.node.nmt.stop_heartbeat()  # type: ignore[no-untyped-call]
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        if self.network.notifier is not None:
            self.network.notifier.stop()
            self.network.notifier = None

    def close(self) -> None:
        """Power off and shut the bus."""
        self.power_off()
        self.network.disconnect()

    def __enter__(self) -> Self:
        """The sensor (not started)."""
        return self

    def __exit__(self, *exc: object) -> None:
        """:meth:`close`."""
        self.close()

    def _boot(self) -> None:
        """Boot-up message and pre-operational, the communication objects reset."""
        nmt = self.node.nmt
        with self._lock:
            if not self.powered:
                return  # a reset taken while powering off
            # restarted below; running, it would send the old state, then 2.4.1's state 0
            nmt.stop_heartbeat()  # type: ignore[no-untyped-call]
            for index in [i for i in self.node.data_store if i < 0x2000]:
                del self.node.data_store[index]
            nmt.state = "INITIALISING"  # the library's NmtSlave sends the boot-up (state 0)
            self.boot_ups_sent += 1
            nmt.state = "PRE-OPERATIONAL"  # and from INITIALISING starts the 1017h heartbeat
            self._tpdo.read()  # TPDO1's parameters and mapping from the dictionary (SDO server)

    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) < 2 or data[1] not in (0, self.node_id):
            return
        if data[0] in _RESET_COMMANDS:
            self._boot()
        else:
            self.node.nmt.on_command(can_id, data, timestamp)  # type: ignore[no-untyped-call]

    def _run(self) -> None:
        """TPDO1 every event-timer period while operational, on a drift-free schedule."""
        due = time.monotonic()
        while True:
            period_ms = self._tpdo.event_timer or 0  # 0 (written over SDO): no event TPDO
            # late (an overloaded host): sent now and the schedule restarted, not a burst
            due = max(due + (period_ms or 100) / 1000.0, time.monotonic())
            if self._stop.wait(due - time.monotonic()):
                return
            if not period_ms or self.node.nmt.state != "OPERATIONAL":
                continue
            with self._lock:
                for var in self._tpdo.map:
                    var.set_data(self.node.get_data(var.index, var.subindex))
                data = bytes(self._tpdo.data)
            try:
                self.network.send_message(self._tpdo.cob_id or 0, data)
            except can.CanError:
                self.send_errors += 1
                continue
            self.pdos_sent += 1

    def _set(self, index: int, subindex: int, value: int) -> None:
        """Write a process value into the dictionary (TPDO1 and the SDO server read it)."""
        var = _variable(self.node.object_dictionary, index, subindex)
        self.node.set_data(index, subindex, var.encode_raw(value))


class CanopenInclinometer(CanopenSensor):
    """A two-axis inclinometer (CiA 410): 6010h long / 6020h lateral slope in TPDO1.

    Signs: long positive nose up (the sensor's x axis, mounted forward, points up), lateral
    positive with the left side up (right side down). Units: 6000h (0.001 deg), 10 = 0.01 deg.
    """

    EDS = "inclinometer.eds"

    def __init__(
        self,
        bus: can.BusABC,
        node_id: int = INCLINOMETER_NODE_ID,
        heartbeat_ms: int = 100,
        period_ms: int = 50,
    ) -> None:
        """Slopes 0 until :meth:`set_slopes`."""
        super().__init__(bus, node_id, heartbeat_ms, period_ms)
        self.resolution_deg = int.from_bytes(self.node.get_data(_RESOLUTION, 0), "little") / 1000

    def counts(self, deg: float) -> int:
        """``deg`` in resolution counts, rounded, clamped to INTEGER16."""
        return max(-0x8000, min(0x7FFF, round(deg / self.resolution_deg)))

    def set_slopes(self, long_deg: float, lat_deg: float) -> None:
        """Set both slopes (deg) together (thread safe: a TPDO has both or neither)."""
        with self._lock:
            self._set(_SLOPE_LONG, 0, self.counts(long_deg))
            self._set(_SLOPE_LAT, 0, self.counts(lat_deg))


class CanopenDistanceSensor(CanopenSensor):
    """A distance sensor (CiA 404 style): 9130h sub 1, the first echo in mm, in TPDO1."""

    EDS = "distance.eds"

    def __init__(
        self,
        bus: can.BusABC,
        node_id: int = DISTANCE_NODE_ID,
        heartbeat_ms: int = 100,
        period_ms: int = 100,
    ) -> None:
        """No echo until :meth:`set_distance`."""
        super().__init__(bus, node_id, heartbeat_ms, period_ms)

    def set_distance(self, m: float | None) -> None:
        """The distance to the first echo, m (None: no echo, sent as 0x7FFFFFFF)."""
        mm = NO_ECHO if m is None else max(0, min(NO_ECHO - 1, round(m * 1000.0)))
        with self._lock:
            self._set(_AI_INPUT_PV, 1, mm)
