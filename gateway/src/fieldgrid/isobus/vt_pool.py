"""The ECU's VT object pool, generated from its configuration, and the ``.fgvp`` file around it.

:func:`build_objects` lays out the pool for a data mask of ``mask_size`` pixels: the figures
(processed and overlap area, overlap, speed, sections working, active faults) with labels and
units, the section bar (one rectangle a section, widths in proportion, the look-ahead hints
as a thin row above), the G x G coverage picture with the machine marker at its centre and a
legend, the health text; the two alarm masks, the soft key masks and their keys. The object
IDs of docs/isobus-vt.md's contract table are fixed (:data:`CONTRACT_IDS`); the others are
this module's. :func:`generate` wraps the pool in the header the firmware checks
(:class:`PoolFile`). The same configuration gives the same bytes.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fieldgrid.errors import InvalidValueError
from fieldgrid.isobus.vt_objects import (
    ALARM_MASK,
    DATA_MASK,
    FILL_ATTRIBUTES,
    FONT_SIZES,
    KEY,
    NUMBER_VARIABLE,
    OUTPUT_RECTANGLE,
    SOFT_KEY_MASK,
    STRING_VARIABLE,
    WORKING_SET,
    AlarmMask,
    Child,
    Container,
    DataMask,
    FillAttributes,
    FontAttributes,
    Key,
    LineAttributes,
    NumberVariable,
    ObjectPointer,
    OutputNumber,
    OutputPolygon,
    OutputRectangle,
    OutputString,
    SoftKeyMask,
    StringVariable,
    VtObject,
    VtPoolError,
    WorkingSet,
    decode_pool,
    encode_pool,
    pool_vt_version,
)

MAGIC = b"FGVP"
FILE_VERSION = 1
HEADER_SIZE = 32
HEADER = struct.Struct("<4sHH7sBHBBIII")
MAX_POOL_SIZE = 16383
"""One ETP message of at most 16384 bytes carries the function byte 0x11 and the pool."""
DEFAULT_SECTION_WIDTHS_M = (1.5,) * 8
DEFAULT_PICTURE_CELL_M = 2.0
MIN_MASK_SIZE, MAX_MASK_SIZE = 240, 1024
MIN_SIDE, MAX_SIDE = 4, 24
MAX_SECTIONS = 16

# The contract's IDs (docs/isobus-vt.md, "Object IDs the firmware changes").
WORKING_SET_ID = 0
MAIN_MASK = 1000
POSE_LOST_MASK = 1001
SENSOR_LOST_MASK = 1002
MAIN_SOFT_KEYS = 2000
ALARM_SOFT_KEYS = 2001
NEW_FIELD_KEY = 3000
ACKNOWLEDGE_KEY = 3010
NEW_FIELD_KEY_CODE = 1
ACKNOWLEDGE_KEY_CODE = 2
PROCESSED_M2, OVERLAP_M2, OVERLAP_PERMILLE, SPEED_MM_S, ACTIVE_FAULTS, SECTIONS_WORKING = range(
    5000, 5006)
HEALTH_TEXT = 5100
HEALTH_TEXT_LENGTH = 32
SECTION_RECT = 4100
HINT_RECT = 4200
CELL_RECT = 10000
FILL_UNKNOWN, FILL_SECTION_OFF, FILL_SECTION_WORKING, FILL_OVERLAP, FILL_PROCESSED, \
    FILL_OBSTACLE, FILL_FREE, FILL_HINT_OFF, FILL_HINT_ON, FILL_HINT_NA = range(7000, 7010)
FILL_COLOURS = {FILL_UNKNOWN: 8, FILL_SECTION_OFF: 1, FILL_SECTION_WORKING: 2, FILL_OVERLAP: 13,
                FILL_PROCESSED: 3, FILL_OBSTACLE: 12, FILL_FREE: 7, FILL_HINT_OFF: 14,
                FILL_HINT_ON: 10, FILL_HINT_NA: 8}
"""The fill attributes by class and their colours (the VT's standard palette)."""


def cell_id(i: int, j: int, side: int) -> int:
    """The coverage cell in column ``i`` from the left, row ``j`` from the top."""
    return CELL_RECT + j * side + i


def contract_ids(sections: int, side: int) -> dict[int, int]:
    """Every ID of the contract table for this many sections and picture side: its type."""
    ids = {WORKING_SET_ID: WORKING_SET, MAIN_MASK: DATA_MASK, POSE_LOST_MASK: ALARM_MASK,
           SENSOR_LOST_MASK: ALARM_MASK, MAIN_SOFT_KEYS: SOFT_KEY_MASK,
           ALARM_SOFT_KEYS: SOFT_KEY_MASK, NEW_FIELD_KEY: KEY, ACKNOWLEDGE_KEY: KEY,
           HEALTH_TEXT: STRING_VARIABLE}
    ids.update(dict.fromkeys(range(PROCESSED_M2, SECTIONS_WORKING + 1), NUMBER_VARIABLE))
    ids.update(dict.fromkeys(FILL_COLOURS, FILL_ATTRIBUTES))
    for k in range(sections):
        ids[SECTION_RECT + k] = OUTPUT_RECTANGLE
        ids[HINT_RECT + k] = OUTPUT_RECTANGLE
    for n in range(side * side):
        ids[CELL_RECT + n] = OUTPUT_RECTANGLE
    return ids


# This module's own IDs.
_FONT_LABEL, _FONT_NUMBER, _FONT_SMALL, _FONT_TITLE_WHITE, _FONT_TITLE_BLACK, \
    _FONT_TEXT_WHITE = range(7100, 7106)
_LINE_BLACK = 7200
_FILL_MARKER = 7020
_NUMBERS = 6000  # Output Number 6000 + n shows Number Variable 5000 + n
_HEALTH_STRING = 6100
_LABELS = 8000
_UNITS = 8020
_DESIGNATOR = 8050
_KEY_TEXT = 8060
_LEGEND_RECT = 8200
_LEGEND_TEXT = 8210
_PICTURE_NOTE = 8230
_ALARM_TEXT = 8300
_PICTURE_POINTER = 9000
_PICTURE = 9001
_MARKER = 9002
_PICTURE_FRAME = 9003
_ROWS = 9100

_BLACK, _WHITE, _RED, _YELLOW = 0, 1, 12, 14


@dataclass(frozen=True)
class PoolConfig:
    """What the pool takes from the ECU's configuration."""

    section_widths_m: tuple[float, ...] = DEFAULT_SECTION_WIDTHS_M
    picture_cell_m: float = DEFAULT_PICTURE_CELL_M


@dataclass(frozen=True)
class PoolOptions:
    """The generator's options: data mask size (pixels, square), picture side G, VT version.

    ``vt_version`` None: the lowest version the objects need (3 for this pool).
    """

    mask_size: int = 480
    picture_side: int = 16
    vt_version: int | None = None


def config_from_mapping(flat: Mapping[str, Any]) -> PoolConfig:
    """The pool's part of a configuration given as dotted keys (unset keys: the defaults).

    Raises:
        InvalidValueError: ``implement.section_widths_m`` is not 1..16 widths of 0.05..50 m,
            ``vt.picture_cell_m`` not a positive number.
    """
    widths = flat.get("implement.section_widths_m", list(DEFAULT_SECTION_WIDTHS_M))
    if (not isinstance(widths, list) or not 1 <= len(widths) <= MAX_SECTIONS
            or not all(isinstance(w, int | float) and not isinstance(w, bool)
                       and 0.05 <= w <= 50 for w in widths)):
        raise InvalidValueError(
            f"implement.section_widths_m = {widths!r}: wanted 1..16 widths of 0.05 .. 50 m")
    cell = flat.get("vt.picture_cell_m", DEFAULT_PICTURE_CELL_M)
    if not isinstance(cell, int | float) or isinstance(cell, bool) or not 0 < cell <= 1000:
        raise InvalidValueError(f"vt.picture_cell_m = {cell!r}: wanted a number of metres > 0")
    return PoolConfig(tuple(float(w) for w in widths), float(cell))


def config_from_toml(path: Path) -> PoolConfig:
    """The pool's part of the ECU's TOML configuration file (the one fieldgridd reads)."""
    from fieldgrid.protocol.config_objects import read_toml  # noqa: PLC0415  # canopen: lazy

    return config_from_mapping(read_toml(path))


def _check_options(config: PoolConfig, options: PoolOptions) -> None:
    if not MIN_MASK_SIZE <= options.mask_size <= MAX_MASK_SIZE:
        raise InvalidValueError(f"mask size {options.mask_size}: wanted {MIN_MASK_SIZE} .. "
                                f"{MAX_MASK_SIZE} pixels")
    if not MIN_SIDE <= options.picture_side <= MAX_SIDE:
        raise InvalidValueError(f"picture side {options.picture_side}: wanted {MIN_SIDE} .. "
                                f"{MAX_SIDE} cells")
    if options.vt_version is not None and not 3 <= options.vt_version <= 6:
        raise InvalidValueError(f"VT version {options.vt_version}: wanted 3 .. 6")
    if not 1 <= len(config.section_widths_m) <= MAX_SECTIONS:
        raise InvalidValueError(f"{len(config.section_widths_m)} sections: wanted 1 .. 16")


def section_edges(widths: Sequence[float], x0: int, total_px: int) -> list[int]:
    """Pixel edges of the section rectangles: widths in proportion, each at least 1 px."""
    total = sum(widths)
    edges = [x0]
    cum = 0.0
    for k, width in enumerate(widths):
        cum += width
        edge = x0 + round(total_px * cum / total)
        left = len(widths) - k - 1  # sections still to place right of this edge
        edges.append(min(max(edge, edges[-1] + 1), x0 + total_px - left))
    return edges


class _Layout:
    """Builds the objects; positions designed for 480 px and scaled to the mask size."""

    def __init__(self, config: PoolConfig, options: PoolOptions) -> None:
        self.config = config
        self.size = options.mask_size
        self.side = options.picture_side
        tier = 0 if self.size < 400 else 1 if self.size < 720 else 2
        # font sizes (Font Attributes' size) of labels, numbers, small text, alarm titles
        self.fonts = ((0, 2, 0, 3), (2, 5, 0, 5), (3, 6, 2, 6))[tier]
        self.label_h, self.number_h, self.small_h, self.title_h = (
            FONT_SIZES[f][1] for f in self.fonts)
        self.objects: list[VtObject] = []

    def px(self, value: float) -> int:
        return round(value * self.size / 480)

    def add(self, obj: VtObject) -> None:
        self.objects.append(obj)

    def text(self, object_id: int, value: str, font: int, width: int, height: int, *,
             justification: int = 0, background: int = _WHITE, transparent: bool = True,
             ) -> None:
        self.add(OutputString(id=object_id, width=width, height=height,
                              background_colour=background, font_attributes=font,
                              options=1 if transparent else 0, justification=justification,
                              value=value))

    def build(self) -> list[VtObject]:
        px, side = self.px, self.side
        sections = len(self.config.section_widths_m)
        # attributes
        label_size, number_size, small_size, title_size = self.fonts
        for font_id, colour, size in ((_FONT_LABEL, _BLACK, label_size),
                                      (_FONT_NUMBER, _BLACK, number_size),
                                      (_FONT_SMALL, _BLACK, small_size),
                                      (_FONT_TITLE_WHITE, _WHITE, title_size),
                                      (_FONT_TITLE_BLACK, _BLACK, title_size),
                                      (_FONT_TEXT_WHITE, _WHITE, label_size)):
            self.add(FontAttributes(id=font_id, colour=colour, size=size))
        self.add(LineAttributes(id=_LINE_BLACK, colour=_BLACK, width=1))
        for fill_id, colour in FILL_COLOURS.items():
            self.add(FillAttributes(id=fill_id, fill_type=2, colour=colour))
        self.add(FillAttributes(id=_FILL_MARKER, fill_type=2, colour=_BLACK))
        label_h = self.label_h
        main = [*self._figures(sections), *self._section_bar(), *self._picture()]
        # the health text
        self.add(OutputString(id=_HEALTH_STRING, width=px(464), height=label_h + 4,
                              background_colour=_WHITE, font_attributes=_FONT_LABEL,
                              variable=HEALTH_TEXT))
        main.append(Child(_HEALTH_STRING, px(8), px(152) + (self.size // 2) // side * side
                          + px(12)))
        self.add(DataMask(id=MAIN_MASK, background_colour=_WHITE, soft_key_mask=MAIN_SOFT_KEYS,
                          children=tuple(main)))
        self._alarm_masks(label_h)
        self._keys()
        self.add(WorkingSet(id=WORKING_SET_ID, background_colour=_WHITE, selectable=1,
                            active_mask=MAIN_MASK, children=(Child(_DESIGNATOR, 0, 0),),
                            languages=("en",)))
        self.text(_DESIGNATOR, "fieldgrid", _FONT_SMALL, 60, 8)
        for variable in range(PROCESSED_M2, SECTIONS_WORKING + 1):
            self.add(NumberVariable(id=variable, value=0))
        # all spaces: what the ECU assumes the VT shows after a connect (docs/isobus-vt.md)
        self.add(StringVariable(id=HEALTH_TEXT, value=" " * HEALTH_TEXT_LENGTH))
        # the Working Set first, the String Variable last (a VT reads the pool in order)
        ws = next(o for o in self.objects if isinstance(o, WorkingSet))
        rest = [o for o in self.objects if o is not ws and not isinstance(o, StringVariable)]
        return [ws, *rest, *(o for o in self.objects if isinstance(o, StringVariable))]

    def _figures(self, sections: int) -> list[Child]:
        """The figures: three columns, two rows of label, number and unit."""
        px = self.px
        label_h, number_h = self.label_h, self.number_h
        main: list[Child] = []
        # the figures: three columns, two rows
        figures = ((PROCESSED_M2, "Area", "ha", 0.0001, 2),
                   (OVERLAP_M2, "Overlap area", "ha", 0.0001, 2),
                   (OVERLAP_PERMILLE, "Overlap share", "%", 0.1, 1),
                   (SPEED_MM_S, "Speed", "km/h", 0.0036, 1),
                   (SECTIONS_WORKING, "Sections on", f"/{sections}", 1.0, 0),
                   (ACTIVE_FAULTS, "Faults", "DM1", 1.0, 0))
        column_w = px(150)
        for n, (variable, label, unit, scale, decimals) in enumerate(figures):
            x = px(8 + (n % 3) * 158)
            y = px(4 + (n // 3) * 50)
            self.text(_LABELS + n, label, _FONT_LABEL, column_w, label_h)
            main.append(Child(_LABELS + n, x, y))
            self.add(OutputNumber(id=_NUMBERS + variable - PROCESSED_M2, width=px(112),
                                  height=number_h, background_colour=_WHITE,
                                  font_attributes=_FONT_NUMBER, options=1, variable=variable,
                                  scale=scale, decimals=decimals, justification=2))
            main.append(Child(_NUMBERS + variable - PROCESSED_M2, x, y + px(14)))
            self.text(_UNITS + n, unit, _FONT_LABEL, px(40), label_h)
            main.append(Child(_UNITS + n, x + px(116), y + px(14) + number_h - label_h))
        return main

    def _section_bar(self) -> list[Child]:
        """The section bar: hints above, sections below, left to right."""
        px = self.px
        sections = len(self.config.section_widths_m)
        main: list[Child] = []
        edges = section_edges(self.config.section_widths_m, px(8), px(464))
        for k in range(sections):
            width = edges[k + 1] - edges[k]
            self.add(OutputRectangle(id=HINT_RECT + k, line_attributes=_LINE_BLACK,
                                     width=width, height=px(8),
                                     fill_attributes=FILL_HINT_NA))
            self.add(OutputRectangle(id=SECTION_RECT + k, line_attributes=_LINE_BLACK,
                                     width=width, height=px(28),
                                     fill_attributes=FILL_SECTION_OFF))
            main.append(Child(HINT_RECT + k, edges[k], px(104)))
            main.append(Child(SECTION_RECT + k, edges[k], px(114)))
        return main

    def _picture(self) -> list[Child]:
        """The coverage picture, its frame, the machine marker, the legend and the scale.

        Rows of cells in containers, in a picture container that an Object Pointer shows: a
        mask holds at most 255 children, and AgIsoStack++'s Data Mask check lists no
        Container among a mask's children (the standard allows one).
        """
        px, side = self.px, self.side
        main: list[Child] = []
        cell = (self.size // 2) // side
        picture = cell * side
        pic_x, pic_y = (self.size - picture) // 2, px(152)
        rows: list[Child] = []
        for j in range(side):
            self.add(Container(id=_ROWS + j, width=picture, height=cell,
                               children=tuple(Child(cell_id(i, j, side), i * cell, 0)
                                              for i in range(side))))
            rows.append(Child(_ROWS + j, 0, j * cell))
            for i in range(side):
                self.add(OutputRectangle(id=cell_id(i, j, side), line_attributes=_LINE_BLACK,
                                         width=cell, height=cell, line_suppression=0x0F,
                                         fill_attributes=FILL_UNKNOWN))
        marker = max(6, cell * 3 // 4) // 2 * 2
        half = marker // 2
        self.add(OutputPolygon(id=_MARKER, width=marker, height=marker,
                               line_attributes=_LINE_BLACK, fill_attributes=_FILL_MARKER,
                               points=((half, 0), (marker, half), (half, marker), (0, half))))
        rows.append(Child(_MARKER, picture // 2 - half, picture // 2 - half))
        self.add(Container(id=_PICTURE, width=picture, height=picture, children=tuple(rows)))
        self.add(ObjectPointer(id=_PICTURE_POINTER, value=_PICTURE))
        self.add(OutputRectangle(id=_PICTURE_FRAME, line_attributes=_LINE_BLACK,
                                 width=picture + 2, height=picture + 2))
        main.append(Child(_PICTURE_FRAME, pic_x - 1, pic_y - 1))
        main.append(Child(_PICTURE_POINTER, pic_x, pic_y))
        # legend left of the picture, scale right of it
        small_h = self.small_h
        legend = ((FILL_PROCESSED, "processed"), (FILL_OVERLAP, "overlap"),
                  (FILL_OBSTACLE, "obstacle"), (FILL_FREE, "free"), (FILL_UNKNOWN, "unknown"))
        for n, (fill, name) in enumerate(legend):
            y = pic_y + px(4) + n * px(16)
            self.add(OutputRectangle(id=_LEGEND_RECT + n, line_attributes=_LINE_BLACK,
                                     width=px(10), height=px(10), fill_attributes=fill))
            main.append(Child(_LEGEND_RECT + n, px(8), y))
            self.text(_LEGEND_TEXT + n, name, _FONT_SMALL, px(100), small_h)
            main.append(Child(_LEGEND_TEXT + n, px(22), y + px(5) - small_h // 2))
        across = side * self.config.picture_cell_m
        for n, note in enumerate(("north up", f"{across:g} m across")):
            self.text(_PICTURE_NOTE + n, note, _FONT_SMALL, px(104), small_h)
            main.append(Child(_PICTURE_NOTE + n, pic_x + picture + px(8),
                              pic_y + px(4) + n * px(14)))
        return main

    def _alarm_masks(self, label_h: int) -> None:
        px = self.px
        for n, (mask, priority, acoustic, background, title_font, text_font, title, lines) in (
                enumerate(((POSE_LOST_MASK, 0, 0, _RED, _FONT_TITLE_WHITE, _FONT_TEXT_WHITE,
                            "POSE LOST", ("No position: mapping and", "sections are stopped.")),
                           (SENSOR_LOST_MASK, 1, 1, _YELLOW, _FONT_TITLE_BLACK, _FONT_LABEL,
                            "SENSOR LOST", ("A sensor went silent;", "the line below says "
                                            "which."))))):
            base = _ALARM_TEXT + n * 10
            self.text(base, title, title_font, px(464), self.title_h,
                      justification=1)
            children = [Child(base, px(8), px(120))]
            for m, line in enumerate(lines):
                self.text(base + 1 + m, line, text_font, px(464), label_h, justification=1)
                children.append(Child(base + 1 + m, px(8), px(170) + m * px(20)))
            children.append(Child(_HEALTH_STRING, px(8), px(260)))
            self.add(AlarmMask(id=mask, background_colour=background,
                               soft_key_mask=ALARM_SOFT_KEYS, priority=priority,
                               acoustic_signal=acoustic, children=tuple(children)))

    def _keys(self) -> None:
        for n, (key, code, mask, lines) in enumerate(
                ((NEW_FIELD_KEY, NEW_FIELD_KEY_CODE, MAIN_SOFT_KEYS, ("New", "field")),
                 (ACKNOWLEDGE_KEY, ACKNOWLEDGE_KEY_CODE, ALARM_SOFT_KEYS, ("Alarm", "OK")))):
            children = []
            for m, line in enumerate(lines):
                text_id = _KEY_TEXT + n * 2 + m
                self.text(text_id, line, _FONT_SMALL, 60, 8, justification=1)
                children.append(Child(text_id, 0, 18 + m * 12))
            self.add(Key(id=key, background_colour=_WHITE, key_code=code,
                         children=tuple(children)))
            self.add(SoftKeyMask(id=mask, background_colour=_WHITE, keys=(key,)))


def build_objects(config: PoolConfig, options: PoolOptions) -> list[VtObject]:
    """The pool's objects in pool order.

    Raises:
        InvalidValueError: an option out of its range.
    """
    _check_options(config, options)
    return _Layout(config, options).build()


@dataclass(frozen=True)
class PoolFile:
    """A ``.fgvp`` file: the header fields and the pool (docs/isobus-vt.md)."""

    vt_version: int
    mask_size: int
    sections: int
    picture_side: int
    pool: bytes

    @property
    def crc(self) -> int:
        """CRC-32 (zlib) of the pool."""
        return zlib.crc32(self.pool)

    @property
    def label(self) -> str:
        """The version label: the first 7 upper-case hex digits of the pool's CRC-32."""
        return f"{self.crc:08X}"[:7]

    def to_bytes(self) -> bytes:
        """Header and pool."""
        return HEADER.pack(MAGIC, FILE_VERSION, HEADER_SIZE, self.label.encode("ascii"),
                           self.vt_version, self.mask_size, self.sections, self.picture_side,
                           len(self.pool), self.crc, 0) + self.pool

    @classmethod
    def parse(cls, data: bytes) -> PoolFile:
        """A file's header and pool, every field checked as the ECU does.

        Raises:
            VtPoolError: naming the field that is wrong.
        """
        if len(data) < HEADER_SIZE:
            raise VtPoolError(f"file of {len(data)} bytes: shorter than the 32-byte header")
        (magic, version, header_size, label, vt_version, mask_size, sections, side, size, crc,
         reserved) = HEADER.unpack_from(data)
        pool = data[HEADER_SIZE:]
        checks = ((magic == MAGIC, f"magic {magic!r}, not b'FGVP'"),
                  (version == FILE_VERSION, f"version {version}, not 1"),
                  (header_size == HEADER_SIZE, f"header size {header_size}, not 32"),
                  (3 <= vt_version <= 6, f"VT version {vt_version}, not 3 .. 6"),
                  (1 <= sections <= MAX_SECTIONS, f"sections {sections}, not 1 .. 16"),
                  (MIN_SIDE <= side <= MAX_SIDE, f"picture side {side}, not 4 .. 24"),
                  (size <= MAX_POOL_SIZE, f"pool size {size}, more than {MAX_POOL_SIZE}"),
                  (size == len(pool), f"pool size {size}, the file holds {len(pool)}"),
                  (zlib.crc32(pool) == crc, f"pool CRC-32 {crc:08X}, the pool's is "
                   f"{zlib.crc32(pool):08X}"),
                  (label == f"{crc:08X}"[:7].encode(), f"version label {label!r} is not the "
                   "CRC's first 7 hex digits"),
                  (reserved == 0, f"reserved {reserved}, not 0"))
        for ok, problem in checks:
            if not ok:
                raise VtPoolError(f"pool file: {problem}")
        return cls(vt_version, mask_size, sections, side, pool)


def generate(config: PoolConfig, options: PoolOptions | None = None) -> PoolFile:
    """The ``.fgvp`` file for ``config``: the pool built, encoded, decoded back and sized.

    Raises:
        InvalidValueError: an option out of range, a VT version lower than the pool needs.
        VtPoolError: the pool is larger than 16383 bytes (or would not decode: a bug).
    """
    options = options or PoolOptions()
    objects = build_objects(config, options)
    pool = encode_pool(objects)
    if len(pool) > MAX_POOL_SIZE:
        raise VtPoolError(f"the pool is {len(pool)} bytes, more than {MAX_POOL_SIZE}: fewer "
                          "sections or a smaller picture side")
    decode_pool(pool)  # what the VT will do
    needed = pool_vt_version(objects)
    vt_version = options.vt_version if options.vt_version is not None else needed
    if vt_version < needed:
        raise InvalidValueError(f"VT version {vt_version}: the pool needs {needed}")
    return PoolFile(vt_version, options.mask_size, len(config.section_widths_m),
                    options.picture_side, pool)


def default_pool() -> PoolFile:
    """The pool of the default configuration (firmware/isobus/default.fgvp)."""
    return generate(PoolConfig(), PoolOptions())


def read_pool(path: Path) -> tuple[PoolFile | None, bytes]:
    """A ``.fgvp`` file (header checked) or a raw pool (``.iop``, any other suffix): the bytes.

    Raises:
        VtPoolError: a ``.fgvp`` file whose header is wrong. (OSError: it cannot be read.)
    """
    data = path.read_bytes()
    if data[:4] == MAGIC:
        parsed = PoolFile.parse(data)
        return parsed, parsed.pool
    return None, data
