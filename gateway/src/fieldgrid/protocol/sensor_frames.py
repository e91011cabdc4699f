"""LiDAR scan frames on the sensor bus (CAN FD), encode and decode; see ``docs/sensor-frames.md``.

One scan of B beams travels as ``ceil(B / 19)`` frames. Every frame is self-describing:

* 29-bit id, J1939 style: priority 6, PGN 0xFF20 (Proprietary B, group extension 0x20),
  source = the LiDAR's address (:data:`DEFAULT_LIDAR_ADDRESS` 0x30);
* CAN FD with bit-rate switch, exactly 64 data bytes;
* byte 0 frame type 0x4C (``'L'``, LiDAR scan, version 1), byte 1 scan sequence number (uint8,
  wraps 255 -> 0, the same in every frame of a scan), bytes 2-3 first beam index (uint16 LE),
  byte 4 beam count n (1..19), byte 5 flags (bit 0: last frame of the scan), then n x
  (range mm uint16 LE, class byte), then 0xFF padding.

Range values: 0..65000 mm valid, :data:`RANGE_NO_RETURN` 0xFFFF (no return / beyond range),
:data:`RANGE_ERROR` 0xFFFE (measurement error); 65001..65533 are reserved (the decoder keeps
them, :attr:`Beam.status` says ``"reserved"``; the daemon treats them as no information).
Class byte: 0 = none sent, 1 ground, 2 crop, 3 obstacle (other values decode, status-free).

The encoder is strict (it raises :class:`ValueError` on anything outside the layout). The
decoder raises :class:`SensorFrameError` for a malformed frame (wrong id, length, type, beam
count, or beams beyond uint16 indexing) and ignores padding and reserved flag bits.
:class:`ScanAssembler` places the beams of received frames by sequence number and first beam
index, so a lost frame loses only its own beams. All functions are pure.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Literal

import can

from fieldgrid.errors import FieldgridError, InvalidValueError
from fieldgrid.protocol import j1939

PGN_LIDAR_SCAN = 0xFF20
PRIORITY_LIDAR_SCAN = 6
DEFAULT_LIDAR_ADDRESS = 0x30
FRAME_TYPE_LIDAR_SCAN = 0x4C
"""``'L'``: LiDAR scan, layout version 1 (a new layout gets a new type byte)."""
FRAME_LENGTH = 64
HEADER_LENGTH = 6
BEAM_BYTES = 3
MAX_BEAMS_PER_FRAME = 19
FLAG_LAST = 0x01
PADDING = 0xFF
MAX_BEAM_INDEX = 0xFFFF

RANGE_MAX_VALID_MM = 65000
RANGE_ERROR = 0xFFFE
RANGE_NO_RETURN = 0xFFFF

CLASS_NONE = 0
CLASS_GROUND = 1
CLASS_CROP = 2
CLASS_OBSTACLE = 3
CLASS_NAMES = {CLASS_NONE: "none", CLASS_GROUND: "ground", CLASS_CROP: "crop",
               CLASS_OBSTACLE: "obstacle"}  # fmt: skip

BeamStatus = Literal["valid", "no_return", "error", "reserved"]


class SensorFrameError(FieldgridError, ValueError):
    """A received frame is not a well-formed LiDAR scan frame."""


@dataclass(frozen=True, slots=True)
class Beam:
    """One beam as sent: raw range (mm or a special value) and class byte."""

    range_mm: int = RANGE_NO_RETURN
    cls: int = CLASS_NONE

    @property
    def status(self) -> BeamStatus:
        """What the range value means."""
        if self.range_mm <= RANGE_MAX_VALID_MM:
            return "valid"
        if self.range_mm == RANGE_NO_RETURN:
            return "no_return"
        if self.range_mm == RANGE_ERROR:
            return "error"
        return "reserved"

    @property
    def range_m(self) -> float | None:
        """Range in metres for a valid beam, else None."""
        return self.range_mm / 1000.0 if self.range_mm <= RANGE_MAX_VALID_MM else None

    def check(self) -> None:
        """Raise ValueError unless this beam may be sent (range valid or special, class 0..3)."""
        if not (
            0 <= self.range_mm <= RANGE_MAX_VALID_MM
            or self.range_mm in (RANGE_ERROR, RANGE_NO_RETURN)
        ):
            raise InvalidValueError(f"range {self.range_mm} mm is not sendable")
        if not CLASS_NONE <= self.cls <= CLASS_OBSTACLE:
            raise InvalidValueError(f"class {self.cls} is not one of 0..3")


def range_to_mm(range_m: float | None) -> int:
    """Encode a range in metres: None, NaN, inf or beyond 65 m -> 0xFFFF; negative -> 0."""
    if range_m is None or math.isnan(range_m):
        return RANGE_NO_RETURN
    mm = round(range_m * 1000.0) if math.isfinite(range_m) else RANGE_NO_RETURN
    if mm > RANGE_MAX_VALID_MM:
        return RANGE_NO_RETURN
    return max(mm, 0)


@dataclass(frozen=True, slots=True)
class ScanFrame:
    """The content of one frame: beams ``first_beam .. first_beam + len(beams) - 1``."""

    seq: int
    first_beam: int
    beams: tuple[Beam, ...]
    last: bool = False
    source: int = DEFAULT_LIDAR_ADDRESS


def lidar_arbitration_id(source: int = DEFAULT_LIDAR_ADDRESS) -> int:
    """29-bit id of a scan frame from ``source`` (0x18FF2030 for 0x30)."""
    return j1939.pack_id(PRIORITY_LIDAR_SCAN, PGN_LIDAR_SCAN, source)


def encode_frame(frame: ScanFrame) -> can.Message:
    """Build the CAN FD message for ``frame``.

    Raises:
        ValueError: seq not 0..255, source not 0..255, 0 or more than 19 beams, beams beyond
            index 65535, or a beam that :meth:`Beam.check` rejects.
    """
    n = len(frame.beams)
    if not 0 <= frame.seq <= 0xFF:
        raise InvalidValueError(f"sequence number {frame.seq} is not a uint8")
    if not 1 <= n <= MAX_BEAMS_PER_FRAME:
        raise InvalidValueError(f"a frame carries 1..{MAX_BEAMS_PER_FRAME} beams, got {n}")
    if frame.first_beam < 0 or frame.first_beam + n - 1 > MAX_BEAM_INDEX:
        raise InvalidValueError(
            f"beams {frame.first_beam}..{frame.first_beam + n - 1} beyond uint16"
        )
    data = bytearray(
        (
            FRAME_TYPE_LIDAR_SCAN,
            frame.seq,
            frame.first_beam & 0xFF,
            frame.first_beam >> 8,
            n,
            FLAG_LAST if frame.last else 0,
        )
    )
    for beam in frame.beams:
        beam.check()
        data += bytes((beam.range_mm & 0xFF, beam.range_mm >> 8, beam.cls))
    data += bytes((PADDING,)) * (FRAME_LENGTH - len(data))
    return can.Message(
        arbitration_id=lidar_arbitration_id(frame.source),
        is_extended_id=True,
        is_fd=True,
        bitrate_switch=True,
        data=data,
    )


def is_scan_frame(msg: can.Message) -> bool:
    """True when ``msg`` has a scan frame's identifier (extended, PGN 0xFF20, any source)."""
    if not msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame:
        return False
    return j1939.unpack_id(msg.arbitration_id & 0x1FFFFFFF).pgn == PGN_LIDAR_SCAN


def decode_frame(msg: can.Message) -> ScanFrame:
    """Decode one scan frame (padding and reserved flag bits are ignored).

    Raises:
        SensorFrameError: not a scan frame id, not 64 bytes, wrong type byte, beam count not
            1..19, or beams beyond index 65535.
    """
    if not is_scan_frame(msg):
        raise SensorFrameError(f"id 0x{msg.arbitration_id:08X} is not a LiDAR scan frame")
    data = bytes(msg.data)
    if len(data) != FRAME_LENGTH:
        raise SensorFrameError(f"scan frame has {len(data)} bytes, expected {FRAME_LENGTH}")
    if data[0] != FRAME_TYPE_LIDAR_SCAN:
        raise SensorFrameError(f"frame type 0x{data[0]:02X} is not 0x4C")
    n = data[4]
    if not 1 <= n <= MAX_BEAMS_PER_FRAME:
        raise SensorFrameError(f"beam count {n} not in 1..{MAX_BEAMS_PER_FRAME}")
    first = data[2] | data[3] << 8
    if first + n - 1 > MAX_BEAM_INDEX:
        raise SensorFrameError(f"beams {first}..{first + n - 1} beyond uint16")
    beams = tuple(
        Beam(data[i] | data[i + 1] << 8, data[i + 2])
        for i in range(HEADER_LENGTH, HEADER_LENGTH + BEAM_BYTES * n, BEAM_BYTES)
    )
    return ScanFrame(
        seq=data[1],
        first_beam=first,
        beams=beams,
        last=bool(data[5] & FLAG_LAST),
        source=msg.arbitration_id & 0xFF,
    )


def split_scan(
    seq: int, beams: Sequence[Beam], *, source: int = DEFAULT_LIDAR_ADDRESS, first_beam: int = 0
) -> list[ScanFrame]:
    """Cut a scan into frames of 19 beams (the last one shorter), the last flagged.

    Raises:
        ValueError: no beams.
    """
    if not beams:
        raise InvalidValueError("a scan needs at least one beam")
    frames = []
    for start in range(0, len(beams), MAX_BEAMS_PER_FRAME):
        chunk = tuple(beams[start : start + MAX_BEAMS_PER_FRAME])
        frames.append(
            ScanFrame(
                seq=seq,
                first_beam=first_beam + start,
                beams=chunk,
                last=start + MAX_BEAMS_PER_FRAME >= len(beams),
                source=source,
            )
        )
    return frames


def encode_scan(
    seq: int, beams: Sequence[Beam], *, source: int = DEFAULT_LIDAR_ADDRESS, first_beam: int = 0
) -> list[can.Message]:
    """Encode one scan as its frames (541 beams -> 29 frames). Raises as :func:`encode_frame`."""
    return [
        encode_frame(frame)
        for frame in split_scan(seq % 256, beams, source=source, first_beam=first_beam)
    ]


@dataclass(slots=True)
class AssembledScan:
    """A scan put together from its frames; ``beams[i]`` is None where a frame was lost."""

    source: int
    seq: int
    beams: list[Beam | None]
    frames: int = 0
    last_seen: bool = False
    """True when the frame flagged *last* arrived."""

    @property
    def complete(self) -> bool:
        """Every beam arrived."""
        return all(beam is not None for beam in self.beams)

    @property
    def missing(self) -> int:
        """Number of beams lost."""
        return sum(beam is None for beam in self.beams)


@dataclass(slots=True)
class ScanAssembler:
    """Reassemble scans from frames, by sequence number and first beam index.

    A scan is emitted at its last frame, or when a frame of another sequence number arrives
    from the same source (then with its lost beams as None). Beams beyond ``beam_count`` are
    dropped and counted. Memory is one scan per source.
    """

    beam_count: int
    _open: dict[int, AssembledScan] = field(default_factory=dict)
    malformed: int = 0
    """Frames that failed to decode."""
    beams_out_of_range: int = 0

    def feed(self, msg: can.Message) -> list[AssembledScan]:
        """Take one message (others than scan frames are ignored); return finished scans."""
        if not is_scan_frame(msg):
            return []
        try:
            frame = decode_frame(msg)
        except SensorFrameError:
            self.malformed += 1
            return []
        return self.feed_frame(frame)

    def feed_frame(self, frame: ScanFrame) -> list[AssembledScan]:
        """Take one decoded frame; return the scans it finishes (0, 1 or 2)."""
        out: list[AssembledScan] = []
        scan = self._open.get(frame.source)
        if scan is not None and scan.seq != frame.seq:
            out.append(self._open.pop(frame.source))
            scan = None
        if scan is None:
            scan = AssembledScan(frame.source, frame.seq, [None] * self.beam_count)
            self._open[frame.source] = scan
        scan.frames += 1
        for offset, beam in enumerate(frame.beams):
            index = frame.first_beam + offset
            if index < self.beam_count:
                scan.beams[index] = beam
            else:
                self.beams_out_of_range += 1
        if frame.last:
            scan.last_seen = True
            out.append(self._open.pop(frame.source))
        return out

    def flush(self) -> list[AssembledScan]:
        """Emit every scan still open (e.g. at the end of a recording)."""
        out = list(self._open.values())
        self._open.clear()
        return out


def assemble(messages: Iterable[can.Message], beam_count: int) -> Iterator[AssembledScan]:
    """All scans in ``messages`` (including an unfinished last one)."""
    assembler = ScanAssembler(beam_count)
    for msg in messages:
        yield from assembler.feed(msg)
    yield from assembler.flush()
