"""Summary codec against the byte layout of docs/summaries.md, commands and DM1."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fieldgrid.errors import MessageDecodeError
from fieldgrid.protocol.summaries import (
    Block,
    Command,
    Dm1,
    Dtc,
    Layout,
    TileMessage,
    cell_state,
    decode_command,
    decode_dm1,
    decode_layout,
    decode_summary,
    decode_tiles,
    encode_dm1,
    encode_layout,
    encode_refresh,
    encode_subscribe,
    encode_summary,
    encode_tiles,
    encode_unsubscribe,
    pack_states,
    peek_sequence,
    unpack_states,
)


def layout(**kw: object) -> Layout:
    base: dict[str, object] = {
        "sequence": 0x1234,
        "coverage_cells": 4,
        "coverage_width": 4096,
        "coverage_height": 2048,
        "coverage_resolution_m": 0.25,
        "local_resolution_m": 0.1,
        "window_cells": 400,
        "datum_latitude_deg": 48.123456789,
        "datum_longitude_deg": 11.5,
        "datum_height_m": 520.5,
        "layers": [("obstacles", 0), ("semantic", 1)],
    }
    base.update(kw)
    return Layout(**base)  # type: ignore[arg-type]


def test_layout_bytes_follow_the_documented_offsets() -> None:
    raw = encode_layout(layout())
    assert raw[0] == 0x10
    assert raw[1:3] == b"\x34\x12"
    assert raw[3] == 1  # version
    assert raw[4] == 2  # local layer count
    assert raw[5] == 4
    assert raw[6:8] == (4096).to_bytes(2, "little")
    assert raw[8:10] == (2048).to_bytes(2, "little")
    assert raw[10:14] == struct.pack("<f", 0.25)
    assert raw[14:18] == struct.pack("<f", 0.1)
    assert raw[18:20] == (400).to_bytes(2, "little")
    assert raw[20:28] == struct.pack("<d", 48.123456789)
    assert raw[28:36] == struct.pack("<d", 11.5)
    assert raw[36:40] == struct.pack("<f", 520.5)
    assert raw[40:] == b"\x00\x09obstacles" + b"\x01\x08semantic"


def test_layout_round_trip_and_geometry() -> None:
    original = layout()
    decoded = decode_summary(encode_layout(original))
    assert isinstance(decoded, Layout)
    assert decoded.local_resolution_m == pytest.approx(0.1, abs=1e-8)  # float32 on the wire
    assert decoded.layers == [("obstacles", 0), ("semantic", 1)]
    assert decoded.datum is not None
    assert decoded.datum.latitude_deg == 48.123456789
    assert decoded.anchored
    assert decoded.summary_cell_m == 1.0
    assert (decoded.summary_width, decoded.summary_height) == (1024, 512)
    # coverage cell (i, j) spans x in [(i - width/2) r, ...): summary cell 0 starts at -512 m
    assert decoded.coverage_cell_origin(0, 0) == (-512.0, -256.0)
    assert decoded.coverage_cell_origin(512, 256) == (0.0, 0.0)
    assert decoded.coverage_cell_at(0.5, -0.5) == (512, 255)


def test_unanchored_layout_has_no_datum() -> None:
    raw = encode_layout(layout(datum_latitude_deg=None, datum_longitude_deg=None,
                               datum_height_m=None, layers=[]))
    assert math.isnan(struct.unpack_from("<d", raw, 20)[0])
    assert len(raw) == 40
    decoded = decode_layout(raw)
    assert decoded.datum_latitude_deg is None
    assert decoded.datum_height_m is None
    assert decoded.datum is None
    assert not decoded.anchored
    # height NaN alone: anchored, height unknown (0 for the ENU origin)
    decoded = decode_layout(encode_layout(layout(datum_height_m=None)))
    assert decoded.datum_height_m is None
    assert decoded.datum is not None
    assert decoded.datum.height_m == 0.0


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda b: b[:39], "header alone is 40"),
        (lambda b: b[:1] + b"\x00\x00\x02" + b[4:], "version 2"),
        (lambda b: b[:4] + b"\x09" + b[5:], "9 local layers"),
        (lambda b: b[:5] + b"\x00" + b[6:], "coverage_cells is 0"),
        (lambda b: b[:10] + struct.pack("<f", 0.0) + b[14:], "coverage resolution"),
        (lambda b: b[:14] + struct.pack("<f", float("nan")) + b[18:], "local resolution"),
        (lambda b: b[:-3], "needs 8 bytes"),
        (lambda b: b + b"\x00", "1 bytes after the last layer"),
        (lambda b: b[:40] + b"\x05\x01x" + b[51:], "unknown kind 5"),
        (lambda b: b[:42] + b"\xffbstacles" + b[51:], "not ASCII"),
        (lambda b: b[:40] + b"\x00", "truncated in local layer 0"),
    ],
)
def test_layout_decode_errors(mutate: object, message: str) -> None:
    raw = encode_layout(layout())
    bad = mutate(raw)  # type: ignore[operator]
    with pytest.raises(MessageDecodeError, match=message):
        decode_summary(bad)


def test_block_state_bit_layout() -> None:
    cells = [0] * 64
    cells[8 * 2 + 5] = 3  # cell (5, 2): k = 21 -> byte 5, bits 2-3
    cells[0] = 1
    cells[63] = 2  # cell (7, 7): byte 15, bits 6-7
    raw = pack_states(cells)
    assert raw[5] == 0b1100
    assert raw[0] == 1
    assert raw[15] == 0b10000000
    assert sum(raw) == 0b1100 + 1 + 0b10000000
    assert cell_state(raw, 5, 2) == 3
    assert cell_state(raw, 7, 7) == 2
    assert cell_state(raw, 1, 0) == 0
    assert unpack_states(raw) == cells
    assert Block(0, 0, 0, raw).state(5, 2) == 3
    with pytest.raises(ValueError, match="64"):
        pack_states([0] * 63)
    with pytest.raises(ValueError, match=r"not 0\.\.3"):
        pack_states([4] + [0] * 63)


def test_tiles_bytes_follow_the_documented_offsets() -> None:
    states = bytes(range(16))
    records = [Block(1, -4, 3, states), Block(0, 9, 10, states)]
    msg = TileMessage(7, True, False, (-30, 12, 50), records)
    raw = encode_tiles(msg)
    assert raw[:6] == bytes((0x20, 7, 0, 0x01, 2, 0))
    assert raw[6:10] == struct.pack("<i", -30)
    assert raw[10:14] == struct.pack("<i", 12)
    assert raw[14:16] == (50).to_bytes(2, "little")
    assert raw[16:21] == bytes((1,)) + struct.pack("<hh", -4, 3)
    assert raw[21:37] == states
    assert raw[37:42] == bytes((0, 9, 0, 10, 0))
    assert len(raw) == 16 + 2 * 21
    decoded = decode_summary(raw)
    assert decoded == msg
    assert peek_sequence(raw) == 7
    end = decode_tiles(encode_tiles(TileMessage(0xFFFF, False, True, (0, 0, 0), [])))
    assert end.refresh_end
    assert not end.refresh_start
    assert end.sequence == 0xFFFF


@pytest.mark.parametrize(
    ("raw", "message"),
    [
        (b"", "empty"),
        (b"\x30\x00\x00", "unknown kind 0x30"),
        (bytes((0x20,)) + bytes(14), "header alone is 16"),
        (bytes((0x20, 0, 0, 0, 1, 0)) + bytes(10), "1 blocks need 37 bytes"),
        (bytes((0x20, 0, 0, 0, 0, 0)) + bytes(11), "0 blocks need 16 bytes"),
    ],
)
def test_tiles_decode_errors(raw: bytes, message: str) -> None:
    with pytest.raises(MessageDecodeError, match=message):
        decode_summary(raw)


def test_tiles_reserved_flag_bits_are_ignored() -> None:
    raw = bytearray(encode_tiles(TileMessage(1, False, False, (0, 0, 8), [])))
    raw[3] = 0xFC
    decoded = decode_tiles(bytes(raw))
    assert not decoded.refresh_start
    assert not decoded.refresh_end


def test_encoders_reject_out_of_range_fields() -> None:
    with pytest.raises(ValueError, match="layout field"):
        encode_layout(layout(coverage_width=70000))
    with pytest.raises(ValueError, match="9 local layers"):
        encode_layout(layout(layers=[("x", 0)] * 9))
    with pytest.raises(ValueError, match="ascii"):
        encode_layout(layout(layers=[("é", 0)]))
    with pytest.raises(ValueError, match="tiles field"):
        encode_tiles(TileMessage(70000, False, False, (0, 0, 0), []))
    with pytest.raises(ValueError, match="int16"):
        Block(0, 40000, 0, bytes(16))
    with pytest.raises(ValueError, match="16 bytes"):
        Block(0, 0, 0, bytes(15))


blocks = st.builds(
    Block,
    st.integers(0, 9),
    st.integers(-0x8000, 0x7FFF),
    st.integers(-0x8000, 0x7FFF),
    st.binary(min_size=16, max_size=16),
)


@given(
    st.integers(0, 0xFFFF),
    st.booleans(),
    st.booleans(),
    st.tuples(st.integers(-(2**31), 2**31 - 1), st.integers(-(2**31), 2**31 - 1),
              st.integers(0, 0xFFFF)),
    st.lists(blocks, max_size=40),
)
def test_tiles_round_trip(seq: int, start: bool, end: bool, window: tuple[int, int, int],
                          records: list[Block]) -> None:
    msg = TileMessage(seq, start, end, window, records)
    assert decode_summary(encode_summary(msg)) == msg


@given(
    st.integers(1, 255),
    st.integers(0, 0xFFFF),
    st.floats(0.0625, 8.0, width=32),
    st.lists(st.tuples(st.text("abcxyz_0", max_size=20), st.integers(0, 1)), max_size=8),
)
def test_layout_round_trip(c: int, width: int, res: float, layers: list[tuple[str, int]]) -> None:
    msg = layout(coverage_cells=c, coverage_width=width, coverage_resolution_m=res,
                 local_resolution_m=res, layers=layers)
    assert decode_summary(encode_summary(msg)) == msg


# ---------------------------------------------------------------------- commands
def test_command_bytes() -> None:
    assert encode_subscribe() == bytes((0x01, 0x01, 0x00, 0x40, 0xFF, 0xFF, 0xFF, 0xFF))
    assert encode_subscribe(0, 0, 0x0003) == bytes((0x01, 0x00, 0, 0, 0x03, 0x00, 0xFF, 0xFF))
    assert encode_subscribe(1, 1785, 1) == bytes((1, 1, 0xF9, 0x06, 1, 0, 0xFF, 0xFF))
    assert encode_refresh() == b"\x02" + b"\xff" * 7
    assert encode_unsubscribe() == b"\x03" + b"\xff" * 7
    assert decode_command(encode_subscribe(1, 9, 0x8001)) == Command(1, 1, 9, 0x8001)
    assert decode_command(encode_refresh()) == Command(2)
    assert decode_command(encode_unsubscribe()) == Command(3)
    for bad in ({"max_transfer": 8}, {"max_transfer": 16385}, {"layers": 0x10000},
                {"flags": 256}):
        with pytest.raises(ValueError):  # noqa: PT011 - every field has its own text
            encode_subscribe(**bad)
    with pytest.raises(MessageDecodeError, match="8"):
        decode_command(b"\x01")
    with pytest.raises(MessageDecodeError, match="0x04"):
        decode_command(b"\x04" + bytes(7))


# ---------------------------------------------------------------------- DM1
def test_dm1_single_frame_as_the_firmware_sends_it() -> None:
    # amber on (bits 3-2 = 01), flash 0xFF, SPN 520192 (0x7F000) FMI 9, occurrence 3, padding
    raw = bytes((0x04, 0xFF, 0x00, 0xF0, (0x7 << 5) | 9, 3, 0xFF, 0xFF))
    dm1 = decode_dm1(raw)
    assert dm1.amber_warning_lamp == 1
    assert dm1.amber_on
    assert (dm1.malfunction_lamp, dm1.red_stop_lamp, dm1.protect_lamp) == (0, 0, 0)
    assert dm1.amber_warning_flash == 3
    assert dm1.faults == [Dtc(520192, 9, 3)]
    assert encode_dm1(dm1) == raw


def test_dm1_no_fault_and_several_faults() -> None:
    none = decode_dm1(bytes((0x00, 0xFF, 0, 0, 0, 0, 0xFF, 0xFF)))
    assert none.faults == []
    assert not none.amber_on
    assert encode_dm1(none) == bytes((0x00, 0xFF, 0, 0, 0, 0, 0xFF, 0xFF))
    faults = [Dtc(520200, 31, 1), Dtc(520201, 31, 126), Dtc(520202, 12, 2, 1)]
    dm1 = Dm1(amber_warning_lamp=1, faults=faults)
    raw = encode_dm1(dm1)
    assert len(raw) == 2 + 4 * 3
    assert raw[2 + 4 * 2 + 3] == 0x80 | 2  # conversion method bit 7
    assert decode_dm1(raw) == dm1
    assert decode_dm1(raw + b"\xff\xff").faults == faults  # BAM padding ignored
    with pytest.raises(MessageDecodeError, match="at least 6"):
        decode_dm1(b"\x04\xff\x00\x00\x00")


@given(st.lists(st.builds(Dtc, st.integers(1, (1 << 19) - 1), st.integers(0, 31),
                          st.integers(0, 126), st.integers(0, 1)), max_size=12),
       st.integers(0, 3), st.integers(0, 3))
def test_dm1_round_trip(faults: list[Dtc], mil: int, amber: int) -> None:
    dm1 = Dm1(malfunction_lamp=mil, amber_warning_lamp=amber, faults=faults)
    assert decode_dm1(encode_dm1(dm1)) == dm1


def test_dm1_spn_19_bits_exactly() -> None:
    # SPN = byte2 | byte3 << 8 | (byte4 >> 5) << 16
    raw = bytes((0, 0xFF, 0x34, 0x12, (0x5 << 5) | 0x11, 0x7F, 0xFF, 0xFF))
    (dtc,) = decode_dm1(raw).faults
    assert dtc.spn == 0x51234
    assert dtc.fmi == 0x11
    assert dtc.occurrence == 0x7F
    with pytest.raises(ValueError, match="19 bits"):
        Dtc(1 << 19, 0)
