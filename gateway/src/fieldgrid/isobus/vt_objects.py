"""ISO 11783-6 Annex B binary objects: dataclasses, their encoder and a strict decoder.

Each object starts with its ID (2 bytes) and type (1 byte); everything is little-endian and
the attributes follow in the order of Annex B. The object types here are those the ECU's pool
uses (:data:`OBJECT_TYPES`). :func:`decode_pool` reads a whole pool as a VT receives it after
the Object Pool Transfer function byte and rejects, naming the object's ID: an unknown type, a
truncated object, an attribute value the standard does not define, a duplicate ID, a second
Working Set, and a reference (child, variable, attribute object, soft key mask, macro) to an
object that is not in the pool or not of a type allowed there.

Each type's attributes are its dataclass fields, declared in Annex B order with their binary
form (:func:`_value`, :func:`_ref`, :func:`_text`, :func:`_items`): one encoder
(:meth:`VtObject.encode`), one decoder (:func:`decode_object`) and one reference walk
(:meth:`VtObject.references`) read that table for every type.

The byte layouts were checked against AgIsoStack++'s parser (the VT server the tests use as
an independent peer); docs/isobus-vt.md says what it accepts differently.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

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
PICTURE_GRAPHIC = 20  # not decoded: a fill pattern can never resolve in a pool of these types
OBJECT_POINTER = 27
MACRO = 28  # not decoded: a macro reference can never resolve in a pool of these types

_GRAPHICS = frozenset({OUTPUT_STRING, OUTPUT_NUMBER, OUTPUT_LINE, OUTPUT_RECTANGLE,
                       OUTPUT_POLYGON, OBJECT_POINTER})
"""Output objects of this module, allowed as children of every parent here."""
_CHILDREN = _GRAPHICS | {CONTAINER}
"""What a Working Set, mask, Container or Key may have as children."""
_SOFT_KEY_CHILDREN = frozenset({KEY, OBJECT_POINTER})

_EXTENDED_MACRO = 0xFF
_FONT_TYPES = frozenset({0, 1, 2, 4, 5, 7})  # ISO 8859-1, -15, -2, -4, -5, -7
_MAX_FONT_SIZE = 14  # 128 x 192


class _Reader:
    """Reads one object's attributes; running out of bytes names the object and attribute."""

    def __init__(self, data: bytes, offset: int, object_id: int, name: str) -> None:
        self.data = data
        self.pos = offset
        self.start = offset
        self.object_id = object_id
        self.name = name
        self.attribute = ""  # what is being read, for the truncation message

    def take(self, n: int) -> bytes:
        if self.pos + n > len(self.data):
            raise VtPoolError(
                f"object {self.object_id} ({self.name}) at byte {self.start - 3}: truncated "
                f"in {self.attribute} (needs {self.pos + n - self.start + 3} bytes, the pool "
                f"has {len(self.data) - self.start + 3} left)", self.object_id)
        chunk = self.data[self.pos:self.pos + n]
        self.pos += n
        return chunk

    def unpack(self, fmt: str) -> Any:
        """One value of struct format ``fmt``, or a tuple when ``fmt`` has several."""
        values = struct.unpack("<" + fmt, self.take(struct.calcsize("<" + fmt)))
        return values[0] if len(values) == 1 else values


def _encode_macro(m: MacroRef) -> bytes:
    if m.macro_id <= 0xFF:
        return struct.pack("<BB", m.event, m.macro_id)
    return struct.pack("<BBBB", _EXTENDED_MACRO, m.macro_id & 0xFF, m.event, m.macro_id >> 8)


def _decode_macro(r: _Reader) -> MacroRef:
    first = r.unpack("B")
    if first == _EXTENDED_MACRO:
        low, event, high = r.unpack("BBB")
        return MacroRef(event, low | high << 8)
    return MacroRef(first, r.unpack("B"))


@dataclass(frozen=True)
class _List:
    """A list attribute's items: how one is encoded and read, and what it refers to."""

    what: str  # the items, plural, for messages
    encode: Callable[[Any], bytes]
    decode: Callable[[_Reader], Any]
    ref: str = ""  # an item as a reference, for messages (the field's types say which)
    ref_id: Callable[[Any], int] = int


_CHILD_LIST = _List("children", lambda c: struct.pack("<Hhh", c.id, c.x, c.y),
                    lambda r: Child(*r.unpack("Hhh")), "child", lambda c: int(c.id))
_KEY_LIST = _List("keys", lambda k: struct.pack("<H", k), lambda r: r.unpack("H"), "key")
_POINT_LIST = _List("points", lambda p: struct.pack("<HH", *p), lambda r: r.unpack("HH"))
_LANGUAGE_LIST = _List("language codes", lambda code: code.encode("ascii"),
                       lambda r: r.take(2).decode("latin-1"))
_MACRO_LIST = _List("macros", _encode_macro, _decode_macro, "macro",
                    lambda m: int(m.macro_id))
_TEXT = "text"  # a latin-1 string after its 2-byte length


@dataclass(frozen=True)
class _Attr:
    """One attribute's binary form: a struct format, ``_TEXT``, or the items of a list.

    ``refers``: the object types a reference (the value, or each item) may name.
    """

    fmt: str
    items: _List | None = None
    refers: frozenset[int] = frozenset()
    null_ok: bool = True  # a reference may be NULL
    label: str = ""  # in messages, when not the field's name

    def what(self, name: str) -> str:
        return self.label or name.replace("_", " ")


_META = "vt"  # the dataclass field metadata key of an _Attr


def _value(fmt: str, default: float = 0) -> Any:
    """A field for one number of struct format ``fmt``."""
    return field(default=default, metadata={_META: _Attr(fmt)})


def _ref(types: Iterable[int], *, null_ok: bool = True, label: str = "") -> Any:
    """A field for a 2-byte object ID, NULL by default."""
    return field(default=NULL_ID, metadata={
        _META: _Attr("H", refers=frozenset(types), null_ok=null_ok, label=label)})


def _text() -> Any:
    return field(default="", metadata={_META: _Attr(_TEXT)})


def _items(kind: _List, types: Iterable[int] = (), default: tuple[Any, ...] = ()) -> Any:
    return field(default=default, metadata={_META: _Attr("", kind, frozenset(types))})


def _macros() -> Any:
    return _items(_MACRO_LIST, {MACRO})


@dataclass(frozen=True)
class _Lists:
    """List attributes that follow each other, laid out as Annex B does.

    Their counts (a byte each) come first, then the items of each in turn.
    """

    members: tuple[tuple[str, _List], ...]


def _attributes(cls: type[VtObject]) -> tuple[tuple[str, _Attr], ...]:
    """``cls``'s attributes in Annex B order (the ID, before the type, is not one)."""
    return tuple((f.name, f.metadata[_META]) for f in dataclasses.fields(cls)
                 if _META in f.metadata)


def _layout(cls: type[VtObject]) -> tuple[tuple[str, _Attr] | _Lists, ...]:
    """``cls``'s attributes as encoded: one by one, each run of lists as one :class:`_Lists`."""
    steps: list[tuple[str, _Attr] | _Lists] = []
    for name, attr in _attributes(cls):
        if attr.items is None:
            steps.append((name, attr))
        elif steps and isinstance(steps[-1], _Lists):
            steps[-1] = _Lists((*steps[-1].members, (name, attr.items)))
        else:
            steps.append(_Lists(((name, attr.items),)))
    return tuple(steps)


def _boolean(value: int, what: str) -> Iterator[str]:
    if value not in (0, 1):
        yield f"{what} {value} is neither 0 nor 1"


@dataclass(frozen=True, kw_only=True)
class VtObject:
    """One object of a pool: its ID; the subclasses add the attributes of their type."""

    TYPE: ClassVar[int]
    NAME: ClassVar[str]
    id: int

    def body(self) -> bytes:
        """The attributes after ID and type."""
        out = bytearray()
        for step in _layout(type(self)):
            if isinstance(step, _Lists):
                lists = [(kind, getattr(self, name)) for name, kind in step.members]
                out += struct.pack(f"<{len(lists)}B", *(len(items) for _, items in lists))
                for kind, items in lists:
                    out += b"".join(map(kind.encode, items))
                continue
            name, attr = step
            if attr.fmt == _TEXT:
                text = getattr(self, name).encode("latin-1")
                out += struct.pack("<H", len(text)) + text
            else:
                out += struct.pack("<" + attr.fmt, getattr(self, name))
        return bytes(out)

    @classmethod
    def decode_body(cls, r: _Reader) -> VtObject:
        """The object whose attributes ``r`` reads (ID and type already read)."""
        values: dict[str, Any] = {}
        for step in _layout(cls):
            if isinstance(step, _Lists):
                counts = []
                for name, _ in step.members:
                    r.attribute = f"the number of {name.replace('_', ' ')}"
                    counts.append(r.unpack("B"))
                for (name, kind), count in zip(step.members, counts, strict=True):
                    r.attribute = name.replace("_", " ")
                    values[name] = tuple(kind.decode(r) for _ in range(count))
                continue
            name, attr = step
            r.attribute = attr.what(name)
            if attr.fmt == _TEXT:
                values[name] = r.take(r.unpack("H")).decode("latin-1")
            else:
                values[name] = r.unpack(attr.fmt)
        return cls(id=r.object_id, **values)

    def references(self) -> Iterator[tuple[str, int, frozenset[int]]]:
        """(what, object ID, the types allowed there) for every object this one refers to.

        NULL attribute references are left out where NULL is allowed; children never are.
        """
        for name, attr in _attributes(type(self)):
            value = getattr(self, name)
            if not attr.refers:
                continue
            if attr.items is not None:
                for item in value:
                    yield attr.items.ref, attr.items.ref_id(item), attr.refers
            elif value != NULL_ID or not attr.null_ok:
                yield attr.what(name), value, attr.refers

    def problems(self) -> Iterator[str]:
        """Attribute values the standard does not define, then lists too long to count."""
        yield from self.value_problems()
        for name, attr in _attributes(type(self)):
            items = getattr(self, name)
            if attr.items is not None and len(items) > 0xFF:
                yield f"{len(items)} {attr.items.what}, at most 255"

    def value_problems(self) -> Iterator[str]:
        """The type's own checks of its attribute values."""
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


@dataclass(frozen=True, kw_only=True)
class WorkingSet(VtObject):
    """Type 0: the working set, its designator (children) and the active mask at start."""

    TYPE: ClassVar[int] = WORKING_SET
    NAME: ClassVar[str] = "Working Set"
    background_colour: int = _value("B", 1)
    selectable: int = _value("B", 1)
    active_mask: int = _ref({DATA_MASK, ALARM_MASK}, null_ok=False)
    children: tuple[Child, ...] = _items(_CHILD_LIST, _CHILDREN)
    macros: tuple[MacroRef, ...] = _macros()
    languages: tuple[str, ...] = _items(_LANGUAGE_LIST, default=("en",))

    def value_problems(self) -> Iterator[str]:
        yield from _boolean(self.selectable, "selectable")
        for code in self.languages:
            if len(code) != 2 or not code.isascii() or not code.isalpha():
                yield f"language code {code!r} is not two ASCII letters"


@dataclass(frozen=True, kw_only=True)
class DataMask(VtObject):
    """Type 1: a data mask, its soft key mask and children."""

    TYPE: ClassVar[int] = DATA_MASK
    NAME: ClassVar[str] = "Data Mask"
    background_colour: int = _value("B", 1)
    soft_key_mask: int = _ref({SOFT_KEY_MASK})
    children: tuple[Child, ...] = _items(_CHILD_LIST, _CHILDREN)
    macros: tuple[MacroRef, ...] = _macros()


@dataclass(frozen=True, kw_only=True)
class AlarmMask(VtObject):
    """Type 2: an alarm mask: priority (0 high, 1 medium, 2 low), acoustic signal (0..3)."""

    TYPE: ClassVar[int] = ALARM_MASK
    NAME: ClassVar[str] = "Alarm Mask"
    background_colour: int = _value("B", 1)
    soft_key_mask: int = _ref({SOFT_KEY_MASK})
    priority: int = _value("B", 1)
    acoustic_signal: int = _value("B", 3)
    children: tuple[Child, ...] = _items(_CHILD_LIST, _CHILDREN)
    macros: tuple[MacroRef, ...] = _macros()

    def value_problems(self) -> Iterator[str]:
        if self.priority > 2:
            yield f"priority {self.priority} (0 high, 1 medium, 2 low)"
        if self.acoustic_signal > 3:
            yield f"acoustic signal {self.acoustic_signal} (0 highest .. 3 none)"


@dataclass(frozen=True, kw_only=True)
class Container(VtObject):
    """Type 3: groups children in a width x height box; hidden 0 or 1."""

    TYPE: ClassVar[int] = CONTAINER
    NAME: ClassVar[str] = "Container"
    width: int = _value("H")
    height: int = _value("H")
    hidden: int = _value("B")
    children: tuple[Child, ...] = _items(_CHILD_LIST, _CHILDREN)
    macros: tuple[MacroRef, ...] = _macros()

    def value_problems(self) -> Iterator[str]:
        yield from _boolean(self.hidden, "hidden")


@dataclass(frozen=True, kw_only=True)
class SoftKeyMask(VtObject):
    """Type 4: the keys of a mask's soft key area (IDs only, no positions)."""

    TYPE: ClassVar[int] = SOFT_KEY_MASK
    NAME: ClassVar[str] = "Soft Key Mask"
    background_colour: int = _value("B", 1)
    keys: tuple[int, ...] = _items(_KEY_LIST, _SOFT_KEY_CHILDREN)
    macros: tuple[MacroRef, ...] = _macros()


@dataclass(frozen=True, kw_only=True)
class Key(VtObject):
    """Type 5: a soft key: its code (reported in Soft Key Activation) and designator."""

    TYPE: ClassVar[int] = KEY
    NAME: ClassVar[str] = "Key"
    background_colour: int = _value("B", 1)
    key_code: int = _value("B")
    children: tuple[Child, ...] = _items(_CHILD_LIST, _CHILDREN)
    macros: tuple[MacroRef, ...] = _macros()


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
    width: int = _value("H")
    height: int = _value("H")
    background_colour: int = _value("B", 1)
    font_attributes: int = _ref({FONT_ATTRIBUTES})
    options: int = _value("B")
    variable: int = _ref({STRING_VARIABLE})
    justification: int = _value("B")
    value: str = _text()
    macros: tuple[MacroRef, ...] = _macros()

    def value_problems(self) -> Iterator[str]:
        if self.options > 0x07:
            yield f"options {self.options:#x} (bits 0-2 only)"
        yield from _justification(self.justification)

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
    width: int = _value("H")
    height: int = _value("H")
    background_colour: int = _value("B", 1)
    font_attributes: int = _ref({FONT_ATTRIBUTES})
    options: int = _value("B")
    variable: int = _ref({NUMBER_VARIABLE})
    value: int = _value("I")
    offset: int = _value("i")
    scale: float = _value("f", 1.0)
    decimals: int = _value("B")
    format: int = _value("B")
    justification: int = _value("B")
    macros: tuple[MacroRef, ...] = _macros()

    def value_problems(self) -> Iterator[str]:
        if self.options > 0x0F:
            yield f"options {self.options:#x} (bits 0-3 only)"
        if self.decimals > 7:
            yield f"decimals {self.decimals} (0..7)"
        yield from _boolean(self.format, "format")
        if not math.isfinite(self.scale):
            yield f"scale {self.scale} is not finite"
        yield from _justification(self.justification)

    def vt_version(self) -> int:
        return 4 if self.options & 0x0C or self.justification & 0x0C else 3


@dataclass(frozen=True, kw_only=True)
class OutputLine(VtObject):
    """Type 13: a line across its width x height box; direction 0 top left to bottom right."""

    TYPE: ClassVar[int] = OUTPUT_LINE
    NAME: ClassVar[str] = "Output Line"
    line_attributes: int = _ref({LINE_ATTRIBUTES})
    width: int = _value("H")
    height: int = _value("H")
    direction: int = _value("B")
    macros: tuple[MacroRef, ...] = _macros()

    def value_problems(self) -> Iterator[str]:
        yield from _boolean(self.direction, "line direction")


@dataclass(frozen=True, kw_only=True)
class OutputRectangle(VtObject):
    """Type 14: a rectangle; line suppression bits 0 top, 1 right, 2 bottom, 3 left."""

    TYPE: ClassVar[int] = OUTPUT_RECTANGLE
    NAME: ClassVar[str] = "Output Rectangle"
    line_attributes: int = _ref({LINE_ATTRIBUTES})
    width: int = _value("H")
    height: int = _value("H")
    line_suppression: int = _value("B")
    fill_attributes: int = _ref({FILL_ATTRIBUTES})
    macros: tuple[MacroRef, ...] = _macros()

    def value_problems(self) -> Iterator[str]:
        if self.line_suppression > 0x0F:
            yield f"line suppression {self.line_suppression:#x} (bits 0-3 only)"


@dataclass(frozen=True, kw_only=True)
class OutputPolygon(VtObject):
    """Type 16: a polygon of points relative to its top left; type 0 convex .. 3 open."""

    TYPE: ClassVar[int] = OUTPUT_POLYGON
    NAME: ClassVar[str] = "Output Polygon"
    width: int = _value("H")
    height: int = _value("H")
    line_attributes: int = _ref({LINE_ATTRIBUTES})
    fill_attributes: int = _ref({FILL_ATTRIBUTES})
    polygon_type: int = _value("B")
    points: tuple[tuple[int, int], ...] = _items(_POINT_LIST, default=((0, 0), (1, 0), (0, 1)))
    macros: tuple[MacroRef, ...] = _macros()

    def value_problems(self) -> Iterator[str]:
        if self.polygon_type > 3:
            yield f"polygon type {self.polygon_type} (0 convex, 1 non-convex, 2 complex, 3 open)"
        if len(self.points) < 3:
            yield f"{len(self.points)} points, at least 3"


@dataclass(frozen=True, kw_only=True)
class NumberVariable(VtObject):
    """Type 21: an unsigned 32-bit value that Output Numbers show."""

    TYPE: ClassVar[int] = NUMBER_VARIABLE
    NAME: ClassVar[str] = "Number Variable"
    value: int = _value("I")


@dataclass(frozen=True, kw_only=True)
class StringVariable(VtObject):
    """Type 22: a fixed-length string (its length is the initial value's)."""

    TYPE: ClassVar[int] = STRING_VARIABLE
    NAME: ClassVar[str] = "String Variable"
    value: str = _text()


@dataclass(frozen=True, kw_only=True)
class FontAttributes(VtObject):
    """Type 23: font colour, size (0 6x8 .. 14 128x192), type (0 ISO 8859-1), style bits."""

    TYPE: ClassVar[int] = FONT_ATTRIBUTES
    NAME: ClassVar[str] = "Font Attributes"
    colour: int = _value("B")
    size: int = _value("B")
    font_type: int = _value("B")
    style: int = _value("B")
    macros: tuple[MacroRef, ...] = _macros()

    def value_problems(self) -> Iterator[str]:
        if self.size > _MAX_FONT_SIZE:
            yield f"font size {self.size} (0..14)"
        if self.font_type not in _FONT_TYPES:
            yield f"font type {self.font_type} (0, 1, 2, 4, 5 or 7)"


FONT_SIZES: tuple[tuple[int, int], ...] = (
    (6, 8), (8, 8), (8, 12), (12, 16), (16, 16), (16, 24), (24, 32), (32, 32), (32, 48),
    (48, 64), (64, 64), (64, 96), (96, 128), (128, 128), (128, 192))
"""Width x height in pixels of each font size (Font Attributes' size 0 .. 14)."""


@dataclass(frozen=True, kw_only=True)
class LineAttributes(VtObject):
    """Type 24: line colour, width in pixels, line art (16-bit pattern, 0xFFFF solid)."""

    TYPE: ClassVar[int] = LINE_ATTRIBUTES
    NAME: ClassVar[str] = "Line Attributes"
    colour: int = _value("B")
    width: int = _value("B", 1)
    line_art: int = _value("H", 0xFFFF)
    macros: tuple[MacroRef, ...] = _macros()


@dataclass(frozen=True, kw_only=True)
class FillAttributes(VtObject):
    """Type 25: fill type (0 none, 1 line colour, 2 fill colour, 3 pattern), colour."""

    TYPE: ClassVar[int] = FILL_ATTRIBUTES
    NAME: ClassVar[str] = "Fill Attributes"
    fill_type: int = _value("B", 2)
    colour: int = _value("B")
    pattern: int = _ref({PICTURE_GRAPHIC}, label="fill pattern")
    macros: tuple[MacroRef, ...] = _macros()

    def value_problems(self) -> Iterator[str]:
        if self.fill_type > 3:
            yield f"fill type {self.fill_type} (0..3)"


@dataclass(frozen=True, kw_only=True)
class ObjectPointer(VtObject):
    """Type 27: shows the object it points to (NULL: nothing) where the pointer is."""

    TYPE: ClassVar[int] = OBJECT_POINTER
    NAME: ClassVar[str] = "Object Pointer"
    value: int = _ref(_CHILDREN | {KEY})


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
