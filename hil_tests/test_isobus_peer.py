"""The daemon against an independent J1939 stack: can-j1939 (PyPI) as a peer on the bus.

can-j1939 reassembles our transport transfers itself (BAM and RTS/CTS, answering the CTS), so
what it delivers is checked byte for byte against what a passive sniffer rebuilds from the raw
frames, and decoded. It also contends for our address through its own J1939-81 claim.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import can
import j1939 as cj  # can-j1939: an independent stack
import pytest

from conftest import Daemon, Recorder
from fieldgrid.protocol import j1939
from fieldgrid.protocol.summaries import Layout, TileMessage, decode_dm1, decode_summary
from fieldgrid.protocol.transport import TransportReceiver
from fieldgrid.sim.geometry import Straight, all_on
from fieldgrid.sim.tractor import Simulator

ECU = 0x80
PEER = 0xA8
PGN_PROPRIETARY_A = 0xEF00
DAEMON_NAME = j1939.Name(identity_number=1, manufacturer_code=1407, function=130,
                         industry_group=2, arbitrary_address_capable=1).pack()


class PeerEcu(cj.ElectronicControlUnit):  # type: ignore[misc]
    """can-j1939's ECU on a bus we opened (echo-filtered on udp_multicast)."""

    def attach(self, bus: can.BusABC) -> None:
        self._bus = bus
        self._notifier = can.Notifier(bus, self._listeners, 0.1)


@dataclass
class Received:
    """Messages can-j1939 delivered to its controller application."""

    items: list[tuple[int, int, bytes]] = field(default_factory=list)  # (pgn, source, data)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def __call__(self, priority: int, pgn: int, sa: int, timestamp: int, data: bytes) -> None:
        with self.lock:
            self.items.append((pgn, sa, bytes(data)))

    def of(self, pgn: int, source: int = ECU) -> list[bytes]:
        with self.lock:
            return [d for p, s, d in self.items if p == pgn and s == source]

    def wait(self, pgn: int, timeout: float, where: Callable[[bytes], bool] = lambda d: True
             ) -> bytes:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            hits = [d for d in self.of(pgn) if where(d)]
            if hits:
                return hits[-1]
            time.sleep(0.02)
        raise AssertionError(f"can-j1939 got no PGN 0x{pgn:04X} from the ECU in {timeout} s")


def peer_name(identity: int) -> cj.Name:
    return cj.Name(arbitrary_address_capable=0, industry_group=2, vehicle_system_instance=0,
                   vehicle_system=0, function=0x3D, function_instance=0, ecu_instance=0,
                   manufacturer_code=1407, identity_number=identity)


class PeerCa(cj.ControllerApplication):  # type: ignore[misc]
    """can-j1939's controller application with one race closed.

    can-j1939 sets WAIT_VETO only after its claim has gone out; a veto that its notifier thread
    handles in between (the daemon answers within a cycle, and a loaded machine can hold the job
    thread that long) finds the state NONE and is ignored. Entering WAIT_VETO first closes it.
    """

    def _send_address_claimed(self, address: int) -> None:
        if (self._device_address_state == cj.ControllerApplication.State.NONE
                and 127 < address < 248):
            self._device_address_state = cj.ControllerApplication.State.WAIT_VETO
        super()._send_address_claimed(address)


def start_peer(bus: can.BusABC, name: cj.Name, address: int) -> tuple[PeerEcu, cj.ControllerApplication,
                                                                      Received]:
    ecu = PeerEcu()
    ecu.attach(bus)
    ca = PeerCa(name, address)
    ecu.add_ca(controller_application=ca)
    received = Received()
    ca.subscribe(received)
    ca.start()
    return ecu, ca, received


def stop_peer(ecu: PeerEcu, ca: cj.ControllerApplication) -> None:
    ca.stop()
    ecu._notifier.stop()  # the bus itself is the fixture's
    ecu.stop()


def wait_state(ca: cj.ControllerApplication, state: int, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and ca.state != state:
        time.sleep(0.02)
    assert ca.state == state, f"can-j1939 state {ca.state}, wanted {state}"


def sniffed(recorder: Recorder, pgn: int, source: int = ECU) -> list[bytes]:
    """Transfers of `pgn` rebuilt from the raw frames by a passive receiver."""
    rx = TransportReceiver(None)
    for m in recorder.select():
        rx.feed(m, m.timestamp)
    return [bytes(r.data) for r in rx.messages() if r.pgn == pgn and r.source == source]


def assert_sniffed(recorder: Recorder, pgn: int, wanted: bytes, timeout: float = 3.0) -> None:
    """`wanted` is among the transfers the passive receiver rebuilds from the recorded frames.

    The recorder is another socket and thread than can-j1939's: on a loaded host its copy of the
    last data packet may arrive after can-j1939 has delivered the message, so it is given time.
    """
    deadline = time.monotonic() + timeout
    while True:
        got = sniffed(recorder, pgn)
        if wanted in got or time.monotonic() > deadline:
            break
        time.sleep(0.05)
    assert wanted in got, (f"can-j1939's {len(wanted)} bytes of PGN 0x{pgn:04X} are not among the "
                           f"{len(got)} transfers rebuilt from the frames: "
                           f"{[(len(g), g[:4].hex()) for g in got]}")


def test_can_j1939_receives_our_bam_and_rts_cts_transfers_intact(
        recorder: Recorder, start_daemon: Callable[..., Daemon],
        open_peer_bus: Callable[[], can.BusABC]) -> None:
    d = start_daemon()
    d.wait_for_line(r"address claimed 0x80", timeout=3)
    ecu, ca, got = start_peer(open_peer_bus(), peer_name(77), PEER)
    try:
        wait_state(ca, cj.ControllerApplication.State.NORMAL, 3)
        # No tractor, no implement: speed, heading, process data missing and pose lost = a DM1
        # with four faults (18 bytes), which only a BAM carries. (On a loaded machine a deadline
        # overrun may come and go first: its DM1 is a different one, not this.)
        four = {520192, 520193, 520194, 520200}
        dm1 = got.wait(0xFECA, timeout=12,
                       where=lambda b: {f.spn for f in decode_dm1(b).faults} == four)
        assert len(dm1) == 18
        decoded = decode_dm1(dm1)
        assert decoded.amber_on
        assert {f.spn for f in decoded.faults} == {520192, 520193, 520194, 520200}
        assert_sniffed(recorder, 0xFECA, dm1)

        # Some processed area, then can-j1939 subscribes by Request: the layout and a refresh
        # come by RTS/CTS to its address (TP-sized: a Request subscribes for 1785 bytes).
        sim = Simulator(open_peer_bus(), time_scale=4.0)
        sim.claim_addresses()
        sim.stand(1.0)  # fieldgridd learns its sources first (8 frames)
        sim.drive([Straight(60.0, all_on(8))])
        sim.stand(1.0)
        ca.send_request(0, PGN_PROPRIETARY_A, ECU)
        layout_bytes = got.wait(PGN_PROPRIETARY_A, timeout=5, where=lambda b: b[0] == 0x10)
        tiles_bytes = got.wait(PGN_PROPRIETARY_A, timeout=5,
                               where=lambda b: b[0] == 0x20 and bool(b[3] & 0x02))
        layout = decode_summary(layout_bytes)
        tiles = decode_summary(tiles_bytes)
        assert isinstance(layout, Layout)
        assert isinstance(tiles, TileMessage)
        assert layout.coverage_cells == 4
        assert [name for name, _ in layout.layers] == ["processed"]
        coverage = [b for b in tiles.blocks if b.layer == 0]
        assert coverage, "the refresh carries the processed strip"
        # 60 m x 12 m at 1 m summary cells: 720 cells processed once (edges may round).
        processed = sum(b.state(u, v) > 0 for b in coverage for u in range(8) for v in range(8))
        assert 600 <= processed <= 840
        assert_sniffed(recorder, PGN_PROPRIETARY_A, layout_bytes)
        assert_sniffed(recorder, PGN_PROPRIETARY_A, tiles_bytes)
        sim.stop()
    finally:
        stop_peer(ecu, ca)


def test_can_j1939_contends_for_our_address(
        recorder: Recorder, start_daemon: Callable[..., Daemon],
        open_peer_bus: Callable[[], can.BusABC]) -> None:
    d = start_daemon()
    d.wait_for_line(r"address claimed 0x80", timeout=3)
    # A higher NAME claiming our address loses: the daemon defends 0x80 and can-j1939 (arbitrary
    # address capable) moves on to the next address itself.
    high = cj.Name(arbitrary_address_capable=1, industry_group=7, vehicle_system_instance=15,
                   vehicle_system=127, function=255, function_instance=31, ecu_instance=7,
                   manufacturer_code=2047, identity_number=0x1FFFFF)
    t = time.time()
    ecu, ca, _ = start_peer(open_peer_bus(), high, ECU)
    try:
        wait_state(ca, cj.ControllerApplication.State.NORMAL, 3)
        deadline = time.monotonic() + 3
        while time.monotonic() < deadline and ca.device_address != 0x81:
            time.sleep(0.02)
        assert ca.device_address == 0x81
        claimed = recorder.wait_for(j1939.PGN_ADDRESS_CLAIMED, ECU, since=t, timeout=2,
                                    where=lambda m: int.from_bytes(m.data, "little") == high.value)
        defended = recorder.wait_for(j1939.PGN_ADDRESS_CLAIMED, ECU, since=claimed.timestamp,
                                     timeout=2,
                                     where=lambda m: int.from_bytes(m.data, "little") == DAEMON_NAME)
        # At once (ISO 11783-5 4.4.3.3): within a cycle and the multicast hop, well inside the
        # contender's 250 ms.
        assert defended.timestamp - claimed.timestamp < 0.1
        assert not [m for m in recorder.select(j1939.PGN_ADDRESS_CLAIMED, since=t)
                    if int.from_bytes(m.data, "little") == DAEMON_NAME and m.arbitration_id & 0xFF != ECU]
    finally:
        stop_peer(ecu, ca)
    # A lower NAME takes it: the daemon moves to the next free address.
    low = cj.Name(arbitrary_address_capable=0, industry_group=0, vehicle_system_instance=0,
                  vehicle_system=0, function=0, function_instance=0, ecu_instance=0,
                  manufacturer_code=0, identity_number=5)
    t = time.time()
    ecu, ca, _ = start_peer(open_peer_bus(), low, ECU)
    try:
        wait_state(ca, cj.ControllerApplication.State.NORMAL, 3)
        moved = recorder.wait_for(j1939.PGN_ADDRESS_CLAIMED, 0x81, since=t, timeout=3)
        assert int.from_bytes(moved.data, "little") == DAEMON_NAME
        d.wait_for_line(r"address claimed 0x81", timeout=3)
        hb = recorder.wait_for(j1939.PGN_HEARTBEAT, 0x81, since=moved.timestamp, timeout=2)
        assert hb.data[0] == 251  # a new address starts a new heartbeat sequence
    finally:
        stop_peer(ecu, ca)


@pytest.fixture(autouse=True)
def _quiet_can_j1939_logs() -> None:
    import logging

    logging.getLogger("j1939").setLevel(logging.ERROR)
