"""ISO 11783-6 Annex B binary objects: dataclasses, their encoder and a strict decoder.

Each object starts with its ID (2 bytes) and type (1 byte); everything is little-endian and
the attributes follow in the order of Annex B. The object types here are those the ECU's pool
uses (:data:`OBJECT_TYPES`). :func:`decode_pool` reads a whole pool as a VT receives it after
the Object Pool Transfer function byte and rejects, naming the object's ID: an unknown type, a
truncated object, an attribute value the standard does not define, a duplicate ID, a second
Working Set, and a reference (child, variable, attribute object, soft key mask, macro) to an
object that is not in the pool or not of a type allowed there.

The byte layouts were checked against AgIsoStack++'s parser (the VT server the tests use as
an independent peer); docs/isobus-vt.md says what it accepts differently.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import ClassVar

from fieldgrid.errors import FieldgridError

NULL_ID = 0xFFFF
"""The NULL object ID: no object (an attribute reference only; never a child)."""


class VtPoolError(FieldgridError):
    """An object pool cannot be encoded or decoded; ``object_id`` names the object at fault."""

    def __init__(self, message: str, object_id: int | None = None) -> None:
        """``message`` is the whole text; ``object_id`` the object it is about, if any."""
        super().__init__(message)
        self.object_id = object_id


@dataclass(frozen=True)
class Child:
    """A child object in a parent's list, at (x, y) pixels from the parent's top left."""

    id: int
    x: int = 0
    y: int = 0


@dataclass(frozen=True)
class MacroRef:
    """An entry of an object's macro list: the event and the Macro object's ID.

    IDs 0..255 take the 2-byte form, larger ones the 4-byte extended form (VT version 5).
    """

    event: int
    macro_id: int


# Object types (Annex B), the ones this module knows.
WORKING_SET = 0
DATA_MASK = 1
ALARM_MASK = 2
CONTAINER = 3
SOFT_KEY_MASK = 4
KEY = 5
OUTPUT_STRING = 11
OUTPUT_NUMBER = 12
OUTPUT_LINE = 13
OUTPUT_RECTANGLE = 14
OUTPUT_POLYGON = 16
NUMBER_VARIABLE = 21
STRING_VARIABLE = 22
FONT_ATTRIBUTES = 23
LINE_ATTRIBUTES = 24
FILL_ATTRIBUTES = 25
OBJECT_POINTER = 27
MACRO = 28  # not decoded: a macro reference can never resolve in a pool of these types

_GRAPHICS = frozenset({OUTPUT_STRING, OUTPUT_NUMBER, OUTPUT_LINE, OUTPUT_RECTANGLE,
                       OUTPUT_POLYGON, OBJECT_POINTER})
"""Output objects of this module, allowed as children of every parent here."""
_WS_CHILDREN = _GRAPHICS | {CONTAINER}
_MASK_CHILDREN = _GRAPHICS | {CONTAINER}
_CONTAINER_CHILDREN = _GRAPHICS | {CONTAINER}
_KEY_CHILDREN = _GRAPHICS | {CONTAINER}
_SOFT_KEY_CHILDREN = frozenset({KEY, OBJECT_POINTER})

_EXTENDED_MACRO = 0xFF
_FONT_TYPES = frozenset({0, 1, 2, 4, 5, 7})  # ISO 8859-1, -15, -2, -4, -5, -7
_MAX_FONT_SIZE = 14  # 128 x 192


class _Reader:
    """Reads one object's attributes; running out of bytes names the object."""

    def __init__(self, data: bytes, offset: int, object_id: int, name: str) -> None:
        self.data = data
        self.pos = offset
        self.start = offset
        self.object_id = object_id
        self.name = name

    def take(self, n: int) -> bytes:
        if self.pos + n > len(self.data):
            raise VtPoolError(
                f"object {self.object_id} ({self.name}) at byte {self.start - 3}: truncated "
                f"(needs {self.pos + n - self.start + 3} bytes, the pool has "
                f"{len(self.data) - self.start + 3} left)", self.object_id)
        chunk = self.data[self.pos:self.pos + n]
        self.pos += n
        return chunk

    def unpack(self, fmt: str) -> tuple[int, ...]:
        values: tuple[int, ...] = struct.unpack("<" + fmt, self.take(struct.calcsize("<" + fmt)))
        return values

    def u8(self) -> int:
        return self.take(1)[0]

    def u16(self) -> int:
        return self.unpack("H")[0]

    def u32(self) -> int:
        return self.unpack("I")[0]

    def i32(self) -> int:
        return self.unpack("i")[0]

    def f32(self) -> float:
        value: float = struct.unpack("<f", self.take(4))[0]
        return value

    def children(self, count: int) -> tuple[Child, ...]:
        return tuple(Child(*self.unpack("Hhh")) for _ in range(count))

    def ids(self, count: int) -> tuple[int, ...]:
        return tuple(self.u16() for _ in range(count))

    def macros(self, count: int) -> tuple[MacroRef, ...]:
        refs = []
        for _ in range(count):
            first = self.u8()
            if first == _EXTENDED_MACRO:
                low, event, high = self.unpack("BBB")
                refs.append(MacroRef(event, low | high << 8))
            else:
                refs.append(MacroRef(first, self.u8()))
        return tuple(refs)

    def text(self, length: int) -> str:
        return self.take(length).decode("latin-1")


def _children(children: Iterable[Child]) -> bytes:
    return b"".join(struct.pack("<Hhh", c.id, c.x, c.y) for c in children)


def _macros(macros: Iterable[MacroRef]) -> bytes:
    out = bytearray()
    for m in macros:
        if m.macro_id <= 0xFF:
            out += struct.pack("<BB", m.event, m.macro_id)
        else:
            out += struct.pack("<BBBB", _EXTENDED_MACRO, m.macro_id & 0xFF, m.event,
                               m.macro_id >> 8)
    return bytes(out)


@dataclass(frozen=True, kw_only=True)
class VtObject:
    """One object of a pool: its ID; the subclasses add the attributes of their type."""

    TYPE: ClassVar[int]
    NAME: ClassVar[str]
    id: int

    def body(self) -> bytes:
        """The attributes after ID and type."""
        raise NotImplementedError

    @classmethod
    def decode_body(cls, r: _Reader) -> VtObject:
        """The object whose attributes ``r`` reads (ID and type already read)."""
        raise NotImplementedError

    def references(self) -> Iterator[tuple[str, int, frozenset[int]]]:
        """(what, object ID, the types allowed there) for every object this one refers to.

        NULL attribute references are left out (allowed); children are never NULL.
        """
        yield from ()

    def problems(self) -> Iterator[str]:
        """Attribute values the standard does not define."""
        yield from ()

    def vt_version(self) -> int:
        """The lowest VT version that shows this object as encoded."""
        return 3

    def encode(self) -> bytes:
        """ID, type and attributes, as in the pool."""
        for problem in self.problems():
            raise VtPoolError(f"object {self.id} ({self.NAME}): {problem}", self.id)
        try:
            return struct.pack("<HB", self.id, self.TYPE) + self.body()
        except (struct.error, UnicodeEncodeError, OverflowError) as exc:
            raise VtPoolError(f"object {self.id} ({self.NAME}): cannot encode: {exc}",
                              self.id) from None


def _attribute(what: str, ref: int, types: Iterable[int]) -> Iterator[tuple[str, int,
                                                                             frozenset[int]]]:
    if ref != NULL_ID:
        yield what, ref, frozenset(types)


def _child_refs(children: Iterable[Child], types: frozenset[int]) -> Iterator[
        tuple[str, int, frozenset[int]]]:
    for child in children:
        yield "child", child.id, types


def _macro_refs(macros: Iterable[MacroRef]) -> Iterator[tuple[str, int, frozenset[int]]]:
    for m in macros:
        yield "macro", m.macro_id, frozenset({MACRO})


def _count(items: tuple[object, ...], what: str) -> Iterator[str]:
    if len(items) > 0xFF:
        yield f"{len(items)} {what}, at most 255"


def _boolean(value: int, what: str) -> Iterator[str]:
    if value not in (0, 1):
        yield f"{what} {value} is neither 0 nor 1"


@dataclass(frozen=True, kw_only=True)
class WorkingSet(VtObject):
    """Type 0: the working set, its designator (children) and the active mask at start."""

    TYPE: ClassVar[int] = WORKING_SET
    NAME: ClassVar[str] = "Working Set"
    background_colour: int = 1
    selectable: int = 1
    active_mask: int = NULL_ID
    children: tuple[Child, ...] = ()
    macros: tuple[MacroRef, ...] = ()
    languages: tuple[str, ...] = ("en",)

    def body(self) -> bytes:
        langs = b"".join(code.encode("ascii") for code in self.languages)
        return (struct.pack("<BBHBBB", self.background_colour, self.selectable,
                            self.active_mask, len(self.children), len(self.macros),
                            len(self.languages))
                + _children(self.children) + _macros(self.macros) + langs)

    @classmethod
    def decode_body(cls, r: _Reader) -> WorkingSet:
        bg, selectable, mask, n_children, n_macros, n_langs = r.unpack("BBHBBB")
        children = r.children(n_children)
        macros = r.macros(n_macros)
        langs = tuple(r.text(2) for _ in range(n_langs))
        return cls(id=r.object_id, background_colour=bg, selectable=selectable,
                   active_mask=mask, children=children, macros=macros, languages=langs)

    def references(self) -> Iterator[tuple[str, int, frozenset[int]]]:
        yield "active mask", self.active_mask, frozenset({DATA_MASK, ALARM_MASK})
        yield from _child_refs(self.children, _WS_CHILDREN)
        yield from _macro_refs(self.macros)

    def problems(self) -> Iterator[str]:
        yield from _boolean(self.selectable, "selectable")
        yield from _count(self.children, "children")
        yield from _count(self.macros, "macros")
        yield from _count(self.languages, "language codes")
        for code in self.languages:
            if len(code) != 2 or not code.isascii() or not code.isalpha():
                yield f"language code {code!r} is not two ASCII letters"


@dataclass(frozen=True, kw_only=True)
class DataMask(VtObject):
    """Type 1: a data mask, its soft key mask and children."""

    TYPE: ClassVar[int] = DATA_MASK
    NAME: ClassVar[str] = "Data Mask"
    background_colour: int = 1
    soft_key_mask: int = NULL_ID
    children: tuple[Child, ...] = ()
    macros: tuple[MacroRef, ...] = ()

    def body(self) -> bytes:
        return (struct.pack("<BHBB", self.background_colour, self.soft_key_mask,
                            len(self.children), len(self.macros))
                + _children(self.children) + _macros(self.macros))

    @classmethod
    def decode_body(cls, r: _Reader) -> DataMask:
        bg, skm, n_children, n_macros = r.unpack("BHBB")
        return cls(id=r.object_id, background_colour=bg, soft_key_mask=skm,
                   children=r.children(n_children), macros=r.macros(n_macros))

    def references(self) -> Iterator[tuple[str, int, frozenset[int]]]:
        yield from _attribute("soft key mask", self.soft_key_mask, {SOFT_KEY_MASK})
        yield from _child_refs(self.children, _MASK_CHILDREN)
        yield from _macro_refs(self.macros)

    def problems(self) -> Iterator[str]:
        yield from _count(self.children, "children")
        yield from _count(self.macros, "macros")


@dataclass(frozen=True, kw_only=True)
class AlarmMask(VtObject):
    """Type 2: an alarm mask: priority (0 high, 1 medium, 2 low), acoustic signal (0..3)."""

    TYPE: ClassVar[int] = ALARM_MASK
    NAME: ClassVar[str] = "Alarm Mask"
    background_colour: int = 1
    soft_key_mask: int = NULL_ID
    priority: int = 1
    acoustic_signal: int = 3
    children: tuple[Child, ...] = ()
    macros: tuple[MacroRef, ...] = ()

    def body(self) -> bytes:
        return (struct.pack("<BHBBBB", self.background_colour, self.soft_key_mask,
                            self.priority, self.acoustic_signal, len(self.children),
                            len(self.macros))
                + _children(self.children) + _macros(self.macros))

    @classmethod
    def decode_body(cls, r: _Reader) -> AlarmMask:
        bg, skm, priority, acoustic, n_children, n_macros = r.unpack("BHBBBB")
        return cls(id=r.object_id, background_colour=bg, soft_key_mask=skm, priority=priority,
                   acoustic_signal=acoustic, children=r.children(n_children),
                   macros=r.macros(n_macros))

    def references(self) -> Iterator[tuple[str, int, frozenset[int]]]:
        yield from _attribute("soft key mask", self.soft_key_mask, {SOFT_KEY_MASK})
        yield from _child_refs(self.children, _MASK_CHILDREN)
        yield from _macro_refs(self.macros)

    def problems(self) -> Iterator[str]:
        if self.priority > 2:
            yield f"priority {self.priority} (0 high, 1 medium, 2 low)"
        if self.acoustic_signal > 3:
            yield f"acoustic signal {self.acoustic_signal} (0 highest .. 3 none)"
        yield from _count(self.children, "children")
        yield from _count(self.macros, "macros")


@dataclass(frozen=True, kw_only=True)
class Container(VtObject):
    """Type 3: groups children in a width x height box; hidden 0 or 1."""

    TYPE: ClassVar[int] = CONTAINER
    NAME: ClassVar[str] = "Container"
    width: int = 0
    height: int = 0
    hidden: int = 0
    children: tuple[Child, ...] = ()
    macros: tuple[MacroRef, ...] = ()

    def body(self) -> bytes:
        return (struct.pack("<HHBBB", self.width, self.height, self.hidden,
                            len(self.children), len(self.macros))
                + _children(self.children) + _macros(self.macros))

    @classmethod
    def decode_body(cls, r: _Reader) -> Container:
        width, height, hidden, n_children, n_macros = r.unpack("HHBBB")
        return cls(id=r.object_id, width=width, height=height, hidden=hidden,
                   children=r.children(n_children), macros=r.macros(n_macros))

    def references(self) -> Iterator[tuple[str, int, frozenset[int]]]:
        yield from _child_refs(self.children, _CONTAINER_CHILDREN)
        yield from _macro_refs(self.macros)

    def problems(self) -> Iterator[str]:
        yield from _boolean(self.hidden, "hidden")
        yield from _count(self.children, "children")
        yield from _count(self.macros, "macros")


@dataclass(frozen=True, kw_only=True)
class SoftKeyMask(VtObject):
    """Type 4: the keys of a mask's soft key area (IDs only, no positions)."""

    TYPE: ClassVar[int] = SOFT_KEY_MASK
    NAME: ClassVar[str] = "Soft Key Mask"
    background_colour: int = 1
    keys: tuple[int, ...] = ()
    macros: tuple[MacroRef, ...] = ()

    def body(self) -> bytes:
        return (struct.pack("<BBB", self.background_colour, len(self.keys), len(self.macros))
                + b"".join(struct.pack("<H", k) for k in self.keys) + _macros(self.macros))

    @classmethod
    def decode_body(cls, r: _Reader) -> SoftKeyMask:
        bg, n_keys, n_macros = r.unpack("BBB")
        return cls(id=r.object_id, background_colour=bg, keys=r.ids(n_keys),
                   macros=r.macros(n_macros))

    def references(self) -> Iterator[tuple[str, int, frozenset[int]]]:
        for key in self.keys:
            yield "key", key, _SOFT_KEY_CHILDREN
        yield from _macro_refs(self.macros)

    def problems(self) -> Iterator[str]:
        yield from _count(self.keys, "keys")
        yield from _count(self.macros, "macros")


@dataclass(frozen=True, kw_only=True)
class Key(VtObject):
    """Type 5: a soft key: its code (reported in Soft Key Activation) and designator."""

    TYPE: ClassVar[int] = KEY
    NAME: ClassVar[str] = "Key"
    background_colour: int = 1
    key_code: int = 0
    children: tuple[Child, ...] = ()
    macros: tuple[MacroRef, ...] = ()

    def body(self) -> bytes:
        return (struct.pack("<BBBB", self.background_colour, self.key_code,
                            len(self.children), len(self.macros))
                + _children(self.children) + _macros(self.macros))

    @classmethod
    def decode_body(cls, r: _Reader) -> Key:
        bg, code, n_children, n_macros = r.unpack("BBBB")
        return cls(id=r.object_id, background_colour=bg, key_code=code,
                   children=r.children(n_children), macros=r.macros(n_macros))

    def references(self) -> Iterator[tuple[str, int, frozenset[int]]]:
        yield from _child_refs(self.children, _KEY_CHILDREN)
        yield from _macro_refs(self.macros)

    def problems(self) -> Iterator[str]:
        yield from _count(self.children, "children")
        yield from _count(self.macros, "macros")


def _justification(value: int) -> Iterator[str]:
    if value & 0x03 == 3 or (value >> 2) & 0x03 == 3 or value > 0x0F:
        yield f"justification {value:#x} (bits 0-1 and 2-3: 0, 1 or 2)"


@dataclass(frozen=True, kw_only=True)
class OutputString(VtObject):
    """Type 11: text, its own ``value`` or a String Variable's (``variable``).

    Options: bit 0 transparent, bit 1 auto-wrap, bit 2 wrap on hyphen (v4). Justification:
    bits 0-1 horizontal (0 left, 1 middle, 2 right), bits 2-3 vertical (v4: top, middle,
    bottom).
    """

    TYPE: ClassVar[int] = OUTPUT_STRING
    NAME: ClassVar[str] = "Output String"
    width: int = 0
    height: int = 0
    background_colour: int = 1
    font_attributes: int = NULL_ID
    options: int = 0
    variable: int = NULL_ID
    justification: int = 0
    value: str = ""
    macros: tuple[MacroRef, ...] = ()

    def body(self) -> bytes:
        text = self.value.encode("latin-1")
        return (struct.pack("<HHBHBHBH", self.width, self.height, self.background_colour,
                            self.font_attributes, self.options, self.variable,
                            self.justification, len(text))
                + text + struct.pack("<B", len(self.macros)) + _macros(self.macros))

    @classmethod
    def decode_body(cls, r: _Reader) -> OutputString:
        width, height, bg, font, options, var, just, length = r.unpack("HHBHBHBH")
        value = r.text(length)
        return cls(id=r.object_id, width=width, height=height, background_colour=bg,
                   font_attributes=font, options=options, variable=var, justification=just,
                   value=value, macros=r.macros(r.u8()))

    def references(self) -> Iterator[tuple[str, int, frozenset[int]]]:
        yield from _attribute("font attributes", self.font_attributes, {FONT_ATTRIBUTES})
        yield from _attribute("variable", self.variable, {STRING_VARIABLE})
        yield from _macro_refs(self.macros)

    def problems(self) -> Iterator[str]:
        if self.options > 0x07:
            yield f"options {self.options:#x} (bits 0-2 only)"
        yield from _justification(self.justification)
        yield from _count(self.macros, "macros")

    def vt_version(self) -> int:
        return 4 if self.options & 0x04 or self.justification & 0x0C else 3


@dataclass(frozen=True, kw_only=True)
class OutputNumber(VtObject):
    """Type 12: a number shown as ``(value + offset) * scale`` with ``decimals`` decimals.

    ``value`` is used when ``variable`` is NULL, else the Number Variable's. Options: bit 0
    transparent, bit 1 leading zeros, bit 2 zero as blank, bit 3 truncate (v4); ``format``
    0 fixed, 1 exponential.
    """

    TYPE: ClassVar[int] = OUTPUT_NUMBER
    NAME: ClassVar[str] = "Output Number"
    width: int = 0
    height: int = 0
    background_colour: int = 1
    font_attributes: int = NULL_ID
    options: int = 0
    variable: int = NULL_ID
    value: int = 0
    offset: int = 0
    scale: float = 1.0
    decimals: int = 0
    format: int = 0
    justification: int = 0
    macros: tuple[MacroRef, ...] = ()

    def body(self) -> bytes:
        return (struct.pack("<HHBHBHIifBBBB", self.width, self.height, self.background_colour,
                            self.font_attributes, self.options, self.variable, self.value,
                            self.offset, self.scale, self.decimals, self.format,
                            self.justification, len(self.macros))
                + _macros(self.macros))

    @classmethod
    def decode_body(cls, r: _Reader) -> OutputNumber:
        width, height, bg, font, options, var = r.unpack("HHBHBH")
        value, offset = r.u32(), r.i32()
        scale = r.f32()
        decimals, fmt, just, n_macros = r.unpack("BBBB")
        return cls(id=r.object_id, width=width, height=height, background_colour=bg,
                   font_attributes=font, options=options, variable=var, value=value,
                   offset=offset, scale=scale, decimals=decimals, format=fmt,
                   justification=just, macros=r.macros(n_macros))

    def references(self) -> Iterator[tuple[str, int, frozenset[int]]]:
        yield from _attribute("font attributes", self.font_attributes, {FONT_ATTRIBUTES})
        yield from _attribute("variable", self.variable, {NUMBER_VARIABLE})
        yield from _macro_refs(self.macros)

    def problems(self) -> Iterator[str]:
        if self.options > 0x0F:
            yield f"options {self.options:#x} (bits 0-3 only)"
        if self.decimals > 7:
            yield f"decimals {self.decimals} (0..7)"
        yield from _boolean(self.format, "format")
        if not math.isfinite(self.scale):
            yield f"scale {self.scale} is not finite"
        yield from _justification(self.justification)
        yield from _count(self.macros, "macros")

    def vt_version(self) -> int:
        return 4 if self.options & 0x0C or self.justification & 0x0C else 3


@dataclass(frozen=True, kw_only=True)
class OutputLine(VtObject):
    """Type 13: a line across its width x height box; direction 0 top left to bottom right."""

    TYPE: ClassVar[int] = OUTPUT_LINE
    NAME: ClassVar[str] = "Output Line"
    line_attributes: int = NULL_ID
    width: int = 0
    height: int = 0
    direction: int = 0
    macros: tuple[MacroRef, ...] = ()

    def body(self) -> bytes:
        return (struct.pack("<HHHBB", self.line_attributes, self.width, self.height,
                            self.direction, len(self.macros)) + _macros(self.macros))

    @classmethod
    def decode_body(cls, r: _Reader) -> OutputLine:
        line, width, height, direction, n_macros = r.unpack("HHHBB")
        return cls(id=r.object_id, line_attributes=line, width=width, height=height,
                   direction=direction, macros=r.macros(n_macros))

    def references(self) -> Iterator[tuple[str, int, frozenset[int]]]:
        yield from _attribute("line attributes", self.line_attributes, {LINE_ATTRIBUTES})
        yield from _macro_refs(self.macros)

    def problems(self) -> Iterator[str]:
        yield from _boolean(self.direction, "line direction")
        yield from _count(self.macros, "macros")


@dataclass(frozen=True, kw_only=True)
class OutputRectangle(VtObject):
    """Type 14: a rectangle; line suppression bits 0 top, 1 right, 2 bottom, 3 left."""

    TYPE: ClassVar[int] = OUTPUT_RECTANGLE
    NAME: ClassVar[str] = "Output Rectangle"
    line_attributes: int = NULL_ID
    width: int = 0
    height: int = 0
    line_suppression: int = 0
    fill_attributes: int = NULL_ID
    macros: tuple[MacroRef, ...] = ()

    def body(self) -> bytes:
        return (struct.pack("<HHHBHB", self.line_attributes, self.width, self.height,
                            self.line_suppression, self.fill_attributes, len(self.macros))
                + _macros(self.macros))

    @classmethod
    def decode_body(cls, r: _Reader) -> OutputRectangle:
        line, width, height, suppression, fill, n_macros = r.unpack("HHHBHB")
        return cls(id=r.object_id, line_attributes=line, width=width, height=height,
                   line_suppression=suppression, fill_attributes=fill,
                   macros=r.macros(n_macros))

    def references(self) -> Iterator[tuple[str, int, frozenset[int]]]:
        yield from _attribute("line attributes", self.line_attributes, {LINE_ATTRIBUTES})
        yield from _attribute("fill attributes", self.fill_attributes, {FILL_ATTRIBUTES})
        yield from _macro_refs(self.macros)

    def problems(self) -> Iterator[str]:
        if self.line_suppression > 0x0F:
            yield f"line suppression {self.line_suppression:#x} (bits 0-3 only)"
        yield from _count(self.macros, "macros")


@dataclass(frozen=True, kw_only=True)
class OutputPolygon(VtObject):
    """Type 16: a polygon of points relative to its top left; type 0 convex .. 3 open."""

    TYPE: ClassVar[int] = OUTPUT_POLYGON
    NAME: ClassVar[str] = "Output Polygon"
    width: int = 0
    height: int = 0
    line_attributes: int = NULL_ID
    fill_attributes: int = NULL_ID
    polygon_type: int = 0
    points: tuple[tuple[int, int], ...] = field(default=((0, 0), (1, 0), (0, 1)))
    macros: tuple[MacroRef, ...] = ()

    def body(self) -> bytes:
        return (struct.pack("<HHHHBBB", self.width, self.height, self.line_attributes,
                            self.fill_attributes, self.polygon_type, len(self.points),
                            len(self.macros))
                + b"".join(struct.pack("<HH", x, y) for x, y in self.points)
                + _macros(self.macros))

    @classmethod
    def decode_body(cls, r: _Reader) -> OutputPolygon:
        width, height, line, fill, kind, n_points, n_macros = r.unpack("HHHHBBB")
        points = tuple((r.u16(), r.u16()) for _ in range(n_points))
        return cls(id=r.object_id, width=width, height=height, line_attributes=line,
                   fill_attributes=fill, polygon_type=kind, points=points,
                   macros=r.macros(n_macros))

    def references(self) -> Iterator[tuple[str, int, frozenset[int]]]:
        yield from _attribute("line attributes", self.line_attributes, {LINE_ATTRIBUTES})
        yield from _attribute("fill attributes", self.fill_attributes, {FILL_ATTRIBUTES})
        yield from _macro_refs(self.macros)

    def problems(self) -> Iterator[str]:
        if self.polygon_type > 3:
            yield f"polygon type {self.polygon_type} (0 convex, 1 non-convex, 2 complex, 3 open)"
        if len(self.points) < 3:
            yield f"{len(self.points)} points, at least 3"
        yield from _count(self.points, "points")
        yield from _count(self.macros, "macros")


@dataclass(frozen=True, kw_only=True)
class NumberVariable(VtObject):
    """Type 21: an unsigned 32-bit value that Output Numbers show."""

    TYPE: ClassVar[int] = NUMBER_VARIABLE
    NAME: ClassVar[str] = "Number Variable"
    value: int = 0

    def body(self) -> bytes:
        return struct.pack("<I", self.value)

    @classmethod
    def decode_body(cls, r: _Reader) -> NumberVariable:
        return cls(id=r.object_id, value=r.u32())


@dataclass(frozen=True, kw_only=True)
class StringVariable(VtObject):
    """Type 22: a fixed-length string (its length is the initial value's)."""

    TYPE: ClassVar[int] = STRING_VARIABLE
    NAME: ClassVar[str] = "String Variable"
    value: str = ""

    def body(self) -> bytes:
        text = self.value.encode("latin-1")
        return struct.pack("<H", len(text)) + text

    @classmethod
    def decode_body(cls, r: _Reader) -> StringVariable:
        return cls(id=r.object_id, value=r.text(r.u16()))


@dataclass(frozen=True, kw_only=True)
class FontAttributes(VtObject):
    """Type 23: font colour, size (0 6x8 .. 14 128x192), type (0 ISO 8859-1), style bits."""

    TYPE: ClassVar[int] = FONT_ATTRIBUTES
    NAME: ClassVar[str] = "Font Attributes"
    colour: int = 0
    size: int = 0
    font_type: int = 0
    style: int = 0
    macros: tuple[MacroRef, ...] = ()

    def body(self) -> bytes:
        return (struct.pack("<BBBBB", self.colour, self.size, self.font_type, self.style,
                            len(self.macros)) + _macros(self.macros))

    @classmethod
    def decode_body(cls, r: _Reader) -> FontAttributes:
        colour, size, kind, style, n_macros = r.unpack("BBBBB")
        return cls(id=r.object_id, colour=colour, size=size, font_type=kind, style=style,
                   macros=r.macros(n_macros))

    def references(self) -> Iterator[tuple[str, int, frozenset[int]]]:
        yield from _macro_refs(self.macros)

    def problems(self) -> Iterator[str]:
        if self.size > _MAX_FONT_SIZE:
            yield f"font size {self.size} (0..14)"
        if self.font_type not in _FONT_TYPES:
            yield f"font type {self.font_type} (0, 1, 2, 4, 5 or 7)"
        yield from _count(self.macros, "macros")


FONT_SIZES: tuple[tuple[int, int], ...] = (
    (6, 8), (8, 8), (8, 12), (12, 16), (16, 16), (16, 24), (24, 32), (32, 32), (32, 48),
    (48, 64), (64, 64), (64, 96), (96, 128), (128, 128), (128, 192))
"""Width x height in pixels of each font size (Font Attributes' size 0 .. 14)."""


@dataclass(frozen=True, kw_only=True)
class LineAttributes(VtObject):
    """Type 24: line colour, width in pixels, line art (16-bit pattern, 0xFFFF solid)."""

    TYPE: ClassVar[int] = LINE_ATTRIBUTES
    NAME: ClassVar[str] = "Line Attributes"
    colour: int = 0
    width: int = 1
    line_art: int = 0xFFFF
    macros: tuple[MacroRef, ...] = ()

    def body(self) -> bytes:
        return (struct.pack("<BBHB", self.colour, self.width, self.line_art, len(self.macros))
                + _macros(self.macros))

    @classmethod
    def decode_body(cls, r: _Reader) -> LineAttributes:
        colour, width, art, n_macros = r.unpack("BBHB")
        return cls(id=r.object_id, colour=colour, width=width, line_art=art,
                   macros=r.macros(n_macros))

    def references(self) -> Iterator[tuple[str, int, frozenset[int]]]:
        yield from _macro_refs(self.macros)

    def problems(self) -> Iterator[str]:
        yield from _count(self.macros, "macros")


@dataclass(frozen=True, kw_only=True)
class FillAttributes(VtObject):
    """Type 25: fill type (0 none, 1 line colour, 2 fill colour, 3 pattern), colour."""

    TYPE: ClassVar[int] = FILL_ATTRIBUTES
    NAME: ClassVar[str] = "Fill Attributes"
    fill_type: int = 2
    colour: int = 0
    pattern: int = NULL_ID
    macros: tuple[MacroRef, ...] = ()

    def body(self) -> bytes:
        return (struct.pack("<BBHB", self.fill_type, self.colour, self.pattern,
                            len(self.macros)) + _macros(self.macros))

    @classmethod
    def decode_body(cls, r: _Reader) -> FillAttributes:
        kind, colour, pattern, n_macros = r.unpack("BBHB")
        return cls(id=r.object_id, fill_type=kind, colour=colour, pattern=pattern,
                   macros=r.macros(n_macros))

    def references(self) -> Iterator[tuple[str, int, frozenset[int]]]:
        # a pattern is a Picture Graphic, a type this module has not: none can resolve
        yield from _attribute("fill pattern", self.pattern, {20})
        yield from _macro_refs(self.macros)

    def problems(self) -> Iterator[str]:
        if self.fill_type > 3:
            yield f"fill type {self.fill_type} (0..3)"
        yield from _count(self.macros, "macros")


@dataclass(frozen=True, kw_only=True)
class ObjectPointer(VtObject):
    """Type 27: shows the object it points to (NULL: nothing) where the pointer is."""

    TYPE: ClassVar[int] = OBJECT_POINTER
    NAME: ClassVar[str] = "Object Pointer"
    value: int = NULL_ID

    def body(self) -> bytes:
        return struct.pack("<H", self.value)

    @classmethod
    def decode_body(cls, r: _Reader) -> ObjectPointer:
        return cls(id=r.object_id, value=r.u16())

    def references(self) -> Iterator[tuple[str, int, frozenset[int]]]:
        yield from _attribute("value", self.value, _CONTAINER_CHILDREN | {KEY})


OBJECT_TYPES: dict[int, type[VtObject]] = {
    cls.TYPE: cls for cls in (
        WorkingSet, DataMask, AlarmMask, Container, SoftKeyMask, Key, OutputString,
        OutputNumber, OutputLine, OutputRectangle, OutputPolygon, NumberVariable,
        StringVariable, FontAttributes, LineAttributes, FillAttributes, ObjectPointer)
}
"""The object types this module encodes and decodes, by type byte."""


def decode_object(data: bytes, offset: int = 0) -> tuple[VtObject, int]:
    """The object at ``offset`` and the offset after it; its attribute values checked.

    Raises:
        VtPoolError: unknown type, truncated object, undefined attribute value.
    """
    if offset + 3 > len(data):
        known = f"object {int.from_bytes(data[offset:offset + 2], 'little')} " \
            if offset + 2 <= len(data) else ""
        raise VtPoolError(f"{known}at byte {offset}: truncated (an object needs ID and type)",
                          None)
    object_id = int.from_bytes(data[offset:offset + 2], "little")
    kind = data[offset + 2]
    cls = OBJECT_TYPES.get(kind)
    if cls is None:
        raise VtPoolError(f"object {object_id} at byte {offset}: unknown object type {kind}",
                          object_id)
    reader = _Reader(data, offset + 3, object_id, cls.NAME)
    obj = cls.decode_body(reader)
    for problem in obj.problems():
        raise VtPoolError(f"object {object_id} ({cls.NAME}) at byte {offset}: {problem}",
                          object_id)
    return obj, reader.pos


def check_pool(objects: Mapping[int, VtObject]) -> None:
    """Check a pool's references: one Working Set, every referenced object there and allowed.

    Raises:
        VtPoolError: naming the object whose reference is wrong.
    """
    sets = [o.id for o in objects.values() if isinstance(o, WorkingSet)]
    if len(sets) != 1:
        raise VtPoolError(f"the pool has {len(sets)} Working Set objects ({sets}), not one",
                          sets[1] if len(sets) > 1 else None)
    for obj in objects.values():
        for what, ref, types in obj.references():
            target = objects.get(ref)
            if target is None:
                raise VtPoolError(f"object {obj.id} ({obj.NAME}): {what} {ref} is not in the "
                                  "pool (dangling reference)", obj.id)
            if target.TYPE not in types:
                raise VtPoolError(f"object {obj.id} ({obj.NAME}): {what} {ref} is a "
                                  f"{target.NAME}, not allowed there", obj.id)


def decode_pool(data: bytes) -> dict[int, VtObject]:
    """Every object of a pool by ID, in pool order; the pool checked (:func:`check_pool`).

    Raises:
        VtPoolError: an empty pool, an object :func:`decode_object` rejects, a duplicate ID,
            a reference :func:`check_pool` rejects.
    """
    if not data:
        raise VtPoolError("the pool is empty")
    objects: dict[int, VtObject] = {}
    offset = 0
    while offset < len(data):
        obj, end = decode_object(data, offset)
        if obj.id in objects:
            raise VtPoolError(f"object {obj.id} at byte {offset}: a second object with this ID",
                              obj.id)
        if obj.id == NULL_ID:
            raise VtPoolError(f"object at byte {offset}: ID 65535 is the NULL ID", obj.id)
        objects[obj.id] = obj
        offset = end
    check_pool(objects)
    return objects


def encode_pool(objects: Iterable[VtObject]) -> bytes:
    """The pool's bytes, objects in the order given; checked as :func:`decode_pool` does."""
    by_id: dict[int, VtObject] = {}
    for obj in objects:
        if obj.id in by_id:
            raise VtPoolError(f"object {obj.id}: a second object with this ID", obj.id)
        by_id[obj.id] = obj
    check_pool(by_id)
    return b"".join(o.encode() for o in by_id.values())


def pool_vt_version(objects: Iterable[VtObject]) -> int:
    """The lowest VT version that shows every object (3 at least)."""
    return max((o.vt_version() for o in objects), default=3)
