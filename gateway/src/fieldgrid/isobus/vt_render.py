"""Draws a pool's mask as a VT shows it: a PNG (Pillow) or a coarse terminal view (rich).

The mask is drawn with its soft key mask's keys in a column of key cells on its right, as a
VT shows the soft key area beside the data area.

The pool is read with :func:`fieldgrid.isobus.vt_objects.decode_pool`, the same decoder the
tests use. ``values`` are the ECU's updates, by object ID: a Number Variable's or String
Variable's new value (Change Numeric / String Value), an Output Number's or Output String's
own value, or, for an Output Rectangle or Polygon, its new fill attributes object (Change
Attribute AID 5). Colours are the VT's standard palette (:func:`palette`); text uses
Pillow's default font at the Font Attributes' height, one character a fixed-width cell
as the VT's fonts have.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from PIL import Image, ImageDraw, ImageFont

from fieldgrid.isobus.vt_objects import (
    FONT_SIZES,
    NULL_ID,
    AlarmMask,
    Container,
    DataMask,
    FillAttributes,
    FontAttributes,
    Key,
    LineAttributes,
    NumberVariable,
    ObjectPointer,
    OutputLine,
    OutputNumber,
    OutputPolygon,
    OutputRectangle,
    OutputString,
    SoftKeyMask,
    StringVariable,
    VtObject,
    VtPoolError,
    WorkingSet,
)

if TYPE_CHECKING:
    from rich.console import Console

Colour = tuple[int, int, int]
Value = int | str

_STANDARD: tuple[Colour, ...] = (
    (0, 0, 0), (255, 255, 255), (0, 153, 0), (0, 153, 153), (153, 0, 0), (153, 0, 153),
    (153, 153, 0), (204, 204, 204), (153, 153, 153), (0, 0, 255), (0, 255, 0), (0, 255, 255),
    (255, 0, 0), (255, 0, 255), (255, 255, 0), (0, 0, 153))
"""ISO 11783-6's 16 standard colours: black, white, green, teal, maroon, purple, olive,
silver, grey, blue, lime, cyan, red, magenta, yellow, navy."""


def palette() -> list[Colour]:
    """The VT's standard 256-colour palette.

    0..15 the standard colours, 16..231 the 6 x 6 x 6 cube (red slowest, steps of 0x33),
    232..255 proprietary in the standard: drawn black here.
    """
    colours = list(_STANDARD)
    colours += [(51 * (n // 36), 51 * (n // 6 % 6), 51 * (n % 6)) for n in range(216)]
    colours += [(0, 0, 0)] * 24
    return colours


PALETTE = palette()

SOFT_KEY_SIZE = 60
"""A key cell's side in pixels: the designator the generator lays its key texts out for."""
_KEY_GAP = 4  # pixels around each key cell
_KEY_FRAME = 8  # grey: the frame of a key cell, as a VT marks its key positions


def format_number(number: OutputNumber, raw: int) -> str:
    """The text an Output Number shows for the raw value ``raw`` (its variable's or own).

    ``(raw + offset) * scale`` with ``decimals`` decimals (fixed or exponential), truncated
    instead of rounded with option bit 3, blank for zero with bit 2 (leading zeros, bit 1,
    need the field's width in characters: the renderer adds them).
    """
    shown = (raw + number.offset) * number.scale
    if number.options & 0x08:
        factor = 10 ** number.decimals
        shown = math.trunc(shown * factor) / factor
    if number.options & 0x04 and shown == 0:
        return ""
    return f"{shown:.{number.decimals}e}" if number.format else f"{shown:.{number.decimals}f}"


@dataclass(frozen=True)
class TextItem:
    """A text the mask shows: where, what, and which object."""

    object_id: int
    x: int
    y: int
    text: str
    key: int | None = None  # the Key it is on, for a soft key's text


class _Renderer:
    def __init__(self, objects: Mapping[int, VtObject], values: Mapping[int, Value]) -> None:
        self.objects = objects
        self.values = values
        self.texts: list[TextItem] = []
        self._fonts: dict[int, ImageFont.ImageFont | ImageFont.FreeTypeFont] = {}

    def colour(self, index: int) -> Colour:
        return PALETTE[index & 0xFF]

    def font(self, height: int) -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
        if height not in self._fonts:
            # a glyph cell of the VT's font: ascender and descender inside its height
            self._fonts[height] = ImageFont.load_default(size=max(6, round(height * 0.8)))
        return self._fonts[height]

    def get(self, object_id: int) -> VtObject | None:
        return self.objects.get(object_id)

    def fill_colour(self, fill_id: int, line_colour: Colour | None) -> Colour | None:
        fill = self.get(fill_id)
        if not isinstance(fill, FillAttributes):
            return None
        if fill.fill_type == 1:
            return line_colour
        if fill.fill_type == 2:  # 0 none, 3 a pattern: not drawn
            return self.colour(fill.colour)
        return None

    def line(self, line_id: int) -> tuple[Colour, int] | None:
        line = self.get(line_id)
        if not isinstance(line, LineAttributes) or line.width == 0:
            return None
        return self.colour(line.colour), line.width

    def draw_mask(self, image: Image.Image, mask: DataMask | AlarmMask) -> None:
        ImageDraw.Draw(image).rectangle((0, 0, image.width - 1, image.height - 1),
                                        fill=self.colour(mask.background_colour))
        for child in mask.children:
            self.draw(image, child.id, child.x, child.y)

    def soft_keys(self, mask: DataMask | AlarmMask) -> tuple[int, list[Key | None]]:
        """The soft key area's background colour and its keys in order.

        None is an empty position: an Object Pointer to NULL.
        """
        keys_mask = self.get(mask.soft_key_mask)
        if not isinstance(keys_mask, SoftKeyMask):
            return 0, []
        keys: list[Key | None] = []
        for key_id in keys_mask.keys:
            key = self.get(key_id)
            if isinstance(key, ObjectPointer):
                key = self.get(key.value)
            keys.append(key if isinstance(key, Key) else None)
        return keys_mask.background_colour, keys

    def draw_soft_keys(self, image: Image.Image, left: int, background: int,
                       keys: list[Key | None]) -> None:
        """The key column from ``left`` on: a framed cell per key position.

        Each key's designator is drawn in its cell, clipped to it as a VT does; the positions
        no key takes stay empty.
        """
        draw = ImageDraw.Draw(image)
        draw.rectangle((left, 0, image.width - 1, image.height - 1),
                       fill=self.colour(background))
        pitch = SOFT_KEY_SIZE + _KEY_GAP
        positions = max(len(keys), (image.height - _KEY_GAP) // pitch)
        for n, key in enumerate(keys + [None] * (positions - len(keys))):
            x, y = left + _KEY_GAP, _KEY_GAP + n * pitch
            draw.rectangle((x - 1, y - 1, x + SOFT_KEY_SIZE, y + SOFT_KEY_SIZE),
                           outline=self.colour(_KEY_FRAME))
            if key is None:
                continue
            cell = Image.new("RGB", (SOFT_KEY_SIZE, SOFT_KEY_SIZE),
                             self.colour(key.background_colour))
            first = len(self.texts)
            self.draw(cell, key.id, 0, 0)
            image.paste(cell, (x, y))
            self.texts[first:] = [replace(t, x=t.x + x, y=t.y + y, key=key.id)
                                  for t in self.texts[first:]]

    def draw(self, image: Image.Image, object_id: int, x: int, y: int) -> None:  # noqa: PLR0912
        obj = self.get(object_id)
        draw = ImageDraw.Draw(image)
        if isinstance(obj, Container | Key | WorkingSet):
            if isinstance(obj, Container) and obj.hidden:
                return
            for child in obj.children:
                self.draw(image, child.id, x + child.x, y + child.y)
        elif isinstance(obj, ObjectPointer):
            if obj.value != NULL_ID:
                self.draw(image, obj.value, x, y)
        elif isinstance(obj, OutputRectangle):
            self.rectangle(draw, obj, x, y)
        elif isinstance(obj, OutputPolygon):
            line = self.line(obj.line_attributes)
            fill_ref = int(self.values.get(obj.id, obj.fill_attributes))
            fill = self.fill_colour(fill_ref, line[0] if line else None)
            points = [(x + px, y + py) for px, py in obj.points]
            if obj.polygon_type == 3:
                if line:
                    draw.line(points, fill=line[0], width=line[1])
            else:
                draw.polygon(points, fill=fill, outline=line[0] if line else None,
                             width=line[1] if line else 1)
        elif isinstance(obj, OutputLine):
            line = self.line(obj.line_attributes)
            if line:
                ends = ((x, y), (x + obj.width, y + obj.height)) if obj.direction == 0 else (
                    (x, y + obj.height), (x + obj.width, y))
                draw.line(ends, fill=line[0], width=line[1])
        elif isinstance(obj, OutputString):
            self.string(image, obj, x, y)
        elif isinstance(obj, OutputNumber):
            self.number(image, obj, x, y)

    def rectangle(self, draw: ImageDraw.ImageDraw, obj: OutputRectangle, x: int, y: int) -> None:
        if obj.width == 0 or obj.height == 0:
            return
        line = self.line(obj.line_attributes)
        fill_ref = int(self.values.get(obj.id, obj.fill_attributes))
        fill = self.fill_colour(fill_ref, line[0] if line else None)
        right, bottom = x + obj.width - 1, y + obj.height - 1
        if fill is not None:
            draw.rectangle((x, y, right, bottom), fill=fill)
        if line is None:
            return
        colour, width = line
        w = width - 1
        sides = ((0, (x, y, right, y + w)), (1, (right - w, y, right, bottom)),
                 (2, (x, bottom - w, right, bottom)), (3, (x, y, x + w, bottom)))
        for bit, box in sides:
            if not obj.line_suppression & (1 << bit):
                draw.rectangle(box, fill=colour)

    def text_box(self, image: Image.Image, obj: OutputString | OutputNumber, x: int, y: int,
                 text: str) -> None:
        if obj.width == 0 or obj.height == 0:
            return
        font_obj = self.get(obj.font_attributes)
        font = font_obj if isinstance(font_obj, FontAttributes) else FontAttributes(id=NULL_ID)
        char_w, char_h = FONT_SIZES[min(font.size, len(FONT_SIZES) - 1)]
        transparent = bool(obj.options & 0x01)
        box = Image.new("RGBA", (obj.width, obj.height),
                        (0, 0, 0, 0) if transparent else (*self.colour(obj.background_colour),
                                                          255))
        pil_font = self.font(char_h)
        draw = ImageDraw.Draw(box)
        # the VT's fonts are fixed-width: one character a char_w x char_h cell
        text_w = len(text) * char_w
        horizontal = obj.justification & 0x03
        vertical = (obj.justification >> 2) & 0x03
        tx = 0.0 if horizontal == 0 else (obj.width - text_w) / (2 if horizontal == 1 else 1)
        ty = 0 if vertical == 0 else (obj.height - char_h) / (2 if vertical == 1 else 1)
        colour = (*self.colour(font.colour), 255)
        for n, char in enumerate(text):
            if char != " ":
                glyph_w = draw.textlength(char, font=pil_font)
                draw.text((tx + n * char_w + (char_w - glyph_w) / 2, ty), char, font=pil_font,
                          fill=colour)
        image.paste(box, (x, y), box)
        self.texts.append(TextItem(obj.id, x, y, text))

    def string(self, image: Image.Image, obj: OutputString, x: int, y: int) -> None:
        text: Value = obj.value
        variable = self.get(obj.variable) if obj.variable != NULL_ID else None
        if isinstance(variable, StringVariable):
            text = self.values.get(variable.id, variable.value)
        else:
            text = self.values.get(obj.id, text)
        self.text_box(image, obj, x, y, str(text).rstrip())

    def number(self, image: Image.Image, obj: OutputNumber, x: int, y: int) -> None:
        raw: Value = obj.value
        variable = self.get(obj.variable) if obj.variable != NULL_ID else None
        if isinstance(variable, NumberVariable):
            raw = self.values.get(variable.id, variable.value)
        else:
            raw = self.values.get(obj.id, raw)
        text = format_number(obj, int(raw))
        if obj.options & 0x02:
            font = self.get(obj.font_attributes)
            size = font.size if isinstance(font, FontAttributes) else 0
            chars = obj.width // FONT_SIZES[min(size, len(FONT_SIZES) - 1)][0]
            sign = "-" if text.startswith("-") else ""
            text = sign + text.lstrip("-").rjust(chars - len(sign), "0")
        self.text_box(image, obj, x, y, text)


def active_mask(objects: Mapping[int, VtObject]) -> int:
    """The Working Set's active mask at start."""
    ws = next((o for o in objects.values() if isinstance(o, WorkingSet)), None)
    if ws is None:
        raise VtPoolError("the pool has no Working Set")
    return ws.active_mask


def render(objects: Mapping[int, VtObject], mask_id: int | None = None,
           values: Mapping[int, Value] | None = None, mask_size: int = 480,
           ) -> tuple[Image.Image, list[TextItem]]:
    """The mask (default: the active one) and its soft keys as an RGB image, and its texts.

    The mask is the image's top left mask_size x mask_size pixels, the key column right of it
    (:data:`SOFT_KEY_SIZE` cells); a soft key mask with more keys than fit beside the mask
    makes the image taller.

    Raises:
        VtPoolError: ``mask_id`` is not a Data Mask or Alarm Mask of the pool.
    """
    mask_id = active_mask(objects) if mask_id is None else mask_id
    mask = objects.get(mask_id)
    if not isinstance(mask, DataMask | AlarmMask):
        raise VtPoolError(f"object {mask_id} is not a Data Mask or Alarm Mask of the pool",
                          mask_id)
    renderer = _Renderer(objects, values or {})
    background, keys = renderer.soft_keys(mask)
    pitch = SOFT_KEY_SIZE + _KEY_GAP
    image = Image.new("RGB", (mask_size + pitch + _KEY_GAP,
                              max(mask_size, len(keys) * pitch + _KEY_GAP)))
    area = Image.new("RGB", (mask_size, mask_size))  # what the mask draws stays inside it
    renderer.draw_mask(area, mask)
    image.paste(area, (0, 0))
    renderer.draw_soft_keys(image, mask_size, background, keys)
    return image, renderer.texts


def print_terminal(image: Image.Image, texts: list[TextItem], console: Console,
                   columns: int = 80) -> None:
    """A coarse view: two pixels of the image a character (half blocks), then the texts."""
    from rich.text import Text  # noqa: PLC0415

    rows = max(1, round(columns * image.height / image.width / 2))
    small = image.resize((columns, rows * 2), Image.Resampling.BOX).convert("RGB")
    for row in range(rows):
        line = Text()
        for col in range(columns):
            top = small.getpixel((col, row * 2))
            bottom = small.getpixel((col, row * 2 + 1))
            assert isinstance(top, tuple)
            assert isinstance(bottom, tuple)
            line.append("\u2580", style=f"rgb({top[0]},{top[1]},{top[2]}) on "
                                        f"rgb({bottom[0]},{bottom[1]},{bottom[2]})")
        console.print(line, no_wrap=True, crop=False)
    for item in sorted(texts, key=lambda t: (t.key is not None, t.y, t.x)):
        if item.text:
            on_key = f" (soft key {item.key})" if item.key is not None else ""
            console.print(f"  ({item.x:3d},{item.y:3d}) #{item.object_id}: {item.text}{on_key}",
                          markup=False, highlight=False)
