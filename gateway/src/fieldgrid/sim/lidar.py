r"""Simulated downward-facing 2D LiDAR (paper Fig. 2) sending real scan frames on the sensor bus.

Mount geometry, in the paper's terms (Sec. III.A.1, Eq. 3) and the REP-103 vehicle frame
``base_link`` (x forward, y left, z up; origin = the simulator's reference point on the ground):

    X_S = Rx(xi) Ry(phi) Rz(gamma) (S, 0, 0)^T + T

        = ( c_phi c_gamma,
            c_xi s_gamma + c_gamma s_phi s_xi,
            s_xi s_gamma - c_gamma s_phi c_xi ) S + T

* ``S``: measured range (m), sent in mm.
* ``gamma``: beam angle in the scan plane, ``gamma_k = start_angle + k * increment`` for beam
  index ``k = 0 .. beam_count - 1`` (the index the frames carry); positive turns the beam
  towards +y (left), so beam 0 is the rightmost.
* ``phi``: mount pitch, positive tilts the beam *down* (``Ry`` with the usual sign: at
  gamma = 0 the beam is ``(cos phi, 0, -sin phi)``).
* ``xi``: mount roll about the vehicle x axis, applied last (outermost). With both roll and
  pitch non-zero this is *not* URDF ``rpy`` order (that is ``Rz Ry Rx``); the default roll is 0.
* ``T = (x, y, z)``: scanner origin in ``base_link``. There is no mount yaw (Eq. 3 has none).

Defaults (:class:`LidarMount`, :class:`ScanGeometry`): ``T = (1.5, 0, 2.0)`` m, ``phi = 30 deg``
(0.5235988 rad), ``xi = 0``; 541 beams, ``start_angle = -45 deg`` (-0.7853982 rad),
``increment = 90 deg / 540`` (0.0029088821 rad), max range 30 m. So on flat ground the central
beam has ``S = z / sin phi = 4.0`` m and hits 3.464 m ahead of the scanner (4.964 m ahead of
the reference point); beam ``k`` hits at lateral ``y = z tan(gamma) / sin(phi)``, i.e. +-4 m at
the ends (an 8 m wide scan line, range 5.657 m at the ends).

Noise (:class:`LidarNoise`, all Gaussian, seeded): range ``sigma_s`` (0.02 m) per beam; mount
angles ``sigma_phi`` (0.02 rad), ``sigma_gamma`` (0.005 rad), ``sigma_xi`` (0.01 rad) and
mount translation ``sigma_x = sigma_y = sigma_z`` (0.01 m), drawn once per scan
(``jitter="scan"``: the vibrating mount) or per beam (``jitter="beam"``: the paper's
independent-per-measurement model; same marginal distribution per point). The ray is cast
along the *jittered* beam from the jittered origin; the frame reports the nominal beam index
and the noisy range, as a real scanner would. The class byte is the world class at the hit
(1 ground, 2 crop, 3 obstacle), replaced by a uniformly drawn other class with probability
``misclassification``; ``send_classes=False`` sends 0 (the daemon then classifies by height).
No hit within ``max_range_m`` -> 0xFFFF; with probability ``error_rate`` a beam is 0xFFFE.

Timing: ``rate_hz`` (25) scans per second of *scenario* time, i.e. one scan every
``1 / (rate_hz * time_scale)`` s of wall time, all ``ceil(beam_count / 19)`` frames back to back.
The vehicle pose comes from a ``pose_source(t) -> Pose | None`` called with the clock time at
which the scan's frames are sent (``Simulator.pose_at_time`` extrapolates the simulator's last
tick to that instant); None skips the scan (no sequence number used). The receiver dates a scan
by the arrival of its frames (fieldgridd: the last frame's receive time), so the rays are cast
*ahead* of the send time (half a period, or 1.5 x the smoothed cost of a scan when more, at
most 0.9 periods) with the pose at the send time, and the frames go out on time: a scan is not
displaced by the ~7 ms of Python its 541 rays cost (3 cm at 4 m/s). A scan that is still not
ready a quarter period after its slot is dropped (``dropped_late``; it takes no sequence
number), as a real driver drops one that missed its slot
(:class:`fieldgrid.sim.sensor.PeriodicStream`).

Ranges come from the world's ``raycast`` (:class:`fieldgrid.sim.world.FieldWorld` or
:class:`~fieldgrid.sim.world.HarvestWorld`, any :class:`~fieldgrid.sim.world.World`; exact, bounded
work per beam);
``method="march"`` uses the generic bounded ray-marcher :func:`fieldgrid.sim.world.raymarch`
against the world's height field instead (slow; for cross-checks).
"""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

import can

from fieldgrid.errors import InvalidValueError
from fieldgrid.protocol import sensor_frames as sf
from fieldgrid.sim.geometry import Pose
from fieldgrid.sim.sensor import PeriodicStream, PoseSource, SensorSimulator
from fieldgrid.sim.world import FieldWorld, Hit, World, raymarch

CLASSES = (sf.CLASS_GROUND, sf.CLASS_CROP, sf.CLASS_OBSTACLE)


@dataclass(frozen=True, slots=True)
class LidarMount:
    """Scanner pose in ``base_link``: ``T = (x, y, z)`` m, roll ``xi`` and pitch ``phi`` rad."""

    x: float = 1.5
    y: float = 0.0
    z: float = 2.0
    roll: float = 0.0
    pitch: float = math.radians(30.0)


@dataclass(frozen=True, slots=True)
class ScanGeometry:
    """Beam angles ``start_angle + k * increment`` (rad), ``k < beam_count``; max range (m)."""

    beam_count: int = 541
    start_angle: float = -math.pi / 4
    increment: float = (math.pi / 2) / 540
    max_range_m: float = 30.0

    def __post_init__(self) -> None:
        """Raises ValueError for no beams, more than 1081 (the daemon's capacity) or range."""
        if not 1 <= self.beam_count <= 1081 or not 0 < self.max_range_m <= 65.0:
            raise InvalidValueError(f"invalid scan geometry {self}")

    def angle(self, k: int) -> float:
        """Nominal angle of beam ``k``."""
        return self.start_angle + k * self.increment

    @property
    def frames_per_scan(self) -> int:
        """Frames of one scan (19 beams each)."""
        return -(-self.beam_count // sf.MAX_BEAMS_PER_FRAME)


@dataclass(frozen=True, slots=True)
class LidarNoise:
    """Gaussian noise sigmas (m, rad) and class / error rates; see the module docstring."""

    sigma_s: float = 0.02
    sigma_phi: float = 0.02
    sigma_gamma: float = 0.005
    sigma_xi: float = 0.01
    sigma_x: float = 0.01
    sigma_y: float = 0.01
    sigma_z: float = 0.01
    jitter: Literal["scan", "beam"] = "scan"
    misclassification: float = 0.0
    error_rate: float = 0.0

    @classmethod
    def none(cls) -> LidarNoise:
        """No noise at all (exact ranges and classes)."""
        return cls(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class Scan:
    """One simulated scan: what was sent (``beams``) and the true hit of each beam."""

    seq: int
    time_s: float
    pose: Pose
    beams: tuple[sf.Beam, ...]
    hits: tuple[Hit | None, ...]


def beam_direction(phi: float, gamma: float, xi: float) -> tuple[float, float, float]:
    """Unit beam direction in ``base_link``: ``Rx(xi) Ry(phi) Rz(gamma) (1, 0, 0)^T`` (Eq. 3)."""
    cp, sp = math.cos(phi), math.sin(phi)
    cg, sg = math.cos(gamma), math.sin(gamma)
    cx, sx = math.cos(xi), math.sin(xi)
    return (cp * cg, cx * sg + cg * sp * sx, sx * sg - cg * sp * cx)


def vehicle_to_map(pose: Pose, x: float, y: float) -> tuple[float, float]:
    """A ``base_link`` (forward, left) vector's map (east, north) components, no translation."""
    sh, ch = math.sin(pose.heading), math.cos(pose.heading)
    return (x * sh - y * ch, x * ch + y * sh)


@dataclass
class LidarSimulator(SensorSimulator):
    """Scans ``world`` from a vehicle pose and sends the scans as frames on ``bus``.

    Use :meth:`scan` / :meth:`send_scan` for single scans, :meth:`run` to scan on schedule in
    the calling thread, or :meth:`start` / :meth:`stop` for a background thread. ``clock`` and
    ``sleep`` can be injected (tests); by default the thread sleeps on its stop event.
    """

    bus: can.BusABC | None
    world: World = field(default_factory=FieldWorld)
    mount: LidarMount = field(default_factory=LidarMount)
    rate_hz: float = 25.0
    time_scale: float = 1.0
    seed: int = 0
    geometry: ScanGeometry = field(default_factory=ScanGeometry)
    noise: LidarNoise = field(default_factory=LidarNoise)
    address: int = sf.DEFAULT_LIDAR_ADDRESS
    send_classes: bool = True
    method: Literal["raycast", "march"] = "raycast"
    clock: Callable[[], float] = time.monotonic
    sleep: Callable[[float], None] | None = None
    KIND: ClassVar[str] = "LiDAR simulator"

    def __post_init__(self) -> None:
        """Raises ValueError for a non-positive rate or time scale."""
        super().__post_init__()
        self._rng = random.Random(self.seed)  # noqa: S311 - simulation noise, not crypto
        self._seq = 0
        # The rays are cast at least half a period ahead, with the pose at the send time.
        self.stream = self._stream(
            "lidar-sim", self.rate_hz, self.scan, self.send_scan, min_lead=0.5
        )
        self.scans_sent = 0
        self.frames_sent = 0
        self.last_scan: Scan | None = None

    @property
    def period_s(self) -> float:
        """Wall time between scans."""
        return self.stream.period_s

    # ------------------------------------------------------------------ scanning
    def scan(self, pose: Pose, time_s: float = 0.0) -> Scan:
        """Simulate one scan from ``pose``, numbered as the next scan sent (sends nothing).

        The number is taken by :meth:`send_scan`, so a scan that is dropped (too late for its
        slot) leaves no gap in the sequence on the bus.
        """
        noise, rng, geo, mount = self.noise, self._rng, self.geometry, self.mount
        gauss = rng.gauss

        def draw() -> tuple[float, float, float, float, float, float]:
            return (
                mount.pitch + gauss(0.0, noise.sigma_phi),
                gauss(0.0, noise.sigma_gamma),
                mount.roll + gauss(0.0, noise.sigma_xi),
                mount.x + gauss(0.0, noise.sigma_x),
                mount.y + gauss(0.0, noise.sigma_y),
                mount.z + gauss(0.0, noise.sigma_z),
            )

        per_beam = noise.jitter == "beam"
        jitter = draw()
        sh, ch = math.sin(pose.heading), math.cos(pose.heading)
        beams: list[sf.Beam] = []
        hits: list[Hit | None] = []
        for k in range(geo.beam_count):
            if per_beam or k == 0:
                if per_beam:
                    jitter = draw()
                phi, d_gamma, xi, tx, ty, tz = jitter
                cp, sp, cx, sx = math.cos(phi), math.sin(phi), math.cos(xi), math.sin(xi)
                origin = (pose.x + tx * sh - ty * ch, pose.y + tx * ch + ty * sh, tz)
            gamma = geo.start_angle + k * geo.increment + d_gamma
            cg, sg = math.cos(gamma), math.sin(gamma)
            # Eq. 3 direction in base_link, then rotated by the heading into the map
            dvx, dvy, dvz = cp * cg, cx * sg + cg * sp * sx, sx * sg - cg * sp * cx
            hit = self._cast(origin, (dvx * sh - dvy * ch, dvx * ch + dvy * sh, dvz))
            hits.append(hit)
            beams.append(self._measure(hit))
        return Scan(self._seq, time_s, pose, tuple(beams), tuple(hits))

    def _cast(
        self, origin: tuple[float, float, float], direction: tuple[float, float, float]
    ) -> Hit | None:
        max_range = self.geometry.max_range_m
        if self.method == "raycast":
            return self.world.raycast(origin, direction, max_range)
        t = raymarch(self.world.height, origin, direction, max_range, step_m=0.005)
        if t is None:
            return None
        x, y = origin[0] + t * direction[0], origin[1] + t * direction[1]
        # the class of the surface the ray reached: nudge along the ray into the surface
        cls = self.world.class_at(x + 1e-6 * direction[0], y + 1e-6 * direction[1])
        return Hit(t, x, y, origin[2] + t * direction[2], cls)

    def _measure(self, hit: Hit | None) -> sf.Beam:
        noise, rng = self.noise, self._rng
        if hit is None:
            return sf.Beam(sf.RANGE_NO_RETURN, sf.CLASS_NONE)
        if noise.error_rate and rng.random() < noise.error_rate:
            return sf.Beam(sf.RANGE_ERROR, sf.CLASS_NONE)
        measured = hit.range_m + (rng.gauss(0.0, noise.sigma_s) if noise.sigma_s else 0.0)
        if measured > self.geometry.max_range_m:
            return sf.Beam(sf.RANGE_NO_RETURN, sf.CLASS_NONE)
        cls = hit.cls
        if noise.misclassification and rng.random() < noise.misclassification:
            cls = rng.choice([c for c in CLASSES if c != cls])
        return sf.Beam(sf.range_to_mm(measured), cls if self.send_classes else sf.CLASS_NONE)

    def frames(self, scan: Scan) -> list[can.Message]:
        """The frames of ``scan`` (29 for 541 beams)."""
        return sf.encode_scan(scan.seq, scan.beams, source=self.address)

    def send_scan(self, scan: Scan) -> int:
        """Send ``scan``'s frames back to back; returns the number sent (errors are counted)."""
        if self.bus is None:
            return 0
        sent = sum(self._send_frame(msg) for msg in self.frames(scan))
        self.frames_sent += sent
        self.scans_sent += 1
        self.last_scan = scan
        self._seq = (scan.seq + 1) % 256
        return sent

    # ------------------------------------------------------------------ schedule
    @property
    def streams(self) -> list[PeriodicStream[Any]]:
        """The scan stream."""
        return [self.stream]

    def run(self, pose_source: PoseSource, *, scans: int | None = None) -> None:
        """Scan on schedule until :meth:`stop` (or ``scans`` scan slots have passed)."""
        self.stream.run(pose_source, slots=scans)
