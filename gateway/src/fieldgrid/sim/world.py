"""A simple field world for the simulated downward LiDAR, in the map frame (ENU, metres).

The world is flat ground at z = 0 everywhere, plus axis-aligned boxes standing on it:

* crop rows: ``row_pitch_m`` (0.75) apart, running north, ``row_width_m`` (0.3) wide,
  ``crop_height_m`` (0.5) tall, row centres at ``rows_x0 + (k + 0.5) * pitch`` for
  ``k = 0 .. row_count - 1`` (default x = -7.875 .. 29.625, so the pass centre lines of the
  ``field`` scenario, x = 0, 10, 22, ... fall between rows or on them as they happen to), over
  ``crop_y0 .. crop_y1`` (5 .. 95 m); south and north of that a bare headland (ground);
* obstacles: boxes, by default one 1 m x 1 m x 1.2 m box at x 1..2, y 50..51, i.e. 1-2 m right
  of the centre line of pass 1 of the ``field`` scenario (in the implement's path), where the
  default LiDAR sees its top (beams reach z = 1.2 m at most 1.6 m to the side) and its side.

:class:`HarvestWorld` is the paper's Fig. 3 harvesting scene: a dense standing crop block
(wheat-like, ``crop_height_m`` 0.8, no gaps, flat top) on one side of a straight crop edge
running north at ``edge_x_m`` (default x = 1.0, i.e. 1 m east of the ``x = 0`` pass, so a
machine driving that pass is on the stubble side and its scan line straddles the edge, as a
harvester's edge-guidance LiDAR sees it), harvested stubble (``stubble_height_m`` 0.12) on the
other, over ``crop_y0 .. crop_y1``; bare ground around it. Class mapping (the paper's two-class
crop classifier: crop / not crop): standing crop -> 2 (crop), stubble -> 1 (ground, i.e. not
crop), bare ground -> 1; optional obstacle boxes -> their class.

Both worlds offer the same interface (:class:`World`): ``height(x, y)`` is the top surface,
``class_at(x, y)`` its class (1 ground, 2 crop, 3 obstacle; where boxes overlap the higher one
wins). ``raycast`` intersects a 3D ray
exactly with the ground and the boxes (slab test against the few boxes whose footprint the
ray's low part crosses: constant work per beam), :func:`raymarch` is a generic bounded
ray-marcher against any height function (used to cross-check ``raycast``).
``truth_raster`` samples ``class_at`` at cell centres. Pure Python, no numpy.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

from fieldgrid.errors import InvalidValueError

CLASS_GROUND = 1
CLASS_CROP = 2
CLASS_OBSTACLE = 3

_EPS = 1e-12


@dataclass(frozen=True, slots=True)
class Box:
    """An axis-aligned box standing on the ground: ``[x0, x1] x [y0, y1] x [0, height]``."""

    x0: float
    y0: float
    x1: float
    y1: float
    height: float
    cls: int = CLASS_OBSTACLE

    def __post_init__(self) -> None:
        """Raises ValueError for an empty box or a negative height."""
        if not (self.x1 > self.x0 and self.y1 > self.y0 and self.height >= 0):
            raise InvalidValueError(f"invalid box {self}")

    def contains_xy(self, x: float, y: float) -> bool:
        """True when (x, y) lies in the footprint (edges included)."""
        return self.x0 <= x <= self.x1 and self.y0 <= y <= self.y1

    def hit(
        self, origin: Sequence[float], direction: Sequence[float], t_max: float
    ) -> float | None:
        """Ray parameter of the first intersection in ``[0, t_max]`` (slab test), or None."""
        t_near, t_far = 0.0, t_max
        # z first: it rejects most rays (this is the hot loop of the LiDAR simulator)
        for o, d, lo, hi in (
            (origin[2], direction[2], 0.0, self.height),
            (origin[0], direction[0], self.x0, self.x1),
            (origin[1], direction[1], self.y0, self.y1),
        ):
            if -_EPS < d < _EPS:
                if o < lo or o > hi:
                    return None
                continue
            inv = 1.0 / d
            t1 = (lo - o) * inv
            t2 = (hi - o) * inv
            if t1 > t2:
                t1, t2 = t2, t1
            if t1 > t_near:  # noqa: PLR1730 - a call costs more
                t_near = t1
            if t2 < t_far:  # noqa: PLR1730
                t_far = t2
            if t_near > t_far:
                return None
        return t_near


@dataclass(frozen=True, slots=True)
class Hit:
    """Where a ray met the world: range along the (unit) ray, point and class."""

    range_m: float
    x: float
    y: float
    z: float
    cls: int


class World(Protocol):
    """What the LiDAR simulator and the tests need of a world.

    Implemented by :class:`FieldWorld` and :class:`HarvestWorld`.
    """

    @property
    def max_height(self) -> float:
        """Highest surface in the world."""
        ...

    def height(self, x: float, y: float) -> float:
        """Height of the top surface at (x, y), metres."""
        ...

    def class_at(self, x: float, y: float) -> int:
        """Class of the top surface at (x, y)."""
        ...

    def raycast(
        self, origin: Sequence[float], direction: Sequence[float], max_range: float
    ) -> Hit | None:
        """First hit of the unit ray within ``max_range``, or None."""
        ...


def _cast_boxes(
    origin: Sequence[float],
    direction: Sequence[float],
    max_range: float,
    top: float,
    candidates: Callable[[float, float, float, float], Sequence[Box]],
) -> Hit | None:
    """Exact first hit of a unit ray with the ground plane and boxes no higher than ``top``.

    ``candidates(x_lo, x_hi, y_lo, y_hi)`` returns (at least) the boxes whose footprint meets
    that bounding rectangle of the ray's part below ``top``.
    """
    ox, oy, oz = origin[0], origin[1], origin[2]
    dx, dy, dz = direction[0], direction[1], direction[2]
    t_ground = -oz / dz if dz < -_EPS else math.inf
    t_end = min(max_range, t_ground)
    if oz > top:
        if dz >= -_EPS:
            return None
        t_start = (oz - top) / -dz
    else:
        t_start = 0.0
    best_t, best_cls = math.inf, CLASS_GROUND
    if t_start <= t_end:
        xa, xb = ox + t_start * dx, ox + t_end * dx
        ya, yb = oy + t_start * dy, oy + t_end * dy
        if xa > xb:
            xa, xb = xb, xa
        if ya > yb:
            ya, yb = yb, ya
        for box in candidates(xa, xb, ya, yb):
            t = box.hit(origin, direction, t_end if t_end < best_t else best_t)
            if t is not None and (t < best_t or (t == best_t and box.cls > best_cls)):
                best_t, best_cls = t, box.cls
    if best_t == math.inf:
        if t_ground > max_range:
            return None
        best_t = t_ground
    return Hit(best_t, ox + best_t * dx, oy + best_t * dy, oz + best_t * dz, best_cls)


@dataclass(frozen=True, slots=True)
class ClassRaster:
    """Classes sampled at cell centres.

    ``cells[i][j]`` is the cell with centre ``(x0 + (j + 0.5) res, y0 + (i + 0.5) res)``; row 0
    is the southmost.
    """

    x0: float
    y0: float
    resolution_m: float
    cells: tuple[tuple[int, ...], ...]

    @property
    def rows(self) -> int:
        """Number of rows (north-south)."""
        return len(self.cells)

    @property
    def cols(self) -> int:
        """Number of columns (east-west)."""
        return len(self.cells[0]) if self.cells else 0

    def at(self, x: float, y: float) -> int | None:
        """Class of the cell holding (x, y), None outside."""
        i = math.floor((y - self.y0) / self.resolution_m)
        j = math.floor((x - self.x0) / self.resolution_m)
        if 0 <= i < self.rows and 0 <= j < self.cols:
            return self.cells[i][j]
        return None

    def count(self, cls: int) -> int:
        """Number of cells of class ``cls``."""
        return sum(row.count(cls) for row in self.cells)


def _truth_raster(
    class_at: Callable[[float, float], int], x0: float, y0: float, w: float, h: float, *, res: float
) -> ClassRaster:
    if res <= 0 or w < 0 or h < 0:
        raise InvalidValueError("truth_raster needs res > 0 and a non-negative size")
    cols, rows = round(w / res), round(h / res)
    cells = tuple(
        tuple(class_at(x0 + (j + 0.5) * res, y0 + (i + 0.5) * res) for j in range(cols))
        for i in range(rows)
    )
    return ClassRaster(x0, y0, res, cells)


@dataclass(frozen=True, slots=True)
class FieldWorld:
    """Flat ground, crop rows running north, a bare headland and box obstacles (see module)."""

    row_pitch_m: float = 0.75
    row_width_m: float = 0.3
    crop_height_m: float = 0.5
    rows_x0: float = -8.25
    row_count: int = 51
    crop_y0: float = 5.0
    crop_y1: float = 95.0
    obstacles: tuple[Box, ...] = field(
        default_factory=lambda: (Box(1.0, 50.0, 2.0, 51.0, 1.2, CLASS_OBSTACLE),)
    )
    _rows: tuple[Box, ...] = field(init=False, repr=False, compare=False)
    _max_height: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        """Raises ValueError for a row pitch not larger than the row width, or bad extents."""
        if self.row_count < 0 or self.crop_height_m < 0 or self.crop_y1 < self.crop_y0:
            raise InvalidValueError(f"invalid field world {self}")
        if self.row_count and not 0 < self.row_width_m < self.row_pitch_m:
            raise InvalidValueError("rows need 0 < width < pitch")
        has_rows = self.row_count > 0 and self.crop_y1 > self.crop_y0
        rows = tuple(self.row_box(k) for k in range(self.row_count)) if has_rows else ()
        heights = [box.height for box in (*self.obstacles, *rows[:1])]
        object.__setattr__(self, "_rows", rows)
        object.__setattr__(self, "_max_height", max(heights, default=0.0))

    @classmethod
    def flat(cls) -> FieldWorld:
        """Bare ground only (no rows, no obstacles)."""
        return cls(row_count=0, obstacles=())

    # ------------------------------------------------------------------ geometry
    def row_centre(self, k: int) -> float:
        """East coordinate of the centre line of row ``k``."""
        return self.rows_x0 + (k + 0.5) * self.row_pitch_m

    def row_box(self, k: int) -> Box:
        """Row ``k`` as a box."""
        c = self.row_centre(k)
        half = self.row_width_m / 2
        return Box(c - half, self.crop_y0, c + half, self.crop_y1, self.crop_height_m, CLASS_CROP)

    @property
    def max_height(self) -> float:
        """Highest surface in the world."""
        return self._max_height

    def _row_at(self, x: float, y: float) -> bool:
        if not self.row_count or not self.crop_y0 <= y <= self.crop_y1:
            return False
        u = (x - self.rows_x0) / self.row_pitch_m - 0.5
        k = round(u)
        if not 0 <= k < self.row_count:
            return False
        return abs(x - self.row_centre(k)) <= self.row_width_m / 2

    def _surface(self, x: float, y: float) -> tuple[float, int]:
        height, cls = 0.0, CLASS_GROUND
        if self._row_at(x, y):
            height, cls = self.crop_height_m, CLASS_CROP
        for box in self.obstacles:
            if box.height > height and box.contains_xy(x, y):
                height, cls = box.height, box.cls
        return height, cls

    def height(self, x: float, y: float) -> float:
        """Height of the top surface at (x, y), metres."""
        return self._surface(x, y)[0]

    def class_at(self, x: float, y: float) -> int:
        """Class of the top surface at (x, y): 1 ground, 2 crop, 3 obstacle."""
        return self._surface(x, y)[1]

    def truth_raster(self, x0: float, y0: float, w: float, h: float, res: float) -> ClassRaster:
        """Classes of the ``w`` x ``h`` m area from (x0, y0) at ``res`` m cells (cell centres).

        Raises:
            ValueError: non-positive resolution or negative size.
        """
        return _truth_raster(self.class_at, x0, y0, w, h, res=res)

    # ------------------------------------------------------------------ rays
    def _candidates(self, x_lo: float, x_hi: float, y_lo: float, y_hi: float) -> list[Box]:
        boxes = [
            box
            for box in self.obstacles
            if box.x0 <= x_hi and box.x1 >= x_lo and box.y0 <= y_hi and box.y1 >= y_lo
        ]
        if self._rows and y_lo <= self.crop_y1 and y_hi >= self.crop_y0:
            half = self.row_width_m / 2
            k_lo = math.ceil((x_lo - half - self.rows_x0) / self.row_pitch_m - 0.5)
            k_hi = math.floor((x_hi + half - self.rows_x0) / self.row_pitch_m - 0.5)
            boxes.extend(self._rows[max(k_lo, 0) : max(min(k_hi + 1, self.row_count), 0)])
        return boxes

    def raycast(
        self, origin: Sequence[float], direction: Sequence[float], max_range: float
    ) -> Hit | None:
        """First hit of the ray ``origin + t direction`` for ``0 <= t <= max_range``, or None.

        ``direction`` must be a unit vector (then ``t`` is the range in metres).

        Exact: ground plane z = 0 and slab tests against the boxes whose footprint the part of
        the ray below :attr:`max_height` crosses (a handful of rows for a downward beam).
        """
        return _cast_boxes(origin, direction, max_range, self._max_height, self._candidates)


@dataclass(frozen=True, slots=True)
class HarvestWorld:
    """The harvesting scene of the paper's Fig. 3 (see module).

    Standing crop on one side of a straight crop edge running north at ``edge_x_m``, stubble on
    the other, bare ground around.

    ``crop_east`` puts the standing crop east of the edge (``edge_x_m .. edge_x_m +
    crop_width_m``) and the stubble west of it (``edge_x_m - stubble_width_m .. edge_x_m``);
    ``False`` mirrors both. Both span ``crop_y0 .. crop_y1``; the edge itself belongs to the
    crop (the higher box wins on shared edges). Stubble is class 1 (ground / not crop).
    """

    edge_x_m: float = 1.0
    crop_height_m: float = 0.8
    stubble_height_m: float = 0.12
    crop_east: bool = True
    crop_width_m: float = 30.0
    stubble_width_m: float = 20.0
    crop_y0: float = 5.0
    crop_y1: float = 95.0
    obstacles: tuple[Box, ...] = ()
    _boxes: tuple[Box, ...] = field(init=False, repr=False, compare=False)
    _max_height: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        """Raises ValueError for stubble not lower than the crop, or empty blocks."""
        if not 0 <= self.stubble_height_m < self.crop_height_m:
            raise InvalidValueError("a harvest world needs 0 <= stubble height < crop height")
        if not (self.crop_width_m > 0 and self.stubble_width_m > 0 and self.crop_y1 > self.crop_y0):
            raise InvalidValueError(f"invalid harvest world {self}")
        e, y0, y1 = self.edge_x_m, self.crop_y0, self.crop_y1
        if self.crop_east:
            crop = Box(e, y0, e + self.crop_width_m, y1, self.crop_height_m, CLASS_CROP)
            stubble = Box(e - self.stubble_width_m, y0, e, y1, self.stubble_height_m, CLASS_GROUND)
        else:
            crop = Box(e - self.crop_width_m, y0, e, y1, self.crop_height_m, CLASS_CROP)
            stubble = Box(e, y0, e + self.stubble_width_m, y1, self.stubble_height_m, CLASS_GROUND)
        boxes = (crop, stubble, *self.obstacles)
        object.__setattr__(self, "_boxes", boxes)
        object.__setattr__(self, "_max_height", max(box.height for box in boxes))

    @property
    def crop_box(self) -> Box:
        """The standing crop block."""
        return self._boxes[0]

    @property
    def stubble_box(self) -> Box:
        """The stubble block."""
        return self._boxes[1]

    @property
    def max_height(self) -> float:
        """Highest surface in the world."""
        return self._max_height

    def edge_distance(self, x: float) -> float:
        """Distance of east coordinate ``x`` from the crop edge (the only edge in the scene)."""
        return abs(x - self.edge_x_m)

    def _surface(self, x: float, y: float) -> tuple[float, int]:
        height, cls = 0.0, CLASS_GROUND
        for box in self._boxes:
            if box.height > height and box.contains_xy(x, y):
                height, cls = box.height, box.cls
        return height, cls

    def height(self, x: float, y: float) -> float:
        """Height of the top surface at (x, y), metres."""
        return self._surface(x, y)[0]

    def class_at(self, x: float, y: float) -> int:
        """Class of the top surface at (x, y): 1 ground or stubble, 2 crop, 3 obstacle."""
        return self._surface(x, y)[1]

    def truth_raster(self, x0: float, y0: float, w: float, h: float, res: float) -> ClassRaster:
        """Classes of the ``w`` x ``h`` m area from (x0, y0) at ``res`` m cells (cell centres).

        Raises:
            ValueError: non-positive resolution or negative size.
        """
        return _truth_raster(self.class_at, x0, y0, w, h, res=res)

    def _candidates(self, x_lo: float, x_hi: float, y_lo: float, y_hi: float) -> tuple[Box, ...]:
        return self._boxes  # a handful: testing them all is cheaper than selecting

    def raycast(
        self, origin: Sequence[float], direction: Sequence[float], max_range: float
    ) -> Hit | None:
        """First hit of the unit ray ``origin + t direction`` for ``0 <= t <= max_range``, or None.

        Exact against the ground plane, the crop and stubble blocks and the obstacles.
        """
        return _cast_boxes(origin, direction, max_range, self._max_height, self._candidates)


def raymarch(
    height: Callable[[float, float], float],
    origin: Sequence[float],
    direction: Sequence[float],
    max_range: float,
    *,
    step_m: float = 0.01,
    max_steps: int = 100_000,
    refine_steps: int = 30,
) -> float | None:
    """Range of the first point where the ray is at or below ``height(x, y)``, or None.

    Marches ``step_m`` at a time (at most ``max_steps``, and not beyond ``max_range``), then
    bisects the last step ``refine_steps`` times. Features thinner than a step can be missed.
    """

    def below(t: float) -> bool:
        z = origin[2] + t * direction[2]
        return z <= height(origin[0] + t * direction[0], origin[1] + t * direction[1])

    if below(0.0):
        return 0.0
    t_prev = 0.0
    for k in range(1, max_steps + 1):
        t = min(k * step_m, max_range)
        if below(t):
            lo, hi = t_prev, t
            for _ in range(refine_steps):
                mid = (lo + hi) / 2
                if below(mid):
                    hi = mid
                else:
                    lo = mid
            return hi
        if t >= max_range:
            return None
        t_prev = t
    return None
