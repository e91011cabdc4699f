"""fieldgrid gnss-bridge: NMEA 0183 sentences as receivers send them (talkers GP / GN / GL,
empty fields without a fix, checksum errors, lines split across reads, 1-20 Hz) turned into
the NMEA 2000 frames the ECU reads; end to end over a pseudo-terminal and a virtual bus."""

from __future__ import annotations

import functools
import math
import operator
import os
import threading
import time
import tty
import uuid
from pathlib import Path

import can
import pytest

from fieldgrid import cli
from fieldgrid.operator.gnss_bridge import (
    MAX_LINE,
    BridgeCounters,
    GnssBridge,
    LineSplitter,
    run_bridge,
)
from fieldgrid.protocol import j1939
from fieldgrid.protocol import nmea2000 as n2k
from fieldgrid.protocol.messages import MessageCodec
from fieldgrid.protocol.node import GatewayNode, NodeOptions


def nmea(body: str) -> str:
    """``$BODY*HH`` with its checksum (XOR of the body's bytes)."""
    checksum = functools.reduce(operator.xor, body.encode(), 0)
    return f"${body}*{checksum:02X}"


RMC = nmea("GNRMC,092750.00,A,5200.0000,N,01000.0000,E,7.78,45.0,241226,,,R")
GGA_RTK = nmea("GNGGA,092750.00,5200.0000,N,01000.0000,E,4,12,0.8,61.7,M,45.3,M,1.0,0001")
GGA_NO_FIX = nmea("GPGGA,,,,,,0,00,99.99,,,,,,")


@pytest.fixture(scope="module")
def codec() -> MessageCodec:
    return MessageCodec()


def bridge(codec: MessageCodec) -> GnssBridge:
    return GnssBridge(codec)


def gnss_position(frames: list[can.Message]) -> n2k.GnssPosition:
    (message,) = n2k.reassemble(frames)
    return n2k.decode_gnss_position(message.data)


def test_a_fix_is_a_position_rapid_and_a_gnss_position(codec: MessageCodec) -> None:
    b = bridge(codec)
    assert b.feed_line(RMC)  # the date, and a course
    frames = b.feed_line(GGA_RTK)
    rapid = codec.decode_frame(frames[0])
    assert rapid is not None
    assert rapid.name == "PositionRapid"
    assert rapid.source == j1939.NULL_ADDRESS  # the sender puts in its address
    assert rapid.signals["Latitude"] == pytest.approx(52.0, abs=1e-7)
    assert rapid.signals["Longitude"] == pytest.approx(10.0, abs=1e-7)
    fix = gnss_position(frames[1:])
    assert fix.method == n2k.GnssMethod.RTK_FIXED
    assert (fix.satellites, fix.gnss_type) == (12, 6)  # GN: multi-constellation, "integrated"
    assert fix.hdop == pytest.approx(0.8)
    assert fix.latitude_deg == pytest.approx(52.0, abs=1e-9)
    assert fix.altitude_m == pytest.approx(61.7 + 45.3)  # above the ellipsoid
    assert fix.geoidal_separation_m == pytest.approx(45.3)
    assert fix.days_since_1970 == 20811  # 2026-12-24, from the RMC
    assert fix.seconds_since_midnight == pytest.approx(9 * 3600 + 27 * 60 + 50)
    assert (b.counters.fixes, b.counters.courses) == (1, 1)


@pytest.mark.parametrize(("quality", "method"), [(1, n2k.GnssMethod.GNSS_FIX),
                                                 (2, n2k.GnssMethod.DGNSS_FIX),
                                                 (5, n2k.GnssMethod.RTK_FLOAT),
                                                 (6, n2k.GnssMethod.ESTIMATED)])
def test_the_fix_quality_is_the_method(codec: MessageCodec, quality: int,
                                       method: n2k.GnssMethod) -> None:
    line = nmea(f"GPGGA,120000.00,4807.0380,N,01131.0000,E,{quality},08,1.2,545.4,M,46.9,M,,")
    fix = gnss_position(bridge(codec).feed_line(line)[1:])
    assert fix.method == method
    assert fix.gnss_type == 0  # GP
    assert fix.latitude_deg == pytest.approx(48 + 7.038 / 60, abs=1e-9)


def test_southern_and_western_hemispheres(codec: MessageCodec) -> None:
    line = nmea("GPGGA,120000.00,3330.0000,S,07040.0000,W,1,08,1.2,545.4,M,46.9,M,,")
    frames = bridge(codec).feed_line(line)
    rapid = codec.decode_frame(frames[0])
    assert rapid is not None
    assert rapid.signals["Latitude"] == pytest.approx(-33.5, abs=1e-7)
    assert rapid.signals["Longitude"] == pytest.approx(-70 - 40 / 60, abs=1e-7)


@pytest.mark.parametrize("line", [
    nmea("GPGGA,120000.00,5200.0000,,01000.0000,E,4,12,0.8,61.7,M,45.3,M,,"),  # no N / S
    nmea("GPGGA,120000.00,5200.0000,N,01000.0000,,4,12,0.8,61.7,M,45.3,M,,"),  # no E / W
])
def test_a_position_without_its_hemisphere_is_no_position(codec: MessageCodec,
                                                          line: str) -> None:
    b = bridge(codec)
    fix = gnss_position(b.feed_line(line))  # only the 129029, and it says: no fix
    assert fix.latitude_deg is None
    assert fix.method == n2k.GnssMethod.NO_GNSS
    assert b.counters.no_fix == 1


def test_a_fix_after_midnight_is_dated_the_next_day(codec: MessageCodec) -> None:
    b = bridge(codec)
    b.feed_line(nmea("GNRMC,235959.50,A,5200.0000,N,01000.0000,E,0.0,0.0,241226,,,R"))
    late = nmea("GNGGA,000000.50,5200.0000,N,01000.0000,E,4,12,0.8,61.7,M,45.3,M,1.0,0001")
    assert gnss_position(b.feed_line(late)[1:]).days_since_1970 == 20812  # 2026-12-25


def test_no_fix_says_so_and_sends_no_position(codec: MessageCodec) -> None:
    b = bridge(codec)
    frames = b.feed_line(GGA_NO_FIX)
    assert [j1939.unpack_id(f.arbitration_id).pgn for f in frames] == \
        [n2k.PGN_GNSS_POSITION_DATA] * len(frames)  # no PositionRapid
    fix = gnss_position(frames)
    assert fix.method == n2k.GnssMethod.NO_GNSS
    assert fix.latitude_deg is None
    assert b.counters.no_fix == 1


def test_headings_and_courses(codec: MessageCodec) -> None:
    b = bridge(codec)
    (heading,) = b.feed_line("$GPHDT,274.07,T*03")  # a receiver's line, its checksum as sent
    decoded = codec.decode_frame(heading)
    assert decoded is not None
    assert decoded.name == "VehicleHeading"
    assert decoded.signals["Heading"] == pytest.approx(math.radians(274.07), abs=1e-4)
    assert b.feed_line(nmea("GNTHS,123.45,V")) == []  # not valid: no heading sent
    (ths,) = b.feed_line(nmea("GNTHS,123.45,A"))
    assert codec.decode_frame(ths) is not None
    assert b.feed_line(nmea("GPVTG,,T,,M,0.000,N,0.000,K,N")) == []  # not valid: no speed 0
    (course,) = b.feed_line(nmea("GPVTG,31.66,T,,M,0.02,N,0.04,K,A"))
    cog = codec.decode_frame(course)
    assert cog is not None
    assert cog.name == "COGSOGRapid"
    assert cog.signals["CourseOverGround"] == pytest.approx(math.radians(31.66), abs=1e-4)
    assert cog.signals["SpeedOverGround"] == pytest.approx(0.01)  # 0.02 kn
    assert b.feed_line(nmea("GPRMC,092751.00,V,,,,,,,241226,,,N")) == []  # no fix: no course
    assert b.counters.headings == 2
    # with VTG heard, an RMC gives no second 129026 for the same fix
    assert b.feed_line(RMC) == []


def test_course_wraps_and_odd_speeds_are_not_available(codec: MessageCodec) -> None:
    b = bridge(codec)
    (wrapped,) = b.feed_line(nmea("GPVTG,359.99999,T,,M,-1.0,N,,K,A"))
    cog = codec.decode_frame(wrapped)
    assert cog is not None
    assert cog.signals["CourseOverGround"] == 0.0  # 2 pi is 0, not beyond the DBC's range
    assert wrapped.data[4:6] == b"\xff\xff"  # a negative speed: not available
    (fast,) = b.feed_line(nmea("GPVTG,10.0,T,,M,2000.0,N,,K,A"))
    assert fast.data[4:6] == (0xFFFE).to_bytes(2, "little")  # beyond 655.32 m/s: error


@pytest.mark.parametrize(("line", "counter"), [
    (GGA_RTK[:-2] + "00", "bad_checksum"),
    (GGA_RTK.split("*")[0], "no_checksum"),
    ("garbage", "no_checksum"),
    (nmea("GPGSV,3,1,11,03,03,111,00,04,15,270,00,06,01,010,00,13,06,292,00"), "unused"),
    (nmea("GPTXT,01,01,02,u-blox ag"), "unused"),
    (nmea("PSRF150,1"), "unused"),  # proprietary (SiRF), unknown to the bridge
    (nmea("GPGST,092750.00,1.2,0.02,0.01,45.0,0.015,0.012,0.03"), "error_statistics"),
    (nmea("GPGGA,092750.00,52xx.0000,N,01000.0000,E,4,12,0.8,61.7,M,45.3,M,,"), "unparsed"),
    (nmea("GPGGA,092750.00,52000.0000,N,01000.0000,E,4,12,0.8,61.7,M,45.3,M,,"),
     "out_of_range"),  # 520 degrees: a receiver's (or a test's) bad formatting
])
def test_bad_and_unused_lines_are_counted_and_send_nothing(codec: MessageCodec, line: str,
                                                           counter: str) -> None:
    b = bridge(codec)
    assert b.feed_line(line) == []
    assert getattr(b.counters, counter) == 1
    assert b.counters.frames == 0


def test_lines_split_across_reads_are_joined_and_a_runaway_line_dropped() -> None:
    counters = BridgeCounters()
    s = LineSplitter(counters)
    stream = (RMC + "\r\n" + GGA_RTK + "\r\n").encode()
    lines = [line for k in range(0, len(stream), 7) for line in s.feed(stream[k:k + 7])]
    assert lines == [RMC, GGA_RTK]
    assert s.feed(b"$" + b"X" * (2 * MAX_LINE) + b"\r\n" + GGA_NO_FIX.encode() + b"\n") == \
        [GGA_NO_FIX]
    assert counters.too_long == 1


# ---------------------------------------------------------------------- end to end
class Receiver:
    """A GNSS receiver on the master side of a pty: RMC + GGA at ``rate_hz``, north at 2 m/s."""

    def __init__(self, rate_hz: float) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.port = os.ttyname(self.slave)
        self.rate_hz = rate_hz
        self.sent = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(1.0 / self.rate_hz):
            north_m = 2.0 * self.sent / self.rate_hz
            minutes = north_m / 1852.0  # one arc minute of latitude
            stamp = time.strftime("%H%M%S", time.gmtime()) + ".00"
            lines = [nmea(f"GNRMC,{stamp},A,5200.{int(minutes * 1e4):04d},N,01000.0000,E,3.9,0.0,"
                          f"241226,,,R"),
                     nmea(f"GNGGA,{stamp},5200.{int(minutes * 1e4):04d},N,01000.0000,E,4,12,"
                          "0.8,61.7,M,45.3,M,1.0,0001"),
                     GGA_RTK[:-2] + "00"]  # and a line hit by noise
            data = ("\r\n".join(lines) + "\r\n").encode()
            half = len(data) // 2  # a read boundary in the middle of a sentence
            os.write(self.master, data[:half])
            os.write(self.master, data[half:])
            self.sent += 1

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        os.close(self.master)
        os.close(self.slave)


@pytest.mark.parametrize("rate_hz", [1.0, 20.0])
def test_the_bridge_claims_and_sends_what_the_receiver_says(
        rate_hz: float, capsys: pytest.CaptureFixture[str]) -> None:
    channel = f"fg-gnss-{uuid.uuid4().hex}"
    receiver = Receiver(rate_hz)
    heard: list[can.Message] = []
    with can.Bus(interface="virtual", channel=channel) as listener:
        try:
            assert cli.main(["gnss-bridge", "--port", receiver.port, "-i", "virtual", "-c",
                             channel, "--duration", "2.5"]) == 0
        finally:
            receiver.close()
        while (msg := listener.recv(0.1)) is not None:
            heard.append(msg)
    pgns = [j1939.unpack_id(m.arbitration_id).pgn for m in heard]
    assert j1939.PGN_ADDRESS_CLAIMED in pgns
    claim = heard[pgns.index(j1939.PGN_ADDRESS_CLAIMED)]
    bridge_address = j1939.unpack_id(claim.arbitration_id).source
    rapid = [m for m, p in zip(heard, pgns, strict=True) if p == j1939.PGN_POSITION_RAPID]
    fixes = n2k.reassemble(heard)
    assert len(rapid) == len(fixes) >= max(1, int(rate_hz * 1.5))
    assert all(j1939.unpack_id(m.arbitration_id).source == bridge_address for m in rapid)
    assert all(n2k.decode_gnss_position(f.data).method == n2k.GnssMethod.RTK_FIXED
               for f in fixes)
    err = capsys.readouterr().err
    assert "bad checksum" in err
    counts = dict(part.rsplit(" ", 1) for part in err.split("gnss-bridge: ")[1].split(", "))
    assert int(counts["bad checksum"]) >= len(fixes) - 1  # the last one may be cut off
    assert int(counts["fixes"]) >= len(fixes)


def test_a_silent_port_and_a_missing_one_are_one_line(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    master, slave = os.openpty()
    try:
        tty.setraw(slave)
        assert cli.main(["gnss-bridge", "--port", os.ttyname(slave), "-i", "virtual", "-c",
                         f"fg-gnss-{uuid.uuid4().hex}", "--duration", "0.5"]) == 1
    finally:
        os.close(master)
        os.close(slave)
    assert "no NMEA sentence heard on" in capsys.readouterr().err
    missing = tmp_path / "ttyUSB9"
    assert cli.main(["gnss-bridge", "--port", str(missing), "-i", "virtual", "-c", "x",
                     "--duration", "0.5"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith(f"fieldgrid gnss-bridge: error: {missing}: cannot open the GNSS port")


class SlowPort:
    """pyserial's read on a port: what has come at once, else the rest after its 0.1 s timeout."""

    def __init__(self, lines: list[str]) -> None:
        self._pending = [(line + "\r\n").encode() for line in lines]
        self.asked: list[int] = []

    @property
    def in_waiting(self) -> int:
        return len(self._pending[0]) if self._pending else 0

    def read(self, size: int = 1) -> bytes:
        self.asked.append(size)
        if not self._pending:
            time.sleep(0.01)
            return b""
        line = self._pending[0]
        if size > len(line):
            time.sleep(0.1)  # the timeout: fewer bytes came than were asked for
        self._pending[0], taken = line[size:], line[:size]
        if not self._pending[0]:
            self._pending.pop(0)
        return taken


@pytest.mark.parametrize("address", [0x00, 0xA0])
def test_fixes_go_out_as_their_line_ends_from_the_address_held(address: int) -> None:
    channel = f"fg-gnss-{uuid.uuid4().hex}"
    port = SlowPort([GGA_RTK] * 10)
    stop = threading.Event()
    with can.Bus(interface="virtual", channel=channel) as listener, GatewayNode(
            can.Bus(interface="virtual", channel=channel), options=NodeOptions(
                identity=5, preferred_address=address), purpose="gnss-bridge") as node:
        started = time.monotonic()
        threading.Timer(0.8, stop.set).start()
        counters = run_bridge(node, port, stop=stop)
        heard = []
        while (msg := listener.recv(0.1)) is not None:
            heard.append(msg)
    assert counters.fixes == 10
    # every read asked for what had come: no read waited out the timeout (10 fixes, 1 s)
    assert all(size <= len(GGA_RTK) + 2 for size in port.asked)
    assert time.monotonic() - started < 1.5
    rapid = [m for m in heard if j1939.pgn_of(m.arbitration_id) == j1939.PGN_POSITION_RAPID]
    assert len(rapid) == 10
    assert {m.arbitration_id & 0xFF for m in rapid} == {address}  # 0 is an address too
