"""CANopen sensors on the sensor bus (docs/canopen.md, "CANopen sensors"), made with the
canopen library's LocalNode from their EDS (fieldgrid.sim.canopen_sensors): the daemon starts
the inclinometer by NMT, its slopes become the pose's attitude (read back over SDO at 2100h
sub 8 / 9, while the tractor's level 127257 on the ISOBUS is foreign), and when it falls
silent (or before it is first heard) the ECU's DM1 names SPN 520213 until it is heard again."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import can
import canopen
import pytest

from conftest import Daemon, split_channel
from fieldgrid.protocol import bus as fgbus
from fieldgrid.protocol.eds import eds_path
from fieldgrid.protocol.node import GatewayNode
from fieldgrid.protocol.summaries import decode_dm1
from fieldgrid.protocol.transport import ReassembledMessage
from fieldgrid.sim.canopen_sensors import CanopenInclinometer
from fieldgrid.sim.canopen_sensors import eds_path as sensor_eds_path
from fieldgrid.sim.tractor import Simulator

ECU_NODE = 16
INCLINOMETER = 32
CONFIG = f"""[canopen]
enabled = true
[[canopen.sensors]]
node_id = {INCLINOMETER}
kind = "inclinometer"
heartbeat_timeout_ms = 600
"""
LOST = 520213


@pytest.fixture
def sensor_channel(request: pytest.FixtureRequest) -> dict[str, str]:
    sensor = request.config.getoption("--sensor-can")
    if sensor is None:
        if not str(request.config.getoption("--can")).startswith("udp_multicast"):
            pytest.skip("no sensor bus: pass --sensor-can")
        sensor = "udp_multicast:239.74.163.3"
    return split_channel(sensor)


@pytest.fixture
def sensor_bus(sensor_channel: dict[str, str]) -> can.BusABC:
    """The inclinometer's own bus; closing the sensor shuts it."""
    return fgbus.open_bus(sensor_channel)


@pytest.fixture
def ecu(sensor_channel: dict[str, str]) -> Iterator[canopen.RemoteNode]:
    """The ECU's own node (16) through the shipped EDS, for its live objects."""
    net = canopen.Network()
    net.connect(**sensor_channel)
    node = net.add_node(ECU_NODE, str(eds_path()))
    node.sdo.RESPONSE_TIMEOUT = 2.0
    yield node
    net.disconnect()


def attitude(ecu: canopen.RemoteNode) -> tuple[float, float]:
    """(roll, pitch) in degrees, REP-103, as the ECU's pose holds them."""
    return float(ecu.sdo[0x2100][8].raw), float(ecu.sdo[0x2100][9].raw)


def wait_for(what: Callable[[], bool], timeout: float, why: str) -> None:
    deadline = time.monotonic() + timeout
    while not what():
        assert time.monotonic() < deadline, why
        time.sleep(0.05)


class Dm1Watch:
    """The SPNs of the ECU's latest DM1, kept by a gateway node on the ISOBUS."""

    def __init__(self, node: GatewayNode) -> None:
        self.spns: set[int] = set()
        self.seen = 0
        self._lock = threading.Lock()
        node.add_listener(self._on)

    def _on(self, delivery: object) -> None:
        if isinstance(delivery, ReassembledMessage) and delivery.pgn == 0xFECA:
            with self._lock:
                self.spns = {f.spn for f in decode_dm1(delivery.data).faults}
                self.seen += 1

    def has(self, spn: int) -> bool:
        with self._lock:
            return spn in self.spns


def test_the_inclinometer_is_the_attitude_and_its_silence_a_dm1(
        start_daemon: Callable[..., Daemon], open_peer_bus: Callable[[], can.BusABC],
        sensor_bus: can.BusABC, ecu: canopen.RemoteNode) -> None:
    d = start_daemon(CONFIG)
    d.wait_for_line(r"canopen sensor node 32: inclinometer, TPDO 0x1A0, heartbeat timeout 600 ms")
    d.wait_for_line(r"address claimed 0x80", timeout=3)
    node = GatewayNode(open_peer_bus(), identity=4344).start()
    dm1 = Dm1Watch(node)
    sim = Simulator(open_peer_bus(), time_scale=1.0)  # standing, its 127257 says level
    standing = threading.Thread(target=sim.stand, args=(60.0,), daemon=True)
    try:
        assert node.wait_claimed(2.0)
        sim.claim_addresses()
        standing.start()
        # Not powered yet: 600 ms after the start it is lost.
        wait_for(lambda: dm1.has(LOST), 4.0, "no DM1 with 520213 for the absent inclinometer")
        with CanopenInclinometer(sensor_bus, node_id=INCLINOMETER, heartbeat_ms=100,
                                 period_ms=50) as inclinometer:
            inclinometer.set_slopes(3.0, -2.0)  # nose 3 deg up, left side 2 deg down
            inclinometer.start()
            # The ECU is its NMT master: it starts it on its boot-up; then TPDOs flow.
            wait_for(lambda: inclinometer.pdos_sent > 10, 5.0,
                     f"the inclinometer was not started ({inclinometer.nmt_state})")
            wait_for(lambda: abs(attitude(ecu)[1] + 3.0) < 0.01, 3.0,
                     f"the pose's attitude is {attitude(ecu)}, not the inclinometer's")
            roll, pitch = attitude(ecu)
            assert roll == pytest.approx(-2.0, abs=0.01)
            assert pitch == pytest.approx(-3.0, abs=0.01)
            for _ in range(20):  # the level 127257s keep coming: they never move the attitude
                time.sleep(0.07)
                assert attitude(ecu) == pytest.approx((roll, pitch), abs=0.01)
            wait_for(lambda: not dm1.has(LOST), 3.0, "520213 still active with the node heard")

            inclinometer.set_slopes(-1.5, 0.5)
            wait_for(lambda: abs(attitude(ecu)[1] - 1.5) < 0.01, 3.0,
                     f"the pose did not follow: {attitude(ecu)}")

            inclinometer.power_off()  # silent: no heartbeat, no TPDO
            lost_at = time.monotonic()
            wait_for(lambda: dm1.has(LOST), 4.0, "no DM1 with 520213 after the heartbeat loss")
            assert time.monotonic() - lost_at > 0.5  # not before the 600 ms timeout
            # Its attitude went stale with it: the pose falls back to level (0 deg).
            wait_for(lambda: attitude(ecu) == (0.0, 0.0), 2.0, f"stale attitude {attitude(ecu)}")

            inclinometer.start()  # powered again: boot-up, the ECU starts it, DM1 clears
            wait_for(lambda: not dm1.has(LOST), 4.0, "520213 still active after the node came back")
            wait_for(lambda: abs(attitude(ecu)[1] - 1.5) < 0.01, 3.0, "no attitude after return")
    finally:
        sim.stop()
        standing.join(timeout=5)
        node.close()
    assert d.stop() == 0
    assert d.wait_for_line(r"canopen sensors: NMT starts \d+, boot-ups 2, heartbeats \d+, "
                           r"losses 2, PDOs \d+ used \d+, malformed 0, implausible 0")


def test_the_table_from_a_sensors_eds_is_a_configuration_the_daemon_takes(
        daemon_binary: Path, tmp_path: Path) -> None:
    """`fieldgrid config sensor EDS` and the firmware agree on [[canopen.sensors]]."""
    tables = []
    for eds, node in (("inclinometer.eds", INCLINOMETER), ("distance.eds", INCLINOMETER + 1)):
        out = subprocess.run([sys.executable, "-m", "fieldgrid", "config", "sensor",
                              str(sensor_eds_path(eds)), "--node-id", str(node)],
                             capture_output=True, text=True, timeout=60, check=False)
        assert out.returncode == 0, out.stderr
        tables.append(out.stdout)
    config = tmp_path / "sensors.toml"
    config.write_text("[canopen]\nenabled = true\n[grid]\n[[grid.layers]]\nname = \"processed\"\n"
                      "[[grid.layers]]\nname = \"obstacle\"\n[ultrasonic]\nenabled = true\n"
                      "layer = \"obstacle\"\n" + "\n".join(tables))
    check = subprocess.run([str(daemon_binary), "--check-config", str(config)],
                           capture_output=True, text=True, timeout=30, check=False)
    assert check.returncode == 0, check.stdout + check.stderr + config.read_text()
