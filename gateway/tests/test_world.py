"""The field and harvest worlds: heights, classes, truth raster, exact ray cast vs ray march."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fieldgrid.sim.world import (
    CLASS_CROP,
    CLASS_GROUND,
    CLASS_OBSTACLE,
    Box,
    FieldWorld,
    HarvestWorld,
    World,
    raymarch,
)

WORLD = FieldWorld()
HARVEST = HarvestWorld()


def test_heights_and_classes() -> None:
    assert WORLD.row_centre(11) == pytest.approx(0.375)
    assert (WORLD.height(0.375, 20.0), WORLD.class_at(0.375, 20.0)) == (0.5, CLASS_CROP)
    assert (WORLD.height(0.0, 20.0), WORLD.class_at(0.0, 20.0)) == (0.0, CLASS_GROUND)
    assert WORLD.class_at(0.375 + 0.149, 20.0) == CLASS_CROP
    assert WORLD.class_at(0.375 + 0.151, 20.0) == CLASS_GROUND
    assert WORLD.class_at(0.375, 2.0) == CLASS_GROUND  # south headland
    assert WORLD.class_at(0.375, 97.0) == CLASS_GROUND  # north headland
    assert WORLD.class_at(-20.0, 20.0) == CLASS_GROUND  # beyond the last row
    assert (WORLD.height(1.5, 50.5), WORLD.class_at(1.5, 50.5)) == (1.2, CLASS_OBSTACLE)
    assert WORLD.max_height == 1.2
    assert FieldWorld.flat().max_height == 0.0
    assert FieldWorld.flat().class_at(0.375, 20.0) == CLASS_GROUND


def test_invalid_worlds() -> None:
    with pytest.raises(ValueError, match="width < pitch"):
        FieldWorld(row_width_m=0.8)
    with pytest.raises(ValueError, match="invalid box"):
        Box(1.0, 0.0, 0.0, 1.0, 1.0)


def test_truth_raster() -> None:
    # 3 m x 2 m of crop at 5 cm: 4 full rows of 0.3 m in 0.75 m pitch -> 40 % crop
    raster = WORLD.truth_raster(0.0125, 20.0, 3.0, 2.0, 0.05)  # no centre on an edge
    assert (raster.rows, raster.cols) == (40, 60)
    assert raster.count(CLASS_CROP) == 40 * 24
    assert raster.count(CLASS_GROUND) == 40 * 36
    assert raster.at(0.375, 20.5) == CLASS_CROP
    assert raster.at(0.74, 20.5) == CLASS_GROUND
    assert raster.at(-0.01, 20.5) is None
    obstacle = WORLD.truth_raster(0.5, 49.5, 2.0, 2.0, 0.1)
    assert obstacle.count(CLASS_OBSTACLE) == 100
    with pytest.raises(ValueError, match="res > 0"):
        WORLD.truth_raster(0, 0, 1, 1, 0)


def test_raycast_straight_down() -> None:
    down = (0.0, 0.0, -1.0)
    gap = WORLD.raycast((0.0, 20.0, 2.0), down, 30.0)
    row = WORLD.raycast((0.375, 20.0, 2.0), down, 30.0)
    box = WORLD.raycast((1.5, 50.5, 2.0), down, 30.0)
    assert gap is not None
    assert row is not None
    assert box is not None
    assert (gap.range_m, gap.cls) == pytest.approx((2.0, CLASS_GROUND))
    assert (row.range_m, row.cls) == pytest.approx((1.5, CLASS_CROP))
    assert (box.range_m, box.cls) == pytest.approx((0.8, CLASS_OBSTACLE))
    assert WORLD.raycast((0.0, 20.0, 2.0), down, 1.9) is None  # beyond max range
    assert WORLD.raycast((0.0, 20.0, 2.0), (0.0, 0.6, 0.8), 30.0) is None  # upwards


def test_raycast_hits_the_side_of_the_obstacle() -> None:
    # level ray at 0.6 m from the south towards the obstacle's south face (y = 50)
    hit = WORLD.raycast((1.5, 45.0, 0.6), (0.0, 1.0, 0.0), 30.0)
    assert hit is not None
    assert (hit.range_m, hit.y, hit.cls) == pytest.approx((5.0, 50.0, 3))


@settings(max_examples=60, deadline=None)
@given(
    x=st.floats(-10.0, 32.0),
    y=st.floats(-2.0, 102.0),
    heading=st.floats(0.0, math.tau),
    gamma=st.floats(-0.8, 0.8),
    pitch=st.floats(0.3, 1.2),
)
def test_raycast_agrees_with_raymarch(
    x: float, y: float, heading: float, gamma: float, pitch: float
) -> None:
    f = (math.cos(pitch) * math.cos(gamma), math.sin(gamma), -math.sin(pitch) * math.cos(gamma))
    sh, ch = math.sin(heading), math.cos(heading)
    d = (f[0] * sh - f[1] * ch, f[0] * ch + f[1] * sh, f[2])
    origin = (x, y, 2.0)
    exact = WORLD.raycast(origin, d, 30.0)
    marched = raymarch(WORLD.height, origin, d, 30.0, step_m=0.002)
    assert exact is not None
    assert marched is not None
    # a step can cut a corner of a row: then the march hits up to one step later
    assert exact.range_m <= marched + 1e-9
    assert marched - exact.range_m < 0.05
    assert exact.z >= -1e-9
    assert exact.z == pytest.approx(WORLD.height(exact.x, exact.y), abs=1e-9) or exact.cls != 1
    assert exact.cls == WORLD.class_at(exact.x + 1e-6 * d[0], exact.y + 1e-6 * d[1])


def test_raymarch_bounds() -> None:
    flat = FieldWorld.flat()
    t = raymarch(flat.height, (0.0, 0.0, 2.0), (0.6, 0.0, -0.8), 30.0, step_m=0.1)
    assert t == pytest.approx(2.5, abs=1e-6)
    assert raymarch(flat.height, (0.0, 0.0, 2.0), (0.6, 0.0, -0.8), 2.0) is None
    assert raymarch(flat.height, (0.0, 0.0, 2.0), (1.0, 0.0, 0.0), 30.0, max_steps=10) is None
    assert raymarch(flat.height, (0.0, 0.0, -1.0), (1.0, 0.0, 0.0), 30.0) == 0.0


# ---------------------------------------------------------------------- harvest world
def test_harvest_heights_and_classes() -> None:
    # default: crop east of the edge at x = 1 (0.8 m), stubble west of it (0.12 m, not crop)
    assert (HARVEST.height(1.5, 20.0), HARVEST.class_at(1.5, 20.0)) == (0.8, CLASS_CROP)
    assert (HARVEST.height(0.0, 20.0), HARVEST.class_at(0.0, 20.0)) == (0.12, CLASS_GROUND)
    assert HARVEST.class_at(1.0, 20.0) == CLASS_CROP  # the edge belongs to the crop
    assert HARVEST.class_at(0.999, 20.0) == CLASS_GROUND
    assert (HARVEST.height(1.5, 2.0), HARVEST.class_at(1.5, 2.0)) == (0.0, CLASS_GROUND)
    assert HARVEST.height(-25.0, 20.0) == 0.0  # beyond the stubble: bare ground
    assert HARVEST.height(35.0, 20.0) == 0.0  # beyond the crop block
    assert HARVEST.max_height == 0.8
    assert HARVEST.edge_distance(0.9) == pytest.approx(0.1)
    assert (HARVEST.crop_box.x0, HARVEST.stubble_box.x1) == (1.0, 1.0)
    west = HarvestWorld(edge_x_m=-2.0, crop_east=False, crop_height_m=1.0)
    assert (west.class_at(-2.5, 20.0), west.height(-2.5, 20.0)) == (CLASS_CROP, 1.0)
    assert (west.class_at(0.0, 20.0), west.height(0.0, 20.0)) == (CLASS_GROUND, 0.12)
    obstacle = HarvestWorld(obstacles=(Box(-1.0, 30.0, 0.0, 31.0, 1.5),))
    assert (obstacle.class_at(-0.5, 30.5), obstacle.max_height) == (CLASS_OBSTACLE, 1.5)


def test_invalid_harvest_worlds() -> None:
    with pytest.raises(ValueError, match="stubble height < crop height"):
        HarvestWorld(stubble_height_m=0.9)
    with pytest.raises(ValueError, match="invalid harvest world"):
        HarvestWorld(crop_width_m=0.0)
    with pytest.raises(ValueError, match="invalid harvest world"):
        HarvestWorld(crop_y0=10.0, crop_y1=5.0)


def test_harvest_truth_raster_and_faces() -> None:
    # 2 m x 1 m across the edge at 10 cm: x 0..1 stubble (not crop), 1..2 crop
    raster = HARVEST.truth_raster(0.0, 20.0, 2.0, 1.0, 0.1)
    assert (raster.rows, raster.cols) == (10, 20)
    assert (raster.count(CLASS_CROP), raster.count(CLASS_GROUND)) == (100, 100)
    assert (raster.at(0.95, 20.5), raster.at(1.05, 20.5)) == (CLASS_GROUND, CLASS_CROP)
    # the crop's face looks west at a machine on the stubble: a level ray hits it at the edge
    hit = HARVEST.raycast((-3.0, 20.0, 0.5), (1.0, 0.0, 0.0), 30.0)
    assert hit is not None
    assert (hit.range_m, hit.x, hit.cls) == pytest.approx((4.0, 1.0, CLASS_CROP))
    # below the stubble top the ray meets the stubble's far (west) face
    low = HARVEST.raycast((-30.0, 20.0, 0.05), (1.0, 0.0, 0.0), 30.0)
    assert low is not None
    assert (low.x, low.cls) == pytest.approx((-19.0, CLASS_GROUND))


def test_harvest_raycast_straight_down() -> None:
    down = (0.0, 0.0, -1.0)
    crop = HARVEST.raycast((1.5, 20.0, 2.0), down, 30.0)
    stubble = HARVEST.raycast((0.0, 20.0, 2.0), down, 30.0)
    headland = HARVEST.raycast((0.0, 2.0, 2.0), down, 30.0)
    assert crop is not None
    assert stubble is not None
    assert headland is not None
    assert (crop.range_m, crop.cls) == pytest.approx((1.2, CLASS_CROP))
    assert (stubble.range_m, stubble.cls) == pytest.approx((1.88, CLASS_GROUND))
    assert (headland.range_m, headland.cls) == pytest.approx((2.0, CLASS_GROUND))
    assert HARVEST.raycast((0.0, 20.0, 2.0), (0.0, 0.6, 0.8), 30.0) is None  # upwards


def _check_against_raymarch(
    world: World, x: float, y: float, angles: tuple[float, float, float]
) -> None:
    heading, gamma, pitch = angles
    f = (math.cos(pitch) * math.cos(gamma), math.sin(gamma), -math.sin(pitch) * math.cos(gamma))
    sh, ch = math.sin(heading), math.cos(heading)
    d = (f[0] * sh - f[1] * ch, f[0] * ch + f[1] * sh, f[2])
    origin = (x, y, 2.0)
    exact = world.raycast(origin, d, 30.0)
    marched = raymarch(world.height, origin, d, 30.0, step_m=0.002)
    assert exact is not None
    assert marched is not None
    assert exact.range_m <= marched + 1e-9
    assert marched - exact.range_m < 0.05
    # on a top surface, or on a vertical face (stubble is class 1 too): just inside along the
    # ray the surface is at least as high as the hit
    inside = (exact.x + 1e-6 * d[0], exact.y + 1e-6 * d[1])
    on_top = exact.z == pytest.approx(world.height(exact.x, exact.y), abs=1e-9)
    assert on_top or exact.z <= world.height(*inside) + 1e-9
    assert exact.z >= -1e-9
    assert exact.cls == world.class_at(*inside)


@settings(max_examples=60, deadline=None)
@given(
    x=st.floats(-5.0, 5.0),
    y=st.floats(0.0, 100.0),
    heading=st.floats(0.0, math.tau),
    gamma=st.floats(-0.8, 0.8),
    pitch=st.floats(0.3, 1.2),
)
def test_harvest_raycast_agrees_with_raymarch(
    x: float, y: float, heading: float, gamma: float, pitch: float
) -> None:
    # y reaches beyond the blocks' ends (5, 95): rays meet the stubble's and crop's end faces
    _check_against_raymarch(HARVEST, x, y, (heading, gamma, pitch))
