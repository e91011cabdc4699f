"""The simulated downward LiDAR: geometry, noise, classes, frames on a bus, timing, CLI."""

from __future__ import annotations

import argparse
import itertools
import math
import re
import statistics
import threading
import time
import uuid
from collections.abc import Callable

import can
import pytest

from conftest import FakeClock, RecordingBus, drain
from fieldgrid.cli import build_parser, main
from fieldgrid.commands.sensors import sensor_bus_config
from fieldgrid.protocol import sensor_frames as sf
from fieldgrid.sim.geometry import Arc, Pose, Straight, all_on
from fieldgrid.sim.lidar import (
    LidarMount,
    LidarNoise,
    LidarSimulator,
    Scan,
    ScanGeometry,
    beam_direction,
    vehicle_to_map,
)
from fieldgrid.sim.tractor import PoseStamp, Simulator
from fieldgrid.sim.world import CLASS_CROP, CLASS_GROUND, CLASS_OBSTACLE, FieldWorld, HarvestWorld

PHI = math.radians(30.0)
GEO = ScanGeometry()


def _flat(noise: LidarNoise | None = None, **kwargs: object) -> LidarSimulator:
    return LidarSimulator(None, FieldWorld.flat(), noise=noise or LidarNoise.none(), **kwargs)  # type: ignore[arg-type]


def test_default_geometry_numbers() -> None:
    assert (GEO.beam_count, GEO.frames_per_scan) == (541, 29)
    assert GEO.angle(0) == pytest.approx(-math.pi / 4)
    assert GEO.angle(540) == pytest.approx(math.pi / 4)
    mount = LidarMount()
    assert (mount.x, mount.y, mount.z, mount.roll, mount.pitch) == (1.5, 0.0, 2.0, 0.0, PHI)
    # Eq. 3: positive pitch tilts down, positive gamma turns left, roll about x
    d = beam_direction(PHI, 0.0, 0.0)
    assert d == pytest.approx((math.cos(PHI), 0.0, -math.sin(PHI)))
    assert beam_direction(0.0, 0.3, 0.0)[1] > 0
    g, xi = 0.2, 0.1
    expected = (
        math.cos(PHI) * math.cos(g),
        math.cos(xi) * math.sin(g) + math.cos(g) * math.sin(PHI) * math.sin(xi),
        math.sin(xi) * math.sin(g) - math.cos(g) * math.sin(PHI) * math.cos(xi),
    )
    assert beam_direction(PHI, g, xi) == pytest.approx(expected)
    # heading north: forward is north, left is west
    assert vehicle_to_map(Pose(0, 0, 0), 1.0, 0.0) == pytest.approx((0.0, 1.0))
    assert vehicle_to_map(Pose(0, 0, 0), 0.0, 1.0) == pytest.approx((-1.0, 0.0))
    assert vehicle_to_map(Pose(0, 0, math.pi / 2), 1.0, 0.0) == pytest.approx((1.0, 0.0))


def test_flat_ground_ranges_are_analytic() -> None:
    scan = _flat().scan(Pose(3.0, 7.0, 0.0))
    for k, beam in enumerate(scan.beams):
        expected = 2.0 / (math.sin(PHI) * math.cos(GEO.angle(k)))
        assert beam.range_mm == round(expected * 1000)
        assert beam.cls == CLASS_GROUND
    centre = scan.hits[270]
    assert centre is not None
    assert (centre.x, centre.y) == pytest.approx((3.0, 7.0 + 1.5 + 2.0 / math.tan(PHI)))
    right, left = scan.hits[0], scan.hits[540]
    assert right is not None
    assert left is not None
    assert right.x == pytest.approx(3.0 + 4.0)
    assert left.x == pytest.approx(3.0 - 4.0)


def test_flat_ground_range_noise() -> None:
    sim = _flat(LidarNoise.none().__class__(sigma_s=0.02, sigma_phi=0, sigma_gamma=0,
                                           sigma_xi=0, sigma_x=0, sigma_y=0, sigma_z=0),
                seed=3)  # fmt: skip
    errors = []
    for _ in range(4):
        scan = sim.scan(Pose(0.0, 0.0, 0.0))
        for k, beam in enumerate(scan.beams):
            expected = 2.0 / (math.sin(PHI) * math.cos(GEO.angle(k)))
            errors.append(beam.range_mm / 1000 - expected)
    assert abs(statistics.fmean(errors)) < 0.002
    assert statistics.stdev(errors) == pytest.approx(0.02, rel=0.08)
    assert max(abs(e) for e in errors) < 5 * 0.02


def test_mount_jitter_scatters_points_within_reason() -> None:
    centre_only = ScanGeometry(beam_count=1, start_angle=0.0)
    sim = _flat(LidarNoise(sigma_s=0.0), seed=1, geometry=centre_only)
    ys = []
    for _ in range(2000):
        hit = sim.scan(Pose(0.0, 0.0, 0.0)).hits[0]
        assert hit is not None
        ys.append(hit.y)
    # ground point ahead = T_x + z / tan(phi): d/dphi = -z / sin^2(phi) = -8 m/rad,
    # d/dz = 1 / tan(phi), d/dx = 1; second-order bias of the pitch term 0.0055 m
    expected_sd = math.sqrt((8 * 0.02) ** 2 + (0.01 / math.tan(PHI)) ** 2 + 0.01**2)
    assert statistics.fmean(ys) == pytest.approx(1.5 + 2.0 / math.tan(PHI) + 0.0055, abs=0.015)
    assert statistics.stdev(ys) == pytest.approx(expected_sd, rel=0.08)


def test_seeded_reproducible() -> None:
    a = LidarSimulator(None, seed=5).scan(Pose(0.0, 20.0, 0.0))
    b = LidarSimulator(None, seed=5).scan(Pose(0.0, 20.0, 0.0))
    c = LidarSimulator(None, seed=6).scan(Pose(0.0, 20.0, 0.0))
    assert a.beams == b.beams
    assert a.beams != c.beams


def test_crop_rows_and_obstacle() -> None:
    sim = LidarSimulator(None, noise=LidarNoise.none())
    crop = sim.scan(Pose(0.0, 20.0, 0.0))
    classes = {b.cls for b in crop.beams}
    assert classes == {CLASS_GROUND, CLASS_CROP}
    for beam, hit in zip(crop.beams, crop.hits, strict=True):
        assert hit is not None
        if beam.cls == CLASS_CROP:  # row top or side
            assert 0.0 <= hit.z <= 0.5 + 1e-9
        else:
            assert hit.z == pytest.approx(0.0)
    # the beams reach z = 1.2 m 1.386 m ahead of the scanner: y = 47.6 + 1.5 + 1.386 = 50.49
    # lies on the top of the obstacle (x 1..2, y 50..51)
    flat = _flat().scan(Pose(0.0, 47.6, 0.0))
    seen = sim.scan(Pose(0.0, 47.6, 0.0))
    on_obstacle = [k for k, b in enumerate(seen.beams) if b.cls == CLASS_OBSTACLE]
    assert 60 < len(on_obstacle) < 150
    for k in on_obstacle:
        hit = seen.hits[k]
        assert hit is not None
        assert 1.0 - 1e-9 <= hit.x <= 2.0 + 1e-9
        assert seen.beams[k].range_mm < flat.beams[k].range_mm - 500
    headland = sim.scan(Pose(0.0, -3.0, 0.0))  # scan line at y = 1.96: bare headland
    assert {b.cls for b in headland.beams} == {CLASS_GROUND}


def test_harvest_edge_scan() -> None:
    # heading north along x = 0 on the stubble, crop edge 1 m east: the right (east) beams see
    # the crop top (0.8 m) beyond x = 1, then the crop's west face, the rest the stubble (0.12 m)
    sim = LidarSimulator(None, HarvestWorld(), noise=LidarNoise.none())
    scan = sim.scan(Pose(0.0, 20.0, 0.0))
    kinds = {"top": 0, "face": 0, "stubble": 0}
    for k, (beam, hit) in enumerate(zip(scan.beams, scan.hits, strict=True)):
        assert hit is not None
        east = -math.tan(GEO.angle(k)) / math.sin(PHI)  # east offset per metre of drop
        cos_g = math.cos(GEO.angle(k))
        if east * (2.0 - 0.8) >= 1.0:
            kind = "top"
            assert (beam.cls, hit.z) == pytest.approx((CLASS_CROP, 0.8))
            assert beam.range_mm == round(1.2 / (math.sin(PHI) * cos_g) * 1000)
        elif east * (2.0 - 0.12) >= 1.0:
            kind = "face"
            assert (beam.cls, hit.x) == pytest.approx((CLASS_CROP, 1.0))
            assert 0.12 <= hit.z <= 0.8
        else:
            kind = "stubble"
            assert (beam.cls, hit.z) == pytest.approx((CLASS_GROUND, 0.12))
            assert beam.range_mm == round(1.88 / (math.sin(PHI) * cos_g) * 1000)
        kinds[kind] += 1
    assert kinds == {"top": 135, "face": 46, "stubble": 360}  # 22.4, 7.7, 59.9 deg
    marched = LidarSimulator(None, HarvestWorld(), noise=LidarNoise.none(), method="march")
    diffs = [
        abs(a.range_mm - b.range_mm)
        for a, b in zip(scan.beams, marched.scan(Pose(0.0, 20.0, 0.0)).beams, strict=True)
    ]
    assert max(diffs) <= 1


def test_march_method_agrees() -> None:
    exact = LidarSimulator(None, noise=LidarNoise.none()).scan(Pose(0.3, 45.5, 0.05))
    marched = LidarSimulator(None, noise=LidarNoise.none(), method="march").scan(
        Pose(0.3, 45.5, 0.05)
    )
    diffs = [abs(a.range_mm - b.range_mm) for a, b in zip(exact.beams, marched.beams, strict=True)]
    assert sorted(diffs)[-5] <= 1  # all but a few corner cuts within a millimetre
    assert sum(a.cls != b.cls for a, b in zip(exact.beams, marched.beams, strict=True)) <= 5


def test_classes_off_misclassification_errors_and_no_return() -> None:
    off = LidarSimulator(None, send_classes=False).scan(Pose(0.0, 20.0, 0.0))
    assert {b.cls for b in off.beams} == {0}
    wrong = LidarSimulator(None, noise=LidarNoise(misclassification=0.2), seed=2)
    bad = total = 0
    for i in range(5):
        scan = wrong.scan(Pose(0.0, 20.0 + i, 0.0))
        for a, b in zip(scan.hits, scan.beams, strict=True):
            assert a is not None
            bad += a.cls != b.cls
            total += 1
    assert bad / total == pytest.approx(0.2, abs=0.03)
    errors = LidarSimulator(None, noise=LidarNoise(error_rate=0.1), seed=4).scan(Pose())
    share = sum(b.range_mm == sf.RANGE_ERROR for b in errors.beams) / 541
    assert share == pytest.approx(0.1, abs=0.04)
    short = LidarSimulator(
        None, geometry=ScanGeometry(max_range_m=4.5), noise=LidarNoise.none()
    ).scan(Pose(0.0, -3.0, 0.0))
    assert short.beams[270].range_mm == 4000
    assert short.beams[0] == sf.Beam(sf.RANGE_NO_RETURN, 0)
    level = LidarSimulator(None, mount=LidarMount(pitch=0.0), noise=LidarNoise.none())
    assert {b.range_mm for b in level.scan(Pose()).beams} == {sf.RANGE_NO_RETURN}


def test_schedule_with_fake_clock(clock: FakeClock) -> None:
    bus = RecordingBus(clock)
    sim = LidarSimulator(bus, time_scale=4.0, clock=clock.now, sleep=clock.sleep)
    poses: list[float] = []

    def source(t: float) -> Pose | None:
        poses.append(t)
        clock.now_s += 0.002  # the ray casting that follows costs time
        return None if len(poses) == 1 else Pose(0.0, 20.0 + t, 0.0)

    sim.run(source, scans=11)
    assert (sim.scans_sent, sim.skipped, sim.frames_sent) == (10, 1, 290)
    assert len(bus.sent) == 290
    starts = [t for i, (t, _) in enumerate(bus.sent) if i % 29 == 0]
    gaps = [b - a for a, b in itertools.pairwise(starts)]
    assert gaps == pytest.approx([0.01] * 9)  # 25 Hz x time scale 4
    # each scan is cast with the pose at the instant its frames go out (the receiver's stamp)
    assert poses[1:] == pytest.approx(starts)
    frames = [sf.decode_frame(m) for _, m in bus.sent]
    assert [f.seq for f in frames[::29]] == list(range(10))
    assert all(m.arbitration_id == 0x18FF2030 for _, m in bus.sent)
    assert sim.last_scan is not None
    assert sim.last_scan.pose.y == pytest.approx(20.0 + poses[-1])


def test_a_scan_too_late_for_its_slot_is_dropped_without_a_sequence_gap(
    clock: FakeClock,
) -> None:
    class SlowThirdScan(LidarSimulator):
        def scan(self, pose: Pose, time_s: float = 0.0) -> Scan:
            result = super().scan(pose, time_s)
            if self.stream.slots == 3:
                clock.now_s += 0.009  # cast in 9 ms: ready 4 ms after its 10 ms slot
            return result

    bus = RecordingBus(clock)
    sim = SlowThirdScan(bus, time_scale=4.0, clock=clock.now, sleep=clock.sleep)
    sim.run(lambda t: Pose(0.0, 20.0 + t, 0.0), scans=6)
    assert (sim.scans_sent, sim.dropped_late, sim.late) == (5, 1, 0)
    frames = [sf.decode_frame(m) for _, m in bus.sent]
    assert [f.seq for f in frames[::29]] == [0, 1, 2, 3, 4]
    starts = [t for i, (t, _) in enumerate(bus.sent) if i % 29 == 0]
    gaps = [b - a for a, b in itertools.pairwise(starts)]
    assert gaps == pytest.approx([0.01, 0.02, 0.01, 0.01])  # the third slot stayed empty


def test_frames_on_a_virtual_bus_at_rate(virtual_bus: Callable[..., can.BusABC]) -> None:
    tx, rx = virtual_bus(), virtual_bus()
    sim = LidarSimulator(tx, time_scale=2.0)  # 50 scans/s wall
    sim.start(lambda _t: Pose(0.0, 47.6, 0.0))
    with pytest.raises(RuntimeError):
        sim.start(lambda _t: Pose())
    time.sleep(0.6)
    sim.stop()
    msgs = drain(rx)
    scans = list(sf.assemble(msgs, 541))
    assert len(msgs) == 29 * sim.scans_sent
    # On a loaded host a scan not ready a quarter period after its slot is dropped (counted,
    # its sequence number not taken) and a slot a period late restarts the schedule later: the
    # scans sent are whole and numbered without gaps, and most follow each other by a period
    # (the median gap: a few dropped or late slots do not move it).
    assert 20 <= sim.scans_sent + sim.dropped_late + sim.late <= 32
    assert sim.scans_sent >= 10
    assert all(s.complete for s in scans)
    assert [s.seq for s in scans] == list(range(len(scans)))
    first = [m.timestamp for m in msgs[::29]]
    gap = statistics.median(b - a for a, b in itertools.pairwise(first))
    assert 1.0 / gap == pytest.approx(50.0, rel=0.15)
    assert any(b is not None and b.cls == CLASS_OBSTACLE for b in scans[0].beams)


def test_pose_stamp_extrapolation() -> None:
    start = Pose(1.0, 2.0, 0.3)
    straight = PoseStamp(10.0, start, 4.0, 0.0)
    assert straight.extrapolate(10.0, 2.0) == start
    moved = straight.extrapolate(10.025, 2.0)  # 0.05 scenario s
    want = Straight(0.2).pose_at(start, 0.2)
    assert (moved.x, moved.y, moved.heading) == pytest.approx((want.x, want.y, want.heading))
    assert straight.extrapolate(99.0, 2.0) == straight.extrapolate(10.05, 2.0)  # one tick max
    arc = Arc(5.0, math.pi, "right")
    turning = PoseStamp(0.0, start, 4.0, 4.0 / 5.0)
    got, want = turning.extrapolate(0.08, 1.0), arc.pose_at(start, 0.32)
    assert (got.x, got.y, got.heading) == pytest.approx((want.x, want.y, want.heading))
    left = PoseStamp(0.0, start, 4.0, -4.0 / 5.0).extrapolate(0.08, 1.0)
    want = Arc(5.0, math.pi, "left").pose_at(start, 0.32)
    assert (left.x, left.y, left.heading) == pytest.approx((want.x, want.y, want.heading))
    assert PoseStamp(0.0, start, 0.0, 0.0).extrapolate(5.0, 1.0) == start


def test_lidar_follows_the_simulator(virtual_bus: Callable[..., can.BusABC]) -> None:
    isobus = virtual_bus()
    sensor_tx, sensor_rx = virtual_bus(), virtual_bus()
    # Real threads and wall time: time scale 1 leaves each 40 ms scan ample margin on a loaded
    # CI machine (a scan costs ~7 ms of Python here).
    sim = Simulator(isobus, time_scale=1.0, answer_requests=False)
    assert sim.pose_at_time(time.monotonic()) is None
    lidar = LidarSimulator(sensor_tx, time_scale=1.0, noise=LidarNoise.none())
    ys: list[float] = []

    def source(t: float) -> Pose | None:
        pose = sim.pose_at_time(t)
        if pose is not None:
            ys.append(pose.y)
        return pose

    lidar.start(source)
    def drive() -> None:
        sim.stand(0.2)
        sim.drive([Straight(6.0, all_on(8))], 4.0)

    driver = threading.Thread(target=drive)
    driver.start()
    driver.join(5.0)
    lidar.stop()
    assert sim.pose.y == pytest.approx(6.0)
    assert ys
    assert ys == sorted(ys)
    assert ys[-1] == pytest.approx(6.0, abs=0.41)
    steps = [b - a for a, b in itertools.pairwise(ys) if b > a]
    # 4 m/s / 25 Hz = 0.16 m a scan. The typical step says the scans follow the simulator's
    # pose; the largest only bounds a stall of the scan thread (a busy 2-core CI machine
    # stalled it by 0.4 m once), which is the scheduler's, not the simulator's.
    assert statistics.median(steps) == pytest.approx(0.16, rel=0.25)
    assert max(steps) < 1.0
    scan_frames = [m for m in drain(sensor_rx) if sf.is_scan_frame(m)]  # one virtual channel
    assert len(scan_frames) == 29 * lidar.scans_sent


def test_sensor_bus_config_defaults() -> None:
    parser = build_parser()
    args = parser.parse_args(["sim", "-i", "udp_multicast", "--lidar"])
    assert args.lidar
    assert sensor_bus_config(args) == {
        "interface": "udp_multicast",
        "channel": "239.74.163.3",
        "fd": True,
    }
    args = parser.parse_args(
        ["sim", "-i", "virtual", "--sensor-interface", "virtual", "--sensor-channel", "s1"]
    )
    assert not args.lidar
    assert sensor_bus_config(args) == {"interface": "virtual", "channel": "s1", "fd": True}
    assert sensor_bus_config(argparse.Namespace(
        interface="virtual", sensor_interface=None, sensor_channel=None
    ))["channel"] == "sensor"  # fmt: skip


def test_sim_command_with_lidar(capsys: pytest.CaptureFixture[str]) -> None:
    channel = f"fg-{uuid.uuid4().hex}"
    listener = can.Bus(interface="virtual", channel=channel + "-sensor")
    try:
        code = main(
            ["sim", "-i", "virtual", "-c", channel, "--scenario", "straight", "--length", "4",
             "--time-scale", "4", "--lead-in", "0.1", "--lead-out", "0.1", "--lidar",
             "--sensor-channel", channel + "-sensor", "--lidar-no-noise"]
        )  # fmt: skip
        msgs = drain(listener)
    finally:
        listener.shutdown()
    err = capsys.readouterr().err
    assert code == 0
    assert "lidar: 541 beams at 25 Hz" in err
    # How many scans go out depends on the host's load: a scan not ready a quarter period
    # after its slot is dropped, by design (on an overloaded host even every one). What the
    # sim counts as sent must all arrive, complete and in sequence.
    summary = re.search(r"lidar: (\d+) scans, (\d+) frames, \d+ late, (\d+) dropped, "
                        r"0 send errors", err)
    assert summary is not None, err
    sent, frames, dropped = int(summary[1]), int(summary[2]), int(summary[3])
    assert sent + dropped >= 1  # the LiDAR ran its schedule
    scans = list(sf.assemble(msgs, 541))
    assert len(scans) == sent
    assert all(s.complete for s in scans)
    assert [s.seq for s in scans] == [k % 256 for k in range(sent)]
    assert sum(s.frames for s in scans) == frames == sum(sf.is_scan_frame(m) for m in msgs)
