"""Monitor: decode the ECU's frames from a virtual bus, status and summary."""

from __future__ import annotations

import io
import json
import math
import os
import shutil
import threading
import time
import uuid
from collections.abc import Callable

import can
import pytest

from fieldgrid.operator.monitor import (
    ECU_MESSAGES,
    NOT_AVAILABLE_RAW,
    Monitor,
    MonitorState,
    fault_text,
    fit_lines,
    heading_degrees,
)
from fieldgrid.protocol import j1939
from fieldgrid.protocol.messages import MessageCodec
from fieldgrid.protocol.summaries import Dm1, Dtc, encode_dm1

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


def test_follows_the_ecu_claim_to_a_new_address(codec: MessageCodec) -> None:
    state = _feed(codec, [_claim(codec, ECU), _status(codec, 1, 0, []),
                          _claim(codec, 0x92)]).state
    assert state.ecu_address == 0x92  # its NAME claimed another address: it moved
    assert state.ecu_name == ECU_NAME
    assert ECU not in state.names  # the old address is free


def test_another_node_winning_the_ecus_address_does_not_take_its_place(
    codec: MessageCodec,
) -> None:
    lower = j1939.Name(identity_number=1, industry_group=2)
    state = _feed(codec, [_claim(codec, ECU), _status(codec, 1, 0, []),
                          _claim(codec, ECU, lower)]).state
    assert state.ecu_name == ECU_NAME  # followed, not looked up at the address
    moved = _feed(codec, [_claim(codec, ECU), _status(codec, 1, 0, []), _claim(codec, ECU, lower),
                          _claim(codec, j1939.NULL_ADDRESS)]).state
    assert moved.cannot_claim == ECU_NAME  # the ECU lost it and says so
    assert moved.ecu_address is None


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


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_lines_mode_is_one_record_a_line_piped_and_fits_a_terminal(
    codec: MessageCodec, monkeypatch: pytest.MonkeyPatch
) -> None:
    frames = [_claim(codec, ECU), _diag(codec, 8), _status(codec, 3100, 200, [1] * 8)]
    piped = _feed(codec, frames, mode="lines")
    piped.render()
    assert isinstance(piped.out, io.StringIO)
    (record,) = piped.out.getvalue().splitlines()  # grep-able: the whole record on one line
    assert record.startswith("monitor: ")
    assert len(record) > 80
    terminal = _feed(codec, frames, mode="lines")
    terminal.out = _Terminal()
    monkeypatch.setattr(shutil, "get_terminal_size", lambda: os.terminal_size((80, 24)))
    terminal.render()
    lines = terminal.out.getvalue().splitlines()
    assert len(lines) > 1
    assert max(len(line) for line in lines) <= 79
    assert " ".join(line.strip() for line in lines).replace(" |", "").split() == \
        record.replace(" |", "").split()  # nothing lost in the breaking


def test_live_mode_redraws_in_place(codec: MessageCodec) -> None:
    monitor = _feed(codec, [_status(codec, 5, 1, [1])], mode="live")
    monitor.columns = 200  # no line broken
    monitor.render()
    monitor.render()
    assert isinstance(monitor.out, io.StringIO)
    assert "\x1b[4F" in monitor.out.getvalue()


# ---------------------------------------------------------------------- new single frames
def _speed(
    codec: MessageCodec, name: str, value: float, t: float, *, reverse: bool = False
) -> can.Message:
    direction = 0 if reverse else 1
    signals: dict[str, dict[str, int | float | str]] = {
        "WheelBasedSpeedDistance": {
            "WheelBasedSpeed": value,
            "WheelBasedDistance": 0.0,
            "MaxTimeOfTractorPower": 0,
            "MachineDirection": direction,
            "KeySwitchState": 0,
            "StartStopState": 0,
            "OperatorDirectionReversed": 0,
        },
        "GroundBasedSpeedDistance": {
            "GroundBasedSpeed": value,
            "GroundBasedDistance": 0.0,
            "GroundBasedDirection": direction,
        },
        "MachineSelectedSpeed": {
            "MachineSelectedSpeed": value,
            "MachineSelectedDistance": 0.0,
            "MssExitReasonCode": 0,
            "MssDirection": direction,
            "MssSpeedSource": 0,
            "MssLimitStatus": 0,
        },
    }
    msg = codec.encode(name, signals[name], source=0x20, strict=False)
    msg.timestamp = t
    return msg


def test_speed_best_fresh_source(codec: MessageCodec) -> None:
    wbsd, gbsd, mss = "WheelBasedSpeedDistance", "GroundBasedSpeedDistance", "MachineSelectedSpeed"
    state = _feed(codec, [_speed(codec, wbsd, 2.0, 10.0)]).state
    assert state.speed == (2.0, "WBSD")
    assert state.ecu_address is None  # the tractor is not the ECU
    assert state.frames_decoded == 0
    state = _feed(codec, [_speed(codec, wbsd, 2.0, 10.0), _speed(codec, gbsd, 2.1, 10.05)]).state
    assert state.speed == (2.1, "GBSD")
    msgs = [
        _speed(codec, mss, 2.2, 10.0),
        _speed(codec, gbsd, 2.1, 10.5),
        _speed(codec, wbsd, 2.0, 11.2),  # MSS is 1.2 s older than the newest: stale
    ]
    state = _feed(codec, msgs).state
    assert state.speed == (2.1, "GBSD")
    assert state.speed_text() == "speed 2.10 m/s (7.6 km/h, GBSD)"
    state = _feed(codec, [_speed(codec, mss, 1.5, 1.0, reverse=True)]).state
    assert state.speed == (-1.5, "MSS")
    # 0xFFFF: not available, the source is forgotten
    na = _speed(codec, wbsd, 65.535, 2.0)
    state = _feed(codec, [_speed(codec, wbsd, 2.0, 1.0), na]).state
    assert state.speed is None
    assert state.speed_text() == "speed -"


def _pose(codec: MessageCodec, x: float, y: float, heading: float) -> can.Message:
    return codec.encode(
        "FG_MachinePose", {"PoseX": x, "PoseY": y, "PoseHeading": heading}, source=ECU, strict=False
    )


def test_pose_and_not_available(codec: MessageCodec) -> None:
    state = _feed(codec, [_pose(codec, 12.3, -4.5, math.pi)]).state
    assert state.ecu_address == ECU  # FG_MachinePose identifies the ECU
    assert state.pose is not None
    assert state.pose[:2] == pytest.approx((12.3, -4.5))
    assert state.pose_text() == "pose x 12.30 y -4.50 m heading 180.0°"
    state = _feed(codec, [_pose(codec, 1.0, 2.0, 6.5535)]).state
    assert state.pose == pytest.approx((1.0, 2.0, None))
    assert state.pose_text() == "pose x 1.00 y 2.00 m heading -"
    state = _feed(codec, [_pose(codec, 1.0, 2.0, 0.0), _pose(codec, 83886.07, 0.0, 0.0)]).state
    assert state.pose is None


def test_hints_health_layers_lines(codec: MessageCodec) -> None:
    hints = [0, 1, 1, 2, 0, 0] + [3] * 10
    msgs = [
        _diag(codec, 6),
        codec.encode(
            "FG_SectionHints",
            {f"SectionHint_{i}": hints[i - 1] for i in range(1, 17)} | {"LookAheadDistance": 2.5},
            source=ECU,
        ),
        codec.encode(
            "FG_CycleHealth",
            {
                "CycleMeanTime": 3.6,
                "CycleMaxTime": 9.25,
                "BusLoad": 41.2,
                "OwnBusLoad": 4.9,
                "BlocksPending": 12,
                "TpAborts": 2,
                "Throttled": 1,
            },
            source=ECU,
        ),
        codec.encode(
            "FG_LayerStats",
            {"LayerIndex": 1, "OccupiedCells": 20, "FreeCells": 3000, "PatchesFused": 77},
            source=ECU,
        ),
        codec.encode(
            "FG_LayerStats",
            {"LayerIndex": 0, "OccupiedCells": 5, "FreeCells": 4000, "PatchesFused": 9},
            source=ECU,
        ),
        codec.encode(
            "FG_LayerRefused",
            {"LayerIndex": 1, "RefusedCells": 1234, "PatchesRefused": 2},
            source=ECU,
        ),
        codec.encode(
            "FG_LayerRefused",
            {"LayerIndex": 0, "RefusedCells": 0, "PatchesRefused": 0},
            source=ECU,
        ),
        codec.encode(
            "FG_MapSchedule",
            {"DeferredCycles": 31, "LateSteps": 2, "DroppedMeasurements": 0, "LatencyMax": 42.5},
            source=ECU,
        ),
    ]
    state = _feed(codec, msgs).state
    assert state.section_hints == hints
    assert state.look_ahead_m == pytest.approx(2.5)
    assert state.hint_bar() == "[.^^?..]"
    assert state.layer_stats[1]["FreeCells"] == 3000
    assert state.detail_lines() == [
        "hints [.^^?..] look-ahead 2.50 m",
        "cycle mean 3.60 max 9.25 ms | bus load 41.2 % (own 4.9 %) | tp aborts 2 "
        "blocks pending 12 throttled | map deferred 31 late 2 dropped 0 latency 42.5 ms",
        "layers 0: occupied 5 free 4000 fused 9; 1: occupied 20 free 3000 fused 77 "
        "REFUSED 1234 cells",
    ]
    assert state.plain_lines()[:4] == state.status_lines()
    assert len(state.status_lines()) == 4  # unchanged for the demo and HIL tests


def test_map_schedule_without_a_mapped_measurement_shows_no_latency(
    codec: MessageCodec,
) -> None:
    health = {
        "CycleMeanTime": 1.0,
        "CycleMaxTime": 2.0,
        "BusLoad": 10.0,
        "OwnBusLoad": 1.0,
        "BlocksPending": 0,
        "TpAborts": 0,
        "Throttled": 0,
    }
    schedule = {"DeferredCycles": 0, "LateSteps": 0, "DroppedMeasurements": 7, "LatencyMax": 6553.5}
    state = _feed(
        codec,
        [
            codec.encode("FG_CycleHealth", health, source=ECU),
            codec.encode("FG_MapSchedule", schedule, source=ECU),
        ],
    ).state
    assert state.health_text() == (
        "cycle mean 1.00 max 2.00 ms | bus load 10.0 % (own 1.0 %) | tp aborts 0 "
        "blocks pending 0 | map deferred 0 late 0 dropped 7 latency -"
    )


def _dm1_frame(payload: bytes, source: int = ECU) -> can.Message:
    return can.Message(arbitration_id=j1939.pack_id(6, j1939.PGN_DM1, source), data=payload)


def test_dm1_single_frame_json_and_foreign(codec: MessageCodec) -> None:
    one = encode_dm1(Dm1(amber_warning_lamp=1, faults=[Dtc(520201, 31, 2)]))
    none = encode_dm1(Dm1())
    msgs = [_dm1_frame(one)]  # before the ECU is known: whose DM1 is it?
    assert _feed(codec, msgs).state.dm1 is None
    msgs = [_status(codec, 10, 0, []), _dm1_frame(one), _dm1_frame(none, source=0x42)]
    monitor = _feed(codec, msgs, mode="json")
    state = monitor.state
    assert state.dm1 is not None
    assert [(f.spn, f.fmi, f.occurrence) for f in state.dm1.faults] == [(520201, 31, 2)]
    assert state.fault_lines() == ["SPN 520201 FMI 31 x2 cycle deadline overrun"]
    assert (
        state.dm1_text() == "DM1 amber lamp, 1 fault: SPN 520201 FMI 31 x2 cycle deadline overrun"
    )
    assert isinstance(monitor.out, io.StringIO)
    rows = [json.loads(line) for line in monitor.out.getvalue().splitlines()]
    assert rows[-1]["name"] == "DM1"
    assert rows[-1]["signals"] == {
        "AmberWarningLamp": 1,
        "Faults": [{"spn": 520201, "fmi": 31, "occurrence": 2, "text": "cycle deadline overrun"}],
    }
    state = _feed(codec, [_status(codec, 10, 0, []), _dm1_frame(one), _dm1_frame(none)]).state
    assert state.dm1 is not None
    assert state.dm1.faults == []
    assert state.dm1_text() == "DM1 no active faults"
    bad = _feed(codec, [_status(codec, 10, 0, []), _dm1_frame(b"\x00\xff\x01")]).state
    assert (bad.dm1, bad.frames_malformed) == (None, 1)


def test_dm1_by_bam_and_a_stalled_bam(codec: MessageCodec) -> None:
    faults = [Dtc(520192, 9, 1), Dtc(520193, 9, 4), Dtc(520195, 9, 126)]
    payload = encode_dm1(Dm1(amber_warning_lamp=1, faults=faults))
    packets = (len(payload) + 6) // 7
    cm = bytes([0x20, len(payload), 0, packets, 0xFF, 0xCA, 0xFE, 0x00])
    padded = payload + b"\xff" * (7 * packets - len(payload))
    tp_cm = j1939.pack_id(7, j1939.PGN_TP_CM, ECU)
    tp_dt = j1939.pack_id(7, j1939.PGN_TP_DT, ECU)
    dts = [
        can.Message(arbitration_id=tp_dt, data=bytes([n + 1]) + padded[7 * n : 7 * n + 7])
        for n in range(packets)
    ]
    monitor = _feed(codec, [_status(codec, 10, 0, []), can.Message(arbitration_id=tp_cm, data=cm)])
    assert monitor.transport.active_sessions == 1
    for msg in dts:
        monitor.handle(msg)
    assert monitor.state.dm1 is not None
    assert [f.spn for f in monitor.state.dm1.faults] == [520192, 520193, 520195]
    assert monitor.state.detail_lines()[-1].startswith("DM1 amber lamp, 3 faults: SPN 520192")
    # a BAM whose DTs stop is dropped after T1 (750 ms) by poll()
    now = [100.0]
    stalled = Monitor(
        can.Bus(interface="virtual", channel="unused"),
        codec=codec,
        mode="quiet",
        clock=lambda: now[0],
    )
    stalled.bus.shutdown()
    stalled.handle(can.Message(arbitration_id=tp_cm, data=cm))
    stalled.handle(dts[0])
    now[0] += 0.8
    stalled.poll()
    assert stalled.transport.active_sessions == 0
    assert stalled.transport.counters.timeouts_bam == 1


def test_tp_to_a_subscriber_is_not_followed(codec: MessageCodec) -> None:
    # an RTS from the ECU to a gateway: the monitor does not reassemble others' transfers
    rts = can.Message(
        arbitration_id=j1939.pack_id(7, j1939.PGN_TP_CM, ECU, 0x26),
        data=bytes([0x10, 37, 0, 6, 0xFF, 0x00, 0xEF, 0x00]),
    )
    monitor = _feed(codec, [rts])
    assert monitor.transport.active_sessions == 0
    assert monitor.state.frames_malformed == 0


def test_silence(codec: MessageCodec) -> None:
    now = [5.0]
    monitor = Monitor(
        can.Bus(interface="virtual", channel="unused"), codec=codec, clock=lambda: now[0]
    )
    monitor.bus.shutdown()
    assert monitor.silence_s() is None
    monitor.handle(_status(codec, 1, 0, []))
    now[0] = 8.5
    assert monitor.silence_s() == pytest.approx(3.5)
    monitor.handle(_heartbeat(codec, 1, 0.0, source=0x42))  # not the ECU's
    assert monitor.silence_s() == pytest.approx(3.5)


def test_live_mode_clears_a_shrinking_block(codec: MessageCodec) -> None:
    monitor = _feed(codec, [_status(codec, 5, 1, [1]), _pose(codec, 1.0, 1.0, 0.0)], mode="live")
    monitor.columns = 200  # no line broken
    monitor.render()
    assert isinstance(monitor.out, io.StringIO)
    assert monitor.out.getvalue().count("\x1b[2K") == 5  # 4 status lines + speed/pose
    assert monitor.out.getvalue().endswith("\x1b[J")


def test_plain_command_prints_lines(
    codec: MessageCodec, capsys: pytest.CaptureFixture[str]
) -> None:
    from fieldgrid.cli import main

    channel = f"fg-{uuid.uuid4().hex}"
    done = threading.Event()
    with can.Bus(interface="virtual", channel=channel) as ecu:

        def send() -> None:  # every 50 ms, as long as the monitor runs
            while not done.is_set():
                for msg in [_diag(codec, 4), _status(codec, 3100, 200, [1, 0, 1, 1])]:
                    ecu.send(msg)
                time.sleep(0.05)

        sender = threading.Thread(target=send)
        sender.start()
        argv = ["monitor", "-i", "virtual", "-c", channel, "--duration", "0.5", "--plain"]
        code = main([*argv, "--listen-only", "--interval", "10"])
        done.set()
        sender.join()
    assert code == 0
    out = capsys.readouterr().out.splitlines()
    # stdout is not a terminal here: a line per --interval, then the summary
    assert out[-2].startswith("monitor: ECU 0x91 NAME (no claim seen) | heartbeat - | ")
    assert "sections [#.##]" in out[-2]
    assert out[-1] == "summary: processed 3100.0 m² (0.3100 ha), overlap 200.0 m² (6.5 %)"


def test_the_map_anchor_and_refused_inputs_are_shown(codec: MessageCodec) -> None:
    state = MonitorState()
    feed = [
        codec.encode("FG_MapIntegrity", {"GnssGated": 3, "AnchorResets": 0, "SweepsHeldBack": 2,
                                         "SweepsRestarted": 1, "HeldArea": 240, "DroppedArea": 0,
                                         "MapAnchor": 1}, source=0x80),
        codec.encode("FG_InputTrust", {"AddressViolations": 4, "RxUnclaimed": 17,
                                       "RxImplausible": 250, "SourceConflicts": 0,
                                       "OdometryDrops": 0, "SpeedScale": -4.8,
                                       "SpeedSensor": 0}, source=0x80),
    ]
    state.ecu_address = 0x80
    for msg in feed:
        frame = codec.decode_frame(msg)
        assert frame is not None
        state.feed(frame)
    assert state.map_not_anchored
    assert state.anchor_text() == "MAP NOT ANCHORED: 240 m² held"
    lines = state.status_lines()
    assert "MAP NOT ANCHORED: 240 m² held" in lines[2]
    assert "implausible 250 unclaimed 17 our-address 4" in lines[3]
    assert fault_text(2128) == "another node uses address 0x80"
    assert fault_text(520206) == "map not anchored: coverage held"


# ---------------------------------------------------------------------- issue 15
def _all_ones(codec: MessageCodec, name: str) -> can.Message:
    """``name`` with every signal at its largest raw value (J1939: not available)."""
    message = codec.message(name)
    raw = {s.name: (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
           for s in message.signals}
    return codec.encode(name, raw, source=ECU, scaling=False, strict=False)


def _json_rows(monitor: Monitor) -> list[dict[str, object]]:
    assert isinstance(monitor.out, io.StringIO)
    return [json.loads(line) for line in monitor.out.getvalue().splitlines()]


def test_json_writes_null_for_not_available(codec: MessageCodec) -> None:
    pose = codec.encode("FG_MachinePose", {"PoseX": 0x7FFFFF, "PoseY": 0x7FFFFF,
                                           "PoseHeading": 0xFFFF},
                        source=ECU, scaling=False, strict=False)
    valid_pose = codec.encode("FG_MachinePose", {"PoseX": 83886.06, "PoseY": -83886.08,
                                                 "PoseHeading": 6.2831}, source=ECU)
    cycle = codec.encode("FG_CycleHealth", {"CycleMeanTime": 4095, "CycleMaxTime": 12,
                                            "BusLoad": 1023, "OwnBusLoad": 1000,
                                            "BlocksPending": 3, "TpAborts": 0, "Throttled": 0},
                         source=ECU, scaling=False, strict=False)
    hints = codec.encode("FG_SectionHints", {f"SectionHint_{i}": (2 if i == 1 else 0)
                                             for i in range(1, 17)}
                         | {"LookAheadDistance": 0xFFFF},
                         source=ECU, scaling=False, strict=False)
    dm1 = can.Message(arbitration_id=j1939.pack_id(6, j1939.PGN_DM1, ECU),
                      data=encode_dm1(Dm1(amber_warning_lamp=3,
                                          faults=[Dtc(520192, 9, 127)])))
    msgs = [_status(codec, 0xFFFFFF, 0xFFFFFF, [1]), pose, valid_pose, cycle, hints, dm1]
    rows = _json_rows(_feed(codec, msgs, mode="json"))
    by_name: dict[str, list[dict[str, object]]] = {}
    for row in rows:
        by_name.setdefault(str(row["name"]), []).append(row["signals"])  # type: ignore[arg-type]
    area = by_name["FG_ProcessedAreaStatus"][0]
    assert area["ProcessedArea"] is None
    assert area["OverlapArea"] is None
    assert area["SectionOn_1"] == 1
    lost, valid = by_name["FG_MachinePose"]
    assert lost == {"PoseX": None, "PoseY": None, "PoseHeading": None}
    assert valid == {"PoseX": 83886.06, "PoseY": -83886.08, "PoseHeading": 6.2831}
    health = by_name["FG_CycleHealth"][0]
    assert health["BusLoad"] is None  # raw 1023: above 100 %
    assert health["OwnBusLoad"] == 100.0
    assert health["CycleMeanTime"] == 40.95  # the whole 12-bit range is valid
    hint = by_name["FG_SectionHints"][0]
    assert hint["SectionHint_1"] is None
    assert hint["SectionHint_2"] == 0
    assert hint["LookAheadDistance"] is None
    faults = by_name["DM1"][0]
    assert faults["AmberWarningLamp"] is None
    assert faults["Faults"] == [{"spn": 520192, "fmi": 9, "occurrence": None,
                                 "text": "speed input missing"}]


def test_json_every_field_of_every_ecu_message_all_ones(codec: MessageCodec) -> None:
    """Every ECU message with every signal at its "not available" all-ones raw value: each
    JSON value is null or a value inside the DBC's range, never a scaled sentinel."""
    names = list(ECU_MESSAGES)  # what the ECU sends (not the commands it takes)
    rows = _json_rows(_feed(codec, [_all_ones(codec, n) for n in names], mode="json"))
    assert sorted(str(r["name"]) for r in rows) == sorted(names)
    nulls = 0
    for row in rows:
        message = codec.message(str(row["name"]))
        signals = row["signals"]
        assert isinstance(signals, dict)
        for name, value in signals.items():
            signal = message.get_signal_by_name(name)
            if value is None:
                nulls += 1
                continue
            eps = 1e-9 * signal.scale
            assert signal.minimum - eps <= value <= signal.maximum + eps, (row["name"], name)
            raw = round((value - signal.offset) / signal.scale)
            assert NOT_AVAILABLE_RAW.get((str(row["name"]), name)) != raw, (row["name"], name)
    assert nulls >= 10


def test_monitor_duration_without_an_ecu_exits_non_zero(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from fieldgrid.cli import main

    channel = f"fg-{uuid.uuid4().hex}"
    with can.Bus(interface="virtual", channel=channel) as other:
        # a tractor's speed is not the ECU
        other.send(can.Message(arbitration_id=j1939.pack_id(3, 0xF022, 0x20), data=bytes(8)))
        for extra in ([], ["--json"]):
            code = main(["monitor", "-i", "virtual", "-c", channel, "--duration", "0.3", *extra])
            assert code == 1
            err = capsys.readouterr().err
            assert "fieldgrid monitor: no ECU seen on " in err
            assert channel in err


def test_plain_never_wraps_at_80_columns(codec: MessageCodec) -> None:
    health = codec.encode("FG_BusHealth", {"RxOverflow": 4095, "TxFailed": 4095,
                                           "RxForeignSource": 4095, "RxBudgetHits": 0,
                                           "PoseFaults": 0, "MapOutsideOrTruncated": 0},
                          source=ECU)
    trust = codec.encode("FG_InputTrust", {"AddressViolations": 255, "RxUnclaimed": 4095,
                                           "RxImplausible": 4095, "SourceConflicts": 0,
                                           "OdometryDrops": 0, "SpeedScale": -4.8,
                                           "SpeedSensor": 0}, source=ECU)
    faults = [Dtc(520192 + k, 9, 3) for k in range(6)]
    dm1 = encode_dm1(Dm1(amber_warning_lamp=1, faults=faults))
    msgs = [_claim(codec, ECU), _status(codec, 3100, 200, [1] * 16), _diag(codec, 16), health,
            trust, can.Message(arbitration_id=j1939.pack_id(6, j1939.PGN_DM1, ECU), data=dm1[:8])]
    monitor = _feed(codec, msgs, mode="live")
    monitor.columns = 80
    assert max(len(line) for line in monitor.state.plain_lines()) > 80  # what is to be broken
    monitor.render()
    assert isinstance(monitor.out, io.StringIO)
    drawn = [line.removeprefix("\x1b[2K") for line in monitor.out.getvalue().split("\n")[:-1]]
    assert all(len(line) < 80 for line in drawn), [len(line) for line in drawn]
    joined = " ".join(drawn)
    for part in ("rx-overflow 4095", "our-address 255", "[################]"):
        assert part in joined
    # the cursor goes back over exactly the lines drawn
    monitor.render()
    assert f"\x1b[{len(drawn)}F" in monitor.out.getvalue()


def test_fit_lines_and_heading_degrees() -> None:
    assert fit_lines(["a | b"], 80) == ["a | b"]
    assert fit_lines(["a" * 30 + " | " + "b" * 30], 40) == ["a" * 30, "  " + "b" * 30]
    assert fit_lines(["word " * 20], 30) == ["word word word word word word", *(
        ["  word word word word word"] * 2), "  word word word word"]
    assert heading_degrees(0.0) == "0.0°"
    assert heading_degrees(math.radians(359.9)) == "359.9°"
    assert heading_degrees(6.2831) == "0.0°"  # 359.995°: never 360.0°
    assert heading_degrees(math.pi / 2) == "90.0°"


def test_pose_lost_keeps_the_last_pose_and_implement_width(codec: MessageCodec) -> None:
    lost = codec.encode("FG_MachinePose", {"PoseX": 0x7FFFFF, "PoseY": 0x7FFFFF,
                                           "PoseHeading": 0xFFFF},
                        source=ECU, scaling=False, strict=False)
    width = codec.encode("ProcessData", {"PD_Command": 3, "PD_ElementNumber": 1, "PD_DDI": 67,
                                         "PD_ActualWorkingWidth": 18.0}, source=0x86)
    monitor = _feed(codec, [_status(codec, 5, 1, [1]), _pose(codec, 4.0, 5.0, 6.2831), width])
    state = monitor.state
    assert state.pose_text() == "pose x 4.00 y 5.00 m heading 0.0°"
    assert not state.pose_lost
    assert state.working_width_m == 18.0
    monitor.handle(lost)
    assert state.pose is None
    assert state.last_pose is not None
    assert state.last_pose[:2] == (4.0, 5.0)
    assert state.last_pose[2] == pytest.approx(6.2831)
    assert state.pose_lost
