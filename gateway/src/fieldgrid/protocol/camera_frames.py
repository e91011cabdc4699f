"""Camera and ultrasonic frames on the sensor bus; see ``docs/sensor-frames.md``.

Mirrors ``firmware/proto/camera_frames.h`` byte for byte (``hil_tests/
test_camera_frames_agreement.py`` encodes on each side and decodes on the other):

* **Label image** (PGN 0xFF21, CAN FD 64 bytes): a segmentation label image of at most
  160 x 120 class ids, run-length coded in raster order. Every frame names its image
  (sequence, width, height) and where its first run starts (row, column), so a lost frame
  loses only the rows it touches; short rows share a frame, a long row continues in the next.
* **Detection list** (PGN 0xFF22, CAN FD 64 bytes): up to 32 bounding boxes, 5 a frame, each
  frame with the list's sequence, detection count and its first index, so a lost frame loses
  only its own detections.
* **Ultrasonic reading** (PGN 0xFF23, 8 bytes, classic or FD): sensor index, sequence, status
  (echo / no echo / fault) and range.

Encoders are strict (:class:`ValueError` on anything outside the layout); decoders raise
:class:`CameraFrameError` for a malformed frame (length, type, reserved values, padding other
than 0xFF, runs overflowing the width). The assemblers keep one item in progress per source,
count what they drop and never let a malformed frame touch an image. All encoders and
decoders are pure.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from enum import IntEnum

import can

from fieldgrid.errors import FieldgridError, InvalidValueError
from fieldgrid.protocol import j1939

FRAME_LENGTH_FD = 64
FRAME_LENGTH_CLASSIC = 8
PADDING = 0xFF
FLAG_LAST = 0x01

PGN_LABEL_IMAGE = 0xFF21
PRIORITY_LABEL_IMAGE = 6
FRAME_TYPE_LABEL_IMAGE = 0x53
"""``'S'``: segmentation label image, layout version 1."""
DEFAULT_CAMERA_ADDRESS = 0x31
MAX_LABEL_WIDTH = 160
MAX_LABEL_HEIGHT = 120
LABEL_BACKGROUND = 0
LABEL_MISSING = 0xFF
"""Reserved on the wire; the class of pixels whose row was not received."""
RUNS_PER_FRAME = 28
LABEL_HEADER_LENGTH = 8

PGN_DETECTIONS = 0xFF22
PRIORITY_DETECTIONS = 5
FRAME_TYPE_DETECTIONS = 0x44
"""``'D'``: detection list, layout version 1."""
MAX_DETECTIONS = 32
DETECTIONS_PER_FRAME = 5
DETECTION_HEADER_LENGTH = 4
DETECTION_SLOT_LENGTH = 12
DISTANCE_NOT_AVAILABLE = 0xFFFF
DISTANCE_MAX_VALID_MM = 65000
CLASS_RESERVED = 0xFF
BOX_MAX_EIGHTHS = 0xFFFF

PGN_ULTRASONIC = 0xFF23
PRIORITY_ULTRASONIC = 5
FRAME_TYPE_ULTRASONIC = 0x55
"""``'U'``: ultrasonic reading, layout version 1."""
DEFAULT_ULTRASONIC_ADDRESS = 0x32
MAX_ULTRASONIC_SENSORS = 32
ULTRASONIC_NO_RANGE = 0xFFFF
ULTRASONIC_MAX_VALID_MM = 65000


class CameraFrameError(FieldgridError, ValueError):
    """A received frame is not a well-formed camera / ultrasonic frame."""


class UltrasonicStatus(IntEnum):
    """Byte 3 of an ultrasonic frame."""

    ECHO = 0
    NO_ECHO = 1
    """Nothing within the sensor's range (information: free up to the range)."""
    FAULT = 2
    """No information."""


def _round(x: float) -> int:
    """Round half away from zero for x >= 0, exactly like C++ ``std::round``."""
    q = math.floor(x)
    return q + 1 if x - q >= 0.5 else q


def _fd_message(priority: int, pgn: int, source: int, data: bytearray) -> can.Message:
    data += bytes((PADDING,)) * (FRAME_LENGTH_FD - len(data))
    return can.Message(arbitration_id=j1939.pack_id(priority, pgn, source), is_extended_id=True,
                       is_fd=True, bitrate_switch=True, data=data)


def _has_pgn(msg: can.Message, pgn: int) -> bool:
    if not msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame:
        return False
    return j1939.unpack_id(msg.arbitration_id & 0x1FFFFFFF).pgn == pgn


def _payload(msg: can.Message, pgn: int, length: int, frame_type: int, what: str) -> bytes:
    if not _has_pgn(msg, pgn):
        raise CameraFrameError(f"id 0x{msg.arbitration_id:08X} is not a {what} frame")
    data = bytes(msg.data)
    if len(data) != length:
        raise CameraFrameError(f"{what} frame has {len(data)} bytes, expected {length}")
    if data[0] != frame_type:
        raise CameraFrameError(f"frame type 0x{data[0]:02X} is not 0x{frame_type:02X}")
    return data


def _check_padding(data: bytes, start: int) -> None:
    if any(b != PADDING for b in data[start:]):
        raise CameraFrameError(f"padding from byte {start} is not all 0xFF")


# ---- label image ---------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class LabelRun:
    """``length`` pixels of class ``cls`` (0..254) along a row."""

    cls: int
    length: int


@dataclass(frozen=True, slots=True)
class LabelFrame:
    """Runs in raster order from (``row``, ``column``) of image ``seq`` (width x height)."""

    seq: int
    width: int
    height: int
    row: int
    column: int
    runs: tuple[LabelRun, ...]
    last: bool = False
    source: int = DEFAULT_CAMERA_ADDRESS

    def problem(self) -> str | None:
        """Why this frame is outside the layout, or None (values are not range-checked)."""
        if not (1 <= self.width <= MAX_LABEL_WIDTH and 1 <= self.height <= MAX_LABEL_HEIGHT):
            return f"image {self.width} x {self.height} not within 1..160 x 1..120"
        if not (0 <= self.row < self.height and 0 <= self.column < self.width):
            return f"start ({self.row}, {self.column}) outside the image"
        if not 1 <= len(self.runs) <= RUNS_PER_FRAME:
            return f"a frame carries 1..{RUNS_PER_FRAME} runs, got {len(self.runs)}"
        return self._runs_problem()

    def _runs_problem(self) -> str | None:
        row, column = self.row, self.column
        for run in self.runs:
            if not 0 <= run.cls < LABEL_MISSING:
                return f"class {run.cls} is not 0..254"
            if row >= self.height:
                return "runs past the last row"
            if run.length < 1 or column + run.length > self.width:
                return f"run of {run.length} at column {column} overflows width {self.width}"
            column += run.length
            if column == self.width:
                row, column = row + 1, 0
        return None


def label_arbitration_id(source: int = DEFAULT_CAMERA_ADDRESS) -> int:
    """29-bit id of a label image frame from ``source`` (0x18FF2131 for 0x31)."""
    return j1939.pack_id(PRIORITY_LABEL_IMAGE, PGN_LABEL_IMAGE, source)


def encode_label_frame(frame: LabelFrame) -> can.Message:
    """Build the CAN FD message for ``frame``.

    Raises:
        ValueError: sequence or source not a uint8, or :meth:`LabelFrame.problem` finds one.
    """
    if not 0 <= frame.seq <= 0xFF:
        raise InvalidValueError(f"sequence number {frame.seq} is not a uint8")
    if (problem := frame.problem()) is not None:
        raise InvalidValueError(problem)
    data = bytearray((FRAME_TYPE_LABEL_IMAGE, frame.seq, frame.width, frame.height, frame.row,
                      frame.column, len(frame.runs), FLAG_LAST if frame.last else 0))
    for run in frame.runs:
        data += bytes((run.cls, run.length))
    return _fd_message(PRIORITY_LABEL_IMAGE, PGN_LABEL_IMAGE, frame.source, data)


def is_label_frame(msg: can.Message) -> bool:
    """True when ``msg`` has a label image frame's identifier (PGN 0xFF21, any source)."""
    return _has_pgn(msg, PGN_LABEL_IMAGE)


def decode_label_frame(msg: can.Message) -> LabelFrame:
    """Decode one label image frame.

    Raises:
        CameraFrameError: not a label frame id, not 64 bytes, wrong type, reserved flag bits,
            or :meth:`LabelFrame.problem` (size, start, run count, class 0xFF, runs overflowing
            the width or the last row), or padding other than 0xFF.
    """
    data = _payload(msg, PGN_LABEL_IMAGE, FRAME_LENGTH_FD, FRAME_TYPE_LABEL_IMAGE, "label image")
    if data[7] & ~FLAG_LAST:
        raise CameraFrameError(f"reserved flag bits in 0x{data[7]:02X}")
    n = data[6]
    if not 1 <= n <= RUNS_PER_FRAME:
        raise CameraFrameError(f"run count {n} not in 1..{RUNS_PER_FRAME}")
    end = LABEL_HEADER_LENGTH + 2 * n
    runs = tuple(LabelRun(data[i], data[i + 1]) for i in range(LABEL_HEADER_LENGTH, end, 2))
    frame = LabelFrame(seq=data[1], width=data[2], height=data[3], row=data[4], column=data[5],
                       runs=runs, last=bool(data[7] & FLAG_LAST),
                       source=msg.arbitration_id & 0xFF)
    if (problem := frame.problem()) is not None:
        raise CameraFrameError(problem)
    _check_padding(data, end)
    return frame


def row_runs(row: Sequence[int]) -> list[LabelRun]:
    """Run-length code of one row (maximal runs)."""
    runs: list[LabelRun] = []
    for cls in row:
        if runs and runs[-1].cls == cls:
            runs[-1] = LabelRun(cls, runs[-1].length + 1)
        else:
            runs.append(LabelRun(cls, 1))
    return runs


def encode_label_image(seq: int, rows: Sequence[Sequence[int]],
                       source: int = DEFAULT_CAMERA_ADDRESS) -> list[can.Message]:
    """The frames of one image, ``rows[v][u]`` = class of pixel (u, v).

    Greedy, as the firmware's ``LabelImageEncoder``: 28 runs a frame in raster order, runs
    split at row ends, the frame holding the final run flagged last.

    Raises:
        ValueError: 0 or more than 120 rows, rows of unequal length or not 1..160 wide, a class
            outside 0..254, or ``seq`` / ``source`` not a uint8.
    """
    height = len(rows)
    width = len(rows[0]) if rows else 0
    if not (1 <= height <= MAX_LABEL_HEIGHT and 1 <= width <= MAX_LABEL_WIDTH):
        raise InvalidValueError(f"image {width} x {height} not within 1..160 x 1..120")
    if any(len(r) != width for r in rows):
        raise InvalidValueError("rows of unequal length")
    placed: list[tuple[int, int, LabelRun]] = []
    for v, r in enumerate(rows):
        column = 0
        for run in row_runs(r):
            placed.append((v, column, run))
            column += run.length
    frames = []
    for k in range(0, len(placed), RUNS_PER_FRAME):
        chunk = placed[k:k + RUNS_PER_FRAME]
        frames.append(encode_label_frame(LabelFrame(
            seq=seq, width=width, height=height, row=chunk[0][0], column=chunk[0][1],
            runs=tuple(run for _, _, run in chunk), last=k + RUNS_PER_FRAME >= len(placed),
            source=source)))
    return frames


@dataclass(slots=True)
class LabelImage:
    """An assembled image: ``rows[v]`` holds the row's class ids, or None if not received."""

    source: int
    seq: int
    width: int
    height: int
    rows: list[tuple[int, ...] | None]
    stamp: float = 0.0
    """Receive time of the image's first frame (the message timestamp)."""

    @property
    def complete(self) -> bool:
        """Every row arrived."""
        return all(r is not None for r in self.rows)

    @property
    def missing_rows(self) -> list[int]:
        """Indices of the rows not received."""
        return [v for v, r in enumerate(self.rows) if r is None]

    def pixel(self, u: int, v: int) -> int:
        """Class of pixel (u, v), :data:`LABEL_MISSING` when its row was lost."""
        row = self.rows[v]
        return LABEL_MISSING if row is None else row[u]


@dataclass(slots=True)
class _ImageInProgress:
    seq: int
    width: int
    height: int
    stamp: float
    next_column: list[int]
    pixels: list[bytearray]
    rows_done: int = 0


@dataclass(slots=True)
class LabelImageAssembler:
    """Reassemble label images, as the firmware's ``LabelImageAssembler`` (one per source).

    Runs are placed by (row, column); a row is received when its pieces arrived contiguously
    from column 0 to the width. An image is emitted at its last frame, when all its rows are
    received, or when a frame of another sequence arrives from the same source. A late frame
    of the image just emitted is dropped (out of order); a frame whose size differs from its
    image's is malformed.
    """

    _open: dict[int, _ImageInProgress] = field(default_factory=dict)
    _last_emitted: dict[int, int] = field(default_factory=dict)
    frames: int = 0
    malformed: int = 0
    out_of_order: int = 0
    images: int = 0
    images_incomplete: int = 0
    lost_rows: int = 0

    def feed(self, msg: can.Message) -> list[LabelImage]:
        """Take one message (other PGNs are ignored); return the images it finishes."""
        if not is_label_frame(msg):
            return []
        try:
            frame = decode_label_frame(msg)
        except CameraFrameError:
            self.frames += 1
            self.malformed += 1
            return []
        return self.feed_frame(frame, msg.timestamp)

    def feed_frame(self, frame: LabelFrame, stamp: float = 0.0) -> list[LabelImage]:
        """Take one decoded frame received at ``stamp``; return the images it finishes (0..2)."""
        self.frames += 1
        if frame.problem() is not None:
            self.malformed += 1
            return []
        out: list[LabelImage] = []
        image = self._open.get(frame.source)
        if image is not None and image.seq != frame.seq:
            out.append(self._emit(frame.source))
            image = None
        if image is not None and (image.width, image.height) != (frame.width, frame.height):
            self.malformed += 1
            return out
        if image is None:
            if self._last_emitted.get(frame.source) == frame.seq:
                self.out_of_order += 1
                return out
            image = _ImageInProgress(frame.seq, frame.width, frame.height, stamp,
                                     [0] * frame.height,
                                     [bytearray(frame.width) for _ in range(frame.height)])
            self._open[frame.source] = image
        if not self._place(image, frame):
            self.out_of_order += 1
        if frame.last or image.rows_done == image.height:
            out.append(self._emit(frame.source))
        return out

    @staticmethod
    def _place(image: _ImageInProgress, frame: LabelFrame) -> bool:
        """Write the runs that continue their rows; False if any did not."""
        in_order = True
        row, column = frame.row, frame.column
        for run in frame.runs:
            if image.next_column[row] == column:
                image.pixels[row][column:column + run.length] = bytes((run.cls,)) * run.length
                image.next_column[row] += run.length
                if image.next_column[row] == image.width:
                    image.rows_done += 1
            else:
                in_order = False
            column += run.length
            if column == image.width:
                row, column = row + 1, 0
        return in_order

    def _emit(self, source: int) -> LabelImage:
        image = self._open.pop(source)
        rows: list[tuple[int, ...] | None] = [
            tuple(image.pixels[v]) if image.next_column[v] == image.width else None
            for v in range(image.height)
        ]
        lost = sum(r is None for r in rows)
        self.images += 1
        if lost:
            self.images_incomplete += 1
            self.lost_rows += lost
        self._last_emitted[source] = image.seq
        return LabelImage(source, image.seq, image.width, image.height, rows, image.stamp)

    def flush(self) -> list[LabelImage]:
        """Emit every image still in progress (e.g. at the end of a recording)."""
        return [self._emit(source) for source in list(self._open)]


# ---- detection list ------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Detection:
    """One bounding box as sent: confidence in 1/255, corners in 1/8 px, distance in mm.

    ``box`` is (u_min, v_min, u_max, v_max), u right, v down; ``distance_mm`` None when the
    sensor gives none.
    """

    cls: int
    confidence_255: int
    box: tuple[int, int, int, int]
    distance_mm: int | None = None

    @classmethod
    def from_values(cls, class_id: int, confidence: float,
                    box_px: tuple[float, float, float, float],
                    distance_m: float | None = None) -> Detection:
        """Round to the wire's resolution, as the firmware's ``to_raw``.

        Confidence is clamped to 0..1, the corners (u_min, v_min, u_max, v_max) to
        0..8191.875 px and ordered; a distance that is None, not finite, negative or beyond
        65 m is not available.
        """
        c = min(confidence, 1.0) if confidence > 0.0 else 0.0
        u0, u1 = _eighths(box_px[0]), _eighths(box_px[2])
        v0, v1 = _eighths(box_px[1]), _eighths(box_px[3])
        mm: int | None = None
        if distance_m is not None and math.isfinite(distance_m) and distance_m >= 0.0:
            mm = _round(distance_m * 1000.0)
            if mm > DISTANCE_MAX_VALID_MM:
                mm = None
        return cls(class_id, _round(c * 255.0), (min(u0, u1), min(v0, v1), max(u0, u1),
                                                  max(v0, v1)), mm)

    @property
    def confidence(self) -> float:
        """0..1."""
        return self.confidence_255 / 255.0

    @property
    def box_px(self) -> tuple[float, float, float, float]:
        """(u_min, v_min, u_max, v_max) in pixels."""
        u0, v0, u1, v1 = self.box
        return (u0 / 8.0, v0 / 8.0, u1 / 8.0, v1 / 8.0)

    @property
    def distance_m(self) -> float | None:
        """Distance in metres, None when not available."""
        return None if self.distance_mm is None else self.distance_mm / 1000.0

    def problem(self) -> str | None:
        """Why this detection cannot be sent, or None."""
        u0, v0, u1, v1 = self.box
        if not 0 <= self.cls < CLASS_RESERVED:
            return f"class {self.cls} is not 0..254"
        if not 0 <= self.confidence_255 <= 0xFF:
            return f"confidence {self.confidence_255} is not a uint8"
        if not all(0 <= x <= BOX_MAX_EIGHTHS for x in self.box):
            return f"box {self.box} not within uint16 eighths of a pixel"
        if u0 > u1 or v0 > v1:
            return f"box {self.box} has min > max"
        if self.distance_mm is not None and not 0 <= self.distance_mm <= DISTANCE_MAX_VALID_MM:
            return f"distance {self.distance_mm} mm not within 0..65000"
        return None


def _eighths(px: float) -> int:
    if not px > 0.0:  # also NaN
        return 0
    raw = _round(px * 8.0)
    return min(raw, BOX_MAX_EIGHTHS)


@dataclass(frozen=True, slots=True)
class DetectionFrame:
    """Detections ``first .. first + len(detections) - 1`` of list ``seq`` of ``count``."""

    seq: int
    count: int
    first: int
    detections: tuple[Detection, ...]
    source: int = DEFAULT_CAMERA_ADDRESS


def detections_in_frame(count: int, first: int) -> int:
    """How many detections the frame at ``first`` of a list of ``count`` carries."""
    return min(DETECTIONS_PER_FRAME, count - first) if count > first else 0


def detection_arbitration_id(source: int = DEFAULT_CAMERA_ADDRESS) -> int:
    """29-bit id of a detection frame from ``source`` (0x14FF2231 for 0x31)."""
    return j1939.pack_id(PRIORITY_DETECTIONS, PGN_DETECTIONS, source)


def _detection_frame_problem(frame: DetectionFrame) -> str | None:
    if not 0 <= frame.count <= MAX_DETECTIONS:
        return f"count {frame.count} not within 0..{MAX_DETECTIONS}"
    first_ok = frame.first == 0 if frame.count == 0 else 0 <= frame.first < frame.count
    if not first_ok:
        return f"first index {frame.first} outside a list of {frame.count}"
    if len(frame.detections) != detections_in_frame(frame.count, frame.first):
        return f"{len(frame.detections)} detections where the frame holds " \
               f"{detections_in_frame(frame.count, frame.first)}"
    for d in frame.detections:
        if (problem := d.problem()) is not None:
            return problem
    return None


def encode_detection_frame(frame: DetectionFrame) -> can.Message:
    """Build the CAN FD message for ``frame``.

    Raises:
        ValueError: sequence or source not a uint8, count beyond 32, first index outside the
            list, not exactly min(5, count - first) detections, or a detection that
            :meth:`Detection.problem` rejects.
    """
    if not 0 <= frame.seq <= 0xFF:
        raise InvalidValueError(f"sequence number {frame.seq} is not a uint8")
    if (problem := _detection_frame_problem(frame)) is not None:
        raise InvalidValueError(problem)
    data = bytearray((FRAME_TYPE_DETECTIONS, frame.seq, frame.count, frame.first))
    for d in frame.detections:
        distance = DISTANCE_NOT_AVAILABLE if d.distance_mm is None else d.distance_mm
        data += bytes((d.cls, d.confidence_255))
        for value in (*d.box, distance):
            data += value.to_bytes(2, "little")
    return _fd_message(PRIORITY_DETECTIONS, PGN_DETECTIONS, frame.source, data)


def is_detection_frame(msg: can.Message) -> bool:
    """True when ``msg`` has a detection frame's identifier (PGN 0xFF22, any source)."""
    return _has_pgn(msg, PGN_DETECTIONS)


def decode_detection_frame(msg: can.Message) -> DetectionFrame:
    """Decode one detection frame.

    Raises:
        CameraFrameError: not a detection frame id, not 64 bytes, wrong type, count beyond
            32, first index outside the list, class 0xFF, min corner beyond max, distance
            65001..65534, or unused slots / padding other than 0xFF.
    """
    data = _payload(msg, PGN_DETECTIONS, FRAME_LENGTH_FD, FRAME_TYPE_DETECTIONS, "detection")
    count, first = data[2], data[3]
    n = detections_in_frame(count, first)
    detections = []
    for k in range(n):
        at = DETECTION_HEADER_LENGTH + DETECTION_SLOT_LENGTH * k
        u0, v0, u1, v1, distance = (int.from_bytes(data[i:i + 2], "little")
                                    for i in range(at + 2, at + 12, 2))
        detections.append(Detection(data[at], data[at + 1], (u0, v0, u1, v1),
                                    None if distance == DISTANCE_NOT_AVAILABLE else distance))
    frame = DetectionFrame(data[1], count, first, tuple(detections), msg.arbitration_id & 0xFF)
    if (problem := _detection_frame_problem(frame)) is not None:
        raise CameraFrameError(problem)
    _check_padding(data, DETECTION_HEADER_LENGTH + DETECTION_SLOT_LENGTH * n)
    return frame


def encode_detection_list(seq: int, detections: Sequence[Detection],
                          source: int = DEFAULT_CAMERA_ADDRESS) -> list[can.Message]:
    """The frames of one list: ceil(n / 5) frames, one frame for an empty list.

    Raises:
        ValueError: more than 32 detections, or as :func:`encode_detection_frame`.
    """
    if len(detections) > MAX_DETECTIONS:
        raise InvalidValueError(f"{len(detections)} detections, at most {MAX_DETECTIONS}")
    return [encode_detection_frame(DetectionFrame(
        seq, len(detections), first, tuple(detections[first:first + DETECTIONS_PER_FRAME]),
        source)) for first in range(0, max(len(detections), 1), DETECTIONS_PER_FRAME)]


@dataclass(slots=True)
class DetectionList:
    """An assembled list: the detections received, in list order (``indices`` their places)."""

    source: int
    seq: int
    count: int
    """Detections the sensor sent."""
    detections: list[Detection]
    indices: list[int]
    stamp: float = 0.0

    @property
    def complete(self) -> bool:
        """Every detection arrived."""
        return len(self.detections) == self.count

    @property
    def missing(self) -> int:
        """Detections lost."""
        return self.count - len(self.detections)


@dataclass(slots=True)
class _ListInProgress:
    seq: int
    count: int
    stamp: float
    slots: dict[int, Detection] = field(default_factory=dict)


@dataclass(slots=True)
class DetectionAssembler:
    """Reassemble detection lists, as the firmware's ``DetectionAssembler`` (one per source).

    A list is emitted when all its detections arrived, or when a frame of another sequence
    arrives (with only the detections received). Repeated detections and late frames of the
    list just emitted count as out of order; a count differing within one list as malformed.
    """

    _open: dict[int, _ListInProgress] = field(default_factory=dict)
    _last_emitted: dict[int, int] = field(default_factory=dict)
    frames: int = 0
    malformed: int = 0
    out_of_order: int = 0
    lists: int = 0
    lists_incomplete: int = 0
    detections_lost: int = 0

    def feed(self, msg: can.Message) -> list[DetectionList]:
        """Take one message (other PGNs are ignored); return the lists it finishes."""
        if not is_detection_frame(msg):
            return []
        try:
            frame = decode_detection_frame(msg)
        except CameraFrameError:
            self.frames += 1
            self.malformed += 1
            return []
        return self.feed_frame(frame, msg.timestamp)

    def feed_frame(self, frame: DetectionFrame, stamp: float = 0.0) -> list[DetectionList]:
        """Take one decoded frame received at ``stamp``; return the lists it finishes (0..2)."""
        self.frames += 1
        if _detection_frame_problem(frame) is not None:
            self.malformed += 1
            return []
        out: list[DetectionList] = []
        current = self._open.get(frame.source)
        if current is not None and current.seq != frame.seq:
            out.append(self._emit(frame.source))
            current = None
        if current is not None and current.count != frame.count:
            self.malformed += 1
            return out
        if current is None:
            if self._last_emitted.get(frame.source) == frame.seq:
                self.out_of_order += 1
                return out
            current = _ListInProgress(frame.seq, frame.count, stamp)
            self._open[frame.source] = current
        repeated = False
        for k, d in enumerate(frame.detections):
            if frame.first + k in current.slots:
                repeated = True
            else:
                current.slots[frame.first + k] = d
        if repeated:
            self.out_of_order += 1
        if len(current.slots) == current.count:
            out.append(self._emit(frame.source))
        return out

    def _emit(self, source: int) -> DetectionList:
        current = self._open.pop(source)
        indices = sorted(current.slots)
        lost = current.count - len(indices)
        self.lists += 1
        if lost:
            self.lists_incomplete += 1
            self.detections_lost += lost
        self._last_emitted[source] = current.seq
        return DetectionList(source, current.seq, current.count,
                             [current.slots[i] for i in indices], indices, current.stamp)

    def flush(self) -> list[DetectionList]:
        """Emit every list still in progress."""
        return [self._emit(source) for source in list(self._open)]


# ---- ultrasonic ----------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class UltrasonicFrame:
    """One reading: ``range_mm`` with an echo, None for no echo or a fault."""

    sensor: int
    seq: int
    status: UltrasonicStatus
    range_mm: int | None = None
    source: int = DEFAULT_ULTRASONIC_ADDRESS

    def problem(self) -> str | None:
        """Why this frame is outside the layout, or None."""
        if not 0 <= self.sensor < MAX_ULTRASONIC_SENSORS:
            return f"sensor index {self.sensor} not within 0..{MAX_ULTRASONIC_SENSORS - 1}"
        if self.status == UltrasonicStatus.ECHO:
            if self.range_mm is None or not 0 <= self.range_mm <= ULTRASONIC_MAX_VALID_MM:
                return f"an echo needs a range of 0..65000 mm, got {self.range_mm}"
        elif self.range_mm is not None:
            return f"status {self.status.name} carries no range, got {self.range_mm}"
        return None


def ultrasonic_arbitration_id(source: int = DEFAULT_ULTRASONIC_ADDRESS) -> int:
    """29-bit id of an ultrasonic frame from ``source`` (0x14FF2332 for 0x32)."""
    return j1939.pack_id(PRIORITY_ULTRASONIC, PGN_ULTRASONIC, source)


def encode_ultrasonic_frame(frame: UltrasonicFrame) -> can.Message:
    """A classic 8-byte frame.

    Raises:
        ValueError: sequence or source not a uint8, or :meth:`UltrasonicFrame.problem`.
    """
    if not 0 <= frame.seq <= 0xFF:
        raise InvalidValueError(f"sequence number {frame.seq} is not a uint8")
    if (problem := frame.problem()) is not None:
        raise InvalidValueError(problem)
    raw = ULTRASONIC_NO_RANGE if frame.range_mm is None else frame.range_mm
    data = bytes((FRAME_TYPE_ULTRASONIC, frame.sensor, frame.seq, int(frame.status),
                  raw & 0xFF, raw >> 8, PADDING, PADDING))
    return can.Message(arbitration_id=ultrasonic_arbitration_id(frame.source),
                       is_extended_id=True, data=data)


def is_ultrasonic_frame(msg: can.Message) -> bool:
    """True when ``msg`` has an ultrasonic frame's identifier (PGN 0xFF23, any source)."""
    return _has_pgn(msg, PGN_ULTRASONIC)


def decode_ultrasonic_frame(msg: can.Message) -> UltrasonicFrame:
    """Decode one ultrasonic frame (classic, or FD with 8 bytes).

    Raises:
        CameraFrameError: not an ultrasonic id, not 8 bytes, wrong type, sensor index beyond
            31, status beyond 2, a range that does not fit the status, bytes 6-7 not 0xFF.
    """
    data = _payload(msg, PGN_ULTRASONIC, FRAME_LENGTH_CLASSIC, FRAME_TYPE_ULTRASONIC,
                    "ultrasonic")
    if data[3] > UltrasonicStatus.FAULT:
        raise CameraFrameError(f"status {data[3]} is reserved")
    _check_padding(data, 6)
    raw = data[4] | data[5] << 8
    frame = UltrasonicFrame(data[1], data[2], UltrasonicStatus(data[3]),
                            None if raw == ULTRASONIC_NO_RANGE else raw,
                            msg.arbitration_id & 0xFF)
    if (problem := frame.problem()) is not None:
        raise CameraFrameError(problem)
    return frame


@dataclass(frozen=True, slots=True)
class RangeReading:
    """What an ISM gets: an echo (valid, range) or no echo (not valid: nothing in range)."""

    sensor: int
    valid: bool
    range_m: float
    stamp: float = 0.0


def range_reading(frame: UltrasonicFrame, stamp: float = 0.0) -> RangeReading | None:
    """The reading of ``frame``, None for a fault (no information)."""
    if frame.status == UltrasonicStatus.FAULT:
        return None
    valid = frame.status == UltrasonicStatus.ECHO and frame.range_mm is not None
    return RangeReading(frame.sensor, valid,
                        frame.range_mm / 1000.0 if frame.range_mm is not None else 0.0, stamp)


@dataclass(slots=True)
class UltrasonicReceiver:
    """Readings of the ultrasonic nodes, as the firmware's ``UltrasonicReceiver``.

    Counts faults and readings lost (sequence gaps per sensor index); the same sequence twice
    in a row from one sensor is dropped as repeated.
    """

    _last: dict[int, int] = field(default_factory=dict)
    frames: int = 0
    malformed: int = 0
    readings: int = 0
    no_echo: int = 0
    faults: int = 0
    lost: int = 0
    repeated: int = 0

    def feed(self, msg: can.Message) -> RangeReading | None:
        """Take one message (other PGNs are ignored); the reading it carries, if any."""
        if not is_ultrasonic_frame(msg):
            return None
        try:
            frame = decode_ultrasonic_frame(msg)
        except CameraFrameError:
            self.frames += 1
            self.malformed += 1
            return None
        return self.feed_frame(frame, msg.timestamp)

    def feed_frame(self, frame: UltrasonicFrame, stamp: float = 0.0) -> RangeReading | None:
        """Take one decoded frame; the reading for the ISMs, None for a fault or a repeat."""
        self.frames += 1
        if frame.problem() is not None:
            self.malformed += 1
            return None
        last = self._last.get(frame.sensor)
        if last is not None:
            if frame.seq == last:
                self.repeated += 1
                return None
            self.lost += (frame.seq - last - 1) & 0xFF
        self._last[frame.sensor] = frame.seq
        if frame.status == UltrasonicStatus.FAULT:
            self.faults += 1
            return None
        if frame.status == UltrasonicStatus.NO_ECHO:
            self.no_echo += 1
        self.readings += 1
        return range_reading(frame, stamp)


def assemble_images(messages: Iterable[can.Message]) -> Iterator[LabelImage]:
    """All label images in ``messages`` (including unfinished last ones)."""
    assembler = LabelImageAssembler()
    for msg in messages:
        yield from assembler.feed(msg)
    yield from assembler.flush()
