"""Monitor: decode the ECU's frames from a virtual bus, status and summary."""

from __future__ import annotations

import io
import json
from collections.abc import Callable

import can
import pytest

from fieldgrid import j1939
from fieldgrid.messages import MessageCodec
from fieldgrid.monitor import Monitor, MonitorState

ECU = 0x91  # not the DBC's 0x80: the monitor must find the ECU by itself
ECU_NAME = j1939.Name(
    identity_number=7,
    manufacturer_code=0x7FF,
    function=130,
    industry_group=2,
    arbitrary_address_capable=1,
)


def _status(
    codec: MessageCodec, area: int, overlap: int, on: list[int], source: int = ECU
) -> can.Message:
    signals: dict[str, int | float | str] = {"ProcessedArea": area, "OverlapArea": overlap}
    signals.update({f"SectionOn_{i}": (on[i - 1] if i <= len(on) else 0) for i in range(1, 17)})
    # strict=False: 0xFFFFFF (not available) lies outside the DBC range
    return codec.encode("FG_ProcessedAreaStatus", signals, source=source, strict=False)


def _diag(codec: MessageCodec, sections: int, source: int = ECU) -> can.Message:
    return codec.encode(
        "FG_Diagnostics",
        {
            "RxMalformed": 1,
            "RxNotAvailable": 2,
            "RxUnknownPgn": 3,
            "DeadlineOverruns": 4,
            "SectionCount": sections,
            "PoseValid": 1,
            "MappingActive": 0,
            "StorageFault": 0,
        },
        source=source,
    )


def _heartbeat(codec: MessageCodec, seq: int, t: float, source: int = ECU) -> can.Message:
    msg = codec.encode("Heartbeat", {"HeartbeatSequence": seq}, source=source)
    msg.timestamp = t
    return msg


def _claim(codec: MessageCodec, source: int, name: j1939.Name = ECU_NAME) -> can.Message:
    return codec.encode("AddressClaimed", name.to_signals(), source=source)


def _feed(codec: MessageCodec, msgs: list[can.Message], mode: str = "quiet") -> Monitor:
    monitor = Monitor(
        can.Bus(interface="virtual", channel="unused"), codec=codec, mode=mode, out=io.StringIO()
    )
    monitor.bus.shutdown()
    for msg in msgs:
        monitor.handle(msg)
    return monitor


def test_decode_and_summary(codec: MessageCodec) -> None:
    sim_claim = _claim(codec, 0xF0, j1939.Name(identity_number=1, industry_group=2))
    msgs = [sim_claim, _claim(codec, ECU), _diag(codec, 6)]
    msgs += [_heartbeat(codec, s, 10.0 + 0.1 * i) for i, s in enumerate([251, 0, 1, 2, 3])]
    msgs += [_status(codec, 2200, 200, [1, 1, 0, 0, 1, 1, 1, 1])]
    monitor = _feed(codec, msgs)
    state = monitor.state
    assert state.ecu_address == ECU
    assert state.ecu_name == ECU_NAME
    assert state.heartbeat_sequence == 3
    assert state.heartbeat_gaps == 0
    assert state.heartbeat_period_s == pytest.approx(0.1)
    assert state.processed_m2 == 2200.0
    assert state.overlap_m2 == 200.0
    assert state.section_count == 6
    assert state.section_bar() == "[##..##]"
    assert monitor.summary() == "summary: processed 2200.0 m² (0.2200 ha), overlap 200.0 m² (9.1 %)"
    lines = state.status_lines()
    assert lines[0].startswith("ECU 0x91 NAME 0x")
    assert "seq   3 period 100 ms" in lines[1]
    assert "rx malformed 1 n/a 2 unknown 3 overruns 4 pose ok mapping off" in lines[3]


def test_heartbeat_gap_and_other_nodes(codec: MessageCodec) -> None:
    msgs = [
        _status(codec, 10, 0, []),
        _heartbeat(codec, 5, 1.0),
        _heartbeat(codec, 7, 1.1),
        _heartbeat(codec, 9, 1.2, source=0x42),
    ]  # another node's heartbeat: ignored
    state = _feed(codec, msgs).state
    assert state.heartbeat_gaps == 1
    assert state.heartbeat_sequence == 7
    assert state.ecu_address == ECU


def test_follows_the_ecu_to_a_new_address(codec: MessageCodec) -> None:
    state = _feed(codec, [_status(codec, 10, 0, []), _status(codec, 20, 0, [], source=0x92)]).state
    assert state.ecu_address == 0x92
    assert state.processed_m2 == 20.0


def test_cannot_claim(codec: MessageCodec) -> None:
    state = _feed(
        codec, [_claim(codec, ECU), _status(codec, 1, 0, []), _claim(codec, j1939.NULL_ADDRESS)]
    ).state
    assert state.cannot_claim == ECU_NAME
    assert state.ecu_address is None
    assert "cannot claim" in state.status_lines()[0]


def test_not_available_area(codec: MessageCodec) -> None:
    state = _feed(codec, [_status(codec, 0xFFFFFF, 0xFFFFFF, [])]).state
    assert state.processed_m2 is None
    assert "processed n/a" in state.status_lines()[2]


def test_malformed_is_counted(codec: MessageCodec) -> None:
    bad = can.Message(arbitration_id=0x1CFF1191, data=b"\x00")
    monitor = _feed(codec, [bad])
    assert monitor.state.frames_decoded == 0
    assert monitor.state.frames_malformed == 1
    assert monitor.state.ecu_address is None


def test_one_byte_heartbeat_is_accepted(codec: MessageCodec) -> None:
    short = can.Message(arbitration_id=j1939.pack_id(3, j1939.PGN_HEARTBEAT, ECU), data=b"\x07")
    state = _feed(codec, [_status(codec, 10, 0, []), short]).state
    assert state.heartbeat_sequence == 7
    assert state.ecu_address == ECU


def test_heartbeats_alone_do_not_make_an_ecu(codec: MessageCodec) -> None:
    # Every ISO 11783 node sends heartbeats; the ECU is known only by its FG_ messages.
    state = _feed(codec, [_heartbeat(codec, 5, 1.0, source=0x42)]).state
    assert state.ecu_address is None
    assert state.heartbeat_count == 0


def test_json_lines(codec: MessageCodec) -> None:
    monitor = _feed(codec, [_status(codec, 5, 1, [1]), _heartbeat(codec, 251, 2.0)], mode="json")
    assert isinstance(monitor.out, io.StringIO)
    rows = [json.loads(line) for line in monitor.out.getvalue().splitlines()]
    assert [r["name"] for r in rows] == ["FG_ProcessedAreaStatus", "Heartbeat"]
    assert rows[0]["source"] == ECU
    assert rows[0]["signals"]["ProcessedArea"] == 5
    assert rows[1]["signals"] == {"HeartbeatSequence": 251}


def test_run_on_a_virtual_bus(virtual_bus: Callable[..., can.BusABC], codec: MessageCodec) -> None:
    listen, ecu = virtual_bus(), virtual_bus()
    for msg in [_claim(codec, ECU), _diag(codec, 8), _status(codec, 3100, 200, [1] * 8)]:
        ecu.send(msg)
    out = io.StringIO()
    monitor = Monitor(listen, codec=codec, mode="lines", out=out, interval_s=10.0)
    state = monitor.run(duration_s=0.3)
    assert isinstance(state, MonitorState)
    assert state.processed_m2 == 3100.0
    assert monitor.summary() == "summary: processed 3100.0 m² (0.3100 ha), overlap 200.0 m² (6.5 %)"
    assert "[########]" in out.getvalue().splitlines()[-1]


def test_live_mode_redraws_in_place(codec: MessageCodec) -> None:
    monitor = _feed(codec, [_status(codec, 5, 1, [1])], mode="live")
    monitor.render()
    monitor.render()
    assert isinstance(monitor.out, io.StringIO)
    assert "\x1b[4F" in monitor.out.getvalue()
