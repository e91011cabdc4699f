"""The gateway's NMEA 2000 navigation code and the firmware's must agree, bit for bit.

129029 GNSS position data is a fast packet, not in the DBC, so test_dbc_agreement.py cannot
hold it; this file drives the firmware's own fast-packet segmenter / assembler, 129029 codec
and WGS84 geodesy through `fieldgrid_codec` (verbs fpencode, fpdecode, encode/decode
GnssPositionData, enu, geodetic) and compares with fieldgrid.protocol.nmea2000 / fieldgrid.protocol.geodesy:

- Python-encoded 129029 frames reassemble and decode in C++ to exactly the floats Python decodes
  (and the C++ encoder writes the payload Python writes), and the other way round;
- fast-packet frames are byte-identical and both assemblers apply the same abort rules;
- malformed / not-available classification matches;
- the geodesy agrees to micrometres, and what the simulator sends (rate of turn, attitude,
  position rapid, 129029) decodes in the firmware to the simulated pose.
"""

from __future__ import annotations

import math
import random
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import pytest

from fieldgrid.errors import MessageDecodeError
from fieldgrid.protocol import j1939
from fieldgrid.protocol import nmea2000 as n2k
from fieldgrid.protocol.geodesy import Geodetic, LocalEnu
from fieldgrid.sim.geometry import Arc, Pose, Straight, all_on
from fieldgrid.sim.navigation import NavigationConfig
from fieldgrid.sim.tractor import Simulator

SAMPLES = 300
GNSS = n2k.PGN_GNSS_POSITION_DATA


class Codec:
    """A running fieldgrid_codec process: one request line, one answer line."""

    def __init__(self, binary: Path) -> None:
        self.proc = subprocess.Popen(
            [str(binary)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )

    def ask(self, line: str) -> str:
        assert self.proc.stdin
        assert self.proc.stdout
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        answer = self.proc.stdout.readline().strip()
        assert answer, f"{line!r}: no answer"
        assert not answer.startswith("error"), f"{line!r} -> {answer}"
        return answer

    def close(self) -> None:
        assert self.proc.stdin
        self.proc.stdin.close()
        assert self.proc.wait(timeout=10) == 0


@pytest.fixture(scope="module")
def codec(build_dir: Path) -> Iterator[Codec]:
    binary = build_dir / "firmware" / "tools" / "fieldgrid_codec"
    assert binary.exists(), f"{binary} missing: build the firmware first"
    c = Codec(binary)
    yield c
    c.close()


# ---------------------------------------------------------------------- helpers
def pairs(answer: str) -> tuple[str, dict[str, str]]:
    status, *rest = answer.split()
    return status, dict(p.split("=", 1) for p in rest)


def cpp_decode_gnss(codec: Codec, payload: bytes) -> tuple[str, dict[str, float]]:
    status, kv = pairs(codec.ask(f"decode GnssPositionData {payload.hex()}"))
    return status, {k: float(v) for k, v in kv.items()}


def cpp_fast_packet_decode(codec: Codec, frames: list[can.Message]) -> tuple[list[tuple[int, int, bytes]], dict[str, int]]:
    request = " ".join(f"{m.arbitration_id:08X} {bytes(m.data).hex()}" for m in frames)
    answer = codec.ask(f"fpdecode {request}")
    assert answer.startswith("ok")
    messages = []
    counters = {}
    for token in answer.split()[1:]:
        key, value = token.split("=", 1)
        if key == "message":
            pgn, source, hex_payload = value.split(",")
            messages.append((int(pgn), int(source), bytes.fromhex(hex_payload)))
        else:
            counters[key] = int(value)
    return messages, counters


def py_fast_packet_decode(frames: list[can.Message]) -> tuple[list[tuple[int, int, bytes]], dict[str, int]]:
    """As the C++ side: a fresh assembler, frame k received at k ms."""
    assembler = n2k.FastPacketAssembler()
    out = []
    for k, m in enumerate(frames):
        msg = can.Message(arbitration_id=m.arbitration_id, is_extended_id=True, data=m.data,
                          timestamp=k * 0.001)
        if (done := assembler.accept(msg)) is not None:
            out.append((done.pgn, done.source, done.data))
    c = assembler.counters
    return out, {name: getattr(c, name) for name in c.__dataclass_fields__}


def assert_same_gnss(py: n2k.GnssPosition, cpp: dict[str, float]) -> None:
    """Python's decode and the firmware's, field by field; floats must be identical."""
    date_ok = py.days_since_1970 is not None and py.seconds_since_midnight is not None
    assert cpp["DateTimeValid"] == date_ok
    if date_ok:
        assert cpp["Days"] == py.days_since_1970
        assert cpp["Seconds"] == py.seconds_since_midnight
    assert cpp["SID"] == py.sid
    assert cpp["PositionValid"] == (py.latitude_deg is not None)
    if py.latitude_deg is not None:
        assert cpp["Latitude"] == py.latitude_deg
        assert cpp["Longitude"] == py.longitude_deg
    for key, value in (("Altitude", py.altitude_m), ("Hdop", py.hdop), ("Pdop", py.pdop),
                       ("GeoidalSeparation", py.geoidal_separation_m)):
        assert cpp[f"{key}Valid"] == (value is not None), key
        if value is not None:
            assert cpp[key] == value, key
    assert (cpp["GnssType"], cpp["Method"], cpp["Integrity"], cpp["Satellites"]) == (
        py.gnss_type, int(py.method), py.integrity, py.satellites)
    assert cpp["ReferenceStations"] == len(py.reference_stations)
    age = py.reference_stations[0].age_s if py.reference_stations else None
    assert cpp["CorrectionAgeValid"] == (age is not None)
    if age is not None:
        assert cpp["CorrectionAge"] == age


def firmware_status(py: n2k.GnssPosition) -> str:
    """The firmware's verdict on what Python decoded: it also drops (kMalformed) values outside
    the physical bounds of firmware/proto/navigation.h, which the gateway's decoder passes on."""
    def outside(value: float | None, lo: float, hi: float) -> bool:
        return value is not None and not lo <= value <= hi

    if (outside(py.altitude_m, -1_000_000_000 * 1e-6, 20_000_000_000 * 1e-6)
            or outside(py.hdop, 0.0, 9999 * 0.01) or outside(py.pdop, 0.0, 9999 * 0.01)
            or 100 < py.satellites < 0xFE
            or outside(py.geoidal_separation_m, -20_000 * 0.01, 20_000 * 0.01)):
        return "malformed"
    return "ok" if py.has_fix else "not_available"


def random_position(rng: random.Random) -> n2k.GnssPosition:
    """Mostly valid fields with off-grid values (rounding), some n.a., some beyond range."""
    def maybe(value: Any, p_none: float = 0.1) -> Any:
        return None if rng.random() < p_none else value

    dated = rng.random() > 0.1
    located = rng.random() > 0.1
    stations = tuple(
        n2k.ReferenceStation(rng.randrange(16), rng.randrange(0x1000),
                             maybe(rng.uniform(0, 700), 0.2))
        for _ in range(rng.choice([0, 0, 1, 1, 2, 5]))
    )
    return n2k.GnssPosition(
        sid=rng.randrange(256),
        days_since_1970=rng.randrange(0xFFFD) if dated else None,
        seconds_since_midnight=rng.uniform(0, 86399.99995) if dated else None,
        latitude_deg=rng.uniform(-90.0, 90.0) if located else None,
        longitude_deg=rng.uniform(-180.0, 180.0) if located else None,
        altitude_m=maybe(rng.uniform(-500.0, 9000.0)),
        gnss_type=rng.randrange(16),
        method=rng.choice(list(n2k.GnssMethod)),
        integrity=rng.randrange(4),
        satellites=rng.randrange(101) if rng.random() < 0.9 else rng.randrange(256),
        hdop=maybe(rng.choice([rng.uniform(0.3, 50.0), rng.uniform(-400, 400)])),
        pdop=maybe(rng.uniform(0.3, 50.0)),
        geoidal_separation_m=maybe(rng.uniform(-110.0, 90.0)),
        reference_stations=stations,
    )


def cpp_encode_request(p: n2k.GnssPosition) -> str:
    """The `encode GnssPositionData` request for what the C++ encoder can express."""
    fields: dict[str, float | None] = {
        "SID": p.sid, "GnssType": p.gnss_type, "Method": int(p.method),
        "Integrity": p.integrity, "Satellites": p.satellites,
        "Days": p.days_since_1970, "Seconds": p.seconds_since_midnight,
        "Latitude": p.latitude_deg, "Longitude": p.longitude_deg, "Altitude": p.altitude_m,
        "Hdop": p.hdop, "Pdop": p.pdop, "GeoidalSeparation": p.geoidal_separation_m,
        "CorrectionAge": p.reference_stations[0].age_s if p.reference_stations else None,
    }
    return "encode GnssPositionData " + " ".join(
        f"{k}={v!r}" for k, v in fields.items() if v is not None)


def cpp_expressible(p: n2k.GnssPosition) -> n2k.GnssPosition:
    """``p`` as the C++ encoder sends it: one station (GPS, id n.a.) when an age is given."""
    age = p.reference_stations[0].age_s if p.reference_stations else None
    return n2k.GnssPosition(
        **{k: getattr(p, k) for k in p.__dataclass_fields__ if k != "reference_stations"},
        reference_stations=() if age is None else (n2k.ReferenceStation(0, 0xFFF, age),),
    )


# ---------------------------------------------------------------------- fast packet
def test_fast_packet_frames_are_identical(codec: Codec) -> None:
    rng = random.Random(32)
    for length in [*range(1, 30), 43, 47, 100, 222, 223]:
        payload = bytes(rng.randrange(256) for _ in range(length))
        sequence, priority, source = rng.randrange(8), rng.randrange(8), rng.randrange(254)
        py = n2k.encode_fast_packet(GNSS, payload, source=source, sequence=sequence,
                                    priority=priority)
        answer = codec.ask(f"fpencode {GNSS} {priority} {source} {sequence} {payload.hex()}")
        tokens = answer.split()
        cpp = list(zip(tokens[::2], tokens[1::2], strict=True))
        assert [(f"{m.arbitration_id:08X}", bytes(m.data).hex()) for m in py] == cpp, length


def test_fast_packet_python_frames_reassemble_in_the_firmware(codec: Codec) -> None:
    rng = random.Random(129029)
    for _ in range(60):
        payloads = [bytes(rng.randrange(256) for _ in range(rng.randrange(1, 224)))
                    for _ in range(3)]
        frames = [f for k, p in enumerate(payloads)
                  for f in n2k.encode_fast_packet(GNSS, p, source=0x1C, sequence=k % 8)]
        messages, counters = cpp_fast_packet_decode(codec, frames)
        assert messages == [(GNSS, 0x1C, p) for p in payloads]
        assert counters["completed"] == 3
        assert counters["frames"] == len(frames)


def test_fast_packet_abort_rules_agree(codec: Codec) -> None:
    rng = random.Random(5)
    a = n2k.encode_fast_packet(GNSS, bytes(range(60)), source=0x1C, sequence=1)
    b = n2k.encode_fast_packet(GNSS, bytes(range(100, 147)), source=0x1C, sequence=2)
    c = n2k.encode_fast_packet(GNSS, bytes(range(20)), source=0x1D, sequence=2)
    short = can.Message(arbitration_id=a[1].arbitration_id, data=a[1].data[:3])
    bad_len = can.Message(arbitration_id=a[0].arbitration_id, data=bytes([0x20, 0]) + bytes(6))
    cases = [
        a[:3] + a[4:] + b,                 # a lost frame: abort, orphans, the next is whole
        a[:2] + b[:1] + a[2:] + b[1:],     # a restart by another message's frame 0
        [*a[:2], b[2], *b],                # another sequence mid-message
        [a[0], a[2], a[1], *a[3:], *b],    # reordered
        [a[0], short, *b],                 # short frame
        [bad_len, *b],
        [f for pair in zip(a, c + c, strict=False) for f in pair],  # two sources interleaved
    ]
    for _ in range(30):  # and random damage: drops, duplicates, swaps
        frames = list(a + b + c)
        for _ in range(rng.randrange(1, 4)):
            i = rng.randrange(len(frames))
            op = rng.randrange(3)
            if op == 0:
                del frames[i]
            elif op == 1:
                frames.insert(i, frames[i])
            else:
                j = rng.randrange(len(frames))
                frames[i], frames[j] = frames[j], frames[i]
        cases.append(frames)
    for frames in cases:
        cpp_messages, cpp_counters = cpp_fast_packet_decode(codec, frames)
        py_messages, py_counters = py_fast_packet_decode(frames)
        assert py_messages == cpp_messages
        for name, value in py_counters.items():
            assert cpp_counters[name] == value, name


# ---------------------------------------------------------------------- 129029
def test_python_gnss_frames_decode_identically_in_the_firmware(codec: Codec) -> None:
    rng = random.Random(2000)
    for k in range(SAMPLES):
        p = random_position(rng)
        payload = n2k.encode_gnss_position(p)
        frames = n2k.encode_fast_packet(GNSS, payload, source=0x1C, sequence=k % 8)
        ((pgn, source, reassembled),), _ = cpp_fast_packet_decode(codec, frames)
        assert (pgn, source, reassembled) == (GNSS, 0x1C, payload)
        status, cpp = cpp_decode_gnss(codec, reassembled)
        py = n2k.decode_gnss_position(payload)
        assert status == firmware_status(py), (p, status)
        if status != "malformed":
            assert_same_gnss(py, cpp)


def test_firmware_gnss_frames_decode_identically_in_python(codec: Codec) -> None:
    rng = random.Random(2001)
    for k in range(SAMPLES):
        p = random_position(rng)
        frame_id, payload_hex = codec.ask(cpp_encode_request(p)).split()
        assert j1939.unpack_id(int(frame_id, 16)) == j1939.J1939Id(3, GNSS, 0x1C)
        payload = bytes.fromhex(payload_hex)
        # the two encoders write the same bytes
        assert payload == n2k.encode_gnss_position(cpp_expressible(p)), p
        tokens = codec.ask(f"fpencode {GNSS} 3 28 {k % 8} {payload_hex}").split()
        frames = [can.Message(arbitration_id=int(i, 16), is_extended_id=True,
                              data=bytes.fromhex(d)) for i, d in zip(tokens[::2], tokens[1::2], strict=True)]
        (message,) = n2k.reassemble(frames)
        assert message.data == payload
        py = n2k.decode_gnss_position(message.data)
        status, cpp = cpp_decode_gnss(codec, payload)
        assert status == firmware_status(py)
        if status != "malformed":
            assert_same_gnss(py, cpp)


def test_malformed_and_not_available_agree(codec: Codec) -> None:
    rng = random.Random(7)
    good = n2k.encode_gnss_position(random_position(random.Random(1)))
    cases = [good[:n] for n in (0, 1, 42)]
    cases += [bytes(rng.randrange(256) for _ in range(rng.randrange(43, 80))) for _ in range(200)]
    for _ in range(200):  # a valid payload with one byte changed
        changed = bytearray(n2k.encode_gnss_position(random_position(rng)))
        changed[rng.randrange(len(changed))] = rng.randrange(256)
        cases.append(bytes(changed))
    seen = set()
    for data in cases:
        if not data:
            continue  # the line protocol cannot carry an empty payload
        status, cpp = cpp_decode_gnss(codec, data)
        try:
            py = n2k.decode_gnss_position(data)
        except MessageDecodeError:
            assert status == "malformed", data.hex()
            seen.add(status)
            continue
        assert status == firmware_status(py), data.hex()
        if status != "malformed":
            assert_same_gnss(py, cpp)
        seen.add(status)
    assert seen == {"ok", "not_available", "malformed"}


# ---------------------------------------------------------------------- geodesy
def test_geodesy_agrees_to_micrometres(codec: Codec) -> None:
    rng = random.Random(84)
    for _ in range(200):
        origin = Geodetic(rng.uniform(-85, 85), rng.uniform(-180, 180), rng.uniform(-100, 3000))
        enu = LocalEnu(origin)
        az, r = rng.uniform(0, math.tau), rng.uniform(0, 5000)
        p = (r * math.sin(az), r * math.cos(az), rng.uniform(-5, 5))
        o = f"{origin.latitude_deg!r} {origin.longitude_deg!r} {origin.height_m!r}"
        lat, lon, h = (float(v) for v in codec.ask(f"geodetic {o} {p[0]!r} {p[1]!r} {p[2]!r}").split())
        g = enu.to_geodetic(p)
        assert g.latitude_deg == pytest.approx(lat, abs=1e-12)  # 0.1 um
        assert g.longitude_deg == pytest.approx(lon, abs=1e-12)
        assert g.height_m == pytest.approx(h, abs=1e-7)
        x, y, z = (float(v) for v in codec.ask(f"enu {o} {lat!r} {lon!r} {h!r}").split())
        assert enu.to_enu(Geodetic(lat, lon, h)) == pytest.approx((x, y, z), abs=1e-7)
        assert (x, y, z) == pytest.approx(p, abs=1e-6)


# ---------------------------------------------------------------------- the simulator
class _Recording(can.BusABC):
    """Records every frame with the simulator's pose at the moment it was sent."""

    def __init__(self) -> None:
        self.sent: list[tuple[can.Message, Pose]] = []
        self.sim: Simulator | None = None
        super().__init__(channel="recording")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        assert self.sim is not None
        self.sent.append((msg, self.sim.pose))

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return None, False


def test_simulator_navigation_decodes_to_its_pose_in_the_firmware(codec: Codec) -> None:
    now = [0.0]

    def sleep(s: float) -> None:
        now[0] += s

    origin = Geodetic(48.7, 9.2, 300.0)
    o = f"{origin.latitude_deg!r} {origin.longitude_deg!r} {origin.height_m!r}"
    bus = _Recording()
    sim = Simulator(bus, time_scale=2.0, speed_mps=4.0, clock=lambda: now[0], sleep=sleep,
                    navigation=NavigationConfig(origin=origin))
    bus.sim = sim
    sim.drive([Straight(30.0, all_on()), Arc(8.0, math.pi, "right"), Straight(20.0),
               Arc(6.0, math.pi / 2, "left")])
    pgn_of = {name: j1939.pgn_of(sim.codec.message(name).frame_id)
              for name in ("RateOfTurn", "Attitude", "PositionRapid")}
    rates, rapid_errors = [], []
    for msg, pose in bus.sent:
        pgn = j1939.pgn_of(msg.arbitration_id)
        data = bytes(msg.data).hex()
        if pgn == pgn_of["RateOfTurn"]:
            status, kv = pairs(codec.ask(f"decode RateOfTurn {data}"))
            assert status == "ok"
            rates.append(float(kv["RateOfTurn"]))
        elif pgn == pgn_of["Attitude"]:
            status, kv = pairs(codec.ask(f"decode Attitude {data}"))
            assert status == "ok"
            assert (float(kv["AttitudePitch"]), float(kv["AttitudeRoll"])) == (0.0, 0.0)
            yaw = float(kv["AttitudeYaw"])
            assert math.remainder(yaw - pose.heading, math.tau) == pytest.approx(0.0, abs=6e-5)
        elif pgn == pgn_of["PositionRapid"]:
            status, kv = pairs(codec.ask(f"decode PositionRapid {data}"))
            assert status == "ok"
            x, y, _ = (float(v) for v in codec.ask(
                f"enu {o} {kv['Latitude']} {kv['Longitude']} {origin.height_m!r}").split())
            rapid_errors.append(math.hypot(x - pose.x, y - pose.y))
    # NMEA 2000 sign: the right turn clockwise = positive; wall-time rate = v / r x time scale
    assert max(rates) == pytest.approx(4.0 / 8.0 * 2.0, abs=1e-6)
    assert min(rates) == pytest.approx(-4.0 / 6.0 * 2.0, abs=1e-6)
    assert rates[0] == 0.0
    assert max(rapid_errors) < 0.012  # 1e-7 deg resolution of 129025
    # 129029: reassembled and decoded by the firmware, mapped back by the firmware's geodesy
    frames = [(m, pose) for m, pose in bus.sent if j1939.pgn_of(m.arbitration_id) == GNSS]
    messages, counters = cpp_fast_packet_decode(codec, [m for m, _ in frames])
    starts = [pose for m, pose in frames if m.data[0] & 0x1F == 0]
    assert counters["completed"] == len(messages) == len(starts) == len(frames) // 7
    assert len(messages) >= 5
    for (_, source, payload), pose in zip(messages, starts, strict=True):
        assert source == 0x1C
        status, cpp = cpp_decode_gnss(codec, payload)
        assert status == "ok"
        assert (cpp["Method"], cpp["Satellites"], cpp["Hdop"]) == (4, 14, 0.8)
        answer = codec.ask(f"enu {o} {cpp['Latitude']!r} {cpp['Longitude']!r} {cpp['Altitude']!r}")
        x, y, z = (float(v) for v in answer.split())
        assert (x, y, z) == pytest.approx((pose.x, pose.y, 0.0), abs=1e-6)
