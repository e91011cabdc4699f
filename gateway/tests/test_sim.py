"""Frames the simulator emits: content, order, rates, distance, section bits."""

from __future__ import annotations

import datetime as dt
import itertools
import math
from collections.abc import Callable

import can
import pytest

from conftest import FakeClock, RecordingBus, drain
from fieldgrid.cli import build_parser
from fieldgrid.commands.scenario_options import navigation_from_args
from fieldgrid.protocol import j1939
from fieldgrid.protocol import nmea2000 as n2k
from fieldgrid.protocol.geodesy import WGS84_A, WGS84_E2, Geodetic, LocalEnu
from fieldgrid.protocol.messages import DecodedFrame, MessageCodec
from fieldgrid.sim.geometry import ALL_OFF, Arc, Pose, Straight, all_on
from fieldgrid.sim.navigation import DEFAULT_NAVIGATION, NavigationConfig
from fieldgrid.sim.scenarios import field_scenario
from fieldgrid.sim.tractor import Simulator


def _decoded(bus: RecordingBus, codec: MessageCodec) -> list[tuple[float, DecodedFrame]]:
    """Every DBC frame sent (the 129029 fast-packet frames are not in the DBC: skipped)."""
    out = []
    for t, msg in bus.sent:
        if j1939.pgn_of(msg.arbitration_id) == n2k.PGN_GNSS_POSITION_DATA:
            continue
        frame = codec.decode_frame(msg)
        assert frame is not None
        out.append((t, frame))
    return out


def _name(msg: can.Message, codec: MessageCodec) -> str:
    if j1939.pgn_of(msg.arbitration_id) == n2k.PGN_GNSS_POSITION_DATA:
        return "GnssPositionData"
    frame = codec.decode_frame(msg)
    assert frame is not None
    return frame.name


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
    names = [_name(msg, codec) for _, msg in bus.sent]
    # immediate switch-on, then one tick: navigation (the first tick with a 129029 in 7 frames),
    # heading, WBSD, process data
    assert names == [
        "ProcessData",
        "RateOfTurn",
        "Attitude",
        "PositionRapid",
        *["GnssPositionData"] * 7,
        "VehicleHeading",
        "WheelBasedSpeedDistance",
        "ProcessData",
    ]


def test_without_navigation_the_heading_only(clock: FakeClock, codec: MessageCodec) -> None:
    bus = RecordingBus(clock)
    sim = Simulator(bus, codec=codec, clock=clock.now, sleep=clock.sleep, navigation=None)
    sim.drive([Straight(0.4, all_on())])
    names = [_name(msg, codec) for _, msg in bus.sent]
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


# ---------------------------------------------------------------------- navigation frames
def _nav_sim(
    clock: FakeClock,
    codec: MessageCodec,
    navigation: NavigationConfig | None = DEFAULT_NAVIGATION,
    **kwargs: float,
) -> tuple[Simulator, RecordingBus]:
    bus = RecordingBus(clock)
    sim = Simulator(
        bus,
        codec=codec,
        clock=clock.now,
        sleep=clock.sleep,
        navigation=navigation,
        **kwargs,  # type: ignore[arg-type]
    )
    return sim, bus


def _named(frames: list[tuple[float, DecodedFrame]], name: str) -> list[DecodedFrame]:
    return [f for _, f in frames if f.name == name]


def _gnss(bus: RecordingBus) -> list[tuple[float, n2k.GnssPosition, int]]:
    """(send time, decoded 129029, sequence counter) of every GNSS message sent."""
    assembler = n2k.FastPacketAssembler()
    out = []
    for t, msg in bus.sent:
        msg.timestamp = t
        if (m := assembler.accept(msg)) is not None:
            assert m.source == 0x1C
            out.append((t, n2k.decode_gnss_position(m.data), msg.data[0] >> 5))
    return out


def test_navigation_sources_priorities_and_rates(clock: FakeClock, codec: MessageCodec) -> None:
    sim, bus = _nav_sim(clock, codec)
    sim.stand(10.0)  # 100 ticks
    by_pgn: dict[int, list[can.Message]] = {}
    for _, msg in bus.sent:
        by_pgn.setdefault(j1939.pgn_of(msg.arbitration_id), []).append(msg)
    for pgn, priority in (
        (n2k.PGN_RATE_OF_TURN, 2),
        (n2k.PGN_ATTITUDE, 3),
        (n2k.PGN_POSITION_RAPID, 2),
        (j1939.PGN_VEHICLE_HEADING, 2),
    ):
        assert len(by_pgn[pgn]) == 100, pgn
        assert {j1939.unpack_id(m.arbitration_id).source for m in by_pgn[pgn]} == {0x1C}
        assert {j1939.unpack_id(m.arbitration_id).priority for m in by_pgn[pgn]} == {priority}
    gnss_frames = by_pgn[n2k.PGN_GNSS_POSITION_DATA]
    assert len(gnss_frames) == 10 * 7  # once per second, 47 bytes = 7 frames
    assert {j1939.unpack_id(m.arbitration_id).priority for m in gnss_frames} == {3}
    gnss = _gnss(bus)
    assert len(gnss) == 10
    assert [seq for _, _, seq in gnss] == [0, 1, 2, 3, 4, 5, 6, 7, 0, 1]
    times = [t for t, _, _ in gnss]
    assert [b - a for a, b in itertools.pairwise(times)] == pytest.approx([1.0] * 9)
    utc = [g.seconds_since_midnight or math.nan for _, g, _ in gnss]
    assert utc[0] == pytest.approx(10 * 3600 + 0.1)  # first tick 100 ms after construction
    assert [b - a for a, b in itertools.pairwise(utc)] == pytest.approx([1.0] * 9, abs=1e-4)
    g = gnss[0][1]
    assert g.days_since_1970 == (dt.date(2024, 6, 1) - dt.date(1970, 1, 1)).days
    assert (g.method, g.satellites, g.gnss_type, g.integrity) == (
        n2k.GnssMethod.RTK_FIXED,
        14,
        0,
        0,
    )
    assert g.hdop == pytest.approx(0.8)
    assert g.pdop == pytest.approx(1.4)
    assert g.geoidal_separation_m is None
    assert len(g.reference_stations) == 1
    assert g.reference_stations[0].age_s == pytest.approx(1.0)
    # the SID ties the navigation frames of one tick together
    frames = _decoded(bus, codec)
    sids = [f.signals["HeadingSID"] for f in _named(frames, "VehicleHeading")]
    assert [f.signals["RateOfTurnSID"] for f in _named(frames, "RateOfTurn")] == sids
    assert [f.signals["AttitudeSID"] for f in _named(frames, "Attitude")] == sids
    assert [x.sid for _, x, _ in gnss] == sids[::10]


def test_gnss_rate_follows_scenario_time(clock: FakeClock, codec: MessageCodec) -> None:
    sim, bus = _nav_sim(clock, codec, time_scale=4.0)
    sim.stand(10.0)
    gnss = _gnss(bus)
    assert len(gnss) == 10  # once per scenario second = every 250 ms of wall time
    times = [t for t, _, _ in gnss]
    assert [b - a for a, b in itertools.pairwise(times)] == pytest.approx([0.25] * 9)


def test_position_of_known_poses(clock: FakeClock, codec: MessageCodec) -> None:
    origin = Geodetic(48.1, 11.5, 500.0)
    sim, bus = _nav_sim(clock, codec, NavigationConfig(origin=origin))
    sim.drive([Straight(100.0, ALL_OFF)])  # north from the origin
    frames = _decoded(bus, codec)
    last = _named(frames, "PositionRapid")[-1]
    s = math.sin(math.radians(48.1))
    meridian = WGS84_A * (1 - WGS84_E2) / (1 - WGS84_E2 * s * s) ** 1.5
    assert float(last.signals["Latitude"]) == pytest.approx(
        48.1 + math.degrees(100.0 / (meridian + 500.0)), abs=1.5e-7
    )
    assert float(last.signals["Longitude"]) == pytest.approx(11.5, abs=1e-7)
    # the exact conversion and its inverse give the pose back (to the 1e-7 deg rounding)
    enu = LocalEnu(origin)
    x, y, _ = enu.to_enu(
        Geodetic(float(last.signals["Latitude"]), float(last.signals["Longitude"]), 500.0)
    )
    assert (x, y) == pytest.approx((0.0, 100.0), abs=0.012)
    # 129029 at 1e-16 deg: the pose to the nanometre, the height above the ellipsoid
    bus.sent.clear()
    sim.pose = Pose(-30.0, 40.0, math.pi / 2)
    sim.stand(1.0)
    gnss = _gnss(bus)
    assert len(gnss) == 1
    g = gnss[0][1]
    assert g.latitude_deg is not None
    assert g.longitude_deg is not None
    assert g.altitude_m is not None
    x, y, z = enu.to_enu(Geodetic(g.latitude_deg, g.longitude_deg, g.altitude_m))
    assert (x, y, z) == pytest.approx((-30.0, 40.0, 0.0), abs=1e-6)
    assert g.altitude_m == pytest.approx(500.0 + 50.0**2 / (2 * 6.37e6), abs=1e-5)
    attitude = _named(_decoded(bus, codec), "Attitude")[-1].signals
    assert float(attitude["AttitudeYaw"]) == pytest.approx(math.pi / 2, abs=1e-4)
    assert attitude["AttitudePitch"] == 0
    assert attitude["AttitudeRoll"] == 0


def test_rate_of_turn_sign_and_scale(clock: FakeClock, codec: MessageCodec) -> None:
    sim, bus = _nav_sim(clock, codec, time_scale=2.0, speed_mps=3.0)
    sim.drive([Arc(6.0, math.pi / 2, "right"), Arc(6.0, math.pi / 2, "left"), Straight(2.0)])
    frames = _decoded(bus, codec)
    ticks = [
        (float(r.signals["RateOfTurn"]), float(h.signals["Heading"]))
        for r, h in zip(_named(frames, "RateOfTurn"), _named(frames, "VehicleHeading"), strict=True)
    ]
    rates = [r for r, _ in ticks]
    wall_rate = 3.0 / 6.0 * 2.0  # v / r, scaled like the speed field
    right = [r for r in rates if r > 0]
    left = [r for r in rates if r < 0]
    assert right == pytest.approx([wall_rate] * len(right), abs=1e-6)
    assert left == pytest.approx([-wall_rate] * len(left), abs=1e-6)
    assert len(right) >= 30
    assert len(left) >= 30
    assert rates.index(left[0]) > rates.index(right[-1])  # right turn first
    assert rates[-1] == 0.0  # the straight
    # positive = clockwise: the heading grows in the right turn
    headings = [h for _, h in ticks]
    first_left = rates.index(left[0])
    assert headings[first_left - 2] > headings[1]
    attitude = _named(frames, "Attitude")
    yaw = [float(f.signals["AttitudeYaw"]) for f in attitude]
    assert yaw == pytest.approx([math.remainder(h, math.tau) for h in headings], abs=1.1e-4)


def test_rate_of_turn_while_standing_is_zero(clock: FakeClock, codec: MessageCodec) -> None:
    sim, bus = _nav_sim(clock, codec)
    sim.stand(0.5)
    rates = {f.signals["RateOfTurn"] for f in _named(_decoded(bus, codec), "RateOfTurn")}
    assert rates == {0}


def test_switch_sends_position_rapid_for_the_crossing(
    clock: FakeClock, codec: MessageCodec
) -> None:
    sim, bus = _nav_sim(clock, codec)
    sim.drive([Straight(0.65, ALL_OFF), Straight(0.3, all_on())])  # steps of 0.4 m
    names = [_name(m, codec) for _, m in bus.sent]
    switch = next(
        i
        for i, (_, m) in enumerate(bus.sent)
        if names[i] == "ProcessData" and _mask(codec.decode_frame(m)) == 0xFF  # type: ignore[arg-type]
    )
    assert names[switch - 3 : switch + 1] == [
        "PositionRapid",
        "VehicleHeading",
        "WheelBasedSpeedDistance",
        "ProcessData",
    ]
    wbsd = codec.decode_frame(bus.sent[switch - 1][1])
    assert wbsd is not None
    assert float(wbsd.signals["WheelBasedDistance"]) == pytest.approx(0.65)
    rapid = codec.decode_frame(bus.sent[switch - 3][1])
    assert rapid is not None
    expected = sim.geodetic_of(Pose(0.0, 0.65))
    assert float(rapid.signals["Latitude"]) == pytest.approx(expected.latitude_deg, abs=1e-7)
    assert float(rapid.signals["Longitude"]) == pytest.approx(expected.longitude_deg, abs=1e-7)


def test_navigation_switches(clock: FakeClock, codec: MessageCodec) -> None:
    def pgns(navigation: NavigationConfig | None) -> set[int]:
        sim, bus = _nav_sim(clock, codec, navigation)
        sim.stand(0.3)
        return {j1939.pgn_of(m.arbitration_id) for _, m in bus.sent}

    base = {j1939.PGN_VEHICLE_HEADING, j1939.PGN_WBSD, j1939.PGN_PROCESS_DATA}
    gnss = {n2k.PGN_POSITION_RAPID, n2k.PGN_GNSS_POSITION_DATA}
    assert pgns(None) == base
    assert pgns(NavigationConfig(gnss=False)) == base | {n2k.PGN_RATE_OF_TURN, n2k.PGN_ATTITUDE}
    assert pgns(NavigationConfig(rate_of_turn=False, attitude=False)) == base | gnss
    assert pgns(NavigationConfig()) == base | gnss | {n2k.PGN_RATE_OF_TURN, n2k.PGN_ATTITUDE}


def test_gnss_noise_is_seeded_and_shared_by_one_fix(clock: FakeClock, codec: MessageCodec) -> None:
    def run(seed: int) -> tuple[list[tuple[float, float]], list[n2k.GnssPosition]]:
        sim, bus = _nav_sim(clock, codec, NavigationConfig(gnss_sigma_m=0.5, seed=seed))
        sim.stand(30.0)
        enu = sim.enu
        offsets = []
        for f in _named(_decoded(bus, codec), "PositionRapid"):
            g = Geodetic(float(f.signals["Latitude"]), float(f.signals["Longitude"]), 100.0)
            x, y, _ = enu.to_enu(g)
            offsets.append((x, y))
        return offsets, [g for _, g, _ in _gnss(bus)]

    offsets, fixes = run(7)
    assert run(7)[0] == offsets
    assert run(8)[0] != offsets
    xs = [x for x, _ in offsets]
    ys = [y for _, y in offsets]
    assert len(xs) == 300
    for values in (xs, ys):
        mean = sum(values) / len(values)
        sigma = math.sqrt(sum((v - mean) ** 2 for v in values) / (len(values) - 1))
        assert abs(mean) < 0.1
        assert sigma == pytest.approx(0.5, rel=0.15)
    # the 129029 of a tick carries the same fix as its 129025 (ticks 0, 10, 20, ...)
    for k, g in enumerate(fixes):
        assert g.latitude_deg is not None
        assert g.longitude_deg is not None
        x, y, _ = LocalEnu(DEFAULT_NAVIGATION.origin).to_enu(
            Geodetic(g.latitude_deg, g.longitude_deg, 100.0)
        )
        assert (x, y) == pytest.approx(offsets[10 * k], abs=0.012)


def test_navigation_config_is_checked() -> None:
    with pytest.raises(ValueError, match="latitude"):
        NavigationConfig(origin=Geodetic(91.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="sigma"):
        NavigationConfig(gnss_sigma_m=-1.0)
    with pytest.raises(ValueError, match="every"):
        NavigationConfig(gnss_every_ticks=0)


def test_navigation_cli_options() -> None:
    parser = build_parser()
    args = parser.parse_args(["sim"])
    assert navigation_from_args(args) == NavigationConfig()
    args = parser.parse_args(
        [
            "sim",
            "--no-gnss",
            "--gnss-origin",
            "48.1,11.5,500",
            "--gnss-sigma",
            "0.3",
            "--gnss-seed",
            "4",
        ]
    )
    nav = navigation_from_args(args)
    assert nav == NavigationConfig(
        origin=Geodetic(48.1, 11.5, 500.0), gnss=False, gnss_sigma_m=0.3, seed=4
    )
    args = parser.parse_args(["demo", "--gnss-origin=-33.5,-70.25"])  # "=" before a minus
    assert navigation_from_args(args) == NavigationConfig(origin=Geodetic(-33.5, -70.25, 100.0))
    assert navigation_from_args(parser.parse_args(["sim", "--no-navigation"])) is None
    for bad in ("1", "1,2,3,4", "x,2", "95,0"):
        with pytest.raises(SystemExit):
            parser.parse_args(["sim", "--gnss-origin", bad])


def test_wheel_slip_makes_wbsd_read_fast(clock: FakeClock, codec: MessageCodec) -> None:
    sim, bus = _sim(clock, codec, wheel_slip=0.05)
    sim.drive([Straight(10.0, ALL_OFF)], speed_mps=4.0)
    wbsd = [f for _, f in _decoded(bus, codec) if f.name == "WheelBasedSpeedDistance"]
    assert wbsd[-1].signals["WheelBasedSpeed"] == pytest.approx(4.2, abs=0.001)
    assert wbsd[-1].signals["WheelBasedDistance"] == pytest.approx(10.5, abs=0.002)
    assert sim.distance_m == pytest.approx(10.0)  # the truth is not stretched


def test_a_speed_and_heading_dropout_sends_everything_else(
    clock: FakeClock, codec: MessageCodec
) -> None:
    sim, bus = _sim(clock, codec)
    sim.speed_heading_silent = True
    sim.drive([Straight(4.0, all_on(8))], speed_mps=4.0)
    names = {f.name for _, f in _decoded(bus, codec)}
    assert "WheelBasedSpeedDistance" not in names
    assert "VehicleHeading" not in names
    assert {"ProcessData", "PositionRapid", "RateOfTurn"} <= names
    assert sim.pose.y == pytest.approx(4.0)  # the machine moved on
