"""DBC codec: round trips for every message, PGN lookup, errors, DBC locator."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import can
import pytest

from fieldgrid.errors import (
    DbcNotFoundError,
    MessageDecodeError,
    MessageEncodeError,
    UnknownMessageError,
)
from fieldgrid.protocol import j1939
from fieldgrid.protocol.dbc import dbc_path
from fieldgrid.protocol.messages import MessageCodec

EXPECTED_MESSAGES = {
    "WheelBasedSpeedDistance",
    "VehicleHeading",
    "ProcessData",
    "AddressClaimed",
    "Request",
    "Heartbeat",
    "FG_ProcessedAreaStatus",
    "FG_Diagnostics",
    "FG_BusHealth",
    "FG_MapIntegrity",
    "FG_InputTrust",
    "FG_LayerRefused",
    "FG_PriorAck",
    "FG_Command",
    "FG_MapSchedule",
    "GroundBasedSpeedDistance",
    "MachineSelectedSpeed",
    "RateOfTurn",
    "Attitude",
    "PositionRapid",
    "COGSOGRapid",
    "FG_LayerStats",
    "FG_CycleHealth",
    "FG_SectionHints",
    "FG_MachinePose",
}


def _value(signal: Any, which: int) -> float:
    """Min, max or a middle raw value of ``signal`` as a physical value."""
    lo = signal.minimum if signal.minimum is not None else 0
    hi = signal.maximum if signal.maximum is not None else 0
    raw_lo = round((lo - signal.offset) / signal.scale)
    raw_hi = round((hi - signal.offset) / signal.scale)
    raw = (raw_lo, raw_hi, (raw_lo + raw_hi) // 2 + 1)[which]
    raw = min(max(raw, raw_lo), raw_hi)
    return float(raw * signal.scale + signal.offset)


def _signal_sets(message: Any) -> list[dict[str, float]]:
    muxes = [s for s in message.signals if s.is_multiplexer]
    if not muxes:
        return [{s.name: _value(s, w) for s in message.signals} for w in range(3)]
    mux = muxes[0]
    ids = sorted({i for s in message.signals for i in (s.multiplexer_ids or [])})
    sets = []
    for mux_id in ids:
        for which in range(3):
            chosen = {
                s.name: _value(s, which)
                for s in message.signals
                if not s.is_multiplexer
                and (s.multiplexer_ids is None or mux_id in s.multiplexer_ids)
            }
            chosen[mux.name] = mux_id
            sets.append(chosen)
    return sets


def test_dbc_has_the_expected_messages(codec: MessageCodec) -> None:
    assert set(codec.names) == EXPECTED_MESSAGES


@pytest.mark.parametrize("name", sorted(EXPECTED_MESSAGES))
def test_round_trip_every_message(codec: MessageCodec, name: str) -> None:
    message = codec.message(name)
    for signals in _signal_sets(message):
        msg = codec.encode(name, signals, source=0x42)
        assert msg.is_extended_id
        assert len(msg.data) == message.length
        decoded = codec.decode(msg)
        assert decoded is not None
        got_name, got = decoded
        assert got_name == name
        assert set(got) == set(signals)
        for key, value in signals.items():
            assert got[key] == pytest.approx(value, abs=1e-9), key


def test_lookup_ignores_source_and_destination(codec: MessageCodec) -> None:
    signals = {"PD_Command": 3, "PD_ElementNumber": 1, "PD_DDI": 141, "PD_ActualWorkState": 1}
    msg = codec.encode("ProcessData", signals, source=0x99, destination=0x80, priority=5)
    assert msg.arbitration_id == j1939.pack_id(5, 0xCB00, 0x99, 0x80)
    frame = codec.decode_frame(msg)
    assert frame is not None
    assert frame.name == "ProcessData"
    assert frame.id == j1939.J1939Id(5, 0xCB00, 0x99, 0x80)
    assert frame.signals["PD_ActualWorkState"] == 1


def test_defaults_come_from_the_dbc(codec: MessageCodec) -> None:
    msg = codec.encode("Heartbeat", {"HeartbeatSequence": 251})
    assert msg.arbitration_id == 0x0CF0E480
    assert bytes(msg.data) == bytes([251] + [0xFF] * 7)  # unused bits padded with 1s


def test_not_a_dbc_frame_is_none(codec: MessageCodec) -> None:
    assert codec.decode(can.Message(arbitration_id=0x123, is_extended_id=False, data=b"1")) is None
    unknown = j1939.pack_id(6, 0xFECA, 0x80)
    assert codec.decode(can.Message(arbitration_id=unknown, data=bytes(8))) is None
    assert codec.name_of_pgn(0xFECA) is None


def test_truncated_frame_raises(codec: MessageCodec) -> None:
    msg = can.Message(arbitration_id=0x18FF1080, data=b"\x01\x02")
    with pytest.raises(MessageDecodeError, match="FG_ProcessedAreaStatus"):
        codec.decode(msg)
    frame = codec.decode_frame(msg, allow_truncated=True)
    assert frame is not None
    assert frame.signals == {}


def test_encode_errors(codec: MessageCodec) -> None:
    with pytest.raises(UnknownMessageError):
        codec.encode("NoSuchMessage", {})
    with pytest.raises(MessageEncodeError, match="HeartbeatSequence"):
        codec.encode("Heartbeat", {})
    with pytest.raises(MessageEncodeError):
        codec.encode("FG_Diagnostics", {"RxMalformed": 70000})


def test_dbc_path_from_source_tree(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("FIELDGRID_DBC", raising=False)
    path = dbc_path()
    assert path.name == "fieldgrid.dbc"
    assert "BO_ 2566852736 FG_ProcessedAreaStatus" in path.read_text()


def test_dbc_path_env_override(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    copy = tmp_path / "x.dbc"
    copy.write_text(dbc_path().read_text())
    monkeypatch.setenv("FIELDGRID_DBC", str(copy))
    assert dbc_path() == copy
    monkeypatch.setenv("FIELDGRID_DBC", str(tmp_path / "missing.dbc"))
    with pytest.raises(DbcNotFoundError, match=r"missing\.dbc"):
        dbc_path()
