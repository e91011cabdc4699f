"""The simulated ultrasonic cones: geometry, noise, frames, timing, CLI."""

from __future__ import annotations

import itertools
import math
import random
import statistics
import uuid

import can
import pytest

from conftest import FakeClock, RecordingBus, drain
from fieldgrid.cli import build_parser, main
from fieldgrid.protocol import camera_frames as cf
from fieldgrid.sim.camera_world import CameraScene, Cylinder
from fieldgrid.sim.geometry import Pose
from fieldgrid.sim.ultrasonic import (
    DEFAULT_MOUNTS,
    UltrasonicMount,
    UltrasonicSimulator,
    cone_distance,
)

HALF = math.radians(20.0)
FORWARD = UltrasonicMount(2.0, 0.0, 0.0)


def _sim(*people: tuple[float, float], **kwargs: object) -> UltrasonicSimulator:
    kwargs.setdefault("mounts", (FORWARD,))
    return UltrasonicSimulator(None, CameraScene.with_people(*people), **kwargs)  # type: ignore[arg-type]


def test_cone_distance_cases() -> None:
    person = Cylinder(0.0, 3.0)
    north = math.pi / 2
    assert cone_distance(0.0, 0.0, north, HALF, person) == pytest.approx(2.75)  # on the axis
    assert cone_distance(0.0, 0.0, 0.0, HALF, person) is None  # looking east
    assert cone_distance(0.0, 2.9, north, HALF, person) == 0.0  # inside
    # beside the cone: the edge ray meets the circle first
    beside = Cylinder(1.3, 3.0)
    edge = north - HALF
    got = cone_distance(0.0, 0.0, north, HALF, beside)
    ex, ey = math.cos(edge), math.sin(edge)
    b = 1.3 * ex + 3.0 * ey
    perp2 = 1.3**2 + 3.0**2 - b * b
    assert got == pytest.approx(b - math.sqrt(0.25**2 - perp2))


def test_cone_distance_matches_a_sampled_disc() -> None:
    rng = random.Random(5)
    checked = 0
    for _ in range(300):
        cyl = Cylinder(rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(0.1, 0.6))
        axis, half = rng.uniform(-math.pi, math.pi), math.radians(rng.uniform(5, 60))
        if cyl.distance_2d(0.0, 0.0) == 0.0:  # the sensor inside
            assert cone_distance(0.0, 0.0, axis, half, cyl) == 0.0
            continue
        best = math.inf
        for k in range(80):  # points of the disc: rings x angles
            r = cyl.radius * k / 79
            for j in range(120 if k else 1):
                a = 2 * math.pi * j / 120
                x, y = cyl.x + r * math.cos(a), cyl.y + r * math.sin(a)
                bearing = (math.atan2(y, x) - axis + math.pi) % math.tau - math.pi
                if abs(bearing) <= half:
                    best = min(best, math.hypot(x, y))
        got = cone_distance(0.0, 0.0, axis, half, cyl)
        if best == math.inf:
            assert got is None or got == pytest.approx(cyl.distance_2d(0, 0), abs=0.02)
        else:
            assert got is not None
            assert got <= best + 1e-9
            assert got == pytest.approx(best, abs=0.02)
            checked += 1
    assert checked > 50


def test_echo_range_is_the_distance_to_the_surface_within_noise() -> None:
    sim = _sim((0.3, 4.5), seed=4)  # vehicle at the origin facing north: sensor at (0, 2)
    pose = Pose(0.0, 0.0, 0.0)
    truth = math.hypot(0.3, 2.5) - 0.25
    ranges = []
    for _ in range(500):
        (reading,) = sim.read(pose).readings
        assert reading.true_range_m == pytest.approx(truth)
        assert reading.range_m is not None
        ranges.append(reading.range_m)
    sigma = 0.02 + 0.01 * truth
    assert statistics.fmean(ranges) == pytest.approx(truth, abs=3 * sigma / math.sqrt(500))
    assert statistics.stdev(ranges) == pytest.approx(sigma, rel=0.1)
    exact = _sim((0.3, 4.5), noise=False).read(pose).readings[0]
    assert exact.range_m == pytest.approx(truth)
    assert exact.frame.range_mm == round(truth * 1000)
    assert exact.frame.status == cf.UltrasonicStatus.ECHO


def test_no_echo_outside_the_cone_or_beyond_range() -> None:
    pose = Pose(0.0, 0.0, 0.0)
    for where in ((2.0, 3.0), (0.0, -3.0), (0.0, 6.3)):  # beside, behind, beyond 4 m
        (reading,) = _sim(where).read(pose).readings
        assert reading.true_range_m is None
        assert reading.range_m is None
        assert reading.frame.status == cf.UltrasonicStatus.NO_ECHO
        assert reading.frame.range_mm is None
    (reading,) = _sim().read(pose).readings  # nothing at all
    assert reading.range_m is None
    # the nearest of two
    (reading,) = _sim((0.0, 5.0), (0.1, 3.5), noise=False).read(pose).readings
    assert reading.target == Cylinder(0.1, 3.5)


def test_mounts_follow_the_pose() -> None:
    left = UltrasonicMount(2.0, 1.0, math.pi / 2)
    sim = UltrasonicSimulator(None, CameraScene.with_people((13.0, 22.0)), (left,), noise=False)
    # facing east at (10, 20): the sensor is at (12, 21), looking north
    (reading,) = sim.read(Pose(10.0, 20.0, math.pi / 2)).readings
    assert reading.range_m is None  # 45 deg off the axis: outside the 20 deg cone
    sim_wide = UltrasonicSimulator(
        None, CameraScene.with_people((13.0, 22.0)),
        (UltrasonicMount(2.0, 1.0, math.pi / 2, half_angle=math.radians(50.0)),), noise=False,
    )  # fmt: skip
    (reading,) = sim_wide.read(Pose(10.0, 20.0, math.pi / 2)).readings
    assert reading.range_m == pytest.approx(math.hypot(1.0, 1.0) - 0.25)
    # and a person straight north of the sensor, 3 m away
    north = UltrasonicSimulator(None, CameraScene.with_people((12.0, 24.0)), (left,), noise=False)
    assert north.read(Pose(10.0, 20.0, math.pi / 2)).readings[0].range_m == pytest.approx(2.75)


def test_headland_edge_scene_puts_posts_and_bales_at_1_to_4_m() -> None:
    # Heading north along x = 0, the default sideways sensors at x = -1 (left) and +1 (right).
    sim = UltrasonicSimulator(None, CameraScene.headland_edge(), noise=False)
    left = [sim.read(Pose(0.0, y - 2.0, 0.0)).readings[2].range_m for y in (8.0, 14.0, 20.0, 26.0)]
    assert left == pytest.approx([1.0, 2.0, 3.0, 3.8])
    bales = [c for c in sim.scene.cylinders if c.radius == 0.6]
    assert len(bales) == 8
    assert bales[1].y - bales[0].y == pytest.approx(2.0)
    for y in (10.0, 17.0, 24.0):  # abeam a bale or a gap: the nearest face is 2 m to 2.2 m off
        r = sim.read(Pose(0.0, y - 2.0, 0.0)).readings[3].range_m
        assert r is not None
        assert 2.0 - 1e-9 <= r <= 2.2


def test_miss_probability_and_validation() -> None:
    sim = _sim((0.0, 4.0), miss_probability=0.3, seed=1)
    misses = sum(sim.read(Pose()).readings[0].range_m is None for _ in range(1000))
    assert 250 < misses < 350
    with pytest.raises(ValueError, match="sensors"):
        UltrasonicSimulator(None, mounts=())
    with pytest.raises(ValueError, match="half_angle"):
        UltrasonicMount(half_angle=math.radians(85.0))


def test_schedule_and_frames_with_fake_clock(clock: FakeClock) -> None:
    bus = RecordingBus(clock)
    sim = UltrasonicSimulator(
        bus, CameraScene.with_people((0.0, 5.0)), time_scale=2.0, clock=clock.now,
        sleep=clock.sleep,
    )  # fmt: skip
    sim.run(lambda t: Pose(0.0, 0.0, 0.0), slots=6)
    assert (sim.slots_sent, sim.frames_sent, sim.readings_sent) == (6, 24, 24)
    assert (sim.echoes_sent, sim.no_echoes_sent) == (12, 12)  # the two forward sensors see it
    assert all(m.arbitration_id == 0x14FF2332 and len(m.data) == 8 for _, m in bus.sent)
    frames = [cf.decode_ultrasonic_frame(m) for _, m in bus.sent]
    assert [f.sensor for f in frames] == [0, 1, 2, 3] * 6
    assert [f.seq for f in frames[::4]] == list(range(6))
    starts = [t for t, _ in bus.sent[::4]]
    assert [b - a for a, b in itertools.pairwise(starts)] == pytest.approx([0.05] * 5)  # 10 Hz x 2
    receiver = cf.UltrasonicReceiver()
    readings = [receiver.feed(m) for _, m in bus.sent]
    front = [r for r in readings if r is not None and r.sensor == 0]
    assert all(r.valid for r in front)
    truth = math.hypot(0.5, 1.5) - 0.25  # sensor 0 at (-0.5, 3.5): 3.5 m ahead, 0.5 m left
    assert statistics.fmean(r.range_m for r in front) == pytest.approx(truth, abs=0.05)
    side = [r for r in readings if r is not None and r.sensor == 2]
    assert side
    assert not any(r.valid for r in side)


def test_default_mounts() -> None:
    assert len(DEFAULT_MOUNTS) == 4
    positions = [(m.x, m.y) for m in DEFAULT_MOUNTS]
    assert positions == [(3.5, 0.5), (3.5, -0.5), (2.0, 1.0), (2.0, -1.0)]
    assert all(m.half_angle == pytest.approx(HALF) and m.max_range_m == 4.0 for m in DEFAULT_MOUNTS)


def test_cli_options_and_sim_command(capsys: pytest.CaptureFixture[str]) -> None:
    parser = build_parser()
    args = parser.parse_args(["sim", "-i", "virtual", "--ultrasonic", "--ultrasonic-sensor",
                              "1,0.5,90", "--ultrasonic-sensor", "2,0,0,30,5"])  # fmt: skip
    assert args.ultrasonic_sensor == [
        UltrasonicMount(1.0, 0.5, math.pi / 2),
        UltrasonicMount(2.0, 0.0, 0.0, math.radians(30.0), 5.0),
    ]
    with pytest.raises(SystemExit):
        parser.parse_args(["sim", "-i", "virtual", "--ultrasonic-sensor", "1,2"])
    channel = f"fg-{uuid.uuid4().hex}"
    listener = can.Bus(interface="virtual", channel=channel + "-sensor")
    try:
        code = main(
            ["sim", "-i", "virtual", "-c", channel, "--scenario", "straight", "--length", "4",
             "--time-scale", "4", "--lead-in", "0.1", "--lead-out", "0.1", "--ultrasonic",
             "--sensor-channel", channel + "-sensor", "--person", "0.3,6.5"]
        )  # fmt: skip
        msgs = drain(listener)
    finally:
        listener.shutdown()
    err = capsys.readouterr().err
    assert code == 0
    assert "ultrasonic: 4 sensors at 10 Hz, 1 cylinders" in err
    assert "0 send errors" in err
    frames = [cf.decode_ultrasonic_frame(m) for m in msgs if cf.is_ultrasonic_frame(m)]
    assert len(frames) >= 16
    echoes = [f for f in frames if f.status == cf.UltrasonicStatus.ECHO]
    assert echoes
    assert all(f.sensor in (0, 1) for f in echoes)
