r"""The camera's (and the ultrasonic cones') field scene, in the map frame (ENU, metres).

A flat field (ground plane z = 0) with:

* a **crop area**, the rectangle ``crop_x0 .. crop_x1`` (east) x ``crop_y0 .. crop_y1`` (north),
  default -50 .. 50 x 5 .. 95 m (the ``field`` / ``straight`` scenarios' passes run north
  through it, the headlands south and north of it are bare ground);
* **tramlines** in the crop (:class:`Tramlines`): pairs of two parallel bare tracks running
  north, the pair's centre line at ``centre_x + k * period_m`` (every integer ``k``; or one
  pair at ``centre_x`` when ``period_m`` is None), the two tracks' centre lines
  ``spacing_m / 2`` either side of it, each ``width_m`` wide (edges included). Default: a pair
  on x = 0 (the scenarios' first pass drives in it), 1.8 m apart, 0.4 m wide, every 18 m;
* the **bare headland** around the crop area (ground);
* **standing cylinders** (:class:`Cylinder`): people by default (radius 0.25 m, height 1.8 m,
  class 4), or posts with another class, standing on the ground anywhere (also in the crop);
  :meth:`CameraScene.headland_edge` builds a row of round bales standing on end and a line of
  fence posts beside a north-running pass (the ultrasonic filter's drive, docs/ultrasonic.md).

Label classes (the ids the camera sends and the daemon's ``[[camera.classes]]`` must use):

===  ==================================================================================
 0   background / sky: the pixel's ray meets nothing within the camera's ``max_range_m``
 1   ground: bare soil, i.e. the headland and the tramline tracks
 2   crop
 3   obstacle (a :class:`Cylinder` with ``cls=3``, e.g. a post; none by default)
 4   person (a :class:`Cylinder`, the default class)
===  ==================================================================================

**Crop height** (``crop_height_m``, default 0): with 0 the crop is a ground class like any
other (a flat label map). With h > 0 the crop is a prism: the crop area minus the tracks,
from the ground up to a flat canopy at z = h (what the contradicting IPM assumes: crop pixels
on the plane z = h, tramline and headland pixels on z = 0). A ray first meets the canopy top
where its canopy point is crop; a ray that passes the canopy height over a track or the
headland and then reaches the crop's footprint before the ground hits the crop's *side wall*
(labelled crop, at that range): a track is visible only where no crop stands between it and
the camera. Tracks are strips, so a ray that leaves one over the crop area has entered crop
(:meth:`CameraScene.canopy_entry`, exact).

Cylinders are solid (side and top cap), intersected exactly; the first hit along the ray wins.

:meth:`CameraScene.raycast` is the generic (reference) ray cast; the camera simulator
(:mod:`fieldgrid.sim.camera`) renders with the same rules from precomputed per-pixel plane
points and is cross-checked against it in the tests. Pure Python, no numpy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from fieldgrid.errors import InvalidValueError
from fieldgrid.sim.world import Hit

LABEL_BACKGROUND = 0
LABEL_GROUND = 1
LABEL_CROP = 2
LABEL_OBSTACLE = 3
LABEL_PERSON = 4
LABEL_NAMES = {
    LABEL_BACKGROUND: "background",
    LABEL_GROUND: "ground",
    LABEL_CROP: "crop",
    LABEL_OBSTACLE: "obstacle",
    LABEL_PERSON: "person",
}

_EPS = 1e-12


@dataclass(frozen=True, slots=True)
class Cylinder:
    """A vertical solid cylinder standing on the ground: centre (x, y), radius, height, class."""

    x: float
    y: float
    radius: float = 0.25
    height: float = 1.8
    cls: int = LABEL_PERSON

    def __post_init__(self) -> None:
        """Raises ValueError for a non-positive radius or height or a class outside 1..254."""
        if not (self.radius > 0 and self.height > 0 and 1 <= self.cls <= 254):
            raise InvalidValueError(f"invalid cylinder {self}")

    def hit(
        self, origin: Sequence[float], direction: Sequence[float], t_max: float
    ) -> float | None:
        """Ray parameter of the first intersection in ``[0, t_max]``, or None.

        The infinite cylinder's interval (2D quadratic) intersected with the slab
        ``0 <= z <= height``: the side, the top cap (or the bottom) whichever comes first.
        """
        ox, oy = origin[0] - self.x, origin[1] - self.y
        dx, dy = direction[0], direction[1]
        a = dx * dx + dy * dy
        c = ox * ox + oy * oy - self.radius * self.radius
        if a < _EPS:  # vertical ray
            if c > 0:
                return None
            t_lo, t_hi = -math.inf, math.inf
        else:
            b = ox * dx + oy * dy
            disc = b * b - a * c
            if disc < 0:
                return None
            root = math.sqrt(disc)
            t_lo, t_hi = (-b - root) / a, (-b + root) / a
        oz, dz = origin[2], direction[2]
        if -_EPS < dz < _EPS:
            if not 0.0 <= oz <= self.height:
                return None
        else:
            z1, z2 = (0.0 - oz) / dz, (self.height - oz) / dz
            if z1 > z2:
                z1, z2 = z2, z1
            t_lo, t_hi = max(t_lo, z1), min(t_hi, z2)
        t_lo = max(t_lo, 0.0)
        if t_lo > t_hi or t_lo > t_max:
            return None
        return t_lo

    def distance_2d(self, x: float, y: float) -> float:
        """Horizontal distance of (x, y) from the cylinder's surface (0 inside)."""
        return max(math.hypot(x - self.x, y - self.y) - self.radius, 0.0)


@dataclass(frozen=True, slots=True)
class Tramlines:
    """Pairs of bare tracks running north (see the module docstring)."""

    centre_x: float = 0.0
    spacing_m: float = 1.8
    width_m: float = 0.4
    period_m: float | None = 18.0

    def __post_init__(self) -> None:
        """Raises ValueError for overlapping tracks or a period too short for a pair."""
        if not 0 < self.width_m < self.spacing_m:
            raise InvalidValueError("tramlines need 0 < width < spacing")
        if self.period_m is not None and not self.period_m > self.spacing_m + self.width_m:
            raise InvalidValueError("the tramline period must exceed spacing + width")

    def offset(self, x: float) -> float:
        """Signed east offset of ``x`` from the nearest pair's centre line."""
        d = x - self.centre_x
        if self.period_m is None:
            return d
        p = self.period_m
        return d - p * math.floor(d / p + 0.5)

    def strip(self, x: float) -> int | None:
        """Which track ``x`` lies on (2 * pair index + 0 west / 1 east), None between tracks."""
        off = self.offset(x)
        if abs(abs(off) - self.spacing_m / 2) > self.width_m / 2:
            return None
        pair = 0 if self.period_m is None else round((x - self.centre_x - off) / self.period_m)
        return 2 * pair + (1 if off > 0 else 0)

    def strip_bounds(self, strip: int) -> tuple[float, float]:
        """East extent [x_lo, x_hi] of track ``strip``."""
        pair, east = divmod(strip, 2)
        centre = self.centre_x + (0.0 if self.period_m is None else pair * self.period_m)
        track = centre + (self.spacing_m / 2 if east else -self.spacing_m / 2)
        return (track - self.width_m / 2, track + self.width_m / 2)

    def track_centres(self, x_lo: float, x_hi: float) -> list[float]:
        """East coordinates of the track centre lines within ``[x_lo, x_hi]``, ascending."""
        half = self.spacing_m / 2
        if self.period_m is None:
            pairs = [self.centre_x]
        else:
            k0 = math.floor((x_lo - half - self.centre_x) / self.period_m)
            k1 = math.ceil((x_hi + half - self.centre_x) / self.period_m)
            pairs = [self.centre_x + k * self.period_m for k in range(k0, k1 + 1)]
        return [x for c in pairs for x in (c - half, c + half) if x_lo <= x <= x_hi]


@dataclass(frozen=True, slots=True)
class CameraScene:
    """Crop area with tramlines, bare headland, standing cylinders (see the module)."""

    crop_x0: float = -50.0
    crop_x1: float = 50.0
    crop_y0: float = 5.0
    crop_y1: float = 95.0
    tramlines: Tramlines | None = field(default_factory=Tramlines)
    crop_height_m: float = 0.0
    cylinders: tuple[Cylinder, ...] = ()

    def __post_init__(self) -> None:
        """Raises ValueError for an empty crop area or a negative crop height."""
        if not (self.crop_x1 > self.crop_x0 and self.crop_y1 > self.crop_y0):
            raise InvalidValueError(f"empty crop area {self}")
        if not self.crop_height_m >= 0:
            raise InvalidValueError("crop height must be >= 0")

    @classmethod
    def with_people(cls, *positions: tuple[float, float], **kwargs: object) -> CameraScene:
        """The default scene (or ``kwargs``' changes) with a person at each (x, y)."""
        people = tuple(Cylinder(x, y) for x, y in positions)
        return cls(cylinders=people, **kwargs)  # type: ignore[arg-type]

    @classmethod
    def headland_edge(
        cls,
        *,
        posts: tuple[tuple[float, float], ...] = ((-2.1, 8.0), (-3.1, 14.0), (-4.1, 20.0),
                                                  (-4.9, 26.0)),
        post_radius_m: float = 0.1,
        bale_x: float = 3.6,
        bale_y: tuple[float, float] = (10.0, 24.0),
        bale_pitch_m: float = 2.0,
        bale_radius_m: float = 0.6,
        **kwargs: object,
    ) -> CameraScene:
        """Fence posts and a row of round bales (class obstacle, 1.2 m high) beside a pass.

        Posts of ``post_radius_m`` at ``posts``; bales along x = ``bale_x`` from ``bale_y[0]``
        to ``bale_y[1]``, every ``bale_pitch_m``. The defaults, beside a pass north along
        x = 0 with sensors 1 m either side of it: posts 1, 2, 3 and 3.8 m left of the left
        sensor, the bales' faces 2 m right of the right one, 0.8 m gaps between them.
        """
        cyl = [Cylinder(x, y, post_radius_m, 1.2, LABEL_OBSTACLE) for x, y in posts]
        n = int((bale_y[1] - bale_y[0]) / bale_pitch_m + 1e-9) + 1
        cyl += [Cylinder(bale_x, bale_y[0] + k * bale_pitch_m, bale_radius_m, 1.2, LABEL_OBSTACLE)
                for k in range(n)]
        return cls(cylinders=tuple(cyl), **kwargs)  # type: ignore[arg-type]

    @property
    def people(self) -> tuple[Cylinder, ...]:
        """The cylinders of class person."""
        return tuple(c for c in self.cylinders if c.cls == LABEL_PERSON)

    # ------------------------------------------------------------------ ground classes
    def in_crop_area(self, x: float, y: float) -> bool:
        """True inside the crop rectangle (edges included), tracks or not."""
        return self.crop_x0 <= x <= self.crop_x1 and self.crop_y0 <= y <= self.crop_y1

    def ground_class(self, x: float, y: float) -> int:
        """Class of the ground at (x, y): 2 crop, 1 ground (headland, tramline track)."""
        if not self.in_crop_area(x, y):
            return LABEL_GROUND
        if self.tramlines is not None and self.tramlines.strip(x) is not None:
            return LABEL_GROUND
        return LABEL_CROP

    def canopy_entry(  # noqa: PLR0911 - early exits of the clipping
        self, xa: float, ya: float, xb: float, yb: float
    ) -> float | None:
        """Where the segment a -> b first enters the crop's footprint, as s in [0, 1], or None.

        ``a`` is a ray's point at canopy height, ``b`` its ground point: the ray is below the
        canopy along the whole segment, so it hits the crop at the first footprint point (the
        canopy top when s = 0, the side wall otherwise). Exact: the segment clipped to the crop
        rectangle (Liang-Barsky), then out of the (convex) track it starts on.
        """
        s0, s1 = 0.0, 1.0
        dx, dy = xb - xa, yb - ya
        for p, q in ((-dx, xa - self.crop_x0), (dx, self.crop_x1 - xa),
                     (-dy, ya - self.crop_y0), (dy, self.crop_y1 - ya)):  # fmt: skip
            if -_EPS < p < _EPS:
                if q < 0:
                    return None
                continue
            r = q / p
            if p < 0:
                if r > s1:
                    return None
                s0 = max(s0, r)
            else:
                if r < s0:
                    return None
                s1 = min(s1, r)
        if s0 > s1:
            return None
        tram = self.tramlines
        if tram is None:
            return s0
        x0 = xa + s0 * dx
        strip = tram.strip(x0)
        if strip is None:
            return s0
        if -_EPS < dx < _EPS:
            return None  # runs along the track
        lo, hi = tram.strip_bounds(strip)
        s_exit = ((hi if dx > 0 else lo) - xa) / dx
        s_exit = max(s_exit, s0)
        return s_exit if s_exit <= s1 else None

    # ------------------------------------------------------------------ rays
    def surface_hit(
        self, origin: Sequence[float], direction: Sequence[float], max_range: float
    ) -> Hit | None:
        """First hit of the unit ray with the ground and the crop (no cylinders), or None."""
        ox, oy, oz = origin[0], origin[1], origin[2]
        dx, dy, dz = direction[0], direction[1], direction[2]
        if dz > -_EPS:
            return None
        t_g = -oz / dz
        h = self.crop_height_m
        if h > 0 and oz > h:
            t_c = (h - oz) / dz
            xa, ya = ox + t_c * dx, oy + t_c * dy
            s = self.canopy_entry(xa, ya, ox + t_g * dx, oy + t_g * dy)
            if s is not None:
                t = t_c + s * (t_g - t_c)
                if t > max_range:
                    return None
                return Hit(t, ox + t * dx, oy + t * dy, oz + t * dz, LABEL_CROP)
            cls = LABEL_GROUND
        else:
            cls = -1
        if t_g > max_range:
            return None
        x, y = ox + t_g * dx, oy + t_g * dy
        if cls < 0:
            cls = self.ground_class(x, y)
        return Hit(t_g, x, y, 0.0, cls)

    def raycast(
        self, origin: Sequence[float], direction: Sequence[float], max_range: float
    ) -> Hit | None:
        """First hit of the unit ray (ground, crop, cylinders) within ``max_range``, or None."""
        best = self.surface_hit(origin, direction, max_range)
        t_best = max_range if best is None else best.range_m
        for cyl in self.cylinders:
            t = cyl.hit(origin, direction, t_best)
            if t is not None and (best is None or t < best.range_m):
                best = Hit(t, origin[0] + t * direction[0], origin[1] + t * direction[1],
                           origin[2] + t * direction[2], cyl.cls)  # fmt: skip
                t_best = t
        return best
