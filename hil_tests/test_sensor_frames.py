"""The LiDAR scan frames of docs/sensor-frames.md: the gateway's simulator and the firmware
must agree bit for bit. Frames encoded by the Python side decode with the firmware's codec and
the other way round, for random scans including no-return and error beams."""

from __future__ import annotations

import random
import subprocess
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from fieldgrid.protocol import sensor_frames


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


def random_scan(rng: random.Random, beams: int) -> list[sensor_frames.Beam]:
    scan = []
    for _ in range(beams):
        roll = rng.random()
        if roll < 0.05:
            scan.append(sensor_frames.Beam(0xFFFF, 0))   # no return
        elif roll < 0.07:
            scan.append(sensor_frames.Beam(0xFFFE, 0))   # measurement error
        else:
            scan.append(sensor_frames.Beam(rng.randint(0, 65000), rng.randint(0, 3)))
    return scan


def test_python_frames_decode_in_the_firmware(codec: subprocess.Popen[str]) -> None:
    rng = random.Random(20)
    for seq in range(40):
        beams = rng.choice([1, 19, 20, 541, 1081])
        scan = random_scan(rng, beams)
        frames = sensor_frames.encode_scan(seq % 256, scan)
        assert len(frames) == -(-beams // 19)
        got: list[tuple[int, int]] = []
        for k, msg in enumerate(frames):
            assert msg.is_fd
            assert msg.bitrate_switch
            assert len(msg.data) == 64
            answer = ask(codec, f"decode LidarScanFrame {bytes(msg.data).hex()}").split()
            assert answer[0] == "ok", answer
            fields = dict(pair.split("=") for pair in answer[1:])
            assert int(fields["Sequence"]) == seq % 256
            assert int(fields["FirstBeam"]) == 19 * k
            assert int(fields["Last"]) == (k == len(frames) - 1)
            got += [(int(fields[f"Range_{b}"]), int(fields[f"Class_{b}"]))
                    for b in range(int(fields["Count"]))]
        assert got == [(b.range_mm, b.cls) for b in scan]


def test_firmware_frames_decode_in_python(codec: subprocess.Popen[str]) -> None:
    rng = random.Random(21)
    for _ in range(200):
        count = rng.randint(1, 19)
        first = rng.randint(0, 1081 - count)
        seq, last = rng.randint(0, 255), rng.random() < 0.5
        beams = random_scan(rng, count)
        request = [f"Sequence={seq}", f"FirstBeam={first}", f"Count={count}", f"Last={int(last)}"]
        for k, b in enumerate(beams):
            request += [f"Range_{k}={b.range_mm}", f"Class_{k}={b.cls}"]
        frame_id, data = ask(codec, "encode LidarScanFrame " + " ".join(request)).split()
        msg = can.Message(arbitration_id=int(frame_id, 16), data=bytes.fromhex(data),
                          is_extended_id=True, is_fd=True, bitrate_switch=True)
        decoded = sensor_frames.decode_frame(msg)
        assert (decoded.seq, decoded.first_beam, decoded.last) == (seq, first, last)
        assert [(b.range_mm, b.cls) for b in decoded.beams] == [(b.range_mm, b.cls) for b in beams]
