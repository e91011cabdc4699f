"""The simulated camera: camera model, label rendering, detections, frames, timing, CLI."""

from __future__ import annotations

import itertools
import math
import random
import time
import uuid
from collections.abc import Callable

import can
import pytest

from conftest import FakeClock, RecordingBus, drain
from fieldgrid.cli import build_parser, main
from fieldgrid.commands.sensors import camera_from_args, scene_from_args
from fieldgrid.protocol import camera_frames as cf
from fieldgrid.sim.camera import (
    CameraModel,
    CameraMount,
    CameraNoise,
    CameraSimulator,
    Intrinsics,
    LabelRenderer,
    base_to_map,
    map_to_base,
)
from fieldgrid.sim.camera_world import (
    LABEL_BACKGROUND,
    LABEL_CROP,
    LABEL_GROUND,
    LABEL_OBSTACLE,
    LABEL_PERSON,
    CameraScene,
    Cylinder,
    Tramlines,
)
from fieldgrid.sim.geometry import Pose

PITCH = 0.4363323129985824  # 25 deg, camera_model.h
SINGLE_PAIR = Tramlines(period_m=None)


def _exact(scene: CameraScene, **kwargs: object) -> CameraSimulator:
    return CameraSimulator(None, scene, noise=CameraNoise.none(), **kwargs)  # type: ignore[arg-type]


def _pixel(cam: CameraModel, pose: Pose, p: tuple[float, float, float]) -> tuple[int, int]:
    uv = cam.project_map(pose, p)
    assert uv is not None
    assert cam.in_image(*uv), (p, uv)
    return round(uv[0]), round(uv[1])


# ---------------------------------------------------------------------- camera model
def test_default_camera_matches_camera_model_h() -> None:
    cam = CameraModel()
    k = cam.intrinsics
    assert (k.fx, k.fy, k.cx, k.cy, k.width, k.height) == (138.6, 138.6, 79.5, 59.5, 160, 120)
    assert cam.position == (1.0, 0.0, 2.0)
    assert cam.mount.pitch == PITCH
    r = cam.r_base_optical
    col = [tuple(r[i][j] for i in range(3)) for j in range(3)]
    # optical x = right = -base y; y = down-ish; z along the axis, tilted down by the pitch
    assert col[0] == pytest.approx((0.0, -1.0, 0.0))
    assert col[1] == pytest.approx((-math.sin(PITCH), 0.0, -math.cos(PITCH)))
    assert col[2] == pytest.approx((math.cos(PITCH), 0.0, -math.sin(PITCH)))
    for a, b in itertools.product(range(3), repeat=2):  # orthonormal
        dot = sum(col[a][i] * col[b][i] for i in range(3))
        assert dot == pytest.approx(1.0 if a == b else 0.0, abs=1e-12)
    uv = cam.project((6.0, 0.0, 0.0))
    assert uv is not None
    assert uv[0] == pytest.approx(79.5)  # straight ahead: the central column
    left = cam.project((6.0, 1.0, 0.0))
    assert left is not None
    assert left[0] < 79.5
    assert cam.project((-3.0, 0.0, 0.0)) is None
    # the principal point's ray meets the ground 2 / tan(25 deg) ahead of the camera
    ground = cam.pixel_to_plane(79.5, 59.5)
    assert ground is not None
    assert ground == pytest.approx((1.0 + 2.0 / math.tan(PITCH), 0.0, 0.0))
    assert cam.pixel_to_plane(79.5, -100.0) is None  # above the horizon


@pytest.mark.parametrize(
    "cam",
    [
        CameraModel(),
        CameraModel(mount=CameraMount(0.5, 0.3, 2.5, 0.06, 0.35, -0.2)),
        CameraModel().scaled(80, 60),
    ],
    ids=["default", "roll-yaw", "80x60"],
)
def test_pixel_ground_pixel_round_trip(cam: CameraModel) -> None:
    pose = Pose(3.0, -7.0, 0.7)
    worst = 0.0
    checked = 0
    for v in range(cam.height // 3, cam.height):
        for u in range(0, cam.width, 3):
            for plane in (0.0, 0.5):
                p = cam.pixel_to_plane(u, v, plane)
                assert p is not None
                assert p[2] == plane
                uv = cam.project(p)
                assert uv is not None
                # the same through the map frame
                uv_map = cam.project_map(pose, base_to_map(pose, p))
                assert uv_map is not None
                worst = max(worst, math.dist(uv, (u, v)), math.dist(uv_map, (u, v)))
                checked += 1
    assert checked > 500
    assert worst < 1e-9


def test_scaled_camera_keeps_the_view() -> None:
    full, half = CameraModel(), CameraModel().scaled(80, 60)
    assert (half.intrinsics.cx, half.intrinsics.cy) == (39.5, 29.5)
    assert half.intrinsics.fx == pytest.approx(69.3)
    # pixel (u, v) of the half image covers full pixels 2u .. 2u + 1: same ray as 2u + 1/2
    for u, v in ((0, 0), (39.5, 29.5), (79, 59), (12, 40)):
        assert half.ray_base(u, v) == pytest.approx(full.ray_base(2 * u + 0.5, 2 * v + 0.5))


def test_map_frame_conventions() -> None:
    pose = Pose(10.0, 20.0, math.pi / 2)  # facing east: forward = +x (east), left = north
    assert base_to_map(pose, (2.0, 1.0, 0.5)) == pytest.approx((12.0, 21.0, 0.5))
    assert map_to_base(pose, (12.0, 21.0, 0.5)) == pytest.approx((2.0, 1.0, 0.5))


# ---------------------------------------------------------------------- scene
def test_scene_ground_classes() -> None:
    scene = CameraScene()
    assert scene.ground_class(0.0, 0.0) == LABEL_GROUND  # headland
    assert scene.ground_class(0.0, 50.0) == LABEL_CROP  # between the tracks
    for x in (-0.9, 0.9, -0.71, 1.09, 18.9, -17.1):
        assert scene.ground_class(x, 50.0) == LABEL_GROUND, x  # on a track
    for x in (-0.65, 1.15, 9.0, 18.0, 16.0):
        assert scene.ground_class(x, 50.0) == LABEL_CROP, x
    tram = scene.tramlines
    assert tram is not None
    assert tram.track_centres(-1.0, 19.0) == pytest.approx([-0.9, 0.9, 17.1, 18.9])
    assert tram.strip(0.9) == 1
    assert tram.strip(-0.9) == 0
    assert tram.strip(17.1) == 2
    assert tram.strip_bounds(2) == pytest.approx((16.9, 17.3))
    single = CameraScene(tramlines=SINGLE_PAIR)
    assert single.ground_class(18.9, 50.0) == LABEL_CROP
    with pytest.raises(ValueError, match="width < spacing"):
        Tramlines(width_m=2.0)
    with pytest.raises(ValueError, match="period"):
        Tramlines(period_m=2.0)


def test_canopy_entry_matches_a_fine_sampling() -> None:
    scene = CameraScene(crop_y0=5.0, crop_y1=40.0, crop_height_m=0.5)
    rng = random.Random(7)
    checked = 0
    for _ in range(400):
        xa, ya = rng.uniform(-3, 3), rng.uniform(0, 45)
        xb, yb = xa + rng.uniform(-4, 4), ya + rng.uniform(-6, 6)
        got = scene.canopy_entry(xa, ya, xb, yb)
        n = 4000
        want = next(
            (k / n for k in range(n + 1)
             if scene.ground_class(xa + k / n * (xb - xa), ya + k / n * (yb - ya)) == LABEL_CROP),
            None,
        )  # fmt: skip
        if want is None:
            assert got is None
        else:
            assert got is not None
            assert got == pytest.approx(want, abs=1.5 / n)
            checked += 1
    assert checked > 100


def test_cylinder_hit() -> None:
    person = Cylinder(0.0, 5.0)
    assert person.hit((0.0, 0.0, 1.0), (0.0, 1.0, 0.0), 20.0) == pytest.approx(4.75)
    assert person.hit((0.0, 0.0, 2.5), (0.0, 1.0, 0.0), 20.0) is None  # over the head
    down = (0.0, math.sqrt(0.5), -math.sqrt(0.5))
    assert person.hit((0.0, 3.0, 4.0), down, 20.0) == pytest.approx(2.2 * math.sqrt(2))  # top
    assert person.hit((0.0, 0.0, 1.0), (0.0, 1.0, 0.0), 4.0) is None  # beyond t_max
    assert person.hit((0.3, 0.0, 1.0), (0.0, 1.0, 0.0), 20.0) is None  # passes beside
    with pytest.raises(ValueError, match="invalid cylinder"):
        Cylinder(0.0, 0.0, radius=0.0)


# ---------------------------------------------------------------------- labels
def test_labels_at_known_pixels() -> None:
    pose = Pose(0.0, 20.0, 0.0)
    person = Cylinder(0.0, 27.0)
    sim = _exact(CameraScene(tramlines=SINGLE_PAIR, cylinders=(person,)))
    cam = sim.camera
    rows = sim.render(pose)
    assert len(rows) == 120
    assert all(len(r) == 160 for r in rows)
    # the person in the central column, from its foot to its head
    for z in (0.2, 0.9, 1.6):
        u, v = _pixel(cam, pose, (0.0, 27.0 - 0.25, z))
        assert u in (79, 80)
        assert rows[v][u] == LABEL_PERSON
    # tramline tracks where their centre lines project; crop between and beside them
    for y in (23.0, 25.0, 30.0, 35.0):  # (farther, the person hides them)
        for x in (-0.9, 0.9):
            u, v = _pixel(cam, pose, (x, y, 0.0))
            assert rows[v][u] == LABEL_GROUND, (x, y)
        for x in (-1.6, 1.6) if y > 24.0 else ():  # nearer, +-1.6 m is outside the view
            u, v = _pixel(cam, pose, (x, y, 0.0))
            assert rows[v][u] == LABEL_CROP, (x, y)
    for y in (23.0, 25.0):  # between the tracks, in front of the person
        u, v = _pixel(cam, pose, (0.3, y, 0.0))
        assert rows[v][u] == LABEL_CROP
    # behind the person: hidden
    u, v = _pixel(cam, pose, (0.0, 40.0, 0.0))
    assert rows[v][u] == LABEL_PERSON
    # the bottom rows see the ground near the vehicle
    assert rows[-1][80] in (LABEL_CROP, LABEL_GROUND)


def test_sky_above_the_horizon_and_beyond_range() -> None:
    cam = CameraModel(mount=CameraMount(pitch=math.radians(10.0)))
    sim = _exact(CameraScene(), camera=cam, max_range_m=30.0)
    rows = sim.render(Pose(0.0, 20.0, 0.0))
    horizon_v = cam.intrinsics.cy - cam.intrinsics.fy * math.tan(math.radians(10.0))  # 35.06
    for v in range(int(horizon_v) + 1):
        assert set(rows[v]) == {LABEL_BACKGROUND}, v
    # below the horizon but farther than 30 m: background too; nearer: crop / ground
    for v in range(int(horizon_v) + 1, cam.height):
        ground = cam.pixel_to_plane(79.5, v)
        assert ground is not None
        far = math.dist(ground, cam.position) > 30.0
        assert (rows[v][80] == LABEL_BACKGROUND) == far, v
    assert LABEL_CROP in rows[-1]


SCENES = {
    "flat": CameraScene(),
    "canopy": CameraScene(crop_height_m=0.5),
    "people-in-crop": CameraScene(
        crop_height_m=0.6,
        cylinders=(Cylinder(0.3, 14.0), Cylinder(2.0, 16.0), Cylinder(0.5, 17.0)),
    ),
    "single-pair-post": CameraScene(
        tramlines=SINGLE_PAIR, crop_height_m=0.3, cylinders=(Cylinder(1.0, 3.0, 0.3, 1.0, 3),)
    ),
    "no-tramlines": CameraScene(tramlines=None, cylinders=(Cylinder(-1.0, 6.0),)),
}


@pytest.mark.parametrize("name", sorted(SCENES))
def test_renderer_equals_the_reference_raycast(name: str) -> None:
    scene = SCENES[name]
    sim = _exact(scene, camera=CameraModel().scaled(80, 60))
    cam = sim.camera
    classes: set[int] = set()
    for pose in (Pose(0.1, 10.0, 0.02), Pose(-0.5, 0.0, 0.3), Pose(3.0, 3.0, math.pi / 2),
                 Pose(0.2, 12.0, -0.1), Pose(0.0, 100.0, math.pi)):  # fmt: skip
        rows = sim.render(pose)
        origin = cam.centre_map(pose)
        for v, u in itertools.product(range(cam.height), range(cam.width)):
            hit = scene.raycast(origin, cam.ray_map(pose, u, v), sim.max_range_m)
            assert rows[v][u] == (LABEL_BACKGROUND if hit is None else hit.cls), (pose, u, v)
        classes.update(c for r in rows for c in r)
    assert {LABEL_BACKGROUND, LABEL_CROP} <= classes
    if scene.cylinders:
        assert scene.cylinders[0].cls in classes


def test_canopy_walls_hide_the_inner_part_of_each_track() -> None:
    """Camera over the pair's centre line, 2 m up, 0.5 m canopy: a track floor point at
    lateral x is seen past the canopy edge at 0.75 x, so only x >= 0.7 / 0.75 = 0.933 m of the
    0.7 .. 1.1 m track is visible, at any distance ahead (tracks along the view)."""
    pose = Pose(0.0, 10.0, 0.0)
    flat = _exact(CameraScene()).render(pose)
    tall = _exact(CameraScene(crop_height_m=0.5)).render(pose)
    ground_flat = sum(r.count(LABEL_GROUND) for r in flat)
    ground_tall = sum(r.count(LABEL_GROUND) for r in tall)
    assert 0 < ground_tall < ground_flat / 2
    cam = CameraModel()
    for y in (14.0, 20.0, 30.0):
        for x in (-1.05, -0.99, 0.99, 1.05):
            u, v = _pixel(cam, pose, (x, y, 0.0))
            assert flat[v][u] == tall[v][u] == LABEL_GROUND, (x, y)
        for x in (-0.8, 0.8):
            u, v = _pixel(cam, pose, (x, y, 0.0))
            assert (flat[v][u], tall[v][u]) == (LABEL_GROUND, LABEL_CROP), (x, y)
    # an 0.8 m canopy hides the tracks entirely from there (0.6 x < 0.7 for x <= 1.1)
    taller = _exact(CameraScene(crop_height_m=0.8)).render(pose)
    assert sum(r.count(LABEL_GROUND) for r in taller) == 0


def test_render_cost() -> None:
    """< 60 ms per 160 x 120 image (best of 3 over 10 poses; ~5-15 ms on an idle host)."""
    scene = CameraScene(crop_height_m=0.5, cylinders=(Cylinder(0.3, 22.0), Cylinder(2.0, 26.0)))
    renderer = LabelRenderer(CameraModel(), scene, 50.0)
    poses = [Pose(0.1, 10.0 + 0.5 * k, 0.02) for k in range(10)]
    best = math.inf
    for _ in range(3):
        start = time.perf_counter()
        for pose in poses:
            renderer.render(pose)
        best = min(best, (time.perf_counter() - start) / len(poses))
    assert best < 0.060


def test_rows_round_trip_through_the_frames() -> None:
    sim = _exact(CameraScene.with_people((0.5, 26.0), crop_height_m=0.5))
    image = sim.image(Pose(0.0, 20.0, 0.05))
    msgs = sim.image_frames(image)
    assert all(m.arbitration_id == cf.label_arbitration_id(0x31) for m in msgs)
    assert all(len(m.data) == 64 and m.is_fd for m in msgs)
    images = list(cf.assemble_images(msgs))
    assert len(images) == 1
    got = images[0]
    assert got.complete
    assert (got.width, got.height, got.seq, got.source) == (160, 120, 0, 0x31)
    assert [list(r) for r in got.rows if r is not None] == image.rows
    assert sim.image(Pose()).seq == 1


def test_label_noise_is_seeded_and_near_its_rate() -> None:
    scene = CameraScene()
    pose = Pose(0.0, 20.0, 0.0)
    clean = _exact(scene).render(pose)

    def noisy(seed: int) -> list[list[int]]:
        return CameraSimulator(None, scene, seed=seed, noise=CameraNoise(label_flip=0.05)).render(
            pose
        )

    a, b, c = noisy(1), noisy(1), noisy(2)
    assert a == b
    assert a != c
    changed = sum(x != y for ra, rc in zip(a, clean, strict=True)
                  for x, y in zip(ra, rc, strict=True))  # fmt: skip
    assert 0.045 * 19200 < changed < 0.055 * 19200
    assert {x for r in a for x in r} <= {0, 1, 2, 4}


# ---------------------------------------------------------------------- detections
@pytest.mark.parametrize(
    ("where", "lateral_tol"),
    [((0.0, 28.0), 0.005), ((0.0, 40.0), 0.005), ((0.4, 30.0), 0.04), ((1.0, 25.0), 0.15),
     ((-4.0, 35.0), 0.15), ((2.0, 26.0), 0.15)],
)  # fmt: skip
def test_bbox_bottom_centre_back_projects_to_the_foot(
    where: tuple[float, float], lateral_tol: float
) -> None:
    """Bottom centre ((u_min + u_max) / 2, v_max) on the ground: the forward coordinate is the
    base circle's nearest (camera rows are lines of constant forward distance), exact; the
    lateral one is the box's u-centre, which a person off the optical axis leans away from
    (verticals converge below the image): a few mm on the axis, 3 cm at 3 deg, <= 15 cm at
    14-31 deg, as a real detector's box (the bbox ISM's extent sigma is w / 4 = 12.5 cm)."""
    pose = Pose(0.0, 20.0, 0.0)
    person = Cylinder(*where)
    sim = _exact(CameraScene(cylinders=(person,)))
    cam = sim.camera
    dets = sim.detect(pose)
    assert len(dets) == 1
    det = dets[0]
    assert det.detection.cls == LABEL_PERSON
    assert det.detection.confidence_255 == round(0.9 * 255)
    u0, v0, u1, v1 = det.box_px
    foot = cam.pixel_to_plane((u0 + u1) / 2, v1)
    assert foot is not None
    p_base = map_to_base(pose, (person.x, person.y, 0.0))
    assert foot[0] == pytest.approx(p_base[0] - person.radius, abs=0.002)
    assert foot[1] == pytest.approx(p_base[1], abs=lateral_tol)
    # the box holds the projected axis (where it is in the image)
    for z in (0.0, 0.9, 1.8):
        uv = cam.project_map(pose, (person.x, person.y, z))
        assert uv is not None
        if cam.in_image(*uv):
            assert u0 <= uv[0] <= u1
            assert min(v0, 0.0) - 0.5 <= uv[1] <= v1
    # the wire values round to 1/8 px and mm; the distance is to the axis at half height
    assert det.detection.box == tuple(round(x * 8) for x in det.box_px)
    assert det.box_px[1] >= 0.0  # the head above the image: clipped to the wire's 0
    centre = cam.centre_map(pose)
    assert det.distance_m == pytest.approx(math.dist(centre, (person.x, person.y, 0.9)))
    assert det.detection.distance_mm == round(det.true_distance_m * 1000)


def test_bbox_of_a_turned_vehicle() -> None:
    """The same geometry seen from any heading: box equal to the north-facing one."""
    person = (0.4, 8.0)
    north = _exact(CameraScene.with_people(person)).detect(Pose(0.0, 0.0, 0.0))
    # rotate the whole situation by 90 deg clockwise: the vehicle faces east
    east = _exact(CameraScene.with_people((person[1], -person[0]))).detect(
        Pose(0.0, 0.0, math.pi / 2)
    )
    assert east[0].box_px == pytest.approx(north[0].box_px, abs=1e-6)


def test_detections_in_view_only_and_clipped() -> None:
    pose = Pose(0.0, 20.0, 0.0)
    scene = CameraScene(cylinders=(
        Cylinder(0.0, 25.0),  # in view
        Cylinder(0.0, 10.0),  # behind
        Cylinder(0.0, 60.0),  # beyond the 30 m detection range
        Cylinder(30.0, 25.0),  # far to the right: outside the image
        Cylinder(-3.0, 25.0, cls=LABEL_OBSTACLE),  # a post: not a detected class
        Cylinder(1.5, 24.0),  # across the right border: clipped
        Cylinder(0.0, 30.0),  # farther (nearest first)
    ))  # fmt: skip
    dets = _exact(scene).detect(pose)
    cyls = [d.cylinder for d in dets]
    assert cyls == [Cylinder(1.5, 24.0), Cylinder(0.0, 25.0), Cylinder(0.0, 30.0)]
    assert [d.true_distance_m for d in dets] == sorted(d.true_distance_m for d in dets)
    clipped = dets[0].box_px
    assert clipped[2] == 159.5
    assert all(x >= 0.0 for x in clipped)
    assert dets[1].box_px[3] < 119.5  # wholly inside
    no_distance = _exact(scene, send_distance=False).detect(pose)
    assert all(d.detection.distance_mm is None for d in no_distance)


def test_detection_noise_and_the_frames() -> None:
    scene = CameraScene.with_people((0.0, 26.0), (1.5, 30.0))
    pose = Pose(0.0, 20.0, 0.0)
    exact = _exact(scene).detect(pose)
    sim = CameraSimulator(None, scene, seed=3, noise=CameraNoise(bbox_sigma_px=1.0))
    du: list[float] = []
    dd: list[float] = []
    for _ in range(300):
        for got, want in zip(sim.detect(pose), exact, strict=True):
            du.extend(g - w for g, w in zip(got.box_px, want.box_px, strict=True))
            assert got.distance_m is not None
            sigma = 0.05 + 0.02 * want.true_distance_m
            dd.append((got.distance_m - want.true_distance_m) / sigma)
    assert sum(du) / len(du) == pytest.approx(0.0, abs=0.1)
    assert math.sqrt(sum(x * x for x in du) / len(du)) == pytest.approx(1.0, rel=0.1)
    assert math.sqrt(sum(x * x for x in dd) / len(dd)) == pytest.approx(1.0, rel=0.1)
    lst = sim.detection_list(pose)
    msgs = sim.list_frames(lst)
    assert len(msgs) == 1
    assert msgs[0].arbitration_id == cf.detection_arbitration_id(0x31)
    out = cf.DetectionAssembler().feed(msgs[0])
    assert len(out) == 1
    assert list(out[0].detections) == [d.detection for d in lst.detections]


# ---------------------------------------------------------------------- schedule
def test_image_schedule_with_fake_clock(clock: FakeClock) -> None:
    bus = RecordingBus(clock)
    sim = CameraSimulator(
        bus, CameraScene.with_people((0.0, 26.0)), camera=CameraModel().scaled(80, 60),
        time_scale=4.0, clock=clock.now, sleep=clock.sleep,
    )  # fmt: skip
    asked: list[float] = []

    def source(t: float) -> Pose | None:
        asked.append(t)
        return None if len(asked) == 1 else Pose(0.0, 20.0, 0.0)

    sim.run_images(source, images=6)
    assert (sim.images_sent, sim.image_stream and sim.image_stream.skipped) == (5, 1)
    assert sim.lists_sent == 0
    images = list(cf.assemble_images(m for _, m in bus.sent))
    assert [i.seq for i in images] == [0, 1, 2, 3, 4]
    assert all(i.complete and (i.width, i.height) == (80, 60) for i in images)
    assert sim.image_frames_sent == len(bus.sent)
    seqs = [cf.decode_label_frame(m).seq for _, m in bus.sent]
    firsts = [bus.sent[i][0] for i in range(len(seqs)) if i == 0 or seqs[i] != seqs[i - 1]]
    assert [b - a for a, b in itertools.pairwise(firsts)] == pytest.approx([0.05] * 4)  # 5 Hz x 4
    assert asked[1:] == pytest.approx(firsts)  # rendered with the pose at the send instant


def test_detection_schedule_with_fake_clock(clock: FakeClock) -> None:
    bus = RecordingBus(clock)
    sim = CameraSimulator(bus, CameraScene.with_people((0.0, 26.0)), clock=clock.now,
                          sleep=clock.sleep)  # fmt: skip
    sim.run_detections(lambda t: Pose(0.0, 20.0, 0.0), lists=10)
    assert (sim.lists_sent, sim.detection_frames_sent, sim.images_sent) == (10, 10, 0)
    times = [t for t, _ in bus.sent]
    assert [b - a for a, b in itertools.pairwise(times)] == pytest.approx([0.1] * 9)  # 10 Hz
    assembler = cf.DetectionAssembler()
    lists = [out for _, m in bus.sent for out in assembler.feed(m)]
    assert [lst.seq for lst in lists] == list(range(10))
    assert all(len(lst.detections) == 1 for lst in lists)


def test_threads_on_a_virtual_bus(virtual_bus: Callable[..., can.BusABC]) -> None:
    tx, rx = virtual_bus(), virtual_bus()
    sim = CameraSimulator(tx, CameraScene.with_people((0.0, 26.0)), time_scale=2.0)
    sim.start(lambda _t: Pose(0.0, 20.0, 0.0))
    with pytest.raises(RuntimeError):
        sim.start(lambda _t: Pose())
    time.sleep(0.7)
    sim.stop()
    msgs = drain(rx)
    images = list(cf.assemble_images(m for m in msgs if cf.is_label_frame(m)))
    assembler = cf.DetectionAssembler()
    lists = [out for m in msgs if cf.is_detection_frame(m) for out in assembler.feed(m)]
    assert 4 <= sim.images_sent <= 9  # 10 images/s wall
    assert 9 <= sim.lists_sent <= 16  # 20 lists/s wall
    assert len(images) == sim.images_sent
    assert all(i.complete for i in images)
    assert len(lists) == sim.lists_sent
    assert sim.send_errors == 0


def test_sim_command_with_camera(capsys: pytest.CaptureFixture[str]) -> None:
    channel = f"fg-{uuid.uuid4().hex}"
    listener = can.Bus(interface="virtual", channel=channel + "-sensor")
    try:
        code = main(
            ["sim", "-i", "virtual", "-c", channel, "--scenario", "straight", "--length", "4",
             "--time-scale", "4", "--lead-in", "0.2", "--lead-out", "0.2", "--camera",
             "--sensor-channel", channel + "-sensor", "--person", "0.3,9", "--person=-2,12",
             "--camera-size", "80x60", "--crop-height", "0.4"]
        )  # fmt: skip
        msgs = drain(listener)
    finally:
        listener.shutdown()
    err = capsys.readouterr().err
    assert code == 0
    assert "camera: 80x60 labels at 5 Hz, detections at 10 Hz, 2 people" in err
    assert "0 send errors" in err
    images = list(cf.assemble_images(m for m in msgs if cf.is_label_frame(m)))
    assert len(images) >= 3
    assert all(i.complete for i in images)
    assert any(LABEL_PERSON in r for i in images for r in i.rows if r is not None)
    assert any(cf.is_detection_frame(m) for m in msgs)


def test_scene_and_camera_options() -> None:
    parser = build_parser()
    args = parser.parse_args(["sim", "-i", "virtual"])
    assert not args.camera
    assert args.person == []
    args = parser.parse_args(["sim", "-i", "virtual", "--camera", "--person", "1,2",
                              "--tramline-period", "0", "--camera-size", "40x30"])  # fmt: skip
    assert args.person == [(1.0, 2.0)]
    assert args.camera_size == (40, 30)
    scene = scene_from_args(args)
    assert scene.tramlines == Tramlines(period_m=None)
    assert scene.cylinders == (Cylinder(1.0, 2.0),)
    camera = camera_from_args(args, None, 1.0)
    assert (camera.camera.width, camera.camera.intrinsics.cx) == (40, 19.5)
    assert camera.image_stream is not None
    assert camera.detection_stream is not None
    only = parser.parse_args(["sim", "-i", "virtual", "--camera", "--camera-only", "detections"])
    camera = camera_from_args(only, None, 1.0)
    assert (camera.image_stream, camera.detection_rate_hz) == (None, 10.0)
    only = parser.parse_args(["sim", "-i", "virtual", "--camera", "--camera-only", "labels"])
    camera = camera_from_args(only, None, 1.0)
    assert (camera.image_rate_hz, camera.detection_stream) == (5.0, None)
    with pytest.raises(SystemExit):
        parser.parse_args(["sim", "-i", "virtual", "--camera-size", "200x10"])
    with pytest.raises(ValueError, match="rates"):
        CameraSimulator(None, image_rate_hz=-1.0)
    assert CameraSimulator(None, image_rate_hz=0.0).image_stream is None
    with pytest.raises(ValueError, match="160 x 120"):
        Intrinsics(width=161)
    with pytest.raises(ValueError, match="canopy"):
        LabelRenderer(CameraModel(), CameraScene(crop_height_m=2.5), 50.0)
