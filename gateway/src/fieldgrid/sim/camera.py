r"""Simulated segmentation camera: label images (PGN 0xFF21) and detections (PGN 0xFF22).

Renders the :class:`~fieldgrid.sim.camera_world.CameraScene` (crop, tramlines, bare ground,
people) with exactly the daemon's camera model (``firmware/ism/camera/camera_model.h``) and sends
the images and detection lists as real frames (:mod:`fieldgrid.protocol.camera_frames`) on the
sensor bus, beside the tractor :class:`~fieldgrid.sim.tractor.Simulator` like the LiDAR
(:mod:`fieldgrid.sim.lidar`).

Camera model (:class:`CameraModel`, the same math as ``CameraModel`` in camera_model.cc):

* ``base_link``: x forward, y left, z up, origin on the ground. The map pose is a
  :class:`~fieldgrid.sim.geometry.Pose` (x east, y north, heading clockwise from north), so a
  base_link vector (x, y) is ``(x sin h - y cos h, x cos h + y sin h)`` in the map.
* camera: mount :class:`CameraMount` in base_link, URDF rpy: ``R = Rz(yaw) Ry(pitch)
  Rx(roll)``; positive pitch tilts the optical axis *down*.
* optical: z along the optical axis, x right, y down; ``R_base_optical = R C`` with C's
  columns (0, -1, 0), (0, 0, -1), (1, 0, 0).
* pixels: ``u = fx X/Z + cx``, ``v = fy Y/Z + cy``; integers at pixel centres; pixel (u, v)
  covers [u - 1/2, u + 1/2) x [v - 1/2, v + 1/2).
* defaults (:class:`Intrinsics`, :class:`CameraMount`): fx = fy = 138.6, cx = 79.5,
  cy = 59.5, 160 x 120; mount (1.0, 0, 2.0) m, pitch 25 deg (0.4363323129985824 rad).

Label image (:meth:`CameraSimulator.render`): one ray per pixel *centre*, the class of the
first hit (cylinders, the crop canopy / side walls, the ground; :mod:`fieldgrid.sim.camera_world`
has the rules and the class ids: 0 nothing within ``max_range_m``, 1 ground, 2 crop,
3 obstacle, 4 person). The mount is static, so every pixel's ray and its points on the ground
plane and on the canopy plane are computed once in base_link (:class:`LabelRenderer`); per
image only the pose changes: two multiply-adds per point into the map, then the ground class.
Cylinders are ray-cast only inside their projected bounding box (+1 px; the whole image when
the cylinder reaches behind the camera's image plane, i.e. stands beside the camera). Cost per
160 x 120 image on the development host (2 cores, CPython 3.11, best of 5 over 25 poses, with
another build running beside it): 5-10 ms on the flat crop with tramlines (``crop_height_m``
0), 14-22 ms with a 0.5 m canopy, +1..4 ms for two people in view, 13-25 ms with a person
beside the camera; 80 x 60 about a quarter of that (``tests/test_camera_sim.py`` asserts
< 60 ms; ``--camera-size 80x60`` or :meth:`CameraModel.scaled` for a lower resolution,
intrinsics scaled with it). While a simulator thread renders, it hands the GIL over every 8
rows, so the LiDAR simulator's scans stay on time at time scale 1 with every sensor on (a few
late at 2); at 4 use 80 x 60 and a lower ``--camera-rate``.

Detections (:meth:`CameraSimulator.detect`): each cylinder of a detected class (default
person) whose silhouette lies in front of the camera (every sample point at optical depth
>= 0.1 m) within ``detection_max_range_m`` (horizontal, camera nadir to the cylinder's axis):
the bounding box of its exact silhouette (64 points on each of the base and top circles plus
the four tangent points of the camera's view), noise added, clipped to the image (lower
corners at 0, the wire's minimum, rather than the image edge -1/2; upper at W - 1/2, H - 1/2),
class = the cylinder's class, confidence 0.9, distance = camera centre to the cylinder's centre
point (axis, half height) plus noise. The box's bottom centre ``((u_min + u_max) / 2, v_max)``
back-projected to the ground (the bbox ISM's IPM foot point): its forward coordinate is
exactly the base circle's nearest (``radius`` short of the axis; with no camera roll an image
row is a line of constant forward distance on the ground), its lateral one the box's u-centre,
which for a person off the optical axis leans outwards (verticals converge below the image):
under 5 mm on the axis, ~3 cm at 3 deg, up to ~15 cm at 15-30 deg off the axis -- what a
detector's box of the whole person gives. Occlusion (between cylinders, by a tall crop) is not
modelled for detections.

Noise (:class:`CameraNoise`, seeded; :meth:`CameraNoise.none` for exact output): a label pixel
is replaced by a uniformly drawn other class of {0, 1, 2, 4} with probability
``label_flip`` (geometric gaps: cost proportional to the pixels flipped); every box corner
coordinate gets N(0, ``bbox_sigma_px``); the distance N(0, ``distance_sigma_m +
distance_sigma_rel * d``).

Timing (:class:`PeriodicStream`, one thread per stream): label images at ``image_rate_hz``
(5) and detection lists at ``detection_rate_hz`` (10) per second of *scenario* time (wall
period ``1 / (rate * time_scale)``), each from ``pose_source(t)`` called with the clock time
``t`` at which the item's frames are sent (the receivers date an image by its frames'
arrival). An image is rendered ahead of that instant (max(half a period, 1.5 x the last
render cost), at most 0.9 periods) and sent on time; None from the pose source skips the
slot. Source address 0x31 (docs/sensor-frames.md).
"""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import can

from fieldgrid.errors import InvalidValueError
from fieldgrid.protocol import camera_frames as cf
from fieldgrid.sim.camera_world import (
    LABEL_BACKGROUND,
    LABEL_CROP,
    LABEL_GROUND,
    LABEL_PERSON,
    CameraScene,
    Cylinder,
)
from fieldgrid.sim.geometry import Pose
from fieldgrid.sim.sensor import PeriodicStream, PoseSource, SensorSimulator

Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]
Rows = list[list[int]]

NOISE_CLASSES = (LABEL_BACKGROUND, LABEL_GROUND, LABEL_CROP, LABEL_PERSON)
MIN_DEPTH_M = 0.1
"""Detections: every silhouette sample point at least this deep in front of the camera."""
SILHOUETTE_SAMPLES = 64


# ---------------------------------------------------------------------- camera model
@dataclass(frozen=True, slots=True)
class Intrinsics:
    """Pinhole intrinsics in label-image pixels (camera_model.h ``PinholeIntrinsics``)."""

    fx: float = 138.6
    fy: float = 138.6
    cx: float = 79.5
    cy: float = 59.5
    width: int = cf.MAX_LABEL_WIDTH
    height: int = cf.MAX_LABEL_HEIGHT

    def __post_init__(self) -> None:
        """Raises ValueError for a size beyond 160 x 120 or non-positive focal lengths."""
        if not (1 <= self.width <= cf.MAX_LABEL_WIDTH and 1 <= self.height <= cf.MAX_LABEL_HEIGHT):
            raise InvalidValueError(
                f"label image {self.width} x {self.height} not within 160 x 120"
            )
        if not (self.fx > 0 and self.fy > 0):
            raise InvalidValueError("focal lengths must be positive")


@dataclass(frozen=True, slots=True)
class CameraMount:
    """Camera pose in base_link: position (m) and URDF roll / pitch / yaw (rad)."""

    x: float = 1.0
    y: float = 0.0
    z: float = 2.0
    roll: float = 0.0
    pitch: float = 0.4363323129985824
    yaw: float = 0.0


def rotation_rpy(roll: float, pitch: float, yaw: float) -> Mat3:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` as rows (lidar_downward.cc ``rotation_rpy``)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return (
        (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        (sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        (-sp, cp * sr, cp * cr),
    )


def base_to_map(pose: Pose, p: Sequence[float]) -> Vec3:
    """A base_link point in the map (the pose is planar: z is unchanged)."""
    sh, ch = math.sin(pose.heading), math.cos(pose.heading)
    return (pose.x + p[0] * sh - p[1] * ch, pose.y + p[0] * ch + p[1] * sh, p[2])


def map_to_base(pose: Pose, p: Sequence[float]) -> Vec3:
    """A map point in base_link."""
    sh, ch = math.sin(pose.heading), math.cos(pose.heading)
    dx, dy = p[0] - pose.x, p[1] - pose.y
    return (dx * sh + dy * ch, -dx * ch + dy * sh, p[2])


@dataclass(frozen=True, slots=True)
class CameraModel:
    """Pinhole camera on a static mount, the same math as ``fg::ism::CameraModel``."""

    intrinsics: Intrinsics = field(default_factory=Intrinsics)
    mount: CameraMount = field(default_factory=CameraMount)
    r_base_optical: Mat3 = field(init=False, repr=False, compare=False)
    """Optical axes (x right, y down, z forward) as columns in base_link (row-major)."""

    def __post_init__(self) -> None:
        """Raises ValueError for a camera at or below the ground."""
        if not self.mount.z > 0:
            raise InvalidValueError("the camera must be above the ground")
        m = self.mount
        r = rotation_rpy(m.roll, m.pitch, m.yaw)
        # R C with C's columns (0,-1,0), (0,0,-1), (1,0,0): columns -r1, -r2, r0 of R
        rbo = tuple((-row[1], -row[2], row[0]) for row in r)
        object.__setattr__(self, "r_base_optical", rbo)

    @property
    def width(self) -> int:
        """Image width, px."""
        return self.intrinsics.width

    @property
    def height(self) -> int:
        """Image height, px."""
        return self.intrinsics.height

    @property
    def position(self) -> Vec3:
        """Camera centre in base_link."""
        return (self.mount.x, self.mount.y, self.mount.z)

    def scaled(self, width: int, height: int) -> CameraModel:
        """The same camera at another label resolution (intrinsics scaled, same mount).

        Pixel centres at integers: ``cx' = (cx + 1/2) W' / W - 1/2`` (likewise cy).
        """
        k = self.intrinsics
        sx, sy = width / k.width, height / k.height
        return CameraModel(
            Intrinsics(k.fx * sx, k.fy * sy, (k.cx + 0.5) * sx - 0.5, (k.cy + 0.5) * sy - 0.5,
                       width, height),
            self.mount,
        )  # fmt: skip

    def to_optical(self, p_base: Sequence[float]) -> Vec3:
        """Optical coordinates (x right, y down, z depth) of a base_link point."""
        d0, d1, d2 = p_base[0] - self.mount.x, p_base[1] - self.mount.y, p_base[2] - self.mount.z
        r = self.r_base_optical
        return (
            r[0][0] * d0 + r[1][0] * d1 + r[2][0] * d2,
            r[0][1] * d0 + r[1][1] * d1 + r[2][1] * d2,
            r[0][2] * d0 + r[1][2] * d1 + r[2][2] * d2,
        )

    def project(self, p_base: Sequence[float]) -> tuple[float, float] | None:
        """Pixel (u, v) of a base_link point; None when not in front (depth <= 0)."""
        x, y, z = self.to_optical(p_base)
        if not z > 0.0:
            return None
        k = self.intrinsics
        return (k.fx * x / z + k.cx, k.fy * y / z + k.cy)

    def ray_base(self, u: float, v: float) -> Vec3:
        """Unit direction of pixel (u, v)'s ray in base_link."""
        k = self.intrinsics
        a, b = (u - k.cx) / k.fx, (v - k.cy) / k.fy
        n = math.sqrt(a * a + b * b + 1.0)
        a, b, c = a / n, b / n, 1.0 / n
        r = self.r_base_optical
        return (
            r[0][0] * a + r[0][1] * b + r[0][2] * c,
            r[1][0] * a + r[1][1] * b + r[1][2] * c,
            r[2][0] * a + r[2][1] * b + r[2][2] * c,
        )

    def pixel_to_plane(self, u: float, v: float, plane_z: float = 0.0) -> Vec3 | None:
        """base_link point where pixel (u, v)'s ray meets the plane z = plane_z, or None."""
        d = self.ray_base(u, v)
        oz = self.mount.z
        if abs(d[2]) < 1e-12:
            return None
        t = (plane_z - oz) / d[2]
        if not t > 0:
            return None
        return (self.mount.x + t * d[0], self.mount.y + t * d[1], plane_z)

    def in_image(self, u: float, v: float) -> bool:
        """True when (u, v) lies in the image: [-1/2, W - 1/2) x [-1/2, H - 1/2)."""
        return -0.5 <= u < self.width - 0.5 and -0.5 <= v < self.height - 0.5

    # map-frame conveniences (planar pose)
    def project_map(self, pose: Pose, p_map: Sequence[float]) -> tuple[float, float] | None:
        """Pixel of a map point seen from ``pose``; None when not in front."""
        return self.project(map_to_base(pose, p_map))

    def centre_map(self, pose: Pose) -> Vec3:
        """Camera centre in the map."""
        return base_to_map(pose, self.position)

    def ray_map(self, pose: Pose, u: float, v: float) -> Vec3:
        """Unit ray direction of pixel (u, v) in the map."""
        d = self.ray_base(u, v)
        sh, ch = math.sin(pose.heading), math.cos(pose.heading)
        return (d[0] * sh - d[1] * ch, d[0] * ch + d[1] * sh, d[2])


# ---------------------------------------------------------------------- rendering
@dataclass(slots=True)
class _RowPlan:
    """The pixels of one image row whose ray can reach a surface within range."""

    u0: int
    gx: list[float]
    gy: list[float]
    tg: list[float]
    """Ground (z = 0) point in base_link and range; inf when beyond max range."""
    kx: list[float]
    ky: list[float]
    tk: list[float]
    """Canopy (z = crop height) point and range (empty lists when the crop height is 0)."""


class LabelRenderer:
    """Per-pixel rays of a static mount, precomputed once; :meth:`render` per pose."""

    def __init__(self, camera: CameraModel, scene: CameraScene, max_range_m: float) -> None:
        """Raises ValueError for a non-positive range or a camera not above the canopy."""
        if not max_range_m > 0:
            raise InvalidValueError("max_range_m must be positive")
        h = scene.crop_height_m
        if not camera.mount.z > h:
            raise InvalidValueError("the camera must be above the crop canopy")
        self.camera, self.scene, self.max_range_m = camera, scene, max_range_m
        w, height = camera.width, camera.height
        cx, cy, cz = camera.position
        self.directions: list[list[Vec3]] = [
            [camera.ray_base(u, v) for u in range(w)] for v in range(height)
        ]
        self.rows: list[_RowPlan | None] = []
        self._ground_over_canopy = cz / (cz - h)
        """Ground range / canopy range of any ray."""
        for v in range(height):
            valid: list[int] = []
            for u, (_dx, _dy, dz) in enumerate(self.directions[v]):
                # the nearest surface a downward ray can meet is the canopy (or the ground)
                if dz < -1e-12 and (h - cz) / dz <= max_range_m:
                    valid.append(u)
            if not valid:
                self.rows.append(None)
                continue
            u0, u1 = valid[0], valid[-1]  # contiguous: a line through a disc, seen in order
            plan = _RowPlan(u0, [], [], [], [], [], [])
            for u in range(u0, u1 + 1):
                dx, dy, dz = self.directions[v][u]
                t = -cz / dz
                plan.gx.append(cx + t * dx)
                plan.gy.append(cy + t * dy)
                plan.tg.append(t if t <= max_range_m else math.inf)
                if h > 0:
                    t = (h - cz) / dz
                    plan.kx.append(cx + t * dx)
                    plan.ky.append(cy + t * dy)
                    plan.tk.append(t)
            self.rows.append(plan)

    # ------------------------------------------------------------------ per pose
    def render(self, pose: Pose, pause: Callable[[], None] | None = None) -> Rows:
        """Label rows ``rows[v][u]`` of the scene seen from ``pose``.

        ``pause`` is called every 8 rows (the simulator passes ``time.sleep(0)``: it hands the
        GIL to a waiting thread, so the LiDAR's scans are not held up by an image).
        """
        w = self.camera.width
        sh, ch = math.sin(pose.heading), math.cos(pose.heading)
        px, py = pose.x, pose.y
        flat = self.scene.crop_height_m == 0
        out: Rows = []
        for v, plan in enumerate(self.rows):
            if pause is not None and v % 8 == 7:
                pause()
            row = [LABEL_BACKGROUND] * w
            if plan is not None:
                if flat:  # every planned pixel's ground point is within range
                    labels = self._classify(plan.gx, plan.gy, (px, py, sh, ch))
                else:
                    labels = self._render_canopy_row(plan, px, py, sh, ch)
                row[plan.u0 : plan.u0 + len(labels)] = labels
            out.append(row)
        if self.scene.cylinders:
            self._overlay_cylinders(out, pose)
        return out

    def _classify(
        self, bx: list[float], by: list[float], frame: tuple[float, float, float, float]
    ) -> list[int]:
        """Ground classes of base_link points (bx, by) seen from ``frame`` (x, y, sin, cos).

        The inner loop: one comprehension, the map point computed in place, no calls.
        """
        px, py, sh, ch = frame
        s = self.scene
        x0, x1, y0, y1 = s.crop_x0, s.crop_x1, s.crop_y0, s.crop_y1
        tram = s.tramlines
        g, c = LABEL_GROUND, LABEL_CROP
        pts = zip(bx, by, strict=True)
        if tram is None:
            return [
                c if x0 <= px + a * sh - b * ch <= x1 and y0 <= py + a * ch + b * sh <= y1 else g
                for a, b in pts
            ]
        lo = (tram.spacing_m - tram.width_m) / 2
        hi = (tram.spacing_m + tram.width_m) / 2
        if tram.period_m is None:
            # tracks: |x - centre| in [lo, hi]
            w0, w1 = tram.centre_x - hi, tram.centre_x - lo
            e0, e1 = tram.centre_x + lo, tram.centre_x + hi
            return [
                c
                if x0 <= (x := px + a * sh - b * ch) <= x1
                and y0 <= py + a * ch + b * sh <= y1
                and not (w0 <= x <= w1 or e0 <= x <= e1)
                else g
                for a, b in pts
            ]
        # q = (x - centre + P/2) mod P lies in [0, P): tracks at q in P/2 +- [lo, hi]
        p = tram.period_m
        hp = p / 2
        m = tram.centre_x - hp
        w0, w1, e0, e1 = hp - hi, hp - lo, hp + lo, hp + hi
        return [
            c
            if x0 <= (x := px + a * sh - b * ch) <= x1
            and y0 <= py + a * ch + b * sh <= y1
            and not (w0 <= (q := (x - m) % p) <= w1 or e0 <= q <= e1)
            else g
            for a, b in pts
        ]

    def _render_canopy_row(
        self, plan: _RowPlan, px: float, py: float, sh: float, ch: float
    ) -> list[int]:
        """Canopy-top labels, then the rays that pass the canopy height off the crop."""
        labels = self._classify(plan.kx, plan.ky, (px, py, sh, ch))
        s = self.scene
        x0, x1, y0, y1 = s.crop_x0, s.crop_x1, s.crop_y0, s.crop_y1
        r_max, crop, bare = self.max_range_m, LABEL_CROP, LABEL_GROUND
        # crop at the canopy point: the canopy top (within range by construction)
        for i in [i for i, lab in enumerate(labels) if lab != crop]:
            tg = plan.tg[i]
            a, b = plan.gx[i], plan.gy[i]
            xb, yb = px + a * sh - b * ch, py + a * ch + b * sh
            if tg != math.inf and s.ground_class(xb, yb) == crop:
                labels[i] = crop  # the ground point is under the crop: the side wall, nearer
                continue
            a, b = plan.kx[i], plan.ky[i]
            xa, ya = px + a * sh - b * ch, py + a * ch + b * sh
            if (
                (xa < x0 and xb < x0) or (xa > x1 and xb > x1)
                or (ya < y0 and yb < y0) or (ya > y1 and yb > y1)
            ):  # fmt: skip
                labels[i] = bare if tg != math.inf else LABEL_BACKGROUND
                continue
            e = s.canopy_entry(xa, ya, xb, yb)
            if e is not None:
                tk = plan.tk[i]
                t_end = tk * self._ground_over_canopy
                labels[i] = crop if tk + e * (t_end - tk) <= r_max else LABEL_BACKGROUND
            else:
                labels[i] = bare if tg != math.inf else LABEL_BACKGROUND
        return labels

    def surface_range(self, pose: Pose, u: int, v: int) -> float:
        """Range of pixel (u, v)'s ground / crop hit, inf when none within range."""
        hit = self.scene.surface_hit(
            self.camera.centre_map(pose), self._ray_map(pose, u, v), self.max_range_m
        )
        return math.inf if hit is None else hit.range_m

    def _ray_map(self, pose: Pose, u: int, v: int) -> Vec3:
        dx, dy, dz = self.directions[v][u]
        sh, ch = math.sin(pose.heading), math.cos(pose.heading)
        return (dx * sh - dy * ch, dx * ch + dy * sh, dz)

    def _overlay_cylinders(self, out: Rows, pose: Pose) -> None:
        cam = self.camera
        w, h = cam.width, cam.height
        origin = cam.centre_map(pose)
        sh, ch = math.sin(pose.heading), math.cos(pose.heading)
        flat = self.scene.crop_height_m == 0
        for cyl in self.scene.cylinders:
            box = silhouette_box(cam, pose, cyl, min_depth=1e-6)
            if box is None:
                if not _may_be_visible(cam, pose, cyl, self.max_range_m):
                    continue
                u_lo, v_lo, u_hi, v_hi = 0, 0, w - 1, h - 1
            else:
                u_lo = max(0, math.floor(box[0]) - 1)
                v_lo = max(0, math.floor(box[1]) - 1)
                u_hi = min(w - 1, math.ceil(box[2]) + 1)
                v_hi = min(h - 1, math.ceil(box[3]) + 1)
            for v in range(v_lo, v_hi + 1):
                dirs, row, plan = self.directions[v], out[v], self.rows[v]
                for u in range(u_lo, u_hi + 1):
                    dx, dy, dz = dirs[u]
                    d = (dx * sh - dy * ch, dx * ch + dy * sh, dz)
                    t = cyl.hit(origin, d, self.max_range_m)
                    if t is None:
                        continue
                    inside = plan is not None and plan.u0 <= u < plan.u0 + len(plan.tg)
                    if flat:
                        t_s = plan.tg[u - plan.u0] if plan is not None and inside else math.inf
                    elif plan is not None and inside and t < plan.tk[u - plan.u0]:
                        t_s = math.inf  # above the canopy: before any crop or ground
                    else:
                        hit = self.scene.surface_hit(origin, d, self.max_range_m)
                        t_s = math.inf if hit is None else hit.range_m
                    # other cylinders were drawn already: this one only where it is the nearest
                    if t < t_s and self._nearest_cylinder(origin, d, t, cyl):
                        row[u] = cyl.cls

    def _nearest_cylinder(self, origin: Vec3, d: Vec3, t: float, cyl: Cylinder) -> bool:
        for other in self.scene.cylinders:
            if other is not cyl:
                t_o = other.hit(origin, d, t)
                if t_o is not None and t_o < t:
                    return False
        return True


def _yield_gil() -> None:
    time.sleep(0)


def _may_be_visible(cam: CameraModel, pose: Pose, cyl: Cylinder, max_range: float) -> bool:
    """Coarse: the cylinder is near enough and not wholly behind the camera."""
    centre = cam.centre_map(pose)
    if math.hypot(cyl.x - centre[0], cyl.y - centre[1]) - cyl.radius > max_range:
        return False
    points = _silhouette_points(cam, pose, cyl)
    return any(cam.to_optical(map_to_base(pose, p))[2] > 0 for p in points)


def _silhouette_points(cam: CameraModel, pose: Pose, cyl: Cylinder) -> list[Vec3]:
    """Points of the base and top circles (map): 64 each plus the view's tangent points."""
    angles = [2 * math.pi * k / SILHOUETTE_SAMPLES for k in range(SILHOUETTE_SAMPLES)]
    c = cam.centre_map(pose)
    dx, dy = c[0] - cyl.x, c[1] - cyl.y
    d = math.hypot(dx, dy)
    if d > cyl.radius:
        toward = math.atan2(dy, dx)
        spread = math.acos(cyl.radius / d)
        angles += [toward - spread, toward + spread]
    pts: list[Vec3] = []
    for z in (0.0, cyl.height):
        pts.extend(
            (cyl.x + cyl.radius * math.cos(a), cyl.y + cyl.radius * math.sin(a), z) for a in angles
        )
    return pts


def silhouette_box(
    cam: CameraModel, pose: Pose, cyl: Cylinder, min_depth: float = MIN_DEPTH_M
) -> tuple[float, float, float, float] | None:
    """Unclipped image bounding box (u_min, v_min, u_max, v_max) of the cylinder's silhouette.

    None when any sample point is shallower than ``min_depth`` (the projection would wrap).
    """
    us: list[float] = []
    vs: list[float] = []
    k = cam.intrinsics
    for p in _silhouette_points(cam, pose, cyl):
        x, y, z = cam.to_optical(map_to_base(pose, p))
        if not z >= min_depth:
            return None
        us.append(k.fx * x / z + k.cx)
        vs.append(k.fy * y / z + k.cy)
    return (min(us), min(vs), max(us), max(vs))


def clip_box(
    box: tuple[float, float, float, float], width: int, height: int
) -> tuple[float, float, float, float] | None:
    """``box`` clipped to the image; None when outside.

    The image spans [-1/2, W - 1/2] x [-1/2, H - 1/2] (pixel centres at integers), the wire's
    corners start at 0: lower corners are clipped at 0, upper ones at W - 1/2, H - 1/2.
    """
    if box[2] <= -0.5 or box[3] <= -0.5:
        return None
    u0, v0 = max(box[0], 0.0), max(box[1], 0.0)
    u1, v1 = min(box[2], width - 0.5), min(box[3], height - 0.5)
    if u0 >= u1 or v0 >= v1:
        return None
    return (u0, v0, u1, v1)


# ---------------------------------------------------------------------- noise, results
@dataclass(frozen=True, slots=True)
class CameraNoise:
    """Seeded noise (see the module docstring)."""

    label_flip: float = 0.0
    bbox_sigma_px: float = 0.5
    distance_sigma_m: float = 0.05
    distance_sigma_rel: float = 0.02

    def __post_init__(self) -> None:
        """Raises ValueError for a probability outside [0, 1) or a negative sigma."""
        if not 0 <= self.label_flip < 1:
            raise InvalidValueError("label_flip must be in [0, 1)")
        if min(self.bbox_sigma_px, self.distance_sigma_m, self.distance_sigma_rel) < 0:
            raise InvalidValueError("noise sigmas must be >= 0")

    @classmethod
    def none(cls) -> CameraNoise:
        """Exact labels, boxes and distances."""
        return cls(0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class SimDetection:
    """A simulated detection: what is sent and the object it came from."""

    detection: cf.Detection
    box_px: tuple[float, float, float, float]
    """Clipped box before the wire's rounding."""
    distance_m: float | None
    cylinder: Cylinder
    true_distance_m: float


@dataclass(frozen=True, slots=True)
class LabelImageResult:
    """One rendered image: its sequence number, clock time, pose and rows."""

    seq: int
    time_s: float
    pose: Pose
    rows: Rows


@dataclass(frozen=True, slots=True)
class DetectionListResult:
    """One detection list."""

    seq: int
    time_s: float
    pose: Pose
    detections: tuple[SimDetection, ...]


# ---------------------------------------------------------------------- simulator
@dataclass
class CameraSimulator(SensorSimulator):
    """Renders label images and detection lists of ``scene`` and sends them on ``bus``.

    :meth:`render` / :meth:`detect` compute single items (no sending);
    :meth:`run_images` / :meth:`run_detections` run one stream on schedule in the calling
    thread (tests, with an injected ``clock`` / ``sleep``); :meth:`start` / :meth:`stop` run
    both streams in background threads. A rate of 0 disables that stream.
    """

    bus: can.BusABC | None
    scene: CameraScene = field(default_factory=CameraScene)
    camera: CameraModel = field(default_factory=CameraModel)
    image_rate_hz: float = 5.0
    detection_rate_hz: float = 10.0
    time_scale: float = 1.0
    seed: int = 0
    noise: CameraNoise = field(default_factory=CameraNoise)
    address: int = cf.DEFAULT_CAMERA_ADDRESS
    max_range_m: float = 50.0
    detection_max_range_m: float = 30.0
    detection_classes: frozenset[int] = frozenset({LABEL_PERSON})
    confidence: float = 0.9
    send_distance: bool = True
    clock: Callable[[], float] = time.monotonic
    sleep: Callable[[float], None] | None = None
    KIND: ClassVar[str] = "camera simulator"

    def __post_init__(self) -> None:
        """Raises ValueError for negative rates, a non-positive time scale or range."""
        super().__post_init__()
        if self.image_rate_hz < 0 or self.detection_rate_hz < 0 or self.time_scale <= 0:
            raise InvalidValueError("rates must be >= 0 and time_scale positive")
        self.renderer = LabelRenderer(self.camera, self.scene, self.max_range_m)
        self._label_rng = random.Random(f"{self.seed}:labels")  # noqa: S311 - simulation
        self._box_rng = random.Random(f"{self.seed}:detections")  # noqa: S311
        self._image_seq = 0
        self._list_seq = 0
        self._threaded = False
        self.images_sent = 0
        self.lists_sent = 0
        self.image_frames_sent = 0
        self.detection_frames_sent = 0
        self.last_image: LabelImageResult | None = None
        self.last_list: DetectionListResult | None = None
        self.image_stream: PeriodicStream[LabelImageResult] | None = None
        self.detection_stream: PeriodicStream[DetectionListResult] | None = None
        if self.image_rate_hz > 0:
            self.image_stream = self._stream(
                "camera-images", self.image_rate_hz, self.image, self.send_image, min_lead=0.5
            )
        if self.detection_rate_hz > 0:
            self.detection_stream = self._stream(
                "camera-detections", self.detection_rate_hz, self.detection_list,
                self.send_detections,
            )  # fmt: skip

    # ------------------------------------------------------------------ items
    def render(self, pose: Pose) -> Rows:
        """The label image from ``pose`` (label noise applied, sends nothing)."""
        rows = self.renderer.render(pose, _yield_gil if self._threaded else None)
        p = self.noise.label_flip
        if p > 0:
            self._flip_labels(rows, p)
        return rows

    def _flip_labels(self, rows: Rows, p: float) -> None:
        rng, w = self._label_rng, self.camera.width
        n = w * len(rows)
        log_q = math.log1p(-p)
        k = -1
        while True:
            k += 1 + int(math.log(1.0 - rng.random()) / log_q)  # geometric gap
            if k >= n:
                return
            row = rows[k // w]
            old = row[k % w]
            row[k % w] = rng.choice([c for c in NOISE_CLASSES if c != old])

    def detect(self, pose: Pose) -> list[SimDetection]:
        """The detections from ``pose`` (noise applied, at most 32, nearest first)."""
        cam, noise, rng = self.camera, self.noise, self._box_rng
        centre = cam.centre_map(pose)
        found: list[SimDetection] = []
        for cyl in self.scene.cylinders:
            if cyl.cls not in self.detection_classes:
                continue
            if math.hypot(cyl.x - centre[0], cyl.y - centre[1]) > self.detection_max_range_m:
                continue
            box = silhouette_box(cam, pose, cyl)
            if box is None:
                continue
            if noise.bbox_sigma_px > 0:
                s = noise.bbox_sigma_px
                box = (box[0] + rng.gauss(0.0, s), box[1] + rng.gauss(0.0, s),
                       box[2] + rng.gauss(0.0, s), box[3] + rng.gauss(0.0, s))  # fmt: skip
                box = (min(box[0], box[2]), min(box[1], box[3]),
                       max(box[0], box[2]), max(box[1], box[3]))  # fmt: skip
            clipped = clip_box(box, cam.width, cam.height)
            if clipped is None:
                continue
            true_d = math.dist(centre, (cyl.x, cyl.y, cyl.height / 2))
            dist: float | None = None
            if self.send_distance:
                sigma = noise.distance_sigma_m + noise.distance_sigma_rel * true_d
                dist = max(true_d + (rng.gauss(0.0, sigma) if sigma > 0 else 0.0), 0.0)
            det = cf.Detection.from_values(cyl.cls, self.confidence, clipped, dist)
            found.append(SimDetection(det, clipped, dist, cyl, true_d))
        found.sort(key=lambda d: d.true_distance_m)
        return found[: cf.MAX_DETECTIONS]

    def image(self, pose: Pose, time_s: float = 0.0) -> LabelImageResult:
        """Render an image and give it the next image sequence number."""
        result = LabelImageResult(self._image_seq, time_s, pose, self.render(pose))
        self._image_seq = (self._image_seq + 1) % 256
        return result

    def detection_list(self, pose: Pose, time_s: float = 0.0) -> DetectionListResult:
        """Detect and give the list the next list sequence number."""
        result = DetectionListResult(self._list_seq, time_s, pose, tuple(self.detect(pose)))
        self._list_seq = (self._list_seq + 1) % 256
        return result

    def image_frames(self, image: LabelImageResult) -> list[can.Message]:
        """The label image frames of ``image`` (PGN 0xFF21)."""
        return cf.encode_label_image(image.seq, image.rows, source=self.address)

    def list_frames(self, lst: DetectionListResult) -> list[can.Message]:
        """The detection list frames (PGN 0xFF22)."""
        return cf.encode_detection_list(
            lst.seq, [d.detection for d in lst.detections], source=self.address
        )

    def send_image(self, image: LabelImageResult) -> int:
        """Send an image's frames back to back; returns the frames sent."""
        sent = sum(self._send_frame(msg) for msg in self.image_frames(image))
        self.image_frames_sent += sent
        self.images_sent += 1
        self.last_image = image
        return sent

    def send_detections(self, lst: DetectionListResult) -> int:
        """Send a detection list's frames; returns the frames sent."""
        sent = sum(self._send_frame(msg) for msg in self.list_frames(lst))
        self.detection_frames_sent += sent
        self.lists_sent += 1
        self.last_list = lst
        return sent

    # ------------------------------------------------------------------ schedule
    def run_images(self, pose_source: PoseSource, *, images: int | None = None) -> None:
        """Run the image stream in the calling thread (``images`` slots, or until stopped)."""
        if self.image_stream is not None:
            self.image_stream.run(pose_source, slots=images)

    def run_detections(self, pose_source: PoseSource, *, lists: int | None = None) -> None:
        """Run the detection stream in the calling thread."""
        if self.detection_stream is not None:
            self.detection_stream.run(pose_source, slots=lists)

    @property
    def streams(self) -> list[PeriodicStream[Any]]:
        """The image and the detection stream (those with a rate)."""
        return [s for s in (self.image_stream, self.detection_stream) if s is not None]

    def start(self, pose_source: PoseSource) -> None:
        """Run both streams in daemon threads. Raises RuntimeError if already running."""
        # rendering beside another thread: hand the GIL over every few rows
        self._threaded = True
        super().start(pose_source)
