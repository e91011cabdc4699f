"""The firmware's codecs and dbc/fieldgrid.dbc must agree, message by message.

Drives the firmware's own encoders/decoders through `fieldgrid_codec` (built with the firmware)
and holds every result against cantools reading the DBC: firmware-encode -> cantools-decode and
cantools-encode -> firmware-decode must both reproduce the physical values, and the frame ids
must carry the DBC's PGN and priority. Random values are drawn inside each signal's range and
on its scale, so a changed bit position, scale, offset or sign on either side fails here.
"""

from __future__ import annotations

import random
import subprocess
from collections.abc import Iterator
from pathlib import Path

import cantools
import pytest

from fieldgrid.protocol import j1939

SAMPLES = 150

# Firmware-side name -> (signals the firmware encodes, signals it decodes); None = not served.
ENCODED = ["WheelBasedSpeedDistance", "VehicleHeading", "ProcessData", "AddressClaimed",
           "Heartbeat", "FG_ProcessedAreaStatus", "FG_Diagnostics", "FG_BusHealth",
           "GroundBasedSpeedDistance", "MachineSelectedSpeed", "RateOfTurn", "Attitude",
           "PositionRapid", "FG_LayerStats", "FG_CycleHealth", "FG_SectionHints",
           "FG_MachinePose", "FG_MapIntegrity", "FG_InputTrust", "FG_LayerRefused",
           "FG_MapSchedule", "FG_PriorAck"]
DECODED = ["WheelBasedSpeedDistance", "VehicleHeading", "ProcessData", "AddressClaimed",
           "Request", "FG_ProcessedAreaStatus", "FG_Diagnostics", "FG_BusHealth",
           "GroundBasedSpeedDistance", "MachineSelectedSpeed", "RateOfTurn", "Attitude",
           "PositionRapid", "FG_LayerStats", "FG_CycleHealth", "FG_SectionHints",
           "FG_MachinePose", "FG_MapIntegrity", "FG_InputTrust", "FG_LayerRefused",
           "FG_MapSchedule", "FG_Command"]
# In the DBC for the gateway alone: the firmware neither sends nor reads them.
GATEWAY_ONLY = {"COGSOGRapid": "sent by fieldgrid gnss-bridge; fieldgridd takes its speed from "
                               "the tractor"}
# Ranges where the firmware deliberately narrows the DBC's (documented in messages.h).
NARROWED = {
    ("VehicleHeading", "Heading"): (0.0, 6.2831),
    ("VehicleHeading", "HeadingReference"): (0, 1),
    ("FG_Diagnostics", "SectionCount"): (0, 16),
    ("AddressClaimed", "NameReserved"): (0, 0),
    ("FG_MachinePose", "PoseX"): (-83886.06, 83886.06),  # raw 0x7FFFFF = not available
    ("FG_MachinePose", "PoseY"): (-83886.06, 83886.06),
    ("FG_MapSchedule", "LatencyMax"): (0.0, 6553.4),  # raw 0xFFFF = nothing mapped
    # direction *error*: the speed's sign is unknown, not used; speed sources 5, 6 reserved;
    # beyond what a machine turns; an Euler pitch beyond +-pi/2 (firmware/proto/navigation.h)
    ("WheelBasedSpeedDistance", "MachineDirection"): (0, 1),
    ("GroundBasedSpeedDistance", "GroundBasedDirection"): (0, 1),
    ("MachineSelectedSpeed", "MssDirection"): (0, 1),
    ("MachineSelectedSpeed", "MssSpeedSource"): (0, 4),
    ("RateOfTurn", "RateOfTurn"): (-5.0, 5.0),
    ("Attitude", "AttitudePitch"): (-1.5708, 1.5708),
}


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


@pytest.fixture(scope="module")
def db(dbc_path: Path) -> cantools.database.can.Database:
    return cantools.database.load_file(str(dbc_path))


def random_signals(
    message: cantools.database.can.Message, rng: random.Random, ddi: int | None = None
) -> dict[str, float]:
    """Values on each signal's scale within its range (for multiplexed ProcessData: one DDI)."""
    values: dict[str, float] = {}
    for sig in message.signals:
        if sig.multiplexer_ids and ddi not in sig.multiplexer_ids:
            continue
        lo, hi = NARROWED.get((message.name, sig.name), (sig.minimum, sig.maximum))
        if sig.is_multiplexer:
            values[sig.name] = float(ddi)  # type: ignore[arg-type]
            continue
        raw_lo = round((lo - sig.offset) / sig.scale)
        raw_hi = int((hi - sig.offset) / sig.scale)
        values[sig.name] = rng.randint(raw_lo, raw_hi) * sig.scale + sig.offset
    return values


def parse_decoded(answer: str) -> tuple[str, dict[str, float]]:
    status, *pairs = answer.split()
    return status, {k: float(v) for k, v in (p.split("=", 1) for p in pairs)}


def assert_same(message: cantools.database.can.Message, want: dict[str, float],
                got: dict[str, float]) -> None:
    for name, value in want.items():
        scale = message.get_signal_by_name(name).scale
        assert got[name] == pytest.approx(value, abs=scale / 2 + 1e-9), (message.name, name)


def cases(db: cantools.database.can.Database, names: list[str]
          ) -> Iterator[tuple[cantools.database.can.Message, int | None]]:
    for name in names:
        message = db.get_message_by_name(name)
        # The firmware serves DDI 161 (section states); other DDIs are traffic it ignores.
        # Its codec serves FG_Command 4 (new field) and 5 (prior list); the subscriptions are
        # the tile publisher's (summary/, held against the gateway in test_summaries.py).
        muxes = {"ProcessData": [161], "FG_Command": [4, 5]}
        for ddi in muxes.get(name, [None]):
            yield message, ddi


def test_every_dbc_message_is_held_against_the_firmware(db: cantools.database.can.Database) -> None:
    # A message added to the DBC without a firmware codec in these lists would go unchecked.
    in_dbc = {m.name for m in db.messages}
    covered = set(ENCODED) | set(DECODED)
    assert in_dbc - covered - set(GATEWAY_ONLY) == set(), \
        "DBC messages no test holds against the firmware"
    assert not covered & set(GATEWAY_ONLY), "a gateway-only message the firmware serves"
    assert covered - in_dbc == set(), "listed messages the DBC does not have"


def test_firmware_encoding_decodes_with_the_dbc(codec: Codec, db: cantools.database.can.Database) -> None:
    rng = random.Random(1939)
    for message, ddi in cases(db, ENCODED):
        want_id = j1939.unpack_id(message.frame_id)
        for _ in range(SAMPLES):
            values = random_signals(message, rng, ddi)
            if message.name == "Heartbeat":
                values["HeartbeatSequence"] = float(rng.randint(0, 251))
            request = " ".join(f"{k}={v!r}" for k, v in values.items())
            frame_id_hex, data_hex = codec.ask(f"encode {message.name} {request}").split()
            got_id = j1939.unpack_id(int(frame_id_hex, 16))
            assert (got_id.pgn, got_id.priority) == (want_id.pgn, want_id.priority), message.name
            decoded = message.decode(bytes.fromhex(data_hex), decode_choices=False)
            assert_same(message, values, decoded)  # type: ignore[arg-type]


def test_dbc_encoding_decodes_with_the_firmware(codec: Codec, db: cantools.database.can.Database) -> None:
    rng = random.Random(11783)
    for message, ddi in cases(db, DECODED):
        for _ in range(SAMPLES):
            values = random_signals(message, rng, ddi)
            data = message.encode(values, strict=True, padding=True)
            status, decoded = parse_decoded(codec.ask(f"decode {message.name} {data.hex()}"))
            assert status == "ok", (message.name, values, status)
            assert_same(message, values, decoded)


def test_dbc_not_available_and_range_markers_match_firmware(codec: Codec) -> None:
    # Raw markers the DBC comments promise: speed 0xFFFF n.a., 0xFCxx reserved (malformed),
    # heading 0xFFFF n.a., a magnetic heading without variation n.a.
    assert codec.ask("decode WheelBasedSpeedDistance ffff000000000001").startswith("not_available")
    assert codec.ask("decode WheelBasedSpeedDistance 00fc000000000001").startswith("malformed")
    assert codec.ask("decode WheelBasedSpeedDistance 0000000000").startswith("malformed")
    assert codec.ask("decode VehicleHeading 00ffffff7fff7ffc").startswith("not_available")
    assert codec.ask("decode VehicleHeading 00e803ff7fff7ffd").startswith("not_available")
    assert codec.ask("decode VehicleHeading 00e803ff7fff7ffc").startswith("ok")
