r"""Simulated ultrasonic (or IR) cone sensors sending reading frames (PGN 0xFF23).

Each sensor (:class:`UltrasonicMount`, the daemon's ``[[ultrasonic.sensors]]`` model,
``firmware/ism/ultrasonic/ultrasonic_ipf.h``) is planar: a mount point (x forward, y left in
``base_link``), a cone axis ``yaw`` counter-clockwise from forward, a half-angle and a maximum
range. Height and tilt are not modelled (the slant range is the horizontal range), as in the
ISM.

Reading (:meth:`UltrasonicSimulator.read`): the *nearest reflector in the cone*, the smallest
horizontal distance from the mount point to any point of a scene cylinder (people, posts:
:class:`~fieldgrid.sim.camera_world.Cylinder`) that lies inside the cone (bearing within
``half_angle`` of the axis) -- exact: the disc's nearest point when its bearing is inside the
cone, otherwise the first intersection of a cone edge with the circle (the cone is convex for
half-angles below 90 deg, so the minimum is on its boundary), 0 when the mount point is inside a
cylinder. Nothing within ``max_range_m`` -> no echo. The ground is not a reflector.

Noise (seeded): the echo's range gets N(0, ``sigma_range_m + sigma_range_relative * r``), clamped
at 0; a noisy range beyond ``max_range_m`` becomes no echo; with probability ``miss_probability``
an echo is swallowed (no echo). Ranges are sent in mm (rounded).

Timing: every sensor reads at ``rate_hz`` (10) per scenario second, the frames of one slot
back to back in sensor order (sensor index = position in ``mounts``, the n-th
``[[ultrasonic.sensors]]`` table of the daemon), each sensor with its own uint8 sequence
number; the pose is the one at the send instant (``pose_source(t)``, like the LiDAR), the
readings cost microseconds and are computed just before. Source address 0x32
(docs/sensor-frames.md). With a ``sink`` the readings go to it instead of the bus (the CANopen
distance sensors of :mod:`fieldgrid.sim.canopen_sensors`).

Default mounts (:data:`DEFAULT_MOUNTS`): two forward-looking sensors on the front of a tractor
(3.5 m ahead of the reference point, 0.5 m either side), two sideways on the cab (2.0 m ahead,
1.0 m left / right, looking left / right); each 20 deg half-angle, 4 m range,
sigma 2 cm + 1 %.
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
from fieldgrid.sim.camera_world import CameraScene, Cylinder
from fieldgrid.sim.geometry import Pose
from fieldgrid.sim.sensor import PeriodicStream, PoseSource, SensorSimulator


@dataclass(frozen=True, slots=True)
class UltrasonicMount:
    """A cone sensor in base_link (the daemon's ``[[ultrasonic.sensors]]`` keys)."""

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0
    """Cone axis, rad, counter-clockwise from base_link x."""
    half_angle: float = math.radians(20.0)
    max_range_m: float = 4.0
    sigma_range_m: float = 0.02
    sigma_range_relative: float = 0.01

    def __post_init__(self) -> None:
        """Raises ValueError for a half-angle outside (0, 80 deg] or a non-positive range."""
        if not 0 < self.half_angle <= math.radians(80.0) + 1e-12:
            raise InvalidValueError("half_angle must be in (0, 80 deg]")
        if not self.max_range_m > 0 or min(self.sigma_range_m, self.sigma_range_relative) < 0:
            raise InvalidValueError(f"invalid ultrasonic mount {self}")

    def sigma_at(self, range_m: float) -> float:
        """Range 1-sigma at ``range_m``."""
        return self.sigma_range_m + self.sigma_range_relative * range_m


DEFAULT_MOUNTS = (
    UltrasonicMount(3.5, 0.5, 0.0),
    UltrasonicMount(3.5, -0.5, 0.0),
    UltrasonicMount(2.0, 1.0, math.pi / 2),
    UltrasonicMount(2.0, -1.0, -math.pi / 2),
)


def _wrap(a: float) -> float:
    return (a + math.pi) % math.tau - math.pi


def cone_distance(
    sx: float, sy: float, axis: float, half_angle: float, cyl: Cylinder
) -> float | None:
    """Distance from (sx, sy) to the nearest point of ``cyl``'s disc inside the cone, or None.

    ``axis`` is the cone axis's map angle (counter-clockwise from east). Exact (see module).
    """
    rx, ry = cyl.x - sx, cyl.y - sy
    d = math.hypot(rx, ry)
    r = cyl.radius
    if d <= r:
        return 0.0
    if abs(_wrap(math.atan2(ry, rx) - axis)) <= half_angle:
        return d - r
    best: float | None = None
    for edge in (axis - half_angle, axis + half_angle):
        ex, ey = math.cos(edge), math.sin(edge)
        b = rx * ex + ry * ey
        if b <= 0:
            continue
        perp2 = d * d - b * b
        if perp2 > r * r:
            continue
        t = b - math.sqrt(r * r - perp2)
        if best is None or t < best:
            best = t
    return best


@dataclass(frozen=True, slots=True)
class UltrasonicReading:
    """One sensor's reading: the geometric truth and what is sent."""

    sensor: int
    seq: int
    true_range_m: float | None
    """Nearest reflector in the cone within range, None: none."""
    range_m: float | None
    """Sent (noisy) range, None: no echo."""
    target: Cylinder | None

    @property
    def frame(self) -> cf.UltrasonicFrame:
        """The reading as a frame (without the source address)."""
        if self.range_m is None:
            return cf.UltrasonicFrame(self.sensor, self.seq, cf.UltrasonicStatus.NO_ECHO)
        mm = min(round(self.range_m * 1000.0), cf.ULTRASONIC_MAX_VALID_MM)
        return cf.UltrasonicFrame(self.sensor, self.seq, cf.UltrasonicStatus.ECHO, mm)


@dataclass(frozen=True, slots=True)
class UltrasonicSlot:
    """The readings of all sensors in one slot."""

    time_s: float
    pose: Pose
    readings: tuple[UltrasonicReading, ...]


@dataclass
class UltrasonicSimulator(SensorSimulator):
    """Reads the scene's cylinders with cone sensors and sends PGN 0xFF23 frames on ``bus``.

    :meth:`read` for single slots, :meth:`run` on schedule in the calling thread (tests, with
    an injected ``clock`` / ``sleep``), :meth:`start` / :meth:`stop` for a background thread.
    """

    bus: can.BusABC | None
    scene: CameraScene = field(default_factory=CameraScene)
    mounts: Sequence[UltrasonicMount] = DEFAULT_MOUNTS
    rate_hz: float = 10.0
    time_scale: float = 1.0
    seed: int = 0
    noise: bool = True
    miss_probability: float = 0.0
    address: int = cf.DEFAULT_ULTRASONIC_ADDRESS
    clock: Callable[[], float] = time.monotonic
    sleep: Callable[[float], None] | None = None
    sink: Callable[[UltrasonicReading], None] | None = None
    """Where the readings go instead of frames on ``bus`` (``fieldgrid sim --canopen-distance``:
    one CANopen distance sensor per mount); counted as frames sent."""
    KIND: ClassVar[str] = "ultrasonic simulator"

    def __post_init__(self) -> None:
        """Raises ValueError for no or too many sensors, a bad rate or probability."""
        super().__post_init__()
        if not 1 <= len(self.mounts) <= cf.MAX_ULTRASONIC_SENSORS:
            raise InvalidValueError(
                f"1 .. {cf.MAX_ULTRASONIC_SENSORS} sensors, got {len(self.mounts)}"
            )
        if not 0 <= self.miss_probability < 1:
            raise InvalidValueError("miss_probability must be in [0, 1)")
        self.mounts = tuple(self.mounts)
        self._rng = random.Random(f"{self.seed}:ultrasonic")  # noqa: S311 - simulation noise
        self._seq = [0] * len(self.mounts)
        self.stream = self._stream("ultrasonic-sim", self.rate_hz, self.read, self.send_slot)
        self.slots_sent = 0
        self.readings_sent = 0
        self.echoes_sent = 0
        self.no_echoes_sent = 0
        self.frames_sent = 0
        self.last_slot: UltrasonicSlot | None = None

    # ------------------------------------------------------------------ readings
    def nearest(self, pose: Pose, sensor: int) -> tuple[float, Cylinder] | None:
        """Geometric nearest reflector (range, cylinder) in sensor ``sensor``'s cone."""
        m = self.mounts[sensor]
        sh, ch = math.sin(pose.heading), math.cos(pose.heading)
        sx, sy = pose.x + m.x * sh - m.y * ch, pose.y + m.x * ch + m.y * sh
        # base_link x is map angle (pi/2 - heading) counter-clockwise from east
        axis = math.pi / 2 - pose.heading + m.yaw
        best: tuple[float, Cylinder] | None = None
        for cyl in self.scene.cylinders:
            d = cone_distance(sx, sy, axis, m.half_angle, cyl)
            if d is not None and d <= m.max_range_m and (best is None or d < best[0]):
                best = (d, cyl)
        return best

    def read(self, pose: Pose, time_s: float = 0.0) -> UltrasonicSlot:
        """Every sensor's reading from ``pose`` (noise applied; uses the sequence numbers)."""
        rng = self._rng
        readings = []
        for k, m in enumerate(self.mounts):
            hit = self.nearest(pose, k)
            measured: float | None = None
            if hit is not None:
                r = hit[0]
                if self.noise:
                    r = max(r + rng.gauss(0.0, m.sigma_at(r)), 0.0)
                missed = self.miss_probability and rng.random() < self.miss_probability
                if r <= m.max_range_m and not missed:
                    measured = r
            readings.append(UltrasonicReading(
                k, self._seq[k], None if hit is None else hit[0], measured,
                None if hit is None else hit[1]))  # fmt: skip
            self._seq[k] = (self._seq[k] + 1) % 256
        return UltrasonicSlot(time_s, pose, tuple(readings))

    def frames(self, slot: UltrasonicSlot) -> list[can.Message]:
        """One 8-byte frame per sensor, in sensor order."""
        out = []
        for reading in slot.readings:
            f = reading.frame
            out.append(cf.encode_ultrasonic_frame(
                cf.UltrasonicFrame(f.sensor, f.seq, f.status, f.range_mm, self.address)))
        return out

    def send_slot(self, slot: UltrasonicSlot) -> int:
        """Send a slot's frames back to back (or give its readings to ``sink``); returns them."""
        sent = 0
        if self.bus is None and self.sink is None:
            return 0
        for msg, reading in zip(self.frames(slot), slot.readings, strict=True):
            if self.sink is not None:
                self.sink(reading)
            elif not self._send_frame(msg):
                continue
            sent += 1
            self.readings_sent += 1
            if reading.range_m is None:
                self.no_echoes_sent += 1
            else:
                self.echoes_sent += 1
        self.frames_sent += sent
        self.slots_sent += 1
        self.last_slot = slot
        return sent

    # ------------------------------------------------------------------ schedule
    @property
    def streams(self) -> list[PeriodicStream[Any]]:
        """The reading stream."""
        return [self.stream]

    def run(self, pose_source: PoseSource, *, slots: int | None = None) -> None:
        """Read and send on schedule until :meth:`stop` (or ``slots`` slots have passed)."""
        self.stream.run(pose_source, slots=slots)
