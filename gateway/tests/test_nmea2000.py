"""NMEA 2000 fast packet and GNSS position data 129029: layout, round trips, receiver rules."""

from __future__ import annotations

import math
import random
import struct

import can
import pytest

from fieldgrid.errors import MessageDecodeError
from fieldgrid.protocol import j1939
from fieldgrid.protocol import nmea2000 as n2k

PGN = n2k.PGN_GNSS_POSITION_DATA


def _payload(n: int, seed: int = 0) -> bytes:
    rng = random.Random(seed)
    return bytes(rng.randrange(256) for _ in range(n))


# ---------------------------------------------------------------------- fast packet
@pytest.mark.parametrize(
    ("length", "frames"), [(1, 1), (6, 1), (7, 2), (13, 2), (14, 3), (43, 7), (47, 7), (223, 32)]
)
def test_frame_count(length: int, frames: int) -> None:
    assert n2k.fast_packet_frame_count(length) == frames
    assert len(n2k.encode_fast_packet(PGN, bytes(length), source=0x1C, sequence=0)) == frames


def test_frame_count_rejects_empty_and_too_long() -> None:
    for bad in (0, 224):
        with pytest.raises(ValueError, match="fast packet length"):
            n2k.fast_packet_frame_count(bad)
    with pytest.raises(ValueError, match="sequence"):
        n2k.encode_fast_packet(PGN, b"\x01", source=0x1C, sequence=8)


def test_single_frame_layout() -> None:
    (frame,) = n2k.encode_fast_packet(PGN, b"\x01\x02\x03", source=0x1C, sequence=5)
    assert frame.is_extended_id
    assert j1939.unpack_id(frame.arbitration_id) == j1939.J1939Id(3, PGN, 0x1C)
    assert bytes(frame.data) == bytes([5 << 5, 3, 1, 2, 3, 0xFF, 0xFF, 0xFF])
    (message,) = n2k.reassemble([frame])
    assert (message.pgn, message.source, message.data) == (PGN, 0x1C, b"\x01\x02\x03")


def test_two_frame_layout() -> None:
    payload = bytes(range(10, 20))  # 6 in frame 0, 4 in frame 1
    f0, f1 = n2k.encode_fast_packet(PGN, payload, source=0x1C, sequence=2, priority=6)
    assert bytes(f0.data) == bytes([0x40, 10, 10, 11, 12, 13, 14, 15])
    assert bytes(f1.data) == bytes([0x41, 16, 17, 18, 19, 0xFF, 0xFF, 0xFF])
    assert j1939.unpack_id(f1.arbitration_id).priority == 6
    assert [m.data for m in n2k.reassemble([f0, f1])] == [payload]


@pytest.mark.parametrize("length", [1, 5, 6, 7, 12, 13, 14, 20, 43, 47, 100, 222, 223])
def test_round_trip_many_lengths(length: int) -> None:
    payload = _payload(length, seed=length)
    frames = n2k.encode_fast_packet(PGN, payload, source=0x1C, sequence=7)
    assert all(len(f.data) == 8 for f in frames)
    assert [f.data[0] & 0x1F for f in frames] == list(range(len(frames)))
    assert all(f.data[0] >> 5 == 7 for f in frames)
    assert frames[0].data[1] == length
    used = 6 + 7 * (len(frames) - 1)
    padding = used - length if length > 6 else 6 - length
    assert bytes(frames[-1].data[8 - padding :]) == b"\xff" * padding
    assert [m.data for m in n2k.reassemble(frames)] == [payload]


def test_messages_of_several_sources_interleave() -> None:
    a = n2k.encode_fast_packet(PGN, _payload(43, 1), source=0x1C, sequence=0)
    b = n2k.encode_fast_packet(PGN, _payload(43, 2), source=0x1D, sequence=0)
    mixed = [f for pair in zip(a, b, strict=True) for f in pair]
    got = {m.source: m.data for m in n2k.reassemble(mixed)}
    assert got == {0x1C: _payload(43, 1), 0x1D: _payload(43, 2)}


def test_back_to_back_messages_with_advancing_sequence() -> None:
    assembler = n2k.FastPacketAssembler()
    done = []
    for k in range(20):
        for f in n2k.encode_fast_packet(PGN, _payload(47, k), source=0x1C, sequence=k % 8):
            if (m := assembler.accept(f)) is not None:
                done.append(m.data)
    assert done == [_payload(47, k) for k in range(20)]
    assert assembler.counters.completed == 20
    assert assembler.active_sessions == 0


def test_lost_frame_aborts_the_message_only() -> None:
    assembler = n2k.FastPacketAssembler()
    first = n2k.encode_fast_packet(PGN, _payload(43, 1), source=0x1C, sequence=1)
    second = n2k.encode_fast_packet(PGN, _payload(43, 2), source=0x1C, sequence=2)
    out = [assembler.accept(f) for f in first[:3] + first[4:]]  # frame 3 lost
    assert out == [None] * 6
    assert assembler.counters.aborted_out_of_order == 1
    assert assembler.counters.orphan_frames == 2  # frames 5 and 6 of the aborted message
    results = [m for f in second if (m := assembler.accept(f)) is not None]
    assert [m.data for m in results] == [_payload(43, 2)]


def test_sequence_change_and_restart_abort() -> None:
    assembler = n2k.FastPacketAssembler()
    a = n2k.encode_fast_packet(PGN, _payload(20, 1), source=0x1C, sequence=3)
    b = n2k.encode_fast_packet(PGN, _payload(20, 2), source=0x1C, sequence=4)
    assembler.accept(a[0])
    assembler.accept(b[1])  # frame 1 of another sequence while one runs
    assert assembler.counters.aborted_new_sequence == 1
    assembler.accept(a[0])
    assembler.accept(b[0])  # a new frame 0 restarts
    assert assembler.counters.aborted_restarted == 1
    results = [m for f in b[1:] if (m := assembler.accept(f)) is not None]
    assert [m.data for m in results] == [_payload(20, 2)]


def test_bad_length_short_frame_and_timeout() -> None:
    assembler = n2k.FastPacketAssembler(timeout_s=0.75)
    assert assembler.accept_data(PGN, 0x1C, bytes([0, 0, 1, 2, 3, 4, 5, 6]), 0.0) is None
    assert assembler.accept_data(PGN, 0x1C, bytes([0, 224, 1, 2, 3, 4, 5, 6]), 0.0) is None
    assert assembler.counters.bad_length == 2
    assert assembler.accept_data(PGN, 0x1C, bytes([0, 10, 1, 2]), 0.0) is None
    assert assembler.counters.aborted_short_frame == 1
    frames = n2k.encode_fast_packet(PGN, _payload(20), source=0x1C, sequence=0)
    assembler.accept_data(PGN, 0x1C, bytes(frames[0].data), 1.0)
    assert assembler.accept_data(PGN, 0x1C, bytes(frames[1].data), 1.8) is None
    assert assembler.counters.aborted_timeout == 1
    assert assembler.counters.orphan_frames == 1


def test_other_pgns_and_standard_frames_are_ignored() -> None:
    assembler = n2k.FastPacketAssembler()
    other = can.Message(arbitration_id=j1939.pack_id(2, 129025, 0x1C), data=bytes(8))
    standard = can.Message(arbitration_id=0x123, is_extended_id=False, data=bytes(8))
    assert assembler.accept(other) is None
    assert assembler.accept(standard) is None
    assert assembler.counters.frames == 0


# ---------------------------------------------------------------------- 129029
FULL = n2k.GnssPosition(
    sid=42,
    days_since_1970=19875,
    seconds_since_midnight=36000.1234,
    latitude_deg=52.123456789012345,
    longitude_deg=-10.98765432109876,
    altitude_m=101.234567,
    gnss_type=2,
    method=n2k.GnssMethod.RTK_FIXED,
    integrity=1,
    satellites=14,
    hdop=0.8,
    pdop=1.4,
    geoidal_separation_m=47.25,
    reference_stations=(n2k.ReferenceStation(0, 0xFFF, 1.5), n2k.ReferenceStation(1, 17, None)),
)


def test_gnss_layout_byte_by_byte() -> None:
    data = n2k.encode_gnss_position(FULL)
    assert len(data) == 43 + 8
    assert data[0] == 42
    assert struct.unpack_from("<H", data, 1)[0] == 19875
    assert struct.unpack_from("<I", data, 3)[0] == 360001234
    lat, lon = struct.unpack_from("<qq", data, 7)
    assert lat == round(52.123456789012345 / 1e-16)  # the double's ulp at 5e17 is 64
    assert abs(lat - 521234567890123450) <= 64
    assert abs(lon + 109876543210987600) <= 16
    assert struct.unpack_from("<q", data, 23)[0] == 101234567
    assert data[31] == 0x42  # type 2, method 4
    assert data[32] == 0xFD  # integrity 1, reserved bits 1
    assert data[33] == 14
    assert struct.unpack_from("<hhi", data, 34) == (80, 140, 4725)
    assert data[42] == 2
    assert struct.unpack_from("<HHHH", data, 43) == (0xFFF0, 150, 0x0111, 0xFFFF)


def test_gnss_round_trip() -> None:
    got = n2k.decode_gnss_position(n2k.encode_gnss_position(FULL))
    assert got.sid == FULL.sid
    assert got.days_since_1970 == FULL.days_since_1970
    assert got.seconds_since_midnight == pytest.approx(36000.1234, abs=5e-5)
    assert got.latitude_deg == pytest.approx(FULL.latitude_deg, abs=1e-15)
    assert got.longitude_deg == pytest.approx(FULL.longitude_deg, abs=1e-15)
    assert got.altitude_m == pytest.approx(FULL.altitude_m, abs=5e-7)
    assert (got.gnss_type, got.method, got.integrity, got.satellites) == (2, 4, 1, 14)
    assert got.hdop == pytest.approx(0.8)
    assert got.pdop == pytest.approx(1.4)
    assert got.geoidal_separation_m == pytest.approx(47.25)
    first = got.reference_stations[0]
    assert (first.station_type, first.station_id) == (0, 0xFFF)
    assert first.age_s == pytest.approx(1.5)
    assert got.reference_stations[1] == n2k.ReferenceStation(1, 17, None)
    assert got.has_fix
    # decoding is idempotent: the decoded values encode to the same bytes
    assert n2k.encode_gnss_position(got) == n2k.encode_gnss_position(FULL)


def test_gnss_random_round_trip_is_exact_on_the_raw_grid() -> None:
    rng = random.Random(129029)
    for _ in range(500):
        p = n2k.GnssPosition(
            sid=rng.randrange(256),
            days_since_1970=rng.randrange(0xFFFD),
            seconds_since_midnight=rng.randrange(864000000) * 1e-4,
            latitude_deg=rng.uniform(-90, 90),
            longitude_deg=rng.uniform(-180, 180),
            altitude_m=rng.uniform(-500, 9000),
            gnss_type=rng.randrange(16),
            method=rng.choice(list(n2k.GnssMethod)),
            integrity=rng.randrange(4),
            satellites=rng.randrange(256),
            hdop=rng.randrange(-32768, 32766) * 0.01,
            pdop=rng.randrange(-32768, 32766) * 0.01,
            geoidal_separation_m=rng.uniform(-100, 100),
        )
        once = n2k.encode_gnss_position(p)
        got = n2k.decode_gnss_position(once)
        assert n2k.encode_gnss_position(got) == once
        assert got.latitude_deg == pytest.approx(p.latitude_deg, abs=5e-14)  # a few ulp
        assert got.longitude_deg == pytest.approx(p.longitude_deg, abs=5e-14)
        assert got.altitude_m == pytest.approx(p.altitude_m, abs=5e-7)


def test_gnss_not_available() -> None:
    empty = n2k.encode_gnss_position(n2k.GnssPosition())
    assert len(empty) == 43
    assert empty[1:7] == b"\xff" * 6
    assert empty[7:31] == struct.pack("<qqq", *[0x7FFF_FFFF_FFFF_FFFF] * 3)
    assert empty[31] == 0xFF  # type n.a., method n.a.
    assert struct.unpack_from("<hhi", empty, 34) == (0x7FFF, 0x7FFF, 0x7FFFFFFF)
    assert empty[42] == 0
    got = n2k.decode_gnss_position(empty)
    assert got == n2k.GnssPosition()
    assert not got.has_fix
    no_fix = n2k.decode_gnss_position(
        n2k.encode_gnss_position(
            n2k.GnssPosition(latitude_deg=1.0, longitude_deg=2.0, method=n2k.GnssMethod.NO_GNSS)
        )
    )
    assert no_fix.has_fix  # a position with method "no GNSS": the receiver checks the method


def test_gnss_clamps_like_the_firmware() -> None:
    p = n2k.GnssPosition(
        seconds_since_midnight=90000.0,
        latitude_deg=95.0,
        longitude_deg=-200.0,
        hdop=1e9,
        pdop=float("nan"),
        altitude_m=-1e9,
    )
    got = n2k.decode_gnss_position(n2k.encode_gnss_position(p))
    assert got.seconds_since_midnight == pytest.approx(86399.9999)
    assert (got.latitude_deg, got.longitude_deg) == (90.0, -180.0)
    assert got.hdop == pytest.approx(327.65)
    assert got.pdop == pytest.approx(-327.68)  # NaN -> the lowest raw value, as in C++
    assert got.altitude_m == pytest.approx(-1e6)


def test_gnss_malformed() -> None:
    good = n2k.encode_gnss_position(FULL)
    with pytest.raises(MessageDecodeError, match="at least 43"):
        n2k.decode_gnss_position(good[:42])
    with pytest.raises(MessageDecodeError, match="stations"):
        n2k.decode_gnss_position(good[:50])
    for method in range(9, 15):
        bad = bytearray(good)
        bad[31] = (method << 4) | 2
        with pytest.raises(MessageDecodeError, match="method"):
            n2k.decode_gnss_position(bytes(bad))
    bad = bytearray(good)
    struct.pack_into("<q", bad, 7, 900_000_000_000_000_001)
    with pytest.raises(MessageDecodeError, match="out of range"):
        n2k.decode_gnss_position(bytes(bad))


def test_gnss_encoder_rejects_bad_integers() -> None:
    with pytest.raises(ValueError, match="satellites"):
        n2k.encode_gnss_position(n2k.GnssPosition(satellites=256))
    with pytest.raises(ValueError, match="both"):
        n2k.encode_gnss_position(n2k.GnssPosition(latitude_deg=1.0))
    with pytest.raises(ValueError, match="station_id"):
        n2k.encode_gnss_position(
            n2k.GnssPosition(reference_stations=(n2k.ReferenceStation(0, 0x1000),))
        )


def test_gnss_through_fast_packet() -> None:
    frames = n2k.encode_fast_packet(PGN, n2k.encode_gnss_position(FULL), source=0x1C, sequence=3)
    assert len(frames) == 8  # 51 bytes
    (message,) = n2k.reassemble(frames)
    assert n2k.decode_gnss_position(message.data).latitude_deg == pytest.approx(
        FULL.latitude_deg, abs=1e-15
    )


def test_rounding_is_half_away_from_zero() -> None:
    assert [n2k.round_half_away(x) for x in (0.5, 1.5, 2.5, -0.5, -2.5)] == [1, 2, 3, -1, -3]
    assert n2k.round_half_away(0.49999999999999994) == 0.0
    assert n2k.to_raw_signed(math.inf, 1.0, -5, 5) == 5
    assert n2k.to_raw_signed(-math.inf, 1.0, -5, 5) == -5
    assert n2k.to_raw_unsigned(-3.0, 1.0, 9) == 0
    assert n2k.to_raw_unsigned(12.0, 1.0, 9) == 9
