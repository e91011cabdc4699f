"""``fieldgrid gnss-bridge``: a serial GNSS receiver (NMEA 0183) onto the ISOBUS as NMEA 2000.

The common retrofit: an ECU without a serial line gets its fixes from a receiver on a serial
port. Sentences are read (pyserial) and parsed (pynmea2, checksum required); each one that
carries something becomes the NMEA 2000 message the ECU reads:

* GGA (position, fix quality, satellites, HDOP, altitude and geoid separation) ->
  PositionRapid 129025 and GNSS Position Data 129029 (fast packet; the fix quality is its
  method, the date the last RMC's). A GGA without a fix sends a 129029 with method "no GNSS"
  and no position, and no 129025: the ECU sees the fix lost, not an old position.
* HDT, and THS in mode A (autonomous) or D (differential) -> VehicleHeading 127250 (true).
* VTG, and RMC with status A -> COGSOGRapid 129026.
* RMC gives the date; GST (pseudo-range error statistics) is counted and not sent: no NMEA
  2000 message of the set carries it (the ECU takes its sigma from the fix method).

Talkers (GP, GN, GL, GA, GB ...) are all taken; THS, which pynmea2 does not know, is read
here. A line without a checksum or with a wrong one, one that does not parse, one longer than
:data:`MAX_LINE` (a stream that lost its line ends) and a sentence of another kind (GSV, TXT,
proprietary ones) are counted and dropped (:class:`BridgeCounters`), as is one whose values
no NMEA 2000 field holds (a latitude beyond 90 degrees); the bytes of a line split across
reads are joined (:class:`LineSplitter`).
"""

from __future__ import annotations

import contextlib
import datetime as dt
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Protocol

import can
import pynmea2

from fieldgrid.errors import FieldgridError, InvalidValueError, MessageEncodeError
from fieldgrid.protocol import j1939
from fieldgrid.protocol import nmea2000 as n2k
from fieldgrid.protocol.messages import MessageCodec
from fieldgrid.protocol.node import GatewayNode

MAX_LINE = 100
"""Bytes of a line at most: NMEA 0183 allows 82 characters; receivers' proprietary ones run
a little longer. A longer run without a line end is dropped (counted)."""

METHOD_OF_QUALITY = {
    0: n2k.GnssMethod.NO_GNSS,
    1: n2k.GnssMethod.GNSS_FIX,
    2: n2k.GnssMethod.DGNSS_FIX,
    3: n2k.GnssMethod.PRECISE_GNSS,
    4: n2k.GnssMethod.RTK_FIXED,
    5: n2k.GnssMethod.RTK_FLOAT,
    6: n2k.GnssMethod.ESTIMATED,
    7: n2k.GnssMethod.MANUAL_INPUT,
    8: n2k.GnssMethod.SIMULATED,
}
"""GGA fix quality -> 129029 method (both follow the same list)."""
GNSS_TYPE_OF_TALKER = {"GP": 0, "GL": 1, "GN": 6, "GB": 6, "BD": 6, "GA": 8}
"""Talker -> 129029 GNSS type: GPS 0, GLONASS 1, Galileo 8; a multi-constellation solution
(GN) and BeiDou, which 129029 has no code for, "integrated" 6; any other GPS."""

KNOTS_TO_MPS = 1852.0 / 3600.0


@dataclass
class BridgeCounters:
    """What the bridge did with the serial input (monotonic)."""

    lines: int = 0
    sentences: int = 0
    """Parsed with a good checksum."""
    no_checksum: int = 0
    bad_checksum: int = 0
    unparsed: int = 0
    too_long: int = 0
    unused: int = 0
    """Good sentences of a kind the bridge does not send (GSV, GSA, ...)."""
    out_of_range: int = 0
    """Good sentences whose values no NMEA 2000 field holds (a latitude of 520 degrees)."""
    fixes: int = 0
    no_fix: int = 0
    headings: int = 0
    courses: int = 0
    error_statistics: int = 0
    frames: int = 0

    def line(self) -> str:
        """``gnss-bridge: lines 120, sentences 118, ...`` with every counter."""
        return "gnss-bridge: " + ", ".join(
            f"{f.name.replace('_', ' ')} {getattr(self, f.name)}" for f in fields(self)
        )


class LineSplitter:
    """Bytes as they come from the port -> complete lines (without CR LF), bounded memory."""

    def __init__(self, counters: BridgeCounters) -> None:
        """Nothing buffered."""
        self._buffer = bytearray()
        self._counters = counters
        self._skipping = False

    def feed(self, data: bytes) -> list[str]:
        """The lines ``data`` completes. O(len(data))."""
        out: list[str] = []
        for byte in data:
            if byte in (0x0D, 0x0A):
                if self._buffer and not self._skipping:
                    out.append(self._buffer.decode("ascii", "replace"))
                self._buffer.clear()
                self._skipping = False
            elif not self._skipping:
                self._buffer.append(byte)
                if len(self._buffer) > MAX_LINE:
                    self._counters.too_long += 1
                    self._buffer.clear()
                    self._skipping = True  # up to the next line end
        return out


def _seconds(stamp: object) -> float | None:
    """Seconds since midnight of a pynmea2 time (None: no time)."""
    if not isinstance(stamp, dt.time):
        return None
    return stamp.hour * 3600 + stamp.minute * 60 + stamp.second + stamp.microsecond * 1e-6


def _angle_raw(degrees: float) -> int:
    """An angle in 0.0001 rad, wrapped to 0 .. 2 pi (359.99999 degrees is 0, not 62832)."""
    return round(math.radians(degrees % 360.0) * 1e4) % n2k.HEADING_RAW_FULL_TURN


def _float(text: object) -> float | None:
    try:
        value = float(str(text))
    except ValueError:
        return None
    return value if math.isfinite(value) else None


class GnssBridge:
    """Sentences in (:meth:`feed_line`), NMEA 2000 frames out.

    The frames carry source address 254 (:data:`~fieldgrid.protocol.j1939.NULL_ADDRESS`): the
    sender puts in the address its node holds when it sends them (:func:`run_bridge`).
    """

    def __init__(self, codec: MessageCodec | None = None) -> None:
        """Nothing heard yet."""
        self.codec = codec or MessageCodec()
        self.counters = BridgeCounters()
        self._date: dt.date | None = None
        self._date_seconds = 0.0
        """Seconds since midnight of the RMC that gave the date (a GGA after midnight)."""
        self._vtg_seen = False
        self._sequence = 0
        self._sid = 0

    def feed_line(self, line: str) -> list[can.Message]:
        """The frames one line makes (empty for a line dropped or not sent)."""
        self.counters.lines += 1
        text = line.strip()
        star = text.rfind("*")
        if not text.startswith(("$", "!")) or star < 0 or len(text) - star != 3:
            self.counters.no_checksum += 1
            return []
        try:
            # pynmea2 checks the checksum before it looks the sentence type up
            frames = self._frames(pynmea2.parse(text, check=True))
        except pynmea2.ChecksumError:
            self.counters.bad_checksum += 1
            return []
        except pynmea2.SentenceTypeError:
            fields_ = text[1:star].split(",")
            if fields_[0][2:] != "THS":
                self.counters.sentences += 1
                self.counters.unused += 1
                return []
            # pynmea2 has no THS: heading, mode
            frames = self._heading(fields_[1] if len(fields_) > 1 else "",
                                   fields_[2] if len(fields_) > 2 else "")
        except (MessageEncodeError, InvalidValueError, OverflowError):
            self.counters.out_of_range += 1
            return []
        except (pynmea2.ParseError, ValueError, TypeError):
            # TypeError: pynmea2's properties on a field a short sentence lacks (None)
            self.counters.unparsed += 1
            return []
        self.counters.sentences += 1
        self.counters.frames += len(frames)
        return frames

    def _frames(self, s: pynmea2.NMEASentence) -> list[can.Message]:
        handler = {
            "GGA": self._gga,
            "RMC": self._rmc,
            "VTG": self._vtg,
            "HDT": self._hdt,
            "GST": self._gst,
        }.get(s.sentence_type)
        if handler is None:
            self.counters.unused += 1
            return []
        return handler(s)

    def _rmc(self, s: pynmea2.NMEASentence) -> list[can.Message]:
        if isinstance(getattr(s, "datestamp", None), dt.date):
            self._date = s.datestamp
            self._date_seconds = _seconds(s.timestamp) or 0.0
        # course from RMC only for a receiver without VTG (most send both: one 129026 a fix);
        # status V or mode N: not valid
        if s.status != "A" or getattr(s, "mode_indicator", "") == "N" or self._vtg_seen:
            return []
        return self._course(_float(s.true_course), _float(s.spd_over_grnd))

    def _vtg(self, s: pynmea2.NMEASentence) -> list[can.Message]:
        self._vtg_seen = True
        if getattr(s, "faa_mode", "") == "N":  # data not valid: no speed, not a standstill
            return []
        knots = _float(s.spd_over_grnd_kts)
        kmh = _float(s.spd_over_grnd_kmph)
        if knots is None and kmh is not None:
            knots = kmh / 1.852
        return self._course(_float(s.true_track), knots)

    def _hdt(self, s: pynmea2.NMEASentence) -> list[can.Message]:
        return self._heading(str(s.heading), "A")

    def _heading(self, degrees: str, mode: str) -> list[can.Message]:
        """HDT (always valid), or THS in mode A (autonomous) or D (differential).

        E (estimated), M (manual), S (simulated) and V (not valid) are no heading to map by.
        """
        heading = _float(degrees)
        if heading is None or mode not in ("A", "D"):
            return []
        self.counters.headings += 1
        signals = {"HeadingSID": self._sid, "Heading": _angle_raw(heading),
                   "Deviation": n2k.NOT_AVAILABLE_16_SIGNED,
                   "Variation": n2k.NOT_AVAILABLE_16_SIGNED, "HeadingReference": 0}
        return [self._encode_raw("VehicleHeading", signals)]

    def _gst(self, _s: pynmea2.NMEASentence) -> list[can.Message]:
        self.counters.error_statistics += 1
        return []

    def _gga(self, s: pynmea2.NMEASentence) -> list[can.Message]:
        quality = int(s.gps_qual or 0)
        method = METHOD_OF_QUALITY.get(quality, n2k.GnssMethod.NOT_AVAILABLE)
        # pynmea2 reads a missing hemisphere as 0 degrees: such a position is no position
        has_position = (bool(s.lat) and bool(s.lon) and quality != 0
                        and s.lat_dir in ("N", "S") and s.lon_dir in ("E", "W"))
        altitude = _float(s.altitude)
        separation = _float(s.geo_sep)
        satellites = int(s.num_sats) if str(s.num_sats).isdigit() else None
        seconds = _seconds(s.timestamp)
        self._sid = (self._sid + 1) % 253  # one SID a fix epoch: its 129026 / 127250 share it
        position = n2k.GnssPosition(
            sid=self._sid,
            days_since_1970=self._days(seconds),
            seconds_since_midnight=seconds,
            latitude_deg=s.latitude if has_position else None,
            longitude_deg=s.longitude if has_position else None,
            altitude_m=(altitude + (separation or 0.0)
                        if has_position and altitude is not None else None),
            gnss_type=GNSS_TYPE_OF_TALKER.get(s.talker, 0),
            method=method if has_position else n2k.GnssMethod.NO_GNSS,
            satellites=0xFF if satellites is None else min(satellites, 0xFC),
            hdop=_float(s.horizontal_dil) if has_position else None,
            geoidal_separation_m=separation,
        )
        frames = []
        if has_position:
            self.counters.fixes += 1
            frames.append(self.codec.encode("PositionRapid", {"Latitude": s.latitude,
                                                              "Longitude": s.longitude},
                                            source=j1939.NULL_ADDRESS))
        else:
            self.counters.no_fix += 1
        frames += n2k.encode_fast_packet(n2k.PGN_GNSS_POSITION_DATA,
                                         n2k.encode_gnss_position(position),
                                         source=j1939.NULL_ADDRESS, sequence=self._sequence)
        self._sequence = (self._sequence + 1) & 7
        return frames

    def _days(self, seconds: float | None) -> int | None:
        """Days since 1970 of a fix at ``seconds`` after midnight (None: no RMC date yet).

        The last RMC's date, one day on when the fix is more than 12 h before that RMC's
        time: it came after midnight.
        """
        if self._date is None:
            return None
        days = (self._date - dt.date(1970, 1, 1)).days
        if seconds is not None and seconds < self._date_seconds - 43200.0:
            days += 1
        return days

    def _course(self, course_deg: float | None, knots: float | None) -> list[can.Message]:
        if course_deg is None and knots is None:
            return []
        if knots is not None and knots < 0:
            knots = None  # a receiver's glitch: no speed rather than a wrapped one
        self.counters.courses += 1
        # beyond 655.32 m/s: the error marker 0xFFFE; none: not available 0xFFFF
        sog = 0xFFFF if knots is None else min(round(knots * KNOTS_TO_MPS / 0.01), 0xFFFE)
        signals = {
            "CogSogSID": self._sid,
            "CogReference": 0 if course_deg is not None else 3,
            "CourseOverGround": 0xFFFF if course_deg is None else _angle_raw(course_deg),
            "SpeedOverGround": sog,
        }
        return [self._encode_raw("COGSOGRapid", signals)]

    def _encode_raw(self, name: str, signals: dict[str, int]) -> can.Message:
        # raw values: "not available" lies outside the signals' physical ranges
        return self.codec.encode(name, signals, source=j1939.NULL_ADDRESS, scaling=False,
                                 strict=False)



class BridgeError(FieldgridError):
    """The bridge cannot run: the port does not open, no address on the bus."""


class SerialLike(Protocol):
    """What :func:`run_bridge` reads: pyserial's ``read`` with a timeout and ``in_waiting``."""

    @property
    def in_waiting(self) -> int:
        """Bytes received and not read yet."""
        ...

    def read(self, size: int = 1) -> bytes:
        """Up to ``size`` bytes; fewer (none) when the timeout passed."""
        ...


def run_bridge(
    node: GatewayNode,
    port: SerialLike,
    *,
    port_name: str = "the GNSS port",
    duration_s: float | None = None,
    clock: Callable[[], float] = time.monotonic,
    stop: threading.Event | None = None,
) -> BridgeCounters:
    """Read ``port``, send what it says through ``node``, until ``duration_s``, Ctrl-C or ``stop``.

    Frames are sent only while the node holds its address (not while it claims one: J1939-81),
    from the address it holds when they are sent (under the node's lock, which its receive
    thread moves the address under). Returns the counters.

    Raises:
        BridgeError: no address within 2 s; the port failed (unplugged), with the counts so far.
        can.CanError: the bus failed (the node's failure).
    """
    if not node.wait_claimed(2.0):
        problem = node.core.problem
        raise BridgeError("could not claim an address on the bus" + (f": {problem}" if problem
                                                                     else ""))
    bridge = GnssBridge(node.core.codec)
    splitter = LineSplitter(bridge.counters)
    start = clock()
    with contextlib.suppress(KeyboardInterrupt):  # Ctrl-C: a normal end, counters kept
        while not (stop is not None and stop.is_set()):
            if duration_s is not None and clock() - start >= duration_s:
                break
            node.raise_failure()
            try:
                # what has come, else wait for one byte: a fix goes out as soon as its line
                # ends (a read of a fixed size waits out the timeout: 100 ms, 0.4 m at 4 m/s)
                data = port.read(max(1, port.in_waiting))
            except OSError as exc:  # pyserial's SerialException: the receiver unplugged
                raise BridgeError(f"{port_name}: the GNSS port failed ({exc}); "
                                  f"{bridge.counters.line()}") from exc
            for line in splitter.feed(data):
                frames = bridge.feed_line(line)
                with node.lock:
                    if not node.core.claimed:
                        continue  # claiming, or the address lost: nothing sent
                    source = node.core.address
                    assert source is not None  # a claimed node holds one
                    for frame in frames:
                        frame.arbitration_id = (frame.arbitration_id & ~0xFF) | source
                        node.send(frame)
    return bridge.counters
