"""What the VT shows of the pool after the ECU's updates: the renderer, and ``fieldgrid vt``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from PIL import Image, ImageChops

from fieldgrid.cli import main
from fieldgrid.isobus import vt_objects as vo
from fieldgrid.isobus import vt_pool as vp
from fieldgrid.isobus.vt_render import PALETTE, SOFT_KEY_SIZE, format_number, render

GREEN, TEAL, MAGENTA, GREY, WHITE, YELLOW = (0, 153, 0), (0, 153, 153), (255, 0, 255), \
    (153, 153, 153), (255, 255, 255), (255, 255, 0)


def positions(objects: dict[int, vo.VtObject], mask: int) -> dict[int, tuple[int, int]]:
    """Every object's top left on the mask (walked here, not with the renderer's code)."""
    found: dict[int, tuple[int, int]] = {}

    def walk(object_id: int, x: int, y: int) -> None:
        found.setdefault(object_id, (x, y))
        obj = objects[object_id]
        if isinstance(obj, vo.ObjectPointer):
            walk(obj.value, x, y)
        for child in getattr(obj, "children", ()):
            walk(child.id, x + child.x, y + child.y)

    walk(mask, 0, 0)
    return found


def centre(objects: dict[int, vo.VtObject], where: dict[int, tuple[int, int]],
           object_id: int) -> tuple[int, int]:
    obj = objects[object_id]
    assert isinstance(obj, vo.OutputRectangle | vo.OutputNumber)
    x, y = where[object_id]
    return x + obj.width // 2, y + obj.height // 2


@pytest.fixture(scope="module")
def pool() -> dict[int, vo.VtObject]:
    return vo.decode_pool(vp.default_pool().pool)


def test_palette_is_the_standard_one() -> None:
    assert len(PALETTE) == 256
    assert PALETTE[:4] == [(0, 0, 0), (255, 255, 255), GREEN, TEAL]
    assert PALETTE[8] == GREY
    assert PALETTE[12:15] == [(255, 0, 0), MAGENTA, YELLOW]
    assert PALETTE[16] == (0, 0, 0)
    assert PALETTE[17] == (0, 0, 51)
    assert PALETTE[16 + 36] == (51, 0, 0)
    assert PALETTE[231] == WHITE


def test_section_and_cell_colours_follow_the_updates(pool: dict[int, vo.VtObject]) -> None:
    side = 16
    values: dict[int, int | str] = {
        vp.SECTION_RECT + 2: vp.FILL_SECTION_WORKING,
        vp.HINT_RECT + 5: vp.FILL_HINT_OFF,
        vp.cell_id(3, 11, side): vp.FILL_OVERLAP,
        vp.cell_id(0, 0, side): vp.FILL_PROCESSED,
    }
    image, _ = render(pool, values=values)
    where = positions(pool, vp.MAIN_MASK)
    assert image.getpixel(centre(pool, where, vp.SECTION_RECT + 2)) == GREEN
    assert image.getpixel(centre(pool, where, vp.SECTION_RECT + 3)) == WHITE  # section off
    assert image.getpixel(centre(pool, where, vp.HINT_RECT + 5)) == YELLOW
    assert image.getpixel(centre(pool, where, vp.HINT_RECT + 4)) == GREY  # not available
    assert image.getpixel(centre(pool, where, vp.cell_id(3, 11, side))) == MAGENTA
    assert image.getpixel(centre(pool, where, vp.cell_id(0, 0, side))) == TEAL
    assert image.getpixel(centre(pool, where, vp.cell_id(15, 0, side))) == GREY  # unknown
    # the contract's geometry: 16 x 16 cells of 15 px, row j from the top, column i from left
    x0, y0 = where[vp.cell_id(0, 0, side)]
    assert where[vp.cell_id(3, 11, side)] == (x0 + 3 * 15, y0 + 11 * 15)
    # the sections' rectangles left to right, the hints above them
    xs = [where[vp.SECTION_RECT + k][0] for k in range(8)]
    assert xs == sorted(xs)
    assert where[vp.HINT_RECT][1] < where[vp.SECTION_RECT][1]


def test_number_text_changes_with_its_value(pool: dict[int, vo.VtObject]) -> None:
    zero, _ = render(pool, values={vp.PROCESSED_M2: 0})
    some, texts = render(pool, values={vp.PROCESSED_M2: 123456})
    box = ImageChops.difference(zero, some).getbbox()
    assert box is not None
    number = pool[6000]
    assert isinstance(number, vo.OutputNumber)
    x, y = positions(pool, vp.MAIN_MASK)[6000]
    left, top, right, bottom = box
    assert x <= left
    assert right <= x + number.width
    assert y <= top
    assert bottom <= y + number.height
    assert {t.object_id: t.text for t in texts}[6000] == "12.35"  # 123456 m2 = 12.3456 ha
    # right-justified: the digits end at the box's right edge
    assert right > x + number.width * 3 // 4


def test_health_text_and_mask_choice(pool: dict[int, vo.VtObject]) -> None:
    _, texts = render(pool, values={vp.HEALTH_TEXT: "lidar lost".ljust(32)})
    assert "lidar lost" in [t.text for t in texts]
    alarm, texts = render(pool, vp.POSE_LOST_MASK)
    assert alarm.getpixel((2, 2)) == (255, 0, 0)
    assert "POSE LOST" in [t.text for t in texts]
    with pytest.raises(vo.VtPoolError, match="object 4100 is not a Data Mask"):
        render(pool, vp.SECTION_RECT)


def _dark_pixels(image: Image.Image, box: tuple[int, int, int, int]) -> int:
    """How many pixels in ``box`` are dark: black text, not a white key or its grey frame."""
    return sum(image.crop(box).convert("L").histogram()[:128])


def test_soft_keys_are_drawn_beside_the_mask(pool: dict[int, vo.VtObject]) -> None:
    image, texts = render(pool)
    assert image.width > 480 + SOFT_KEY_SIZE
    assert image.height == 480
    on_key = {t.text: t for t in texts if t.key == vp.NEW_FIELD_KEY}
    assert set(on_key) == {"New", "field"}
    new = on_key["New"]
    assert new.x > 480
    assert new.x + SOFT_KEY_SIZE <= image.width
    assert new.y < on_key["field"].y < SOFT_KEY_SIZE
    # the label's pixels are in the key's cell: black text on the key's white, gone when
    # the label is blank
    cell = (480, 0, image.width, SOFT_KEY_SIZE + 8)
    assert _dark_pixels(image, cell) > 10
    assert image.getpixel((new.x + 2, new.y + SOFT_KEY_SIZE // 2)) == WHITE
    blank, _ = render(pool, values={8060: "", 8061: ""})
    assert _dark_pixels(blank, cell) == 0
    assert blank.crop((0, 0, 480, 480)).tobytes() == image.crop((0, 0, 480, 480)).tobytes()
    alarm_keys = [t.text for t in render(pool, vp.POSE_LOST_MASK)[1] if t.key is not None]
    assert alarm_keys == ["Alarm", "OK"]


def test_soft_key_positions_follow_the_mask_order(pool: dict[int, vo.VtObject]) -> None:
    # an Object Pointer to NULL keeps its position empty; one to a Key shows the Key
    objects = dict(pool)
    objects[9500] = vo.ObjectPointer(id=9500)
    objects[9501] = vo.ObjectPointer(id=9501, value=vp.NEW_FIELD_KEY)
    objects[vp.MAIN_SOFT_KEYS] = vo.SoftKeyMask(id=vp.MAIN_SOFT_KEYS, keys=(9500, 9501))
    image, texts = render(objects)
    first = {t.text: t for t in render(pool)[1]}["New"]
    moved = {t.text: t for t in texts}["New"]
    assert (moved.x, moved.y) == (first.x, first.y + SOFT_KEY_SIZE + 4)
    assert _dark_pixels(image, (480, 0, image.width, SOFT_KEY_SIZE + 2)) == 0


def test_number_format() -> None:
    n = vo.OutputNumber(id=1, variable=vo.NULL_ID, scale=0.0036, decimals=1)
    assert format_number(n, 2500) == "9.0"
    assert format_number(vo.OutputNumber(id=1, scale=0.1, decimals=1, offset=-10), 37) == "2.7"
    assert format_number(vo.OutputNumber(id=1, scale=1.0, decimals=2, options=0x08), 0) == \
        "0.00"
    assert format_number(vo.OutputNumber(id=1, scale=0.001, decimals=2, options=0x08),
                         1999) == "1.99"  # truncated, not rounded
    assert format_number(vo.OutputNumber(id=1, scale=0.001, decimals=2), 1999) == "2.00"
    assert format_number(vo.OutputNumber(id=1, options=0x04), 0) == ""
    assert format_number(vo.OutputNumber(id=1, decimals=1, format=1), 12345) == "1.2e+04"


def test_cli_pool_and_show(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    toml = tmp_path / "fieldgridd.toml"
    toml.write_text("[implement]\nsection_widths_m = [3.0, 3.0, 3.0, 3.0]\n")
    out = tmp_path / "pool.fgvp"
    assert main(["vt", "pool", "--config", str(toml), "--picture-side", "12", "-o",
                 str(out)]) == 0
    printed = capsys.readouterr().out
    parsed = vp.PoolFile.parse(out.read_bytes())
    assert (parsed.sections, parsed.picture_side) == (4, 12)
    assert f"label {parsed.label}" in printed
    assert f"pool {len(parsed.pool)} bytes" in printed
    assert f"{144 + 4 + 4 + 5 + 1:5d}  Output Rectangle" in printed  # cells, sections, hints,
    # the legend's and the picture's frame

    values = tmp_path / "values.json"
    values.write_text(json.dumps({"5000": 250000, str(vp.SECTION_RECT + 1): 7002}))
    png = tmp_path / "main.png"
    assert main(["vt", "show", str(out), "--values", str(values), "--png", str(png)]) == 0
    image = Image.open(png).convert("RGB")
    objects = vo.decode_pool(parsed.pool)
    where = positions(objects, vp.MAIN_MASK)
    assert image.getpixel(centre(objects, where, vp.SECTION_RECT + 1)) == GREEN
    capsys.readouterr()

    raw = tmp_path / "pool.iop"
    raw.write_bytes(parsed.pool)
    assert main(["vt", "show", str(raw), "--values", str(values)]) == 0
    terminal = capsys.readouterr().out
    assert "\u2580" in terminal
    assert "#6000: 25.00" in terminal
    assert f"#8060: New (soft key {vp.NEW_FIELD_KEY})" in terminal


def test_cli_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.fgvp"
    data = bytearray(vp.default_pool().to_bytes())
    data[40] ^= 0xFF
    bad.write_bytes(bytes(data))
    assert main(["vt", "show", str(bad)]) == 1
    assert "fieldgrid vt: error: pool file: pool CRC-32" in capsys.readouterr().err
    assert main(["vt", "pool", "--picture-side", "30", "-o", str(tmp_path / "x.fgvp")]) == 1
    assert "picture side 30" in capsys.readouterr().err
    values = tmp_path / "v.json"
    values.write_text("[1, 2]")
    good = tmp_path / "good.fgvp"
    good.write_bytes(vp.default_pool().to_bytes())
    assert main(["vt", "show", str(good), "--values", str(values)]) == 1
    assert "wanted an object" in capsys.readouterr().err
