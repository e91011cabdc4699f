"""The new field command against the real daemon: `fieldgrid field new` -> ACK with the archive
number, the processed area back to 0 on the bus, the old map whole in the archive file on the
ECU's disk, the new field kept over a restart; a NACK while the machine moves."""

from __future__ import annotations

import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import can
import pytest
from test_foundation import ECU, TIME_SCALE, claimed, settle
from test_summaries import gateway, mirror_of

from conftest import Daemon, Recorder
from fieldgrid.protocol import j1939
from fieldgrid.protocol.node import GatewayNode
from fieldgrid.sim.geometry import Straight, all_on
from fieldgrid.sim.tractor import Simulator


def field_new(request: pytest.FixtureRequest) -> subprocess.CompletedProcess[str]:
    channel = request.config.getoption("--can")
    interface, _, rest = channel.partition(":")
    return subprocess.run(
        [sys.executable, "-m", "fieldgrid", "field", "new", "-i", interface, "-c",
         rest.split(",")[0], "--timeout", "5"],
        capture_output=True, text=True, timeout=30, check=False)


def mirror_area_m2(node: GatewayNode) -> float:
    with node.lock:
        return mirror_of(node).coverage_area_m2()[0]


def archive_area_m2(path: Path) -> tuple[int, float]:
    """(archive number, processed area) of an archive file (io/coverage_store.h layout)."""
    data = path.read_bytes()
    assert data[:4] == b"FGFA"
    number, = struct.unpack_from("<I", data, 8)
    resolution, = struct.unpack_from("<d", data, 16)
    width, height, processed = struct.unpack_from("<IIQ", data, 24)
    cells = data[64:64 + width * height]
    assert len(data) == 64 + width * height + 4
    assert sum(1 for c in cells if c) == processed
    return number, processed * resolution * resolution


def test_new_field_archives_the_map_and_starts_empty(
        request: pytest.FixtureRequest, recorder: Recorder,
        start_daemon: Callable[..., Daemon], open_peer_bus: Callable[[], can.BusABC],
        tmp_path: Path) -> None:
    state = tmp_path / "field-state"
    d = start_daemon(state_dir=state)
    claimed(d)
    sim = Simulator(open_peer_bus(), time_scale=TIME_SCALE)
    sim.claim_addresses()
    sim.stand(1.0)
    with gateway(open_peer_bus) as node:  # a subscribed monitor's mirror clears too
        sim.drive([Straight(50.0, all_on(8))])
        before = settle(sim, recorder)["ProcessedArea"]
        assert before == pytest.approx(600, rel=0.02)
        assert mirror_area_m2(node) == pytest.approx(before, rel=0.1)

        result = field_new(request)
        assert result.returncode == 0, result.stderr
        assert "new field started on ECU 0x80: the previous map is archive 1" in result.stdout
        ack = recorder.select(j1939.PGN_ACKNOWLEDGEMENT, ECU)[-1]
        assert ack.data[0] == 0
        assert ack.data[1] == 0x04
        assert ack.data[2:4] == b"\x01\x00"
        assert settle(sim, recorder, 1.0)["ProcessedArea"] == 0
        deadline = time.monotonic() + 10.0
        while mirror_area_m2(node) != 0 and time.monotonic() < deadline:
            sim.stand(0.5)
        assert mirror_area_m2(node) == 0
        assert node.counters.sequence_gaps == 0

    number, archived = archive_area_m2(state / "archive-0.field")
    assert number == 1
    assert archived == pytest.approx(before, abs=1.0)

    assert d.stop() == 0
    again = start_daemon(state_dir=state)
    claimed(again)
    assert settle(sim, recorder, 1.0)["ProcessedArea"] == 0  # the new field, not the old one
    sim.drive([Straight(20.0, all_on(8))])
    assert settle(sim, recorder)["ProcessedArea"] == pytest.approx(240, rel=0.05)
    second = field_new(request)
    assert second.returncode == 0, second.stderr
    assert "archive 2" in second.stdout  # numbers go on across restarts
    assert archive_area_m2(state / "archive-1.field")[1] == pytest.approx(240, rel=0.05)
    assert archive_area_m2(state / "archive-0.field") == (1, archived)


def test_new_field_is_refused_while_the_machine_moves(
        request: pytest.FixtureRequest, recorder: Recorder,
        start_daemon: Callable[..., Daemon], open_peer_bus: Callable[[], can.BusABC],
        tmp_path: Path) -> None:
    state = tmp_path / "moving"
    d = start_daemon(state_dir=state)
    claimed(d)
    sim = Simulator(open_peer_bus(), time_scale=1.0)  # 4 m/s for 10 s
    sim.claim_addresses()
    sim.stand(1.0)
    drive = threading.Thread(target=sim.drive, args=([Straight(40.0, all_on(8))],))
    drive.start()
    try:
        result = field_new(request)
    finally:
        drive.join()
    assert result.returncode == 1
    assert "new field refused by ECU 0x80: the machine is moving" in result.stdout
    assert not (state / "archive-0.field").exists()
    assert settle(sim, recorder)["ProcessedArea"] == pytest.approx(480, rel=0.05)
    assert d.stop() == 0
