"""Bus fault injection on the real daemon: foreign nodes flooding valid-looking speed, heading
and GNSS (and frames under the daemon's own address), speed and heading dropouts while GNSS
goes on, GNSS arriving late, and a slipping wheel. Each drive asserts the processed area and
overlap against the scenario's truth and what the daemon says about it on the bus
(FG_MapIntegrity, FG_InputTrust, DM1); the figures are printed (pytest -s) and quoted in
docs/reliability.md."""

from __future__ import annotations

import dataclasses
import math
import random
import threading
import time
from collections.abc import Callable, Iterator

import can
import pytest
from test_foundation import ECU, TIME_SCALE, claimed, decoded, settle

from conftest import Daemon, Recorder
from fieldgrid.protocol import j1939
from fieldgrid.protocol import nmea2000 as n2k
from fieldgrid.protocol.geodesy import Geodetic
from fieldgrid.sim.geometry import ALL_OFF, Arc, Straight, all_on
from fieldgrid.sim.navigation import DEFAULT_NAVIGATION
from fieldgrid.sim.scenarios import field_scenario
from fieldgrid.sim.tractor import SimNode, Simulator, default_nodes
from fieldgrid.sim.truth import Truth, compute_truth

from .conftest import dm1_spns

FIELD = field_scenario()
TRUTH = FIELD.truth()  # 3100 m2 processed, 200 m2 overlap
FOREIGN = 0x2A   # claims an address, then floods
UNCLAIMED = 0x33  # never claims
NOT_ANCHORED_SPN = 520206
ADDRESS_VIOLATION_SPN = 2000 + ECU


def latest(rec: Recorder, pgn: int, since: float = 0.0) -> dict[str, float]:
    frames = rec.select(pgn, ECU, since=since)
    assert frames, f"no PGN 0x{pgn:04X} from the ECU"
    return decoded(frames[-1])


def report(name: str, status: dict[str, float], rec: Recorder,
           mi: dict[str, float] | None = None, truth: Truth = TRUTH) -> None:
    mi = mi or latest(rec, j1939.PGN_FG_MAP_INTEGRITY)
    it = latest(rec, j1939.PGN_FG_INPUT_TRUST)
    print(f"\n{name}: processed {status['ProcessedArea']:.0f} m2 overlap {status['OverlapArea']:.0f}"
          f" m2 (truth {truth.processed_m2:.0f} / {truth.overlap_m2:.0f}); gated"
          f" {mi['GnssGated']:.0f}, resets {mi['AnchorResets']:.0f}, held back"
          f" {mi['SweepsHeldBack']:.0f}, restarted {mi['SweepsRestarted']:.0f}, dropped"
          f" {mi['DroppedArea']:.0f} m2; refused: implausible {it['RxImplausible']:.0f},"
          f" unclaimed {it['RxUnclaimed']:.0f}, own address {it['AddressViolations']:.0f};"
          f" speed scale {it['SpeedScale']:+.2f} %")


def drive_field(sim: Simulator, rec: Recorder) -> tuple[dict[str, float], dict[str, float]]:
    """The field scenario; its final status, and FG_MapIntegrity as it was at the end of the
    drive (the simulator stops at once, faster than a tractor brakes: the filter's speed trails
    it by about a metre, which RTK fixes see, so what the stop adds is not the drive's)."""
    sim.claim_addresses()
    sim.stand(1.0)
    sim.run_phases(FIELD)
    at_end = latest(rec, j1939.PGN_FG_MAP_INTEGRITY)
    sim.set_sections(ALL_OFF)
    return settle(sim, rec), at_end


class Flood:
    """Valid-looking random speed, heading and GNSS at 20 frames/s per message and sender: from
    a node that claimed an address, from one that never did, and under the ECU's address."""

    def __init__(self, bus: can.BusABC, seed: int = 7) -> None:
        self.bus = bus
        self.rng = random.Random(seed)
        self.stop = threading.Event()
        self.rounds = 0
        names = {n.label: n.name for n in default_nodes()}
        self.senders = [
            Simulator(bus, nodes=[SimNode(label, sa, names[label]) for label in names],
                      answer_requests=False)
            for sa in (FOREIGN, UNCLAIMED, ECU)
        ]
        self.claimer = Simulator(bus, nodes=[SimNode("tractor", FOREIGN, j1939.Name(
            identity_number=0x2A2A, manufacturer_code=0x7FE, function=134, industry_group=2))],
            answer_requests=False)

    def _position(self) -> Geodetic:
        o = DEFAULT_NAVIGATION.origin
        return Geodetic(o.latitude_deg + self.rng.uniform(-0.005, 0.005),
                        o.longitude_deg + self.rng.uniform(-0.005, 0.005), o.height_m)

    def run(self) -> None:
        while not self.stop.is_set():
            if self.rounds % 20 == 0:  # claims once a second (it answers no request)
                self.claimer.claim_addresses()
            for sim in self.senders:
                sa = sim.nodes[0].address
                sim.send_heading(self.rng.uniform(0.0, math.tau))
                sim.send_position_rapid(self._position())
                sim.send_gnss_position(self._position())
                for name, signals in (
                    ("GroundBasedSpeedDistance", {
                        "GroundBasedSpeed": self.rng.uniform(0.0, 20.0),
                        "GroundBasedDistance": self.rng.uniform(0.0, 1e5),
                        "GroundBasedDirection": 1}),
                    ("MachineSelectedSpeed", {
                        "MachineSelectedSpeed": self.rng.uniform(0.0, 20.0),
                        "MachineSelectedDistance": self.rng.uniform(0.0, 1e5),
                        "MssExitReasonCode": 63, "MssDirection": 1, "MssSpeedSource": 1,
                        "MssLimitStatus": 7}),
                ):
                    self.bus.send(sim.codec.encode(name, signals, source=sa, strict=False))
            self.rounds += 1
            time.sleep(0.05)


@pytest.fixture
def flood(open_peer_bus: Callable[[], can.BusABC]) -> Iterator[Flood]:
    f = Flood(open_peer_bus())
    t = threading.Thread(target=f.run, daemon=True)
    t.start()
    yield f
    f.stop.set()
    t.join(timeout=5)


def test_a_flood_of_foreign_speed_heading_and_gnss_leaves_area_and_overlap_within_1_percent(
        recorder: Recorder, start_daemon: Callable[..., Daemon],
        open_peer_bus: Callable[[], can.BusABC], flood: Flood) -> None:
    d = start_daemon()
    claimed(d)
    sim = Simulator(open_peer_bus(), time_scale=TIME_SCALE)
    s, mi = drive_field(sim, recorder)
    report("flood", s, recorder, mi)
    assert flood.rounds >= 100
    assert s["ProcessedArea"] == pytest.approx(TRUTH.processed_m2, rel=0.01)
    assert s["OverlapArea"] == pytest.approx(TRUTH.overlap_m2, abs=0.01 * TRUTH.processed_m2)
    it = latest(recorder, j1939.PGN_FG_INPUT_TRUST)
    assert it["AddressViolations"] > 100  # the frames under our address, counted ...
    assert it["RxUnclaimed"] > 100
    assert it["SourceConflicts"] == 0  # ... and no random node ever qualified
    health = latest(recorder, j1939.PGN_FG_BUS_HEALTH)
    assert health["RxForeignSource"] + it["RxImplausible"] > 1000
    assert mi["AnchorResets"] == 0
    assert any(ADDRESS_VIOLATION_SPN in spns for spns in dm1_spns(recorder, since=time.time() - 3.0))
    claims = recorder.select(j1939.PGN_ADDRESS_CLAIMED, ECU, since=d.started_at + 2.0)
    assert 1 <= len(claims) <= 2 + (time.time() - d.started_at)  # re-claimed, at most 1/s


DROPOUT_PATH = [Straight(60.0, all_on(8)), Arc(40.0, 30.0 / 40.0, "right", all_on(8)),
                Straight(60.0, all_on(8))]
"""60 m straight, 30 m on a 40 m curve, 60 m straight, all sections on."""


def drive_with_dropouts(sim: Simulator) -> None:
    """DROPOUT_PATH with speed and heading silent for 2 s (8 m) on the first straight and for
    2 s in the curve; every other frame goes on."""
    sim.claim_addresses()
    sim.stand(1.0)
    gap_s = 2.0 / TIME_SCALE
    timers = [threading.Timer(delay, setattr, (sim, "speed_heading_silent", on)) for delay, on in (
        (30.0 / 4.0 / TIME_SCALE, True), (30.0 / 4.0 / TIME_SCALE + gap_s, False),
        (72.0 / 4.0 / TIME_SCALE, True), (72.0 / 4.0 / TIME_SCALE + gap_s, False))]
    for t in timers:
        t.start()
    sim.drive(DROPOUT_PATH)
    for t in timers:
        t.join()
    sim.set_sections(ALL_OFF)


@pytest.mark.parametrize("gnss", [True, False])
def test_a_speed_and_heading_dropout_is_never_bridged(
        recorder: Recorder, start_daemon: Callable[..., Daemon],
        open_peer_bus: Callable[[], can.BusABC], gnss: bool) -> None:
    truth = compute_truth(DROPOUT_PATH, FIELD.implement, resolution_m=0.01)
    # Without GNSS the machine's global map is its odom frame (which cannot be persisted).
    d = start_daemon("" if gnss else '[global_map]\nframe = "odom"\n[storage]\nenabled = false\n')
    claimed(d)
    sim = Simulator(open_peer_bus(), time_scale=TIME_SCALE,
                    navigation=DEFAULT_NAVIGATION if gnss else None)
    drive_with_dropouts(sim)
    s = settle(sim, recorder)
    gap_m2 = 2 * 12.0 * 8.0  # two gaps of 8 m at 12 m: not known to be processed
    report(f"dropouts {'with' if gnss else 'without'} GNSS (truth less the two 8 m gaps: "
           f"{truth.processed_m2 - gap_m2:.0f} m2)", s, recorder, truth=truth)
    assert s["ProcessedArea"] <= truth.processed_m2 + 0.01 * truth.processed_m2
    assert s["ProcessedArea"] >= truth.processed_m2 - gap_m2 - 0.01 * truth.processed_m2
    assert s["OverlapArea"] <= 0.01 * truth.processed_m2  # nothing bridged, nothing doubled
    mi = latest(recorder, j1939.PGN_FG_MAP_INTEGRITY)
    assert mi["DroppedArea"] == 0  # anchored before: placed after the gap by GNSS (or odom)
    assert mi["MapAnchor"] == (0 if gnss else 2)
    health = latest(recorder, j1939.PGN_FG_BUS_HEALTH)
    assert health["PoseFaults"] >= 2  # both gaps stopped mapping


def test_driving_before_the_first_fix_is_held_and_drawn_in_the_map_frame(
        recorder: Recorder, start_daemon: Callable[..., Daemon],
        open_peer_bus: Callable[[], can.BusABC]) -> None:
    # Pass 1 without GNSS (it comes 20 m before the headland), the rest of the field with it.
    d = start_daemon()
    claimed(d)
    no_gnss = dataclasses.replace(DEFAULT_NAVIGATION, gnss=False)
    sim = Simulator(open_peer_bus(), time_scale=TIME_SCALE, navigation=no_gnss)
    sim.claim_addresses()
    sim.stand(1.0)
    phases = FIELD.phases
    sim.drive([Straight(80.0, all_on(8))])
    held = latest(recorder, j1939.PGN_FG_MAP_INTEGRITY, since=time.time() - 1.2)
    hints = latest(recorder, j1939.PGN_FG_SECTION_HINTS, since=time.time() - 0.4)
    status = latest(recorder, j1939.PGN_FG_PROCESSED_AREA_STATUS, since=time.time() - 0.4)
    assert held["MapAnchor"] == 1  # not anchored: held, said so
    assert held["HeldArea"] > 600
    assert status["ProcessedArea"] == 0  # nothing drawn in a frame not anchored
    assert all(hints[f"SectionHint_{i}"] == 2 for i in range(1, 9))  # never "processed ahead"
    assert any(NOT_ANCHORED_SPN in spns for spns in dm1_spns(recorder, since=time.time() - 2.0))
    sim.navigation = DEFAULT_NAVIGATION
    sim.drive([Straight(20.0, all_on(8))])
    for phase in phases[1:]:
        sim.drive(phase.segments)
    sim.set_sections(ALL_OFF)
    s = settle(sim, recorder)
    report("first fix late", s, recorder)
    assert s["ProcessedArea"] == pytest.approx(TRUTH.processed_m2, rel=0.01)
    assert s["OverlapArea"] == pytest.approx(TRUTH.overlap_m2, abs=0.01 * TRUTH.processed_m2)
    mi = latest(recorder, j1939.PGN_FG_MAP_INTEGRITY)
    assert mi["MapAnchor"] == 0
    assert mi["HeldArea"] == 0
    assert mi["DroppedArea"] == 0


@pytest.mark.parametrize(("method", "sigma_m"), [(n2k.GnssMethod.RTK_FIXED, 0.02),
                                             (n2k.GnssMethod.DGNSS_FIX, 0.7)])
def test_a_slipping_wheel_is_estimated_not_taken_as_noise(
        recorder: Recorder, start_daemon: Callable[..., Daemon],
        open_peer_bus: Callable[[], can.BusABC], method: n2k.GnssMethod, sigma_m: float) -> None:
    d = start_daemon()
    claimed(d)
    nav = dataclasses.replace(DEFAULT_NAVIGATION, method=method, gnss_sigma_m=sigma_m, seed=3)
    sim = Simulator(open_peer_bus(), time_scale=TIME_SCALE, navigation=nav, wheel_slip=0.05)
    s, mi = drive_field(sim, recorder)
    report(f"5 % slip, {method.name} {sigma_m} m", s, recorder, mi)
    it = latest(recorder, j1939.PGN_FG_INPUT_TRUST)
    fixes = sum(1 for _ in recorder.select(n2k.PGN_POSITION_RAPID, 0x1C))
    assert it["SpeedScale"] == pytest.approx(100.0 * (1.0 / 1.05 - 1.0), abs=1.0)
    assert mi["AnchorResets"] == 0
    assert mi["GnssGated"] <= 0.01 * fixes  # good fixes are not rejected
    assert s["ProcessedArea"] == pytest.approx(TRUTH.processed_m2, rel=0.01)
    assert s["OverlapArea"] == pytest.approx(TRUTH.overlap_m2, abs=0.01 * TRUTH.processed_m2)
