"""Frames the simulator emits: content, order, rates, distance, section bits."""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable

import can
import pytest

from conftest import FakeClock, RecordingBus, drain
from fieldgrid import j1939
from fieldgrid.geometry import ALL_OFF, Straight, all_on
from fieldgrid.messages import DecodedFrame, MessageCodec
from fieldgrid.scenarios import field_scenario
from fieldgrid.sim import Simulator


def _decoded(bus: RecordingBus, codec: MessageCodec) -> list[tuple[float, DecodedFrame]]:
    out = []
    for t, msg in bus.sent:
        frame = codec.decode_frame(msg)
        assert frame is not None
        out.append((t, frame))
    return out


def _sim(clock: FakeClock, codec: MessageCodec, **kwargs: float) -> tuple[Simulator, RecordingBus]:
    bus = RecordingBus(clock)
    sim = Simulator(bus, codec=codec, clock=clock.now, sleep=clock.sleep, **kwargs)  # type: ignore[arg-type]
    return sim, bus


def _mask(frame: DecodedFrame) -> int:
    return sum(1 << (i - 1) for i in range(1, 9) if frame.signals[f"SectionState_{i}"] == 1)


@pytest.fixture(scope="module")
def field_run() -> tuple[list[tuple[float, DecodedFrame]], Simulator]:
    clock = FakeClock()
    codec = MessageCodec()
    sim, bus = _sim(clock, codec, time_scale=4.0)
    truth = sim.run_scenario("field")
    assert truth.processed_m2 == pytest.approx(3100.0)
    return _decoded(bus, codec), sim


def test_address_claims_first(
    field_run: tuple[list[tuple[float, DecodedFrame]], Simulator],
) -> None:
    frames, _ = field_run
    claims = [f for _, f in frames[:3]]
    assert [f.name for f in claims] == ["AddressClaimed"] * 3
    assert {f.source for f in claims} == {0xF0, 0x1C, 0x86}
    names = [j1939.Name.from_signals(f.signals) for f in claims]
    assert len({n.pack() for n in names}) == 3
    assert all(n.industry_group == 2 and n.arbitrary_address_capable == 0 for n in names)
    assert all(f.source != 0x80 for f in claims)  # the daemon's address stays free
    assert sum(f.name == "AddressClaimed" for _, f in frames) == 3


def test_sources_and_destination(
    field_run: tuple[list[tuple[float, DecodedFrame]], Simulator],
) -> None:
    frames, _ = field_run
    by_name = {f.name: f for _, f in frames}
    assert by_name["WheelBasedSpeedDistance"].source == 0xF0
    assert by_name["VehicleHeading"].source == 0x1C
    assert by_name["ProcessData"].source == 0x86
    assert by_name["ProcessData"].id.destination == 0xFF


def test_heading_precedes_wbsd_every_tick(
    field_run: tuple[list[tuple[float, DecodedFrame]], Simulator],
) -> None:
    frames, _ = field_run
    names = [f.name for _, f in frames]
    wbsd = [i for i, n in enumerate(names) if n == "WheelBasedSpeedDistance"]
    assert len(wbsd) > 800
    assert all(names[i - 1] == "VehicleHeading" for i in wbsd)


def test_tick_rate_and_speed_field_scale_with_time(
    field_run: tuple[list[tuple[float, DecodedFrame]], Simulator],
) -> None:
    frames, sim = field_run
    wbsd = [(t, f) for t, f in frames if f.name == "WheelBasedSpeedDistance"]
    intervals = [b[0] - a[0] for a, b in itertools.pairwise(wbsd)]
    regular = [dt for dt in intervals if dt == pytest.approx(0.025, abs=1e-9)]
    assert len(regular) > 0.95 * len(intervals)  # the rest: switch instants, short last steps
    assert max(intervals) <= 0.025 + 1e-9
    moving = [f for _, f in wbsd if float(f.signals["WheelBasedSpeed"]) > 0]
    assert all(f.signals["WheelBasedSpeed"] == pytest.approx(16.0) for f in moving)
    assert sim.late_ticks == 0


def test_distance_is_cumulative_and_matches_speed_times_dt(
    field_run: tuple[list[tuple[float, DecodedFrame]], Simulator],
) -> None:
    frames, _ = field_run
    wbsd = [(t, f) for t, f in frames if f.name == "WheelBasedSpeedDistance"]
    for (t0, a), (t1, b) in itertools.pairwise(wbsd):
        step = float(b.signals["WheelBasedDistance"]) - float(a.signals["WheelBasedDistance"])
        assert step >= 0
        expected = float(b.signals["WheelBasedSpeed"]) * (t1 - t0)
        assert step == pytest.approx(expected, abs=0.0011)  # 1 mm resolution
        assert b.signals["MachineDirection"] == 1
        assert b.signals["MaxTimeOfTractorPower"] == 0xFF
    total = field_scenario().segments
    length = sum(s.length for s in total)
    assert wbsd[-1][1].signals["WheelBasedDistance"] == pytest.approx(length, abs=0.001)
    assert length == pytest.approx(300.0 + 5 * math.pi + 6 * math.pi)


def test_heading_and_not_available_fields(
    field_run: tuple[list[tuple[float, DecodedFrame]], Simulator],
) -> None:
    frames, _ = field_run
    headings = [f for _, f in frames if f.name == "VehicleHeading"]
    raw = MessageCodec().message("VehicleHeading")
    assert all(f.signals["HeadingReference"] == 0 for f in headings)
    assert all(f.signals["Deviation"] == pytest.approx(0x7FFF * 1e-4) for f in headings)
    assert all(f.signals["Variation"] == pytest.approx(0x7FFF * 1e-4) for f in headings)
    values = {round(float(f.signals["Heading"]), 4) for f in headings}
    assert 0.0 in values
    assert round(math.pi, 4) in values  # pass 2 heads south
    assert max(values) < 2 * math.pi
    assert raw is not None


def test_section_bits(field_run: tuple[list[tuple[float, DecodedFrame]], Simulator]) -> None:
    frames, _ = field_run
    process = [f for _, f in frames if f.name == "ProcessData"]
    assert all(f.signals["PD_Command"] == 3 and f.signals["PD_ElementNumber"] == 1 for f in process)
    assert all(f.signals["PD_DDI"] == 161 for f in process)
    assert all(f.signals[f"SectionState_{i}"] == 3 for f in process for i in range(9, 17))
    masks = [_mask(f) for f in process]
    changes = [m for i, m in enumerate(masks) if i == 0 or m != masks[i - 1]]
    assert changes == [0x00, 0xFF, 0x00, 0xFF, 0x00, 0xFF, 0xF0, 0xFF, 0x00]


def test_switch_is_sent_at_the_exact_boundary(
    field_run: tuple[list[tuple[float, DecodedFrame]], Simulator],
) -> None:
    frames, _ = field_run
    last_distance = 0.0
    at_switch: list[tuple[float, int]] = []
    previous = None
    for _, f in frames:
        if f.name == "WheelBasedSpeedDistance":
            last_distance = float(f.signals["WheelBasedDistance"])
        elif f.name == "ProcessData":
            mask = _mask(f)
            if previous is not None and mask != previous:
                at_switch.append((last_distance, mask))
            previous = mask
    turn1, turn2 = 5 * math.pi, 6 * math.pi
    expected = [
        0.0,
        100.0,
        100 + turn1,
        200 + turn1,
        200 + turn1 + turn2,
        225 + turn1 + turn2,
        275 + turn1 + turn2,
        300 + turn1 + turn2,
    ]
    assert [d for d, _ in at_switch] == pytest.approx(expected, abs=0.0011)
    assert [m for _, m in at_switch] == [0xFF, 0, 0xFF, 0, 0xFF, 0xF0, 0xFF, 0]


def test_process_data_every_tick_and_at_once(clock: FakeClock, codec: MessageCodec) -> None:
    sim, bus = _sim(clock, codec)
    sim.drive([Straight(0.4, all_on())])
    names = [f.name for _, f in _decoded(bus, codec)]
    # immediate switch-on, then one tick: heading, WBSD, process data
    assert names == ["ProcessData", "VehicleHeading", "WheelBasedSpeedDistance", "ProcessData"]


def test_standing_still_keeps_distance(clock: FakeClock, codec: MessageCodec) -> None:
    sim, bus = _sim(clock, codec)
    sim.drive([Straight(2.0, ALL_OFF)])
    bus.sent.clear()
    start = clock.now()
    sim.stand(1.0)
    frames = _decoded(bus, codec)
    wbsd = [f for _, f in frames if f.name == "WheelBasedSpeedDistance"]
    assert len(wbsd) == 10
    assert {f.signals["WheelBasedSpeed"] for f in wbsd} == {0}
    assert all(f.signals["WheelBasedDistance"] == pytest.approx(2.0) for f in wbsd)
    assert clock.now() - start == pytest.approx(1.0)


def test_stand_until(clock: FakeClock, codec: MessageCodec) -> None:
    sim, bus = _sim(clock, codec)
    calls = iter([False, False, True])
    sim.stand(10.0, until=lambda: next(calls))
    assert sum(m.arbitration_id & 0xFFFF00 == 0xFE4800 for _, m in bus.sent) == 2


def test_time_scale_one_rates(clock: FakeClock, codec: MessageCodec) -> None:
    sim, bus = _sim(clock, codec, speed_mps=2.0)
    start = clock.now()
    sim.drive([Straight(10.0, all_on())])
    assert clock.now() - start == pytest.approx(5.0)
    wbsd = [(t, f) for t, f in _decoded(bus, codec) if f.name == "WheelBasedSpeedDistance"]
    assert len(wbsd) == 50
    assert all(f.signals["WheelBasedSpeed"] == pytest.approx(2.0) for _, f in wbsd)


def test_rejects_speed_that_does_not_fit(clock: FakeClock, codec: MessageCodec) -> None:
    with pytest.raises(ValueError, match="does not fit"):
        _sim(clock, codec, time_scale=20.0, speed_mps=4.0)
    with pytest.raises(ValueError, match="time_scale"):
        _sim(clock, codec, time_scale=0.0)


def test_stop_ends_a_drive(clock: FakeClock, codec: MessageCodec) -> None:
    sim, _bus = _sim(clock, codec)
    sim.stop()
    sim.drive([Straight(100.0, all_on())])
    assert sim.distance_m == 0.0


def test_on_a_virtual_bus_and_answers_requests(
    virtual_bus: Callable[..., can.BusABC], codec: MessageCodec, clock: FakeClock
) -> None:
    sim_bus, peer = virtual_bus(), virtual_bus()
    sim = Simulator(sim_bus, codec=codec, clock=clock.now, sleep=clock.sleep)
    sim.claim_addresses()
    peer.send(
        codec.encode(
            "Request", {"RequestedPGN": j1939.PGN_ADDRESS_CLAIMED}, source=0x80, destination=0xFF
        )
    )
    sim.drive([Straight(0.8, all_on())])
    received = [codec.decode_frame(m) for m in drain(peer)]
    names = [f.name for f in received if f is not None]
    assert names.count("AddressClaimed") == 6  # 3 at start + 3 answering the request
    assert names.count("WheelBasedSpeedDistance") == 2
    last = [f for f in received if f is not None and f.name == "WheelBasedSpeedDistance"][-1]
    assert last.signals["WheelBasedDistance"] == pytest.approx(0.8)
