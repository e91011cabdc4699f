"""NMEA 2000 fast packet and GNSS position data (PGN 129029), as the firmware reads them.

Single-frame navigation messages (127250 heading, 127251 rate of turn, 127257 attitude, 129025
position rapid) are in ``dbc/fieldgrid.dbc`` and go through :class:`fieldgrid.protocol.messages.
MessageCodec`. 129029 is longer than a CAN frame and travels as a *fast packet*, which a DBC
cannot express; this module follows ``firmware/proto/fast_packet.h`` and
``firmware/proto/navigation.h``.

Fast packet (:func:`encode_fast_packet`, :class:`FastPacketAssembler`): byte 0 of every frame =
sequence counter (bits 5-7, one per message, wraps 7 -> 0) | frame counter (bits 0-4). Frame 0
carries the total payload length in byte 1 and payload bytes 0..5 in bytes 2..7; frame n >= 1
carries the next 7 payload bytes in bytes 1..7. Unused bytes of the last frame are 0xFF; every
frame has 8 data bytes. At most 32 frames, 6 + 31 x 7 = 223 payload bytes.

GNSS position data payload (:func:`encode_gnss_position`, :func:`decode_gnss_position`),
little-endian, 43 bytes + 4 per reference station::

    0 SID u8 | 1 date u16 days since 1970-01-01 | 3 time u32 0.0001 s since midnight |
    7 latitude i64 1e-16 deg | 15 longitude i64 1e-16 deg | 23 altitude i64 1e-6 m (WGS84
    ellipsoid) | 31 bits 0-3 GNSS type, 4-7 method | 32 bits 0-1 integrity, 2-7 reserved (1s) |
    33 satellites u8 | 34 HDOP i16 0.01 | 36 PDOP i16 0.01 | 38 geoidal separation i32 0.01 m |
    42 reference stations u8 | per station: u16 (bits 0-3 type, 4-15 id), u16 age 0.01 s.

Not-available markers: date 0xFFFF, time 0xFFFFFFFF, lat/lon/altitude int64 max, HDOP/PDOP
0x7FFF, geoidal separation 0x7FFFFFFF, age 0xFFFF; ``None`` on this side. Physical values are
rounded half away from zero and clamped exactly as the C++ encoder does, and decoded as
``raw * scale`` in double, so a payload decodes to the same floats on both sides
(``hil_tests/test_navigation_agreement.py``).
"""

from __future__ import annotations

import enum
import math
import struct
from collections.abc import Iterable
from dataclasses import dataclass, field

import can

from fieldgrid.errors import InvalidValueError, MessageDecodeError
from fieldgrid.protocol import j1939

PGN_RATE_OF_TURN = 127251  # 0x1F113
PGN_ATTITUDE = 127257  # 0x1F119
PGN_POSITION_RAPID = j1939.PGN_POSITION_RAPID  # 129025, 0x1F801
PGN_GNSS_POSITION_DATA = 129029  # 0x1F805, fast packet
PRIORITY_GNSS_POSITION_DATA = 3  # the NMEA 2000 default priority of 129029

FAST_PACKET_MAX_PAYLOAD = 223
FAST_PACKET_MAX_FRAMES = 32
FAST_PACKET_FIRST_BYTES = 6
FAST_PACKET_NEXT_BYTES = 7
FAST_PACKET_DEFAULT_TIMEOUT_S = 0.75
"""Silence after which a half-received message is dropped (the firmware's 750 ms)."""

GNSS_POSITION_MIN_LEN = 43

_I64_NA = 0x7FFF_FFFF_FFFF_FFFF
_I32_NA = 0x7FFF_FFFF
_I32_VALID_MIN = -0x8000_0000
_I32_VALID_MAX = 0x7FFF_FFFC
_I16_NA = 0x7FFF
_U16_NA = 0xFFFF
_U32_NA = 0xFFFF_FFFF
_LAT_1E16_MAX = 900_000_000_000_000_000
_LON_1E16_MAX = 1_800_000_000_000_000_000
_ALT_1E6_MAX = 1_000_000_000_000
_TIME_RAW_MAX = 863_999_999  # 0.0001 s: the last tick before midnight
_TIME_RAW_LIMIT = 864_000_000
_DAYS_VALID_LIMIT = 0xFFFD
_AGE_RAW_MAX = 0xFFFC
_AGE_VALID_LIMIT = 0xFFFD
_STATION_ID_NA = 0xFFF


class GnssMethod(enum.IntEnum):
    """Fix quality, the 129029 "method" nibble (9..14 are reserved: malformed)."""

    NO_GNSS = 0
    GNSS_FIX = 1
    DGNSS_FIX = 2
    PRECISE_GNSS = 3
    RTK_FIXED = 4
    RTK_FLOAT = 5
    ESTIMATED = 6
    MANUAL_INPUT = 7
    SIMULATED = 8
    NOT_AVAILABLE = 15


# ---------------------------------------------------------------------- rounding as in C++
def round_half_away(x: float) -> float:
    """``std::round``: the nearest integer, halves away from zero (``x`` finite)."""
    a = abs(x)
    f = math.floor(a)
    r = f + 1.0 if a - f >= 0.5 else f  # a - f is exact for doubles
    return math.copysign(r, x)


def to_raw_signed(value: float, scale: float, lo: int, hi: int) -> int:
    """Raw field value: ``value / scale`` rounded half away from zero, clamped to ``[lo, hi]``.

    NaN gives ``lo``. Exactly the firmware's rounding (``navigation.cc``).
    """
    raw = value / scale
    if math.isnan(raw):
        return lo
    raw = round_half_away(raw) if math.isfinite(raw) else raw
    if not raw > lo:
        return lo
    if raw >= hi:
        return hi
    return int(raw)


def to_raw_unsigned(value: float, scale: float, max_raw: int) -> int:
    """As :func:`to_raw_signed` for ``[0, max_raw]`` (NaN gives 0)."""
    raw = value / scale
    if math.isnan(raw):
        return 0
    raw = round_half_away(raw) if math.isfinite(raw) else raw
    if not raw > 0.0:
        return 0
    return max_raw if raw >= max_raw else int(raw)


def _check_int(name: str, value: int, lo: int, hi: int) -> None:
    if not lo <= value <= hi:
        raise InvalidValueError(f"{name}={value!r} outside {lo}..{hi}")


# ---------------------------------------------------------------------- fast packet
def fast_packet_frame_count(length: int) -> int:
    """Frames of a fast packet of ``length`` payload bytes (1..223).

    Raises:
        ValueError: ``length`` is 0 or more than 223.
    """
    if not 1 <= length <= FAST_PACKET_MAX_PAYLOAD:
        raise InvalidValueError(f"fast packet length {length} outside 1..{FAST_PACKET_MAX_PAYLOAD}")
    if length <= FAST_PACKET_FIRST_BYTES:
        return 1
    return 1 + -(-(length - FAST_PACKET_FIRST_BYTES) // FAST_PACKET_NEXT_BYTES)


def encode_fast_packet(
    pgn: int,
    payload: bytes,
    *,
    source: int,
    sequence: int,
    priority: int = PRIORITY_GNSS_POSITION_DATA,
) -> list[can.Message]:
    """Split ``payload`` into fast-packet frames (8 data bytes each, 0xFF padding), broadcast.

    Args:
        pgn: a PDU2 PGN (NMEA 2000 fast-packet PGNs are).
        payload: 1..223 bytes.
        source: source address.
        sequence: sequence counter 0..7 (the caller advances it once per message).
        priority: 0..7.

    Raises:
        ValueError: payload length, sequence, or an id field out of range.
    """
    count = fast_packet_frame_count(len(payload))
    _check_int("sequence", sequence, 0, 7)
    can_id = j1939.pack_id(priority, pgn, source)
    frames = []
    offset = 0
    for n in range(count):
        if n == 0:
            head = bytes([(sequence << 5) | n, len(payload)])
            chunk = payload[:FAST_PACKET_FIRST_BYTES]
        else:
            head = bytes([(sequence << 5) | n])
            chunk = payload[offset : offset + FAST_PACKET_NEXT_BYTES]
        offset += len(chunk)
        data = (head + chunk).ljust(8, b"\xff")
        frames.append(can.Message(arbitration_id=can_id, is_extended_id=True, data=data))
    return frames


@dataclass(frozen=True, slots=True)
class FastPacketMessage:
    """One reassembled fast-packet message."""

    pgn: int
    source: int
    data: bytes
    timestamp: float
    """Receive time of its last frame."""


@dataclass(slots=True)
class FastPacketCounters:
    """What :class:`FastPacketAssembler` saw; names as in ``fast_packet.h``."""

    frames: int = 0
    completed: int = 0
    aborted_out_of_order: int = 0
    aborted_new_sequence: int = 0
    aborted_restarted: int = 0
    aborted_timeout: int = 0
    aborted_short_frame: int = 0
    orphan_frames: int = 0
    bad_length: int = 0


@dataclass(slots=True)
class _Session:
    sequence: int
    total: int
    next_frame: int
    last_s: float
    data: bytearray = field(default_factory=bytearray)


class FastPacketAssembler:
    """Reassembles fast packets per (PGN, source) with the firmware's rules (``fast_packet.h``).

    A frame n >= 1 that is not the next one, of another sequence counter, or too short aborts
    its message (counted); a frame 0 restarts it; a session silent for ``timeout_s`` is dropped.
    Only frames of ``pgns`` are looked at (default: 129029).
    """

    def __init__(
        self,
        pgns: Iterable[int] = (PGN_GNSS_POSITION_DATA,),
        timeout_s: float = FAST_PACKET_DEFAULT_TIMEOUT_S,
    ) -> None:
        """Set up with no session."""
        self.pgns = frozenset(pgns)
        self.timeout_s = timeout_s
        self.counters = FastPacketCounters()
        self._sessions: dict[tuple[int, int], _Session] = {}

    @property
    def active_sessions(self) -> int:
        """Messages being reassembled."""
        return len(self._sessions)

    def expire(self, now_s: float) -> None:
        """Drop (and count) sessions silent for longer than the timeout."""
        for key, s in list(self._sessions.items()):
            if now_s - s.last_s > self.timeout_s:
                del self._sessions[key]
                self.counters.aborted_timeout += 1

    def accept(self, msg: can.Message) -> FastPacketMessage | None:
        """Feed a received frame; returns the message it completed, else None.

        Frames that are not extended, or of a PGN outside ``pgns``, are ignored (not counted).
        """
        if not msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
            return None
        ident = j1939.unpack_id(msg.arbitration_id & 0x1FFFFFFF)
        if ident.pgn not in self.pgns:
            return None
        return self.accept_data(ident.pgn, ident.source, bytes(msg.data), float(msg.timestamp))

    def accept_data(  # noqa: PLR0911 - one return per rule of fast_packet.h
        self, pgn: int, source: int, data: bytes, now_s: float
    ) -> FastPacketMessage | None:
        """Feed one frame's data of ``pgn`` from ``source`` received at ``now_s``."""
        c = self.counters
        c.frames += 1
        self.expire(now_s)
        if len(data) < 1:
            c.aborted_short_frame += 1
            return None
        sequence, frame_no = data[0] >> 5, data[0] & 0x1F
        key = (pgn, source)
        s = self._sessions.get(key)
        if frame_no == 0:
            if s is not None:
                c.aborted_restarted += 1
                del self._sessions[key]
            if len(data) < 2:
                c.aborted_short_frame += 1
                return None
            total = data[1]
            if not 1 <= total <= FAST_PACKET_MAX_PAYLOAD:
                c.bad_length += 1
                return None
            first = min(total, FAST_PACKET_FIRST_BYTES)
            if len(data) < 2 + first:
                c.aborted_short_frame += 1
                return None
            if total == first:
                c.completed += 1
                return FastPacketMessage(pgn, source, bytes(data[2 : 2 + first]), now_s)
            self._sessions[key] = _Session(sequence, total, 1, now_s, bytearray(data[2:8]))
            return None
        if s is None:
            c.orphan_frames += 1
            return None
        if sequence != s.sequence:
            del self._sessions[key]
            c.aborted_new_sequence += 1
            return None
        if frame_no != s.next_frame:
            del self._sessions[key]
            c.aborted_out_of_order += 1
            return None
        n = min(s.total - len(s.data), FAST_PACKET_NEXT_BYTES)
        if len(data) < 1 + n:
            del self._sessions[key]
            c.aborted_short_frame += 1
            return None
        s.data += data[1 : 1 + n]
        s.next_frame += 1
        s.last_s = now_s
        if len(s.data) < s.total:
            return None
        del self._sessions[key]
        c.completed += 1
        return FastPacketMessage(pgn, source, bytes(s.data), now_s)


# ---------------------------------------------------------------------- 129029
@dataclass(frozen=True, slots=True)
class ReferenceStation:
    """One differential reference station of a 129029."""

    station_type: int = 0
    """4 bits: 0 GPS, 1 GLONASS, ... (as the GNSS type)."""
    station_id: int = _STATION_ID_NA
    """12 bits; 0xFFF not available."""
    age_s: float | None = None
    """Age of its corrections (0.01 s), None not available."""


@dataclass(frozen=True, slots=True)
class GnssPosition:
    """The fields of a 129029; ``None`` = not available. Defaults: everything n.a."""

    sid: int = 0xFF
    days_since_1970: int | None = None
    seconds_since_midnight: float | None = None
    latitude_deg: float | None = None
    """WGS84, north positive; latitude and longitude are available together or not at all."""
    longitude_deg: float | None = None
    altitude_m: float | None = None
    """Above the WGS84 ellipsoid."""
    gnss_type: int = 0xF
    """4 bits: 0 GPS, 1 GLONASS, 2 GPS+GLONASS, ... 15 n.a."""
    method: GnssMethod = GnssMethod.NOT_AVAILABLE
    integrity: int = 3
    """0 no checking, 1 safe, 2 caution, 3 n.a."""
    satellites: int = 0xFF
    """0xFF n.a."""
    hdop: float | None = None
    pdop: float | None = None
    geoidal_separation_m: float | None = None
    reference_stations: tuple[ReferenceStation, ...] = ()

    @property
    def has_fix(self) -> bool:
        """Position and method available (the firmware's ``kOk``; the method may be NO_GNSS)."""
        return self.latitude_deg is not None and self.method != GnssMethod.NOT_AVAILABLE


def _i16_field(value: float | None, scale: float) -> int:
    return _I16_NA if value is None else to_raw_signed(value, scale, -32768, 32765)


def encode_gnss_position(p: GnssPosition) -> bytes:
    """The 129029 payload of ``p``: 43 bytes + 4 per reference station.

    Physical values are rounded and clamped to their fields (as the firmware does);
    integers must fit.

    Raises:
        ValueError: an integer field does not fit, latitude without longitude (or the reverse),
            or more than 45 reference stations (the payload would exceed 223 bytes).
    """
    _check_int("sid", p.sid, 0, 0xFF)
    _check_int("gnss_type", p.gnss_type, 0, 0xF)
    _check_int("method", int(p.method), 0, 0xF)
    _check_int("integrity", p.integrity, 0, 3)
    _check_int("satellites", p.satellites, 0, 0xFF)
    if (p.latitude_deg is None) != (p.longitude_deg is None):
        raise InvalidValueError("latitude and longitude must both be given or both be None")
    max_stations = (FAST_PACKET_MAX_PAYLOAD - GNSS_POSITION_MIN_LEN) // 4
    if len(p.reference_stations) > max_stations:
        raise InvalidValueError(f"at most {max_stations} reference stations fit a fast packet")
    days = _U16_NA if p.days_since_1970 is None else p.days_since_1970
    _check_int("days_since_1970", days, 0, 0xFFFF)
    time_raw = (
        _U32_NA
        if p.seconds_since_midnight is None
        else to_raw_unsigned(p.seconds_since_midnight, 1e-4, _TIME_RAW_MAX)
    )
    if p.latitude_deg is None or p.longitude_deg is None:
        lat = lon = _I64_NA
    else:
        lat = to_raw_signed(p.latitude_deg, 1e-16, -_LAT_1E16_MAX, _LAT_1E16_MAX)
        lon = to_raw_signed(p.longitude_deg, 1e-16, -_LON_1E16_MAX, _LON_1E16_MAX)
    alt = (
        _I64_NA
        if p.altitude_m is None
        else to_raw_signed(p.altitude_m, 1e-6, -_ALT_1E6_MAX, _ALT_1E6_MAX)
    )
    sep = (
        _I32_NA
        if p.geoidal_separation_m is None
        else to_raw_signed(p.geoidal_separation_m, 0.01, _I32_VALID_MIN, _I32_VALID_MAX)
    )
    out = bytearray(
        struct.pack(
            "<BHIqqqBBBhhiB",
            p.sid,
            days,
            time_raw,
            lat,
            lon,
            alt,
            (p.gnss_type & 0xF) | (int(p.method) << 4),
            0xFC | p.integrity,
            p.satellites,
            _i16_field(p.hdop, 0.01),
            _i16_field(p.pdop, 0.01),
            sep,
            len(p.reference_stations),
        )
    )
    for st in p.reference_stations:
        _check_int("station_type", st.station_type, 0, 0xF)
        _check_int("station_id", st.station_id, 0, 0xFFF)
        age = _U16_NA if st.age_s is None else to_raw_unsigned(st.age_s, 0.01, _AGE_RAW_MAX)
        out += struct.pack("<HH", st.station_type | (st.station_id << 4), age)
    return bytes(out)


def decode_gnss_position(data: bytes) -> GnssPosition:
    """Decode a reassembled 129029 payload (bytes beyond the declared stations are ignored).

    Raises:
        MessageDecodeError: shorter than 43 bytes or than the stations it declares, a reserved
            method (9..14), or latitude beyond +-90 / longitude beyond +-180 degrees (the
            firmware's ``kMalformed``).
    """
    if len(data) < GNSS_POSITION_MIN_LEN:
        raise MessageDecodeError(f"129029: {len(data)} bytes, at least 43 needed")
    stations = data[42]
    if len(data) < GNSS_POSITION_MIN_LEN + 4 * stations:
        raise MessageDecodeError(f"129029: {len(data)} bytes, too short for {stations} stations")
    (sid, days, time_raw, lat, lon, alt, type_method, integrity, sats, hdop, pdop, sep, _) = (
        struct.unpack_from("<BHIqqqBBBhhiB", data)
    )
    method_raw = type_method >> 4
    if GnssMethod.SIMULATED < method_raw < GnssMethod.NOT_AVAILABLE:
        raise MessageDecodeError(f"129029: reserved method {method_raw}")
    position_na = lat >= _I64_NA - 1 or lon >= _I64_NA - 1
    if not position_na and (abs(lat) > _LAT_1E16_MAX or abs(lon) > _LON_1E16_MAX):
        raise MessageDecodeError("129029: latitude or longitude out of range")
    refs = []
    for k in range(stations):
        word, age = struct.unpack_from("<HH", data, GNSS_POSITION_MIN_LEN + 4 * k)
        refs.append(
            ReferenceStation(word & 0xF, word >> 4, age * 0.01 if age < _AGE_VALID_LIMIT else None)
        )
    return GnssPosition(
        sid=sid,
        days_since_1970=days if days < _DAYS_VALID_LIMIT else None,
        seconds_since_midnight=time_raw * 1e-4 if time_raw < _TIME_RAW_LIMIT else None,
        latitude_deg=None if position_na else lat * 1e-16,
        longitude_deg=None if position_na else lon * 1e-16,
        altitude_m=alt * 1e-6 if alt < _I64_NA - 1 else None,
        gnss_type=type_method & 0xF,
        method=GnssMethod(method_raw),
        integrity=integrity & 0x3,
        satellites=sats,
        hdop=hdop * 0.01 if hdop < _I16_NA - 1 else None,
        pdop=pdop * 0.01 if pdop < _I16_NA - 1 else None,
        geoidal_separation_m=sep * 0.01 if sep < _I32_NA - 1 else None,
        reference_stations=tuple(refs),
    )


def reassemble(
    messages: Iterable[can.Message], pgns: Iterable[int] = (PGN_GNSS_POSITION_DATA,)
) -> list[FastPacketMessage]:
    """Every fast-packet message of ``pgns`` that ``messages`` complete, in order.

    One fresh :class:`FastPacketAssembler` without timeout; timestamps as the messages carry.
    """
    assembler = FastPacketAssembler(pgns, timeout_s=math.inf)
    return [m for msg in messages if (m := assembler.accept(msg)) is not None]
