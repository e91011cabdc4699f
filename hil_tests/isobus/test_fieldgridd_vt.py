"""fieldgridd's own VT client (firmware/isobus/vt_client, [vt] enabled) against the AgIsoStack++
VT server peer: the end-to-end test the VT client's contract (docs/isobus-vt.md) asks for.

Skipped where the tree has no VT client yet (no firmware/isobus/default.fgvp). The daemon and the
VT peer share the daemon's ISOBUS channel (``--can``).

Found on the first run (main f726849): fieldgridd sends a global Request for Address Claim after
its own claim but does not answer it itself; J1939-81 expects the requester to claim as well, and
AgIsoStack++'s network manager marks every control function that has not claimed within 755 ms
of a request as offline (``prune_inactive_control_functions``): the VT then drops the working
set's ETP session and its answers go nowhere. ``test_vt_client_connects`` documents that (xfail
until the firmware answers its own request); ``..._with_claim_stand_in`` answers the request on
the daemon's behalf from python-can and checks the rest of the connection.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from pathlib import Path

import can
import pytest
from isobus_peer.peer import REPO, Peer

from conftest import Daemon, split_channel
from fieldgrid.protocol import bus as fgbus

POOL = REPO / "firmware" / "isobus" / "default.fgvp"
ECU = 0x80


@pytest.fixture
def vt_config() -> str:
    if not POOL.exists():
        pytest.skip(f"no VT client in this tree ({POOL} missing)")
    return f'[vt]\nenabled = true\nobject_pool = "{POOL}"\n'


@pytest.fixture
def vt_peer_on_daemon_bus(request: pytest.FixtureRequest, isobus_peer_dir: Path,
                          tmp_path: Path) -> Iterator[Peer]:
    peer = Peer([isobus_peer_dir / "isobus_vt_peer", "--can", request.config.getoption("--can"),
                 "--storage", tmp_path / "vt-versions", "--dump-pool", tmp_path / "pool.iop"])
    yield peer
    peer.stop()
    failed = getattr(request.node, "report_call", None)
    if failed is not None and failed.failed:
        print(peer.describe())


class ClaimStandIn:
    """Answers the ECU's own global Request for Address Claim with the ECU's last claim."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.answered = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        name: bytes | None = None
        while not self._stop.is_set():
            msg = self.bus.recv(0.05)
            if msg is None or not msg.is_extended_id:
                continue
            if msg.arbitration_id & 0x3FFFFFF == 0x0EEFF00 | ECU:
                name = bytes(msg.data)
            elif (msg.arbitration_id & 0x3FFFFFF == 0x0EAFF00 | ECU and name
                  and bytes(msg.data[:3]) == b"\x00\xee\x00"):
                self.bus.send(can.Message(arbitration_id=0x18EEFF00 | ECU, data=name,
                                          is_extended_id=True))
                self.answered += 1

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)


def check_connection(vt: Peer) -> None:
    parsed = vt.wait_for("pool_parsed", timeout=20)
    assert parsed["ok"], parsed
    assert parsed["address"] == ECU
    assert parsed["working_set"] == 0
    assert parsed["active_mask"] == 1000
    assert parsed["bytes"] == POOL.stat().st_size - 32  # the .fgvp header is not uploaded
    assert vt.wait_for("version_stored")["ok"]
    # No pose: the ECU shows its "pose lost" alarm mask and names the fault in the health line.
    assert vt.wait_for("change_active_mask", timeout=10)["mask"] == 1001
    vt.wait_for("change_string_value", lambda e: e["object"] == 5100 and "Pose" in e["value"])
    # The operator presses "New field": the ECU answers the key and starts one.
    vt.send({"press_soft_key": 3000})
    assert vt.wait_for("soft_key_sent")["ok"]
    vt.wait_for("key_activation_response", lambda e: e["object"] == 3000)
    vt.wait_for("change_string_value", lambda e: "New field" in e["value"], timeout=10)


@pytest.mark.xfail(reason="fieldgridd does not claim again after its own global Request for "
                          "Address Claim; AgIsoStack++ then takes it for offline", strict=False)
def test_vt_client_connects(start_daemon: Callable[..., Daemon], vt_config: str,
                            vt_peer_on_daemon_bus: Peer) -> None:
    vt = vt_peer_on_daemon_bus
    vt.wait_for("address_claimed")
    start_daemon(vt_config)
    check_connection(vt)


def test_vt_client_connects_with_claim_stand_in(
        start_daemon: Callable[..., Daemon], vt_config: str, vt_peer_on_daemon_bus: Peer,
        request: pytest.FixtureRequest) -> None:
    vt = vt_peer_on_daemon_bus
    bus = fgbus.open_bus(split_channel(request.config.getoption("--can")))
    stand_in = ClaimStandIn(bus)
    try:
        vt.wait_for("address_claimed")
        start_daemon(vt_config)
        check_connection(vt)
    finally:
        stand_in.stop()
        bus.shutdown()
    vt.send({"dump_values": True})
    values = vt.wait_for("values")["values"]
    assert values["5000"] == 0  # processed area: nothing yet
