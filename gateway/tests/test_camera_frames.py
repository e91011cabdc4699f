"""Camera and ultrasonic sensor-bus frames: layouts, round trips, loss semantics, strictness."""

from __future__ import annotations

import can
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fieldgrid.protocol import camera_frames as cf


def striped(width: int, height: int, stripes: int) -> list[list[int]]:
    """Rows of ``stripes + 1`` bands (as the firmware test's image_of)."""
    return [[((u * (stripes + 1)) // width + v) % 4 for u in range(width)] for v in range(height)]


def altered(msg: can.Message, index: int, value: int) -> can.Message:
    data = bytearray(msg.data)
    data[index] = value
    return can.Message(arbitration_id=msg.arbitration_id, is_extended_id=True, is_fd=msg.is_fd,
                       bitrate_switch=msg.bitrate_switch, data=data)


# ---- label image ---------------------------------------------------------------------------


def test_label_frame_layout() -> None:
    frame = cf.LabelFrame(seq=9, width=160, height=120, row=4, column=150,
                          runs=(cf.LabelRun(2, 10), cf.LabelRun(1, 100), cf.LabelRun(0, 60)),
                          last=True)
    msg = cf.encode_label_frame(frame)
    assert msg.arbitration_id == 0x18FF2131
    assert msg.is_fd
    assert msg.bitrate_switch
    assert bytes(msg.data) == bytes((0x53, 9, 160, 120, 4, 150, 3, 1, 2, 10, 1, 100, 0, 60)) \
        + b"\xff" * 50
    assert cf.decode_label_frame(msg) == frame


@st.composite
def label_frames(draw: st.DrawFn) -> cf.LabelFrame:
    width = draw(st.integers(1, 160))
    height = draw(st.integers(1, 120))
    row, column = draw(st.integers(0, height - 1)), draw(st.integers(0, width - 1))
    runs = []
    r, c = row, column
    for _ in range(draw(st.integers(1, 28))):
        if r >= height:
            break
        length = draw(st.integers(1, width - c))
        runs.append(cf.LabelRun(draw(st.integers(0, 254)), length))
        c += length
        if c == width:
            r, c = r + 1, 0
    return cf.LabelFrame(draw(st.integers(0, 255)), width, height, row, column, tuple(runs),
                         draw(st.booleans()), draw(st.integers(0, 255)))


@given(label_frames())
def test_label_frames_round_trip(frame: cf.LabelFrame) -> None:
    msg = cf.encode_label_frame(frame)
    assert len(msg.data) == 64
    assert cf.decode_label_frame(msg) == frame


@given(st.integers(1, 20), st.integers(1, 12), st.data())
def test_label_images_round_trip(width: int, height: int, data: st.DataObject) -> None:
    rows = [data.draw(st.lists(st.integers(0, 3), min_size=width, max_size=width))
            for _ in range(height)]
    frames = cf.encode_label_image(200, rows)
    assert [cf.decode_label_frame(m).last for m in frames] == [False] * (len(frames) - 1) + [True]
    images = list(cf.assemble_images(frames))
    assert len(images) == 1
    assert images[0].complete
    assert images[0].rows == [tuple(r) for r in rows]


def test_short_rows_share_frames_and_long_rows_continue() -> None:
    flat = cf.encode_label_image(1, striped(160, 120, 0))
    assert len(flat) == 5  # one run a row, 28 rows a frame
    assert cf.decode_label_frame(flat[1]).row == 28
    busy = cf.encode_label_image(2, striped(160, 4, 39))  # 40 runs a row
    assert len(busy) == 6
    second = cf.decode_label_frame(busy[1])
    assert (second.row, second.column) == (0, 112)


def test_a_lost_frame_loses_only_its_rows() -> None:
    rows = striped(160, 30, 39)
    frames = cf.encode_label_image(3, rows)
    a = cf.LabelImageAssembler()
    out = [img for k, m in enumerate(frames) if k != 2 for img in a.feed(m)]
    assert len(out) == 1
    image = out[0]
    assert image.missing_rows == [1, 2]
    assert image.pixel(5, 1) == cf.LABEL_MISSING
    assert image.rows[3] == tuple(rows[3])
    assert (a.lost_rows, a.images_incomplete, a.out_of_order) == (2, 1, 2)


def test_a_lost_last_frame_is_closed_by_the_next_image_and_repeats_are_dropped() -> None:
    rows = striped(160, 120, 0)
    first = cf.encode_label_image(255, rows)[:-1]
    second = cf.encode_label_image(0, rows)
    a = cf.LabelImageAssembler()
    assert [a.feed(m) for m in first] == [[]] * len(first)
    closed = a.feed(second[0])
    assert [img.seq for img in closed] == [255]
    assert closed[0].missing_rows == list(range(112, 120))
    done = [img for m in second[1:] for img in a.feed(m)]
    assert [img.seq for img in done] == [0]
    assert done[0].complete
    assert a.feed(second[-1]) == []
    assert a.out_of_order == 1
    assert a.flush() == []


def test_one_frame_can_close_an_image_and_complete_the_next() -> None:
    a = cf.LabelImageAssembler()
    for m in cf.encode_label_image(1, striped(160, 120, 0))[:-1]:
        a.feed(m)
    tiny = striped(8, 4, 1)
    (only,) = cf.encode_label_image(2, tiny)
    images = a.feed(only)
    assert [img.seq for img in images] == [1, 2]
    assert images[1].rows == [tuple(r) for r in tiny]


def test_images_from_two_sources_assemble_apart() -> None:
    a = cf.LabelImageAssembler()
    left = cf.encode_label_image(1, striped(16, 4, 3), source=0x31)
    right = cf.encode_label_image(1, striped(16, 4, 5), source=0x35)
    out = [img for pair in zip(left, right, strict=False) for m in pair for img in a.feed(m)]
    out += [img for m in right[len(left):] for img in a.feed(m)]
    assert sorted(img.source for img in out) == [0x31, 0x35]
    assert all(img.complete for img in out)


@pytest.mark.parametrize(("index", "value"), [
    (0, 0x4C), (2, 0), (2, 161), (3, 121), (4, 2), (5, 8), (6, 0), (6, 29), (7, 0x02),
    (8, 0xFF), (9, 0), (9, 9), (20, 0), (5, 4),
])
def test_malformed_label_frames(index: int, value: int) -> None:
    msg = cf.encode_label_frame(cf.LabelFrame(0, 8, 2, 0, 0, (cf.LabelRun(1, 8),
                                                                 cf.LabelRun(2, 8))))
    bad = altered(msg, index, value)
    with pytest.raises(cf.CameraFrameError):
        cf.decode_label_frame(bad)
    a = cf.LabelImageAssembler()
    assert a.feed(bad) == []
    assert (a.frames, a.malformed) == (1, 1)


def test_malformed_label_frames_more() -> None:
    msg = cf.encode_label_frame(cf.LabelFrame(0, 8, 2, 0, 0, (cf.LabelRun(1, 8),
                                                                 cf.LabelRun(2, 8))))
    past_last_row = bytearray(msg.data)
    past_last_row[6], past_last_row[12], past_last_row[13] = 3, 1, 1
    short = bytes(msg.data)[:48]
    for data in (past_last_row, short):
        with pytest.raises(cf.CameraFrameError):
            cf.decode_label_frame(can.Message(arbitration_id=msg.arbitration_id,
                                              is_extended_id=True, is_fd=True, data=data))
    with pytest.raises(cf.CameraFrameError):
        cf.decode_label_frame(cf.encode_ultrasonic_frame(cf.UltrasonicFrame(0, 0,
                                                         cf.UltrasonicStatus.NO_ECHO)))


def test_a_size_change_within_an_image_is_malformed() -> None:
    a = cf.LabelImageAssembler()
    a.feed_frame(cf.LabelFrame(5, 16, 3, 0, 0, (cf.LabelRun(1, 16),)))
    assert a.feed_frame(cf.LabelFrame(5, 15, 3, 1, 0, (cf.LabelRun(1, 15),))) == []
    assert a.malformed == 1
    (image,) = a.flush()
    assert image.missing_rows == [1, 2]


def test_label_encoder_is_strict() -> None:
    with pytest.raises(ValueError, match="not within"):
        cf.encode_label_image(0, [])
    with pytest.raises(ValueError, match="not within"):
        cf.encode_label_image(0, [[0] * 161])
    with pytest.raises(ValueError, match="unequal"):
        cf.encode_label_image(0, [[0] * 4, [0] * 5])
    with pytest.raises(ValueError, match="class 255"):
        cf.encode_label_image(0, [[0, 255]])
    with pytest.raises(ValueError, match="uint8"):
        cf.encode_label_image(256, [[0]])


# ---- detection list ------------------------------------------------------------------------


def detections_of(n: int) -> list[cf.Detection]:
    """As the firmware test's list_of."""
    return [cf.Detection.from_values(1 + i % 5, (i * 7 % 256) / 255.0,
                                     (i * 10.125, 20.5, i * 10.125 + 33.875, 100.0),
                                     1.5 + i * 0.25 if i % 3 else None) for i in range(n)]


def test_detection_frame_layout() -> None:
    frames = cf.encode_detection_list(4, detections_of(7))
    assert len(frames) == 2
    assert frames[0].arbitration_id == 0x14FF2231
    assert frames[0].is_fd
    assert bytes(frames[0].data[:16]) == bytes(
        (0x44, 4, 7, 0, 1, 0, 0, 0, 164, 0, 15, 1, 32, 3, 0xFF, 0xFF))
    second = cf.decode_detection_frame(frames[1])
    assert (second.count, second.first, len(second.detections)) == (7, 5, 2)
    assert bytes(frames[1].data[28:]) == b"\xff" * 36
    d = second.detections[0]
    assert d.cls == 1
    assert d.confidence == 35 / 255
    assert d.box_px == (50.625, 20.5, 84.5, 100.0)
    assert d.distance_m == 2.75
    assert second.detections[1].distance_m is None


detections = st.builds(
    lambda c, conf, u, v, du, dv, dist: cf.Detection(c, conf, (u, v, u + du, v + dv), dist),
    st.integers(0, 254), st.integers(0, 255), st.integers(0, 30000), st.integers(0, 30000),
    st.integers(0, 30000), st.integers(0, 30000),
    st.one_of(st.none(), st.integers(0, 65000)))


@given(st.lists(detections, max_size=32), st.integers(0, 255))
def test_detection_lists_round_trip(items: list[cf.Detection], seq: int) -> None:
    frames = cf.encode_detection_list(seq, items)
    assert len(frames) == max(1, -(-len(items) // 5))
    a = cf.DetectionAssembler()
    out = [lst for m in frames for lst in a.feed(m)]
    assert len(out) == 1
    assert out[0].complete
    assert out[0].detections == items
    assert out[0].seq == seq


def test_a_lost_frame_loses_only_its_detections() -> None:
    items = detections_of(32)
    a = cf.DetectionAssembler()
    frames = cf.encode_detection_list(11, items)
    assert len(frames) == 7
    assert [lst for k, m in enumerate(frames) if k != 1 for lst in a.feed(m)] == []
    out = a.feed(cf.encode_detection_list(12, [])[0])  # closes 11, completes the empty 12
    assert [lst.seq for lst in out] == [11, 12]
    assert out[0].indices == [*range(5), *range(10, 32)]
    assert out[0].detections == items[:5] + items[10:]
    assert out[0].missing == 5
    assert out[1].detections == []
    assert (a.lists, a.lists_incomplete, a.detections_lost) == (2, 1, 5)


def test_repeats_and_count_changes_are_counted() -> None:
    frames = cf.encode_detection_list(1, detections_of(8))
    a = cf.DetectionAssembler()
    assert a.feed(frames[0]) == []
    assert a.feed(frames[0]) == []
    assert a.out_of_order == 1
    second = cf.decode_detection_frame(frames[1])
    wrong = cf.DetectionFrame(1, 9, 5, (*second.detections, second.detections[0]))
    assert a.feed_frame(wrong) == []
    assert a.malformed == 1
    (done,) = a.feed(frames[1])
    assert done.complete


@pytest.mark.parametrize(("index", "value"), [
    (0, 0x53), (2, 33), (3, 3), (2, 2), (4, 0xFF), (63, 0), (15, 0xFE),
])
def test_malformed_detection_frames(index: int, value: int) -> None:
    msg = cf.encode_detection_list(0, detections_of(3))[0]
    with pytest.raises(cf.CameraFrameError):
        cf.decode_detection_frame(altered(msg, index, value))


def test_malformed_detection_frames_more() -> None:
    msg = cf.encode_detection_list(0, detections_of(3))[0]
    u_min_beyond_max = altered(altered(msg, 6, 0xFF), 7, 0xFF)
    v_min_beyond_max = altered(altered(msg, 8, 0xFF), 9, 0xFF)
    distance_reserved = altered(altered(msg, 14, 0xFE), 15, 0xFF)
    empty_with_first = altered(cf.encode_detection_list(0, [])[0], 3, 1)
    for bad in (u_min_beyond_max, v_min_beyond_max, distance_reserved, empty_with_first):
        with pytest.raises(cf.CameraFrameError):
            cf.decode_detection_frame(bad)


def test_detection_values_are_rounded_clamped_and_checked() -> None:
    d = cf.Detection.from_values(3, 1.7, (50.06, -3.0, 10.0, 1e9), 70.0)
    assert d.confidence_255 == 255
    assert d.box == (80, 0, 400, 65535)
    assert d.distance_mm is None
    half = cf.Detection.from_values(0, 0.5, (0.0625, 0, 1, 1), 0.0005)  # halves round up
    assert (half.confidence_255, half.box[0], half.distance_mm) == (128, 1, 1)
    assert cf.Detection.from_values(0, float("nan"), (0, 0, 0, 0)).confidence_255 == 0
    with pytest.raises(ValueError, match="class 255"):
        cf.encode_detection_list(0, [cf.Detection(255, 0, (0, 0, 0, 0))])
    with pytest.raises(ValueError, match="min > max"):
        cf.encode_detection_list(0, [cf.Detection(1, 0, (5, 0, 4, 0))])
    with pytest.raises(ValueError, match="at most 32"):
        cf.encode_detection_list(0, detections_of(33))


# ---- ultrasonic ----------------------------------------------------------------------------


def test_ultrasonic_layout_and_round_trip() -> None:
    frame = cf.UltrasonicFrame(3, 200, cf.UltrasonicStatus.ECHO, 1234)
    msg = cf.encode_ultrasonic_frame(frame)
    assert msg.arbitration_id == 0x14FF2332
    assert not msg.is_fd
    assert bytes(msg.data) == bytes((0x55, 3, 200, 0, 0xD2, 0x04, 0xFF, 0xFF))
    assert cf.decode_ultrasonic_frame(msg) == frame
    fd = can.Message(arbitration_id=msg.arbitration_id, is_extended_id=True, is_fd=True,
                     data=msg.data)
    assert cf.decode_ultrasonic_frame(fd) == frame
    for status in (cf.UltrasonicStatus.NO_ECHO, cf.UltrasonicStatus.FAULT):
        quiet = cf.UltrasonicFrame(31, 0, status)
        assert cf.decode_ultrasonic_frame(cf.encode_ultrasonic_frame(quiet)) == quiet


@pytest.mark.parametrize(("index", "value"), [
    (0, 0x44), (1, 32), (3, 3), (3, 1), (7, 0), (6, 0xFE),
])
def test_malformed_ultrasonic_frames(index: int, value: int) -> None:
    msg = cf.encode_ultrasonic_frame(cf.UltrasonicFrame(3, 200, cf.UltrasonicStatus.ECHO, 1234))
    with pytest.raises(cf.CameraFrameError):
        cf.decode_ultrasonic_frame(altered(msg, index, value))
    echo_without_range = altered(altered(msg, 4, 0xFF), 5, 0xFF)
    with pytest.raises(cf.CameraFrameError):
        cf.decode_ultrasonic_frame(echo_without_range)


def test_ultrasonic_encoder_is_strict() -> None:
    with pytest.raises(ValueError, match="needs a range"):
        cf.encode_ultrasonic_frame(cf.UltrasonicFrame(0, 0, cf.UltrasonicStatus.ECHO))
    with pytest.raises(ValueError, match="carries no range"):
        cf.encode_ultrasonic_frame(cf.UltrasonicFrame(0, 0, cf.UltrasonicStatus.FAULT, 5))
    with pytest.raises(ValueError, match="sensor index"):
        cf.encode_ultrasonic_frame(cf.UltrasonicFrame(32, 0, cf.UltrasonicStatus.NO_ECHO))


def test_ultrasonic_receiver_readings_statuses_and_losses() -> None:
    r = cf.UltrasonicReceiver()
    echo, none, fault = (cf.UltrasonicStatus.ECHO, cf.UltrasonicStatus.NO_ECHO,
                         cf.UltrasonicStatus.FAULT)
    assert r.feed_frame(cf.UltrasonicFrame(0, 10, echo, 850), 1.0) == \
        cf.RangeReading(0, True, 0.85, 1.0)
    assert r.feed_frame(cf.UltrasonicFrame(1, 0, none)) == cf.RangeReading(1, False, 0.0)
    assert r.feed_frame(cf.UltrasonicFrame(0, 13, fault)) is None
    assert r.feed_frame(cf.UltrasonicFrame(0, 13, fault)) is None
    assert r.feed_frame(cf.UltrasonicFrame(1, 255, echo, 0)) == cf.RangeReading(1, True, 0.0)
    bad = altered(cf.encode_ultrasonic_frame(cf.UltrasonicFrame(2, 0, echo, 5)), 3, 7)
    assert r.feed(bad) is None
    assert (r.frames, r.readings, r.no_echo, r.faults, r.repeated, r.lost, r.malformed) == \
        (6, 3, 1, 1, 1, 2 + 254, 1)
