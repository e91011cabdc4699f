"""The ECU as a CANopen node on the sensor bus, driven by the canopen library's RemoteNode
with the shipped EDS (docs/canopen.md): heartbeat, identity and configuration reads; a write
after the unlock while stationary is accepted, persisted and read back after a restart; a
write while moving is refused with 0x08000022, an out-of-range one with 0x06090031, and
neither changes the file."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import can
import canopen
import pytest
from canopen.sdo.base import SdoVariable
from test_foundation import claimed

from conftest import Daemon, split_channel
from fieldgrid.protocol.eds import UNLOCK_INDEX, UNLOCK_KEY, eds_path
from fieldgrid.sim.geometry import Straight, all_on
from fieldgrid.sim.tractor import Simulator

NODE = 34
CONFIG = "[canopen]\nenabled = true\nnode_id = 34\nheartbeat_period_ms = 200\n"


@pytest.fixture
def network(request: pytest.FixtureRequest) -> Iterator[canopen.Network]:
    """A canopen Network on the daemon's sensor bus (the start_daemon fixture's channel)."""
    isobus = request.config.getoption("--can")
    sensor = request.config.getoption("--sensor-can")
    if sensor is None:
        if not isobus.startswith("udp_multicast"):
            pytest.skip("no sensor bus: pass --sensor-can")
        sensor = "udp_multicast:239.74.163.3"
    net = canopen.Network()
    net.connect(**split_channel(sensor))
    yield net
    net.disconnect()


def speed_object(node: canopen.RemoteNode) -> SdoVariable:
    var = node.sdo["Configuration [pose]"]["pose.max_speed_mps"]
    assert isinstance(var, SdoVariable)
    return var


def test_sdo_reads_and_safe_writes(start_daemon: Callable[..., Daemon], network: canopen.Network,
                                   open_peer_bus: Callable[[], can.BusABC]) -> None:
    d = start_daemon(CONFIG)
    claimed(d)
    d.wait_for_line(r"canopen node 34 on the sensor bus, heartbeat 200 ms")
    node = network.add_node(NODE, str(eds_path()))
    node.sdo.RESPONSE_TIMEOUT = 2.0
    node.nmt.wait_for_heartbeat(timeout=2.0)
    assert node.nmt.state == "PRE-OPERATIONAL"
    assert node.sdo[0x1018][2].raw == 0x46470001
    assert node.sdo[0x1018][3].raw == node.object_dictionary.device_information.revision_number
    assert node.sdo[0x1017].raw == 200
    assert speed_object(node).raw == 20.0
    assert node.sdo["Configuration [storage]"]["storage.directory"].raw  # a segmented upload

    argv = [str(a) for a in d.proc.args]  # type: ignore[union-attr]
    config = Path(argv[argv.index("--config") + 1])
    sim = Simulator(open_peer_bus(), time_scale=1.0)
    sim.claim_addresses()
    sim.stand(1.0)
    with pytest.raises(canopen.SdoAbortedError) as locked:
        speed_object(node).raw = 12.5
    assert locked.value.code == 0x08000022
    node.sdo[UNLOCK_INDEX][1].raw = UNLOCK_KEY
    speed_object(node).raw = 12.5
    d.wait_for_line(r"canopen: pose\.max_speed_mps = 12\.5 written to .* SDO client")
    assert node.sdo[UNLOCK_INDEX]["Restart required"].raw is True
    persisted = config.read_text()
    assert "[pose]\nmax_speed_mps = 12.5\n" in persisted

    with pytest.raises(canopen.SdoAbortedError) as too_high:
        speed_object(node).raw = 40.5
    assert too_high.value.code == 0x06090031
    drive = threading.Thread(target=sim.drive, args=([Straight(16.0, all_on(8))],))
    drive.start()  # 4 m/s for 4 s
    try:
        time.sleep(1.0)
        with pytest.raises(canopen.SdoAbortedError) as moving:
            speed_object(node).raw = 10.0
    finally:
        drive.join()
    assert moving.value.code == 0x08000022
    assert config.read_text() == persisted
    assert speed_object(node).raw == 12.5

    # The restart with the same file: the written value is the configuration now.
    assert d.stop() == 0
    again = Daemon(argv)
    try:
        again.wait_for_line(r"canopen node 34 on the sensor bus")
        node.nmt.wait_for_heartbeat(timeout=2.0)
        assert speed_object(node).raw == 12.5
        assert node.sdo[UNLOCK_INDEX]["Restart required"].raw is False
    finally:
        assert again.stop() == 0
