"""The SDO exchange over the kernel's CAN stack: the canopen library's RemoteNode (python-can
socketcan on vcan1, the daemon's sensor bus) reads the ECU's identity and a configuration value,
is refused a write while locked (0x08000022) and out of range (0x06090031), and has one accepted
after the unlock, persisted to the config file. The host tier's test_canopen_sdo.py covers the
rest (moving, restart) on the multicast bus; the VM is emulated, so the timeouts are wide.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import canopen
import pytest
from canopen.sdo.base import SdoVariable

from conftest import Daemon, split_channel
from fieldgrid.protocol.eds import UNLOCK_INDEX, UNLOCK_KEY, eds_path

NODE = 34
CONFIG = """
[storage]
enabled = false
[canopen]
enabled = true
node_id = 34
heartbeat_period_ms = 500
"""


@pytest.fixture
def network(request: pytest.FixtureRequest) -> Iterator[canopen.Network]:
    net = canopen.Network()
    net.connect(**split_channel(request.config.getoption("--sensor-can")))
    yield net
    net.disconnect()


def speed(node: canopen.RemoteNode) -> SdoVariable:
    var = node.sdo["Configuration [pose]"]["pose.max_speed_mps"]
    assert isinstance(var, SdoVariable)
    return var


def test_sdo_over_vcan(start_daemon: Callable[..., Daemon], network: canopen.Network) -> None:
    d = start_daemon(CONFIG)
    d.wait_for_line(r"canopen node 34 on the sensor bus", timeout=20)
    node = network.add_node(NODE, str(eds_path()))
    node.sdo.RESPONSE_TIMEOUT = 10.0
    node.nmt.wait_for_heartbeat(timeout=20.0)
    assert node.sdo[0x1018][2].raw == 0x46470001
    assert speed(node).raw == 20.0
    with pytest.raises(canopen.SdoAbortedError) as locked:
        speed(node).raw = 12.5
    assert locked.value.code == 0x08000022
    node.sdo[UNLOCK_INDEX][1].raw = UNLOCK_KEY
    with pytest.raises(canopen.SdoAbortedError) as too_high:
        speed(node).raw = 40.5
    assert too_high.value.code == 0x06090031
    speed(node).raw = 12.5
    d.wait_for_line(r"canopen: pose\.max_speed_mps = 12\.5 written to .* SDO client", timeout=20)
    argv = [str(a) for a in d.proc.args]  # type: ignore[union-attr]
    assert "[pose]\nmax_speed_mps = 12.5\n" in Path(argv[argv.index("--config") + 1]).read_text()
    assert speed(node).raw == 12.5
    assert d.stop() == 0
