"""The camera and ultrasonic frames of docs/sensor-frames.md: the gateway and the firmware must
agree bit for bit. Both sides encode the same images / lists / readings to identical frames;
frames encoded by one side, with frames lost, decode and assemble identically on the other
(images with lost rows and multi-frame rows, detection lists with missing frames, ultrasonic
statuses), and both reject the same damaged frames. The firmware side is the fieldgrid_codec
tool (firmware/tools/codec_cli.cc)."""

from __future__ import annotations

import random
import subprocess
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from fieldgrid.protocol import camera_frames as cf


@pytest.fixture(scope="module")
def codec(build_dir: Path) -> Iterator[subprocess.Popen[str]]:
    binary = build_dir / "firmware" / "tools" / "fieldgrid_codec"
    assert binary.exists(), f"{binary} missing: build the firmware first"
    proc = subprocess.Popen([str(binary)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True)
    yield proc
    assert proc.stdin is not None
    proc.stdin.close()
    assert proc.wait(timeout=10) == 0


def ask(proc: subprocess.Popen[str], line: str) -> str:
    assert proc.stdin is not None
    assert proc.stdout is not None
    proc.stdin.write(line + "\n")
    proc.stdin.flush()
    return proc.stdout.readline().strip()


def frames_of(answer: str) -> list[can.Message]:
    """`<id> <data> ...` from the codec as messages."""
    words = answer.split()
    assert words, answer
    assert words[0] not in ("none", "error"), answer
    return [can.Message(arbitration_id=int(words[i], 16), data=bytes.fromhex(words[i + 1]),
                        is_extended_id=True, is_fd=len(words[i + 1]) > 16,
                        bitrate_switch=len(words[i + 1]) > 16)
            for i in range(0, len(words), 2)]


def wire(msgs: list[can.Message]) -> list[tuple[int, bytes]]:
    return [(m.arbitration_id, bytes(m.data)) for m in msgs]


def fields_of(answer: str) -> dict[str, list[str]]:
    """`ok k=v k=v ...` -> {k: [v, ...]} (image= and list= repeat)."""
    words = answer.split()
    assert words[0] == "ok", answer
    out: dict[str, list[str]] = {}
    for word in words[1:]:
        key, _, value = word.partition("=")
        out.setdefault(key, []).append(value)
    return out


def stamped(msgs: list[can.Message]) -> list[can.Message]:
    """Frame k received at k ms, as the codec's decode verbs assume."""
    for k, m in enumerate(msgs):
        m.timestamp = k / 1000.0
    return msgs


def repeat_one(rng: random.Random, stream: list[can.Message]) -> None:
    """Insert a copy of one frame somewhere (a repeat, or a frame of another image)."""
    m = stream[rng.randrange(len(stream))]
    stream.insert(rng.randrange(len(stream)), can.Message(
        arbitration_id=m.arbitration_id, is_extended_id=True, is_fd=m.is_fd,
        bitrate_switch=m.bitrate_switch, data=m.data))


def mutations(rng: random.Random, data: bytes, n: int) -> Iterator[bytes]:
    for _ in range(n):
        bad = bytearray(data)
        for _ in range(rng.choice([1, 1, 2])):
            bad[rng.randrange(len(bad))] = rng.choice([0, 1, 0xFE, 0xFF, rng.randrange(256)])
        yield bytes(bad)


# ---- label image ---------------------------------------------------------------------------


def random_image(rng: random.Random, width: int, height: int) -> list[list[int]]:
    """Rows of varying busyness: flat, a few segments, or pixel noise (rows over 28 runs)."""
    rows = []
    for _ in range(height):
        kind = rng.random()
        if kind < 0.3:
            rows.append([rng.randrange(255)] * width)
        elif kind < 0.8:
            row: list[int] = []
            while len(row) < width:
                row += [rng.randrange(6)] * rng.randint(1, 30)
            rows.append(row[:width])
        else:
            rows.append([rng.choice([0, 1, 2, 254]) for _ in range(width)])
    return rows


def firmware_images(answer: str) -> tuple[list[tuple[int, int, int, int, list[bytes | None]]],
                                          dict[str, int]]:
    f = fields_of(answer)
    images = []
    for text in f.pop("image", []):
        seq, w, h, stamp, received, pixels = text.split(",")
        width = int(w)
        rows: list[bytes | None] = []
        for v, flag in enumerate(received):
            row = bytes.fromhex(pixels[2 * v * width:2 * (v + 1) * width])
            rows.append(row if flag == "1" else None)
            if flag == "0":
                assert row == b"\xff" * width  # missing rows are kLabelMissing
        images.append((int(seq), width, int(h), int(stamp), rows))
    return images, {k: int(v[0]) for k, v in f.items()}


def python_images(msgs: list[can.Message]) -> tuple[list[tuple[int, int, int, int,
                                                               list[bytes | None]]],
                                                    dict[str, int]]:
    a = cf.LabelImageAssembler()
    done = [img for m in msgs for img in a.feed(m)] + a.flush()
    images = [(img.seq, img.width, img.height, round(img.stamp * 1e6),
               [None if r is None else bytes(r) for r in img.rows]) for img in done]
    counters = {"frames": a.frames, "malformed": a.malformed, "out_of_order": a.out_of_order,
                "images": a.images, "images_incomplete": a.images_incomplete,
                "lost_rows": a.lost_rows}
    return images, counters


def test_both_sides_encode_identical_label_frames(codec: subprocess.Popen[str]) -> None:
    rng = random.Random(50)
    for seq in range(30):
        width, height = rng.choice([(160, 120), (1, 1), (160, 1), (1, 120), (80, 60),
                                    (rng.randint(1, 160), rng.randint(1, 120))])
        rows = random_image(rng, width, height)
        python = cf.encode_label_image(seq * 9 % 256, rows)
        pixels = bytes(p for row in rows for p in row).hex()
        firmware = frames_of(ask(codec, f"labelencode {seq * 9 % 256} {width} {height} {pixels}"))
        assert wire(firmware) == wire(python)
        assert all(m.is_fd and len(m.data) == 64 for m in python)
    assert ask(codec, "labelencode 0 2 1 00ff") == "none"  # class 0xFF is not sendable


def test_label_images_with_lost_frames_assemble_identically(
        codec: subprocess.Popen[str]) -> None:
    rng = random.Random(51)
    multi_frame_rows = lost_rows = out_of_order = double_emits = 0
    for _ in range(25):
        stream: list[can.Message] = []
        for k in range(rng.randint(1, 4)):
            width, height = rng.choice([(160, 120), (8, 4), (rng.randint(1, 160),
                                                              rng.randint(1, 120))])
            rows = random_image(rng, width, height)
            frames = cf.encode_label_image((k + rng.randrange(3)) % 256, rows)
            multi_frame_rows += sum(cf.decode_label_frame(m).column != 0 for m in frames)
            loss = rng.choice([0.0, 0.05, 0.3])
            kept = [m for m in frames if rng.random() >= loss]
            if rng.random() < 0.2 and kept:
                kept.pop()  # the last frame lost: the next image closes this one
            stream += kept
        if rng.random() < 0.3 and stream:
            repeat_one(rng, stream)
        stamped(stream)
        answer = ask(codec, "labeldecode " + " ".join(bytes(m.data).hex() for m in stream))
        python = python_images(stream)
        assert firmware_images(answer) == python
        lost_rows += python[1]["lost_rows"]
        out_of_order += python[1]["out_of_order"]
        check = cf.LabelImageAssembler()
        double_emits += sum(len(check.feed(m)) == 2 for m in stream)
    assert multi_frame_rows > 50  # rows continued in a second frame were exercised
    assert lost_rows > 100
    assert out_of_order > 5
    assert double_emits > 0  # one frame closed an image and completed the next


def test_firmware_label_frames_decode_in_python(codec: subprocess.Popen[str]) -> None:
    rng = random.Random(52)
    for seq in range(20):
        width, height = rng.randint(1, 160), rng.randint(1, 120)
        rows = random_image(rng, width, height)
        pixels = bytes(p for row in rows for p in row).hex()
        frames = frames_of(ask(codec, f"labelencode {seq} {width} {height} {pixels}"))
        (image,) = cf.assemble_images(frames)
        assert (image.seq, image.width, image.height) == (seq, width, height)
        assert image.rows == [tuple(r) for r in rows]


def test_damaged_label_frames_are_rejected_alike(codec: subprocess.Popen[str]) -> None:
    rng = random.Random(53)
    frames = cf.encode_label_image(7, random_image(rng, 37, 20))
    rejected = 0
    for msg in frames[:6]:
        for data in mutations(rng, bytes(msg.data), 120):
            answer = ask(codec, f"labelframe {data.hex()}")
            bad = can.Message(arbitration_id=msg.arbitration_id, is_extended_id=True,
                              is_fd=True, data=data)
            try:
                frame = cf.decode_label_frame(bad)
            except cf.CameraFrameError:
                assert answer == "malformed", data.hex()
                rejected += 1
                continue
            runs = ",".join(f"{r.cls}:{r.length}" for r in frame.runs)
            assert answer == (f"ok Sequence={frame.seq} Width={frame.width} "
                              f"Height={frame.height} Row={frame.row} Column={frame.column} "
                              f"Last={int(frame.last)} Runs={runs}")
    assert rejected > 150  # and the rest decoded to the same fields


# ---- detection list ------------------------------------------------------------------------


def random_detections(rng: random.Random, n: int) -> list[cf.Detection]:
    out = []
    for _ in range(n):
        u, v = rng.randrange(60000), rng.randrange(60000)
        out.append(cf.Detection(rng.randrange(255), rng.randrange(256),
                                (u, v, u + rng.randrange(5536), v + rng.randrange(5536)),
                                rng.choice([None, 0, 65000, rng.randrange(65001)])))
    return out


def raw_text(d: cf.Detection) -> str:
    distance = cf.DISTANCE_NOT_AVAILABLE if d.distance_mm is None else d.distance_mm
    return ",".join(str(x) for x in (d.cls, d.confidence_255, *d.box, distance))


def test_both_sides_encode_identical_detection_frames(codec: subprocess.Popen[str]) -> None:
    rng = random.Random(60)
    for seq in range(40):
        items = random_detections(rng, rng.choice([0, 1, 5, 6, 31, 32, rng.randint(0, 32)]))
        python = cf.encode_detection_list(seq, items)
        firmware = frames_of(ask(codec, f"detencode {seq} " + " ".join(map(raw_text, items))))
        assert wire(firmware) == wire(python)
        assert len(python) == max(1, -(-len(items) // 5))


def firmware_lists(answer: str) -> tuple[list[tuple[int, int, list[tuple[object, ...]]]],
                                         dict[str, int]]:
    f = fields_of(answer)
    lists = []
    for text in f.pop("list", []):
        head, _, body = text.partition(",")
        stamp, _, rest = body.partition(",")
        count, _, dets = rest.partition(",")
        parsed: list[tuple[object, ...]] = []
        for item in dets.split("/") if int(count) else []:
            c, conf, u0, v0, u1, v1, has, dist = item.split(",")
            parsed.append((int(c), float(conf), float(u0), float(v0), float(u1), float(v1),
                           float(dist) if has == "1" else None))
        assert len(parsed) == int(count)
        lists.append((int(head), int(stamp), parsed))
    return lists, {k: int(v[0]) for k, v in f.items()}


def python_lists(msgs: list[can.Message]) -> tuple[list[tuple[int, int, list[tuple[object, ...]]]],
                                                   dict[str, int]]:
    a = cf.DetectionAssembler()
    done = [lst for m in msgs for lst in a.feed(m)] + a.flush()
    lists = [(lst.seq, round(lst.stamp * 1e6),
              [(d.cls, d.confidence, *d.box_px, d.distance_m) for d in lst.detections])
             for lst in done]
    counters = {"frames": a.frames, "malformed": a.malformed, "out_of_order": a.out_of_order,
                "lists": a.lists, "lists_incomplete": a.lists_incomplete,
                "detections_lost": a.detections_lost}
    return lists, counters


def test_detection_lists_with_missing_frames_assemble_identically(
        codec: subprocess.Popen[str]) -> None:
    rng = random.Random(61)
    incomplete = 0
    for _ in range(40):
        stream: list[can.Message] = []
        for seq in range(rng.randint(1, 5)):
            frames = cf.encode_detection_list(seq, random_detections(rng, rng.randint(0, 32)))
            stream += [m for m in frames if rng.random() >= rng.choice([0.0, 0.2, 0.5])]
        if rng.random() < 0.3 and stream:
            repeat_one(rng, stream)
        stamped(stream)
        answer = ask(codec, "detdecode " + " ".join(bytes(m.data).hex() for m in stream))
        python = python_lists(stream)
        assert firmware_lists(answer) == python
        incomplete += python[1]["lists_incomplete"]
    assert incomplete > 10


def test_damaged_detection_frames_are_rejected_alike(codec: subprocess.Popen[str]) -> None:
    rng = random.Random(62)
    rejected = 0
    for msg in cf.encode_detection_list(3, random_detections(rng, 13)):
        for data in mutations(rng, bytes(msg.data), 150):
            answer = ask(codec, f"detframe {data.hex()}")
            bad = can.Message(arbitration_id=msg.arbitration_id, is_extended_id=True,
                              is_fd=True, data=data)
            try:
                frame = cf.decode_detection_frame(bad)
            except cf.CameraFrameError:
                assert answer == "malformed", data.hex()
                rejected += 1
                continue
            expected = (f"ok Sequence={frame.seq} Count={frame.count} First={frame.first} "
                        f"N={len(frame.detections)}")
            expected += "".join(f" Det_{k}={raw_text(d)}" for k, d in enumerate(frame.detections))
            assert answer == expected
    assert rejected > 150


# ---- ultrasonic ----------------------------------------------------------------------------


def random_reading(rng: random.Random, sensor: int, seq: int) -> cf.UltrasonicFrame:
    status = rng.choice(list(cf.UltrasonicStatus))
    return cf.UltrasonicFrame(sensor, seq, status, rng.choice([0, 65000, rng.randrange(65001)])
                              if status == cf.UltrasonicStatus.ECHO else None)


def test_ultrasonic_readings_agree(codec: subprocess.Popen[str]) -> None:
    rng = random.Random(70)
    stream: list[can.Message] = []
    seqs = dict.fromkeys(range(6), 0)
    for _ in range(300):
        sensor = rng.choice([0, 1, 2, 5, 17, 31])
        seqs[sensor] = (seqs.get(sensor, 0) + rng.choice([1, 1, 1, 0, 2, 200])) % 256
        frame = random_reading(rng, sensor, seqs[sensor])
        msg = cf.encode_ultrasonic_frame(frame)
        raw = cf.ULTRASONIC_NO_RANGE if frame.range_mm is None else frame.range_mm
        firmware = frames_of(ask(codec, f"usencode {sensor} {frame.seq} {int(frame.status)} "
                                        f"{raw}"))
        assert wire(firmware) == wire([msg])
        assert not firmware[0].is_fd
        if rng.random() < 0.1:
            msg = can.Message(arbitration_id=msg.arbitration_id, is_extended_id=True,
                              data=next(mutations(rng, bytes(msg.data), 1)))
        stream.append(msg)
    stamped(stream)
    f = fields_of(ask(codec, "usdecode " + " ".join(bytes(m.data).hex() for m in stream)))
    receiver = cf.UltrasonicReceiver()
    frames_seen: list[str] = []
    readings: list[tuple[int, bool, float, int]] = []
    for msg in stream:
        try:
            fr = cf.decode_ultrasonic_frame(msg)
            raw = cf.ULTRASONIC_NO_RANGE if fr.range_mm is None else fr.range_mm
            frames_seen.append(f"ok,{fr.sensor},{fr.seq},{int(fr.status)},{raw}")
        except cf.CameraFrameError:
            frames_seen.append("malformed")
        reading = receiver.feed(msg)
        if reading is not None:
            readings.append((reading.sensor, reading.valid, reading.range_m,
                             round(reading.stamp * 1e6)))
    assert f["frame"] == frames_seen
    assert [(int(s), v == "1", float(r), int(t))
            for s, v, r, t in (x.split(",") for x in f.get("reading", []))] == readings
    counters = {k: int(v[0]) for k, v in f.items() if k not in ("frame", "reading")}
    assert counters == {"frames": receiver.frames, "malformed": receiver.malformed,
                        "readings": receiver.readings, "no_echo": receiver.no_echo,
                        "faults": receiver.faults, "lost": receiver.lost,
                        "repeated": receiver.repeated}
    assert receiver.faults > 20
    assert receiver.no_echo > 20
    assert receiver.malformed > 5
