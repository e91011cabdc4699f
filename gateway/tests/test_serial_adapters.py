"""Every gateway command that uses a bus (the simulator and the demo aside, which drive the
ECU's own bus), on a USB-serial CAN adapter: python-can's ``slcan`` and ``serial`` interfaces
(through pyserial) on a pseudo-terminal whose far end is an adapter emulator
(:mod:`serial_adapters`) bridged to a virtual bus, with the ECU stand-ins of the other tests
on that bus."""

from __future__ import annotations

import json
import uuid
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from fieldgrid import cli
from fieldgrid.operator.export import mirror_from_log
from fieldgrid.protocol import j1939
from fieldgrid.protocol import nmea2000 as n2k
from serial_adapters import PtyAdapter
from test_export import ServingEcu, field_cells
from test_field_command import FakeEcu
from test_gnss_bridge import Receiver

PROTOCOLS = ["slcan", "serial"]


@pytest.fixture(params=PROTOCOLS)
def adapter(request: pytest.FixtureRequest) -> Iterator[PtyAdapter]:
    a = PtyAdapter(request.param, f"fg-tty-{uuid.uuid4().hex}")
    yield a
    a.close()


def bus_args(a: PtyAdapter) -> list[str]:
    """The command line a user types for the adapter at ``a.port``."""
    if a.protocol == "slcan":  # the adapters need no 2 s settling time after open here
        return ["-i", "slcan", "-c", a.port, "-b", "250000", "--bus-kwargs", "sleep_after_open=0"]
    return ["-i", "serial", "-c", a.port]


def channel_of(a: PtyAdapter) -> str:
    return str(a.bus.channel_info).removeprefix("Virtual bus channel ")


def test_monitor_hears_the_ecu(adapter: PtyAdapter, capsys: pytest.CaptureFixture[str]) -> None:
    ecu = FakeEcu(channel_of(adapter), None)
    try:
        assert cli.main(["monitor", *bus_args(adapter), "--duration", "1", "--lines"]) == 0
    finally:
        ecu.close()
    assert "ECU 0x80" in capsys.readouterr().out
    assert adapter.to_host > 0
    if adapter.protocol == "slcan":
        assert adapter.bitrate == 250_000
        assert adapter.commands[-1] == "C"  # closed when the command ended


def test_field_new_is_sent_and_answered(adapter: PtyAdapter,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    ecu = FakeEcu(channel_of(adapter), bytes([0, 4, 7, 0, 0, 0x00, 0xEF, 0x00]))
    try:
        assert cli.main(["field", "new", *bus_args(adapter), "--timeout", "3"]) == 0
    finally:
        ecu.close()
    assert "new field started on ECU 0x80" in capsys.readouterr().out
    assert [j1939.unpack_id(m.arbitration_id).pgn for m in ecu.commands] == [0xEF00]


def test_export_live_and_record(adapter: PtyAdapter, tmp_path: Path) -> None:
    cells = field_cells()
    ecu = ServingEcu(channel_of(adapter), cells)
    try:
        geojson = tmp_path / "live.geojson"
        assert cli.main(["export", *bus_args(adapter), "--geojson", str(geojson),
                         "--timeout", "10"]) == 0
        doc = json.loads(geojson.read_text())
        assert doc["features"][0]["properties"]["area_m2"] == len(cells)
        log = tmp_path / "bus.log"
        assert cli.main(["record", str(log), *bus_args(adapter), "--duration", "2"]) == 0
    finally:
        ecu.close()
    result = mirror_from_log(log)  # record subscribed: the log exports on its own
    assert result.mirror is not None
    assert result.mirror.coverage_area_m2()[0] == len(cells)


def test_replay_sends_the_log(adapter: PtyAdapter, tmp_path: Path) -> None:
    log = tmp_path / "three.log"
    frames = [can.Message(timestamp=1_798_000_000.0 + 0.01 * k,
                          arbitration_id=j1939.pack_id(6, 0xFF10, 0x80), is_extended_id=True,
                          data=bytes([k] * 8), channel="can0") for k in range(3)]
    with can.Logger(str(log)) as logger:
        for f in frames:
            logger.on_message_received(f)
    with can.Bus(interface="virtual", channel=channel_of(adapter)) as listener:
        assert cli.main(["replay", str(log), *bus_args(adapter), "--speed", "0"]) == 0
        heard = [listener.recv(1.0) for _ in frames]
    assert [(m.arbitration_id, bytes(m.data)) for m in heard if m is not None] == [
        (f.arbitration_id, bytes(f.data)) for f in frames]


def test_a_missing_adapter_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["monitor", "-i", "slcan", "-c", "/dev/fieldgrid-no-such-tty",
                     "--duration", "0.2"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "/dev/fieldgrid-no-such-tty" in err[0]
    assert err[0].endswith("that this user may open it (group dialout)")


def test_gnss_bridge_sends_fixes_through_the_adapter(adapter: PtyAdapter) -> None:
    receiver = Receiver(10.0)  # a GNSS receiver on a second pty
    with can.Bus(interface="virtual", channel=channel_of(adapter)) as listener:
        try:
            assert cli.main(["gnss-bridge", "--port", receiver.port, *bus_args(adapter),
                             "--duration", "1.5"]) == 0
        finally:
            receiver.close()
        heard = []
        while (msg := listener.recv(0.2)) is not None:
            heard.append(msg)
    rapid = [m for m in heard if j1939.pgn_of(m.arbitration_id) == j1939.PGN_POSITION_RAPID]
    assert len(rapid) >= 5
    assert len(n2k.reassemble(heard)) == len(rapid)
