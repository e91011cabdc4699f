"""LiDAR scan frames: exact layout, encode/decode round trips, reassembly with lost frames."""

from __future__ import annotations

import can
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fieldgrid.protocol import sensor_frames as sf

ranges = st.one_of(
    st.integers(0, sf.RANGE_MAX_VALID_MM), st.sampled_from([sf.RANGE_ERROR, sf.RANGE_NO_RETURN])
)
beams = st.builds(sf.Beam, ranges, st.integers(0, 3))


@st.composite
def frames(draw: st.DrawFn) -> sf.ScanFrame:
    content = tuple(draw(st.lists(beams, min_size=1, max_size=19)))
    return sf.ScanFrame(
        seq=draw(st.integers(0, 255)),
        first_beam=draw(st.integers(0, 0xFFFF - len(content) + 1)),
        beams=content,
        last=draw(st.booleans()),
        source=draw(st.integers(0, 0xFF)),
    )


def test_layout_of_one_frame() -> None:
    frame = sf.ScanFrame(
        seq=7, first_beam=0x0123, beams=(sf.Beam(4000, 1), sf.Beam(0xFFFF, 0)), last=True
    )
    msg = sf.encode_frame(frame)
    assert msg.arbitration_id == 0x18FF2030
    assert msg.is_extended_id
    assert msg.is_fd
    assert msg.bitrate_switch
    assert msg.dlc == 64
    assert len(msg.data) == 64
    assert bytes(msg.data[:12]) == bytes(
        [0x4C, 7, 0x23, 0x01, 2, 0x01, 0xA0, 0x0F, 1, 0xFF, 0xFF, 0]
    )
    assert bytes(msg.data[12:]) == b"\xff" * 52
    assert sf.lidar_arbitration_id(0x31) == 0x18FF2031


@given(frames())
def test_frame_round_trip(frame: sf.ScanFrame) -> None:
    msg = sf.encode_frame(frame)
    assert len(msg.data) == 64
    assert sf.decode_frame(msg) == frame


@given(frames())
def test_bytes_round_trip(frame: sf.ScanFrame) -> None:
    data = bytes(sf.encode_frame(frame).data)
    again = sf.encode_frame(
        sf.decode_frame(
            can.Message(arbitration_id=sf.lidar_arbitration_id(frame.source), data=data, is_fd=True)
        )
    )
    assert bytes(again.data) == data


@given(st.lists(beams, min_size=1, max_size=1081), st.integers(0, 1000))
def test_scan_round_trip(scan: list[sf.Beam], seq: int) -> None:
    msgs = sf.encode_scan(seq, scan)
    assert len(msgs) == -(-len(scan) // 19)
    decoded = [sf.decode_frame(m) for m in msgs]
    assert [f.last for f in decoded] == [False] * (len(msgs) - 1) + [True]
    assert {f.seq for f in decoded} == {seq % 256}
    (assembled,) = sf.assemble(msgs, len(scan))
    assert assembled.beams == scan
    assert assembled.complete
    assert assembled.last_seen
    assert assembled.frames == len(msgs)


def _scan541() -> list[sf.Beam]:
    return [sf.Beam(1000 + 7 * i, i % 4) for i in range(541)]


def test_541_beams_are_29_frames() -> None:
    msgs = sf.encode_scan(200, _scan541())
    frames_ = [sf.decode_frame(m) for m in msgs]
    assert len(msgs) == 29
    assert [len(f.beams) for f in frames_] == [19] * 28 + [9]
    assert [f.first_beam for f in frames_] == [19 * i for i in range(29)]
    assert all(len(m.data) == 64 and m.is_fd and m.bitrate_switch for m in msgs)
    assert bytes(msgs[-1].data[6 + 27 :]) == b"\xff" * (64 - 33)
    (scan,) = sf.assemble(msgs, 541)
    assert scan.beams == _scan541()
    assert scan.seq == 200
    assert scan.source == 0x30


def test_lost_frame_loses_only_its_beams() -> None:
    msgs = sf.encode_scan(5, _scan541())
    del msgs[3]  # beams 57..75
    (scan,) = sf.assemble(msgs, 541)
    assert scan.missing == 19
    assert not scan.complete
    assert scan.last_seen
    expected = _scan541()
    for i, beam in enumerate(scan.beams):
        assert beam == (None if 57 <= i < 76 else expected[i])


def test_lost_last_frame_closes_scan_at_next_sequence() -> None:
    first = sf.encode_scan(9, _scan541())[:-1]
    second = sf.encode_scan(10, _scan541())
    assembler = sf.ScanAssembler(541)
    out: list[sf.AssembledScan] = []
    for msg in first + second:
        out.extend(assembler.feed(msg))
    assert [s.seq for s in out] == [9, 10]
    assert out[0].missing == 9
    assert not out[0].last_seen
    assert out[1].complete
    # sequence wraps 255 -> 0
    assert [sf.decode_frame(m).seq for m in sf.encode_scan(256, _scan541()[:5])] == [0]


def test_sources_are_assembled_apart() -> None:
    a = sf.encode_scan(1, _scan541()[:38], source=0x30)
    b = sf.encode_scan(1, _scan541()[:38], source=0x31)
    interleaved = [a[0], b[0], a[1], b[1]]
    scans = list(sf.assemble(interleaved, 38))
    assert sorted(s.source for s in scans) == [0x30, 0x31]
    assert all(s.complete for s in scans)


def _raw(data: bytes, can_id: int = 0x18FF2030) -> can.Message:
    return can.Message(arbitration_id=can_id, data=data, is_fd=True)


@pytest.mark.parametrize(
    ("data", "can_id"),
    [
        (bytes([0x4C, 0, 0, 0, 1, 1, 0, 0, 1]) + b"\xff" * 55, 0x18FF2130),  # other PGN
        (bytes([0x4C, 0, 0, 0, 1, 1, 0, 0, 1]) + b"\xff" * 3, 0x18FF2030),  # 12 bytes
        (bytes([0x4D, 0, 0, 0, 1, 1, 0, 0, 1]) + b"\xff" * 55, 0x18FF2030),  # type
        (bytes([0x4C, 0, 0, 0, 0, 1]) + b"\xff" * 58, 0x18FF2030),  # 0 beams
        (bytes([0x4C, 0, 0, 0, 20, 1]) + b"\xff" * 58, 0x18FF2030),  # 20 beams
        (bytes([0x4C, 0, 0xFF, 0xFF, 2, 1]) + b"\xff" * 58, 0x18FF2030),  # beyond 65535
    ],
)
def test_malformed_frames(data: bytes, can_id: int) -> None:
    with pytest.raises(sf.SensorFrameError):
        sf.decode_frame(_raw(data, can_id))
    assembler = sf.ScanAssembler(541)
    assert assembler.feed(_raw(data, can_id)) == []
    assert assembler.malformed == (0 if can_id != 0x18FF2030 else 1)


def test_decoder_is_lenient_with_reserved_values() -> None:
    data = bytes([0x4C, 3, 0, 0, 2, 0x81, 0xE9, 0xFD, 9, 0xFE, 0xFF, 0]) + b"\x00" * 52
    frame = sf.decode_frame(_raw(data))
    assert frame.last
    assert frame.beams == (sf.Beam(65001, 9), sf.Beam(0xFFFE, 0))
    assert [b.status for b in frame.beams] == ["reserved", "error"]
    assert sf.Beam(0xFFFF).status == "no_return"
    assert sf.Beam(1234).range_m == 1.234


def test_encoder_is_strict() -> None:
    good = (sf.Beam(1, 1),)
    for bad in (
        sf.ScanFrame(256, 0, good),
        sf.ScanFrame(0, 0, ()),
        sf.ScanFrame(0, 0, good * 20),
        sf.ScanFrame(0, 0xFFFF, good * 2),
        sf.ScanFrame(0, 0, (sf.Beam(65001, 1),)),
        sf.ScanFrame(0, 0, (sf.Beam(1, 4),)),
        sf.ScanFrame(0, 0, good, source=256),
    ):
        with pytest.raises(ValueError):  # noqa: PT011 - several causes
            sf.encode_frame(bad)
    with pytest.raises(ValueError, match="at least one"):
        sf.encode_scan(0, [])


def test_range_to_mm() -> None:
    assert sf.range_to_mm(4.0004) == 4000
    assert sf.range_to_mm(-0.01) == 0
    assert sf.range_to_mm(65.0) == 65000
    assert sf.range_to_mm(65.001) == sf.RANGE_NO_RETURN
    assert sf.range_to_mm(None) == sf.RANGE_NO_RETURN
    assert sf.range_to_mm(float("inf")) == sf.RANGE_NO_RETURN
    assert sf.range_to_mm(float("nan")) == sf.RANGE_NO_RETURN
