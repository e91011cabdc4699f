"""The VT object pool: every object type's binary form, the strict decoder, the generator.

The encoder and decoder are checked against each other for every type (hypothesis draws the
attribute values) and against byte layouts written out here from ISO 11783-6 Annex B; the
generated pool against the contract of docs/isobus-vt.md (IDs, types, header, size).
"""

from __future__ import annotations

import itertools
import struct
import zlib
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fieldgrid.errors import InvalidValueError
from fieldgrid.isobus import vt_objects as vo
from fieldgrid.isobus import vt_pool as vp

REPO = Path(__file__).resolve().parents[2]

u8 = st.integers(0, 0xFF)
u16 = st.integers(0, 0xFFFF)
i16 = st.integers(-0x8000, 0x7FFF)
ids = st.integers(0, 0xFFFE)
bit = st.integers(0, 1)
latin1 = st.text(st.characters(min_codepoint=0, max_codepoint=255), max_size=40)
children = st.lists(st.builds(vo.Child, ids, i16, i16), max_size=6).map(tuple)
macros = st.lists(st.builds(vo.MacroRef, st.integers(0, 0xFE), u16), max_size=4).map(tuple)
justification = st.sampled_from([h | v << 2 for h in range(3) for v in range(3)])

STRATEGIES: dict[type[vo.VtObject], st.SearchStrategy[Any]] = {
    vo.WorkingSet: st.builds(
        vo.WorkingSet, id=ids, background_colour=u8, selectable=bit, active_mask=u16,
        children=children, macros=macros,
        languages=st.lists(st.text("abcdefghijklmnopqrstuvwxyz", min_size=2, max_size=2),
                           max_size=4).map(tuple)),
    vo.DataMask: st.builds(vo.DataMask, id=ids, background_colour=u8, soft_key_mask=u16,
                           children=children, macros=macros),
    vo.AlarmMask: st.builds(vo.AlarmMask, id=ids, background_colour=u8, soft_key_mask=u16,
                            priority=st.integers(0, 2), acoustic_signal=st.integers(0, 3),
                            children=children, macros=macros),
    vo.Container: st.builds(vo.Container, id=ids, width=u16, height=u16, hidden=bit,
                            children=children, macros=macros),
    vo.SoftKeyMask: st.builds(vo.SoftKeyMask, id=ids, background_colour=u8,
                              keys=st.lists(ids, max_size=8).map(tuple), macros=macros),
    vo.Key: st.builds(vo.Key, id=ids, background_colour=u8, key_code=u8, children=children,
                      macros=macros),
    vo.OutputString: st.builds(vo.OutputString, id=ids, width=u16, height=u16,
                               background_colour=u8, font_attributes=u16,
                               options=st.integers(0, 7), variable=u16,
                               justification=justification, value=latin1, macros=macros),
    vo.OutputNumber: st.builds(vo.OutputNumber, id=ids, width=u16, height=u16,
                               background_colour=u8, font_attributes=u16,
                               options=st.integers(0, 15), variable=u16,
                               value=st.integers(0, 2**32 - 1),
                               offset=st.integers(-2**31, 2**31 - 1),
                               scale=st.floats(width=32, allow_nan=False, allow_infinity=False),
                               decimals=st.integers(0, 7), format=bit,
                               justification=justification, macros=macros),
    vo.OutputLine: st.builds(vo.OutputLine, id=ids, line_attributes=u16, width=u16,
                             height=u16, direction=bit, macros=macros),
    vo.OutputRectangle: st.builds(vo.OutputRectangle, id=ids, line_attributes=u16, width=u16,
                                  height=u16, line_suppression=st.integers(0, 15),
                                  fill_attributes=u16, macros=macros),
    vo.OutputPolygon: st.builds(vo.OutputPolygon, id=ids, width=u16, height=u16,
                                line_attributes=u16, fill_attributes=u16,
                                polygon_type=st.integers(0, 3),
                                points=st.lists(st.tuples(u16, u16), min_size=3,
                                                max_size=10).map(tuple), macros=macros),
    vo.NumberVariable: st.builds(vo.NumberVariable, id=ids, value=st.integers(0, 2**32 - 1)),
    vo.StringVariable: st.builds(vo.StringVariable, id=ids, value=latin1),
    vo.FontAttributes: st.builds(vo.FontAttributes, id=ids, colour=u8,
                                 size=st.integers(0, 14),
                                 font_type=st.sampled_from([0, 1, 2, 4, 5, 7]), style=u8,
                                 macros=macros),
    vo.LineAttributes: st.builds(vo.LineAttributes, id=ids, colour=u8, width=u8,
                                 line_art=u16, macros=macros),
    vo.FillAttributes: st.builds(vo.FillAttributes, id=ids, fill_type=st.integers(0, 3),
                                 colour=u8, pattern=u16, macros=macros),
    vo.ObjectPointer: st.builds(vo.ObjectPointer, id=ids, value=u16),
}


def test_every_object_type_has_a_strategy() -> None:
    assert set(STRATEGIES) == set(vo.OBJECT_TYPES.values())
    assert sorted(vo.OBJECT_TYPES) == [0, 1, 2, 3, 4, 5, 11, 12, 13, 14, 16, 21, 22, 23, 24,
                                       25, 27]


@pytest.mark.parametrize("kind", list(STRATEGIES), ids=lambda k: k.__name__)
@given(data=st.data(), tail=st.binary(max_size=8))
def test_round_trip_of_every_object_type(kind: type[vo.VtObject], data: st.DataObject,
                                         tail: bytes) -> None:
    obj = data.draw(STRATEGIES[kind])
    assert type(obj) is kind
    encoded = obj.encode()
    assert encoded[:3] == struct.pack("<HB", obj.id, obj.TYPE)
    decoded, end = vo.decode_object(encoded + tail)
    assert decoded == obj
    assert end == len(encoded)  # the object's length is its own: what follows is the next one


@pytest.mark.parametrize(
    ("obj", "expected"),
    [  # Annex B layouts written out by hand: ID, type, then the attributes in order
        (vo.WorkingSet(id=0, background_colour=1, selectable=1, active_mask=1000,
                       children=(vo.Child(8050, 2, -3),), languages=("en", "de")),
         "0000 00 01 01 e803 01 00 02 721f 0200 fdff 656e 6465"),
        (vo.DataMask(id=1000, background_colour=1, soft_key_mask=2000,
                     children=(vo.Child(4100, 8, 114),)),
         "e803 01 01 d007 01 00 0410 0800 7200"),
        (vo.AlarmMask(id=1001, background_colour=12, soft_key_mask=2001, priority=0,
                      acoustic_signal=0, macros=(vo.MacroRef(10, 5),)),
         "e903 02 0c d107 00 00 00 01 0a05"),
        (vo.Container(id=9001, width=240, height=15, hidden=0),
         "2923 03 f000 0f00 00 00 00"),
        (vo.SoftKeyMask(id=2000, background_colour=1, keys=(3000,)),
         "d007 04 01 01 00 b80b"),
        (vo.Key(id=3000, background_colour=1, key_code=1), "b80b 05 01 01 00 00"),
        (vo.OutputString(id=8000, width=150, height=12, background_colour=1,
                         font_attributes=7100, options=1, variable=0xFFFF, justification=2,
                         value="Area"),
         "401f 0b 9600 0c00 01 bc1b 01 ffff 02 0400 41726561 00"),
        (vo.OutputNumber(id=6000, width=112, height=24, background_colour=1,
                         font_attributes=7101, options=1, variable=5000, value=7, offset=-2,
                         scale=0.5, decimals=2, format=0, justification=2),
         "7017 0c 7000 1800 01 bd1b 01 8813 07000000 feffffff 0000003f 02 00 02 00"),
        (vo.OutputLine(id=1, line_attributes=7200, width=10, height=20, direction=1),
         "0100 0d 201c 0a00 1400 01 00"),
        (vo.OutputRectangle(id=4100, line_attributes=7200, width=58, height=28,
                            line_suppression=0, fill_attributes=7001),
         "0410 0e 201c 3a00 1c00 00 591b 00"),
        (vo.OutputPolygon(id=9002, width=10, height=10, line_attributes=7200,
                          fill_attributes=7020, polygon_type=0,
                          points=((5, 0), (10, 5), (5, 10))),
         "2a23 10 0a00 0a00 201c 6c1b 00 03 00 05000000 0a000500 05000a00"),
        (vo.NumberVariable(id=5000, value=0x01020304), "8813 15 04030201"),
        (vo.StringVariable(id=5100, value="ok"), "ec13 16 0200 6f6b"),
        (vo.FontAttributes(id=7100, colour=0, size=2, font_type=0, style=0),
         "bc1b 17 00 02 00 00 00"),
        (vo.LineAttributes(id=7200, colour=0, width=1, line_art=0xFFFF),
         "201c 18 00 01 ffff 00"),
        (vo.FillAttributes(id=7002, fill_type=2, colour=2), "5a1b 19 02 02 ffff 00"),
        (vo.ObjectPointer(id=9000, value=9001), "2823 1b 2923"),
        (vo.DataMask(id=1, macros=(vo.MacroRef(3, 0x1234),)),  # extended macro reference
         "0100 01 01 ffff 00 01 ff340312"),
    ],
)
def test_byte_layouts(obj: vo.VtObject, expected: str) -> None:
    assert obj.encode().hex() == expected.replace(" ", "")
    assert vo.decode_object(bytes.fromhex(expected))[0] == obj


# --- the decoder's errors name the object ----------------------------------------------------

def _default() -> tuple[bytes, dict[int, vo.VtObject]]:
    pool = vp.default_pool().pool
    return pool, vo.decode_pool(pool)


def _offset_of(pool: bytes, objects: dict[int, vo.VtObject], object_id: int) -> int:
    offset = 0
    for obj in objects.values():
        if obj.id == object_id:
            return offset
        offset += len(obj.encode())
    raise AssertionError(object_id)


def test_truncated_object_is_named() -> None:
    pool, objects = _default()
    start = _offset_of(pool, objects, vp.MAIN_MASK)
    with pytest.raises(vo.VtPoolError, match=r"object 1000 \(Data Mask\).*truncated") as err:
        vo.decode_pool(pool[:start + 20])
    assert err.value.object_id == vp.MAIN_MASK
    last = list(objects)[-1]
    with pytest.raises(vo.VtPoolError, match=rf"object {last} .*truncated"):
        vo.decode_pool(pool[:-1])


@pytest.mark.parametrize(("obj", "length", "attribute"), [
    (vo.DataMask(id=5, children=(vo.Child(8),)), 5, "soft key mask"),
    (vo.DataMask(id=5, children=(vo.Child(8),)), 7, "the number of macros"),
    (vo.DataMask(id=5, children=(vo.Child(8),)), 10, "children"),
    (vo.OutputString(id=5, value="Area"), 15, "value"),
    (vo.OutputString(id=5, value="Area", macros=(vo.MacroRef(1, 300),)), 21, "macros"),
    (vo.OutputPolygon(id=5), 14, "points"),
    (vo.OutputNumber(id=5), 22, "scale"),
])
def test_truncation_names_the_attribute(obj: vo.VtObject, length: int, attribute: str) -> None:
    with pytest.raises(vo.VtPoolError, match=rf"object 5 \({obj.NAME}\) at byte 0: truncated "
                       rf"in {attribute} \(needs \d+ bytes, the pool has {length} left\)"):
        vo.decode_object(obj.encode()[:length])


@pytest.mark.parametrize(("obj", "what"), [
    (vo.Key(id=5, children=(vo.Child(8),) * 256), "256 children"),
    (vo.SoftKeyMask(id=5, keys=(8,) * 300), "300 keys"),
    (vo.OutputPolygon(id=5, points=((0, 0),) * 256), "256 points"),
    (vo.WorkingSet(id=5, languages=("en",) * 256), "256 language codes"),
    (vo.LineAttributes(id=5, macros=(vo.MacroRef(1, 2),) * 256), "256 macros"),
])
def test_a_list_too_long_for_its_count_is_named(obj: vo.VtObject, what: str) -> None:
    with pytest.raises(vo.VtPoolError, match=rf"object 5 \({obj.NAME}\): {what}, at most 255"):
        obj.encode()


def test_unknown_type_is_named() -> None:
    pool, objects = _default()
    start = _offset_of(pool, objects, vp.SECTION_RECT + 3)
    bad = bytearray(pool)
    bad[start + 2] = 99
    with pytest.raises(vo.VtPoolError, match=r"object 4103 at byte .*unknown object type 99") \
            as err:
        vo.decode_pool(bytes(bad))
    assert err.value.object_id == 4103


def test_dangling_reference_is_named() -> None:
    _, objects = _default()
    without = [o for o in objects.values() if o.id != vp.FILL_SECTION_OFF]
    pool = b"".join(o.encode() for o in without)  # encode_pool would refuse it already
    with pytest.raises(vo.VtPoolError, match=r"object 4100 \(Output Rectangle\): fill "
                       r"attributes 7001 is not in the pool \(dangling reference\)") as err:
        vo.decode_pool(pool)
    assert err.value.object_id == 4100
    with pytest.raises(vo.VtPoolError, match="object 4100"):
        vo.encode_pool(without)


def test_reference_to_an_object_of_the_wrong_type_is_named() -> None:
    _, objects = _default()
    wrong = [vo.OutputNumber(id=o.id, variable=vp.HEALTH_TEXT)
             if o.id == 6000 else o for o in objects.values()]
    with pytest.raises(vo.VtPoolError, match=r"object 6000 .*variable 5100 is a String "
                       r"Variable, not allowed there"):
        vo.decode_pool(b"".join(o.encode() for o in wrong))


def test_duplicate_id_second_working_set_and_bad_values_are_named() -> None:
    pool, objects = _default()
    with pytest.raises(vo.VtPoolError, match=r"object 5000 .*a second object with this ID"):
        vo.decode_pool(pool + objects[5000].encode())
    with pytest.raises(vo.VtPoolError, match=r"2 Working Set objects \(\[0, 7\]\)"):
        vo.decode_pool(pool + vo.WorkingSet(id=7, active_mask=1000).encode())
    bad = bytearray(pool)
    start = _offset_of(pool, objects, vp.POSE_LOST_MASK)
    bad[start + 6] = 5  # the priority byte
    with pytest.raises(vo.VtPoolError, match=r"object 1001 \(Alarm Mask\).*priority 5"):
        vo.decode_pool(bytes(bad))
    with pytest.raises(vo.VtPoolError, match=r"object 9 .*font type 3"):
        vo.FontAttributes(id=9, font_type=3).encode()
    with pytest.raises(vo.VtPoolError, match="empty"):
        vo.decode_pool(b"")


# --- the generated pool ----------------------------------------------------------------------

def test_generated_pool_decodes_and_every_reference_resolves() -> None:
    pool, objects = _default()
    assert vo.encode_pool(objects.values()) == pool
    for obj in objects.values():
        for _what, ref, types in obj.references():
            assert ref in objects, (obj.id, ref)
            assert objects[ref].TYPE in types
    assert isinstance(next(iter(objects.values())), vo.WorkingSet)  # first, as VTs expect


@pytest.mark.parametrize(("widths", "side"), [((1.5,) * 8, 16), ((3.0,), 4),
                                              ((0.05,) + (50.0,) * 15, 24), ((2.0,) * 5, 7)])
def test_contract_ids_are_present_with_their_types(widths: tuple[float, ...], side: int) -> None:
    pool = vp.generate(vp.PoolConfig(widths), vp.PoolOptions(picture_side=side))
    objects = vo.decode_pool(pool.pool)
    for object_id, kind in vp.contract_ids(len(widths), side).items():
        assert object_id in objects, object_id
        assert kind == objects[object_id].TYPE, object_id
    assert not any(vp.SECTION_RECT + len(widths) <= i < vp.SECTION_RECT + 100 or
                   vp.CELL_RECT + side * side <= i < vp.CELL_RECT + 1000 for i in objects)
    ws = objects[0]
    assert isinstance(ws, vo.WorkingSet)
    assert ws.active_mask == vp.MAIN_MASK
    assert ws.languages == ("en",)
    main = objects[vp.MAIN_MASK]
    assert isinstance(main, vo.DataMask)
    assert main.soft_key_mask == vp.MAIN_SOFT_KEYS
    for mask, priority in ((vp.POSE_LOST_MASK, 0), (vp.SENSOR_LOST_MASK, 1)):
        alarm = objects[mask]
        assert isinstance(alarm, vo.AlarmMask)
        assert alarm.priority == priority
        assert alarm.soft_key_mask == vp.ALARM_SOFT_KEYS
    pose_lost = objects[vp.POSE_LOST_MASK]
    assert isinstance(pose_lost, vo.AlarmMask)
    assert pose_lost.acoustic_signal == 0  # the loudest
    for key, code, mask in ((vp.NEW_FIELD_KEY, 1, vp.MAIN_SOFT_KEYS),
                            (vp.ACKNOWLEDGE_KEY, 2, vp.ALARM_SOFT_KEYS)):
        key_obj, mask_obj = objects[key], objects[mask]
        assert isinstance(key_obj, vo.Key)
        assert isinstance(mask_obj, vo.SoftKeyMask)
        assert key_obj.key_code == code
        assert key in mask_obj.keys
    # docs/isobus-vt.md, "Fill attributes by class"
    contract = {7000: 8, 7001: 1, 7002: 2, 7003: 13, 7004: 3, 7005: 12, 7006: 7, 7007: 14,
                7008: 10, 7009: 8}
    for fill_id, colour in contract.items():
        fill = objects[fill_id]
        assert isinstance(fill, vo.FillAttributes)
        assert (fill.fill_type, fill.colour) == (2, colour)
    health = objects[vp.HEALTH_TEXT]
    assert isinstance(health, vo.StringVariable)
    assert health.value == " " * 32  # the firmware's shadow after a connect: all spaces


def test_numbers_show_the_variables_scaled() -> None:
    _, objects = _default()
    shown = {o.variable: o for o in objects.values() if isinstance(o, vo.OutputNumber)}
    expected = {5000: (0.0001, 2), 5001: (0.0001, 2), 5002: (0.1, 1), 5003: (0.0036, 1),
                5004: (1.0, 0), 5005: (1.0, 0)}
    for variable, (scale, decimals) in expected.items():
        number = shown[variable]
        assert number.scale == pytest.approx(scale, rel=1e-6)
        assert (number.decimals, number.offset, number.format) == (decimals, 0, 0)


def test_every_section_and_cell_is_drawn_on_the_main_mask() -> None:
    _, objects = _default()
    seen: set[int] = set()

    def walk(object_id: int) -> None:
        seen.add(object_id)
        obj = objects[object_id]
        if isinstance(obj, vo.ObjectPointer):
            walk(obj.value)
        for child in getattr(obj, "children", ()):
            walk(child.id)

    walk(vp.MAIN_MASK)
    for object_id, kind in vp.contract_ids(8, 16).items():
        if kind == vo.OUTPUT_RECTANGLE:
            assert object_id in seen, object_id
    main = objects[vp.MAIN_MASK]
    assert isinstance(main, vo.DataMask)
    assert len(main.children) <= 255


def test_section_widths_are_proportional() -> None:
    widths = (1.0, 2.0, 3.0, 2.0)
    objects = vo.decode_pool(vp.generate(vp.PoolConfig(widths)).pool)
    px = []
    for k in range(4):
        rect = objects[vp.SECTION_RECT + k]
        assert isinstance(rect, vo.OutputRectangle)
        px.append(rect.width)
    assert sum(px) == 464
    assert px == [58, 116, 174, 116]
    edges = vp.section_edges((0.05,) + (50.0,) * 15, 8, 464)
    assert all(b - a >= 1 for a, b in itertools.pairwise(edges))
    assert edges[-1] == 8 + 464


def test_header_fields_and_crc() -> None:
    config = vp.PoolConfig((1.5,) * 6)
    pool = vp.generate(config, vp.PoolOptions(mask_size=480, picture_side=20))
    data = pool.to_bytes()
    (magic, version, header_size, label, vt_version, mask, sections, side, size, crc,
     reserved) = struct.unpack_from("<4sHH7sBHBBIII", data)
    assert (magic, version, header_size) == (b"FGVP", 1, 32)
    assert crc == zlib.crc32(data[32:])
    assert label == f"{crc:08X}"[:7].encode()
    assert label.decode().upper() == label.decode()
    assert (vt_version, mask, sections, side, reserved) == (3, 480, 6, 20, 0)
    assert size == len(data) - 32 == len(pool.pool)
    assert vp.PoolFile.parse(data) == pool


@pytest.mark.parametrize(("offset", "value", "field"), [
    (0, b"FGVX", "magic"), (4, b"\x02\x00", "version"), (6, b"\x20\x01", "header size"),
    (8, b"XXXXXXX", "version label"), (15, b"\x02", "VT version"), (18, b"\x00", "sections"),
    (19, b"\x03", "picture side"), (20, b"\x00\x00\x00\x00", "pool size"),
    (24, b"\x00\x00\x00\x00", "pool CRC-32"), (28, b"\x01\x00\x00\x00", "reserved")])
def test_a_wrong_header_field_is_named(offset: int, value: bytes, field: str) -> None:
    data = bytearray(vp.default_pool().to_bytes())
    data[offset:offset + len(value)] = value
    with pytest.raises(vo.VtPoolError, match=field):
        vp.PoolFile.parse(bytes(data))


def test_size_stays_within_one_etp_message() -> None:
    largest = vp.generate(vp.PoolConfig((0.05,) + (50.0,) * 15),
                          vp.PoolOptions(picture_side=24, mask_size=1024))
    assert len(largest.pool) <= vp.MAX_POOL_SIZE
    print(f"G = 24, 16 sections: {len(largest.pool)} bytes")
    default = vp.default_pool()
    assert len(default.pool) < len(largest.pool)


def test_deterministic(tmp_path: Path) -> None:
    toml = tmp_path / "fieldgridd.toml"
    toml.write_text("[implement]\nsection_widths_m = [2.0, 3.0, 2.0]\n")
    first = vp.generate(vp.config_from_toml(toml)).to_bytes()
    assert first == vp.generate(vp.config_from_toml(toml)).to_bytes()
    assert first == vp.generate(vp.PoolConfig((2.0, 3.0, 2.0))).to_bytes()
    assert vp.PoolFile.parse(first).sections == 3
    assert first != vp.default_pool().to_bytes()


def test_config_and_options_are_checked(tmp_path: Path) -> None:
    assert vp.config_from_mapping({}) == vp.PoolConfig()
    for bad in ([], [1.5] * 17, [0.01], ["1.5"], [True], 1.5):
        with pytest.raises(InvalidValueError, match=r"implement\.section_widths_m"):
            vp.config_from_mapping({"implement.section_widths_m": bad})
    for options in (vp.PoolOptions(picture_side=3), vp.PoolOptions(picture_side=25),
                    vp.PoolOptions(mask_size=100), vp.PoolOptions(vt_version=2)):
        with pytest.raises(InvalidValueError):
            vp.generate(vp.PoolConfig(), options)
    assert vp.generate(vp.PoolConfig(), vp.PoolOptions(vt_version=5)).vt_version == 5
    (tmp_path / "bad.toml").write_text("[implement\n")
    with pytest.raises(InvalidValueError, match="not a TOML file"):
        vp.config_from_toml(tmp_path / "bad.toml")


def test_shipped_default_pool_is_current() -> None:
    shipped = REPO / "firmware" / "isobus" / "default.fgvp"
    assert shipped.read_bytes() == vp.default_pool().to_bytes(), "run tools/gen_docs.py"
