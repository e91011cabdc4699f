"""The global processed-area map survives restarts and power cuts, and a bad file never stops
the ECU: the real daemon, its state directory, and the simulator on the bus."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import can
import pytest
from test_foundation import ECU, TIME_SCALE, claimed, decoded, latest_status, settle

from conftest import Daemon, Recorder
from fieldgrid.protocol import j1939
from fieldgrid.sim.geometry import Pose, Straight, all_on
from fieldgrid.sim.tractor import Simulator


def first_status(rec: Recorder, d: Daemon) -> dict[str, float]:
    return decoded(rec.wait_for(j1939.PGN_FG_PROCESSED_AREA_STATUS, ECU, since=d.started_at,
                                timeout=3))


def test_processed_area_survives_a_restart(
        recorder: Recorder, start_daemon: Callable[..., Daemon],
        open_peer_bus: Callable[[], can.BusABC], tmp_path: Path) -> None:
    state = tmp_path / "field-state"
    d = start_daemon(state_dir=state)
    claimed(d)
    sim = Simulator(open_peer_bus(), time_scale=TIME_SCALE)
    sim.claim_addresses()
    sim.stand(1.0)
    sim.drive([Straight(50.0, all_on(8))])
    before = settle(sim, recorder)["ProcessedArea"]
    assert before == pytest.approx(600, rel=0.02)
    assert d.stop() == 0
    again = start_daemon(state_dir=state)
    again.wait_for_line(r"snapshot loaded")
    claimed(again)
    assert first_status(recorder, again)["ProcessedArea"] == before


def test_restart_elsewhere_maps_in_the_stored_map_frame(
        recorder: Recorder, start_daemon: Callable[..., Daemon],
        open_peer_bus: Callable[[], can.BusABC], tmp_path: Path) -> None:
    """The map's datum (the first GNSS fix's origin) is stored with it: a restart 25 m further
    on, whose first fix is elsewhere, still lands its passes on the stored cells."""
    state = tmp_path / "field-state"
    d = start_daemon(state_dir=state)
    claimed(d)
    sim = Simulator(open_peer_bus(), time_scale=TIME_SCALE)
    sim.claim_addresses()
    sim.stand(1.0)
    sim.drive([Straight(50.0, all_on(8))])  # y 0 .. 50
    assert settle(sim, recorder)["ProcessedArea"] == pytest.approx(600, rel=0.02)
    assert d.stop() == 0
    again = start_daemon(state_dir=state)
    again.wait_for_line(r"map datum .* \(restored\)")
    claimed(again)
    sim.pose = Pose(0.0, 25.0, 0.0)  # the machine starts the second run half-way up
    sim.stand(1.0)
    sim.drive([Straight(50.0, all_on(8))])  # y 25 .. 75: 25 m over the stored pass
    s = settle(sim, recorder)
    assert s["ProcessedArea"] == pytest.approx(900, rel=0.02)
    assert s["OverlapArea"] == pytest.approx(300, rel=0.05)
    assert again.stop() == 0
    # A configured origin elsewhere would put new passes in another frame: refused, nothing lost.
    other = start_daemon("[pose]\norigin_latitude_deg = 48.0\norigin_longitude_deg = 11.0\n",
                         state_dir=state)
    other.wait_for_line(r"pose.origin_\* = 48.000000000, 11.000000000, .* differs from the datum")
    assert other.proc.wait(timeout=10) == 2
    other.killed = True  # exited by itself


def test_power_cut_loses_at_most_one_second_of_coverage(
        recorder: Recorder, start_daemon: Callable[..., Daemon],
        open_peer_bus: Callable[[], can.BusABC], tmp_path: Path) -> None:
    state = tmp_path / "field-state"
    d = start_daemon(state_dir=state)
    claimed(d)
    sim = Simulator(open_peer_bus(), time_scale=1.0, sync_switches=False)  # real 4 m/s
    sim.claim_addresses()
    sim.stand(1.0)  # fieldgridd learns its sources first (8 frames)
    sim.drive([Straight(20.0, all_on(8))])  # 5 s
    d.kill()  # mid-field: the tractor is still moving in the truth below
    truth_m2 = 12.0 * sim.distance_m
    again = start_daemon(state_dir=state)
    claimed(again)
    restored = first_status(recorder, again)["ProcessedArea"]
    assert restored <= truth_m2 + 12.0  # never more than was driven (+ one cell row of edges)
    assert restored >= truth_m2 - 12.0 * 4.0 * 1.0  # at most 1 s of driving at 4 m/s lost


def test_corrupt_map_file_is_set_aside_and_the_ecu_starts_empty(
        recorder: Recorder, start_daemon: Callable[..., Daemon], tmp_path: Path) -> None:
    state = tmp_path / "field-state"
    state.mkdir()
    (state / "coverage.snap").write_bytes(b"FGCS" + bytes(range(256)) * 40)
    d = start_daemon(state_dir=state)
    d.wait_for_line(r"snapshot REJECTED \(set aside\)")
    claimed(d)
    assert first_status(recorder, d)["ProcessedArea"] == 0
    diag = decoded(recorder.wait_for(j1939.PGN_FG_DIAGNOSTICS, ECU, since=time.time(), timeout=2))
    assert diag["StorageFault"] == 1
    assert list(state.glob("coverage.snap.rejected-*")), list(state.iterdir())
    latest_status(recorder, since=time.time())  # still publishing
