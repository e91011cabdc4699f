"""Vehicle path kinematics and implement geometry in a local ENU map frame.

Frame: x east, y north (metres). Heading ``psi`` is clockwise from north (radians), so the
direction of travel is ``(sin psi, cos psi)`` and the vehicle's right is ``(cos psi, -sin psi)``.
A path is a list of segments driven by the vehicle reference point, each with a section mask
(bit ``i`` = section ``i + 1``; section 1 is the leftmost).

Everything is pure; invalid arguments raise ``ValueError``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Literal

from fieldgrid.errors import InvalidValueError

Turn = Literal["left", "right"]


def section_mask(*sections: int) -> int:
    """Mask with the given 1-based sections on. Raises ValueError for a section < 1."""
    mask = 0
    for section in sections:
        if section < 1:
            raise InvalidValueError(f"sections are numbered from 1, got {section}")
        mask |= 1 << (section - 1)
    return mask


def all_on(count: int = 8) -> int:
    """Mask with sections 1..count on."""
    return (1 << count) - 1


ALL_OFF = 0


@dataclass(frozen=True, slots=True)
class Pose:
    """Position (m) and heading (rad, clockwise from north, not wrapped)."""

    x: float = 0.0
    y: float = 0.0
    heading: float = 0.0

    @property
    def direction(self) -> tuple[float, float]:
        """Unit vector of travel."""
        return (math.sin(self.heading), math.cos(self.heading))

    @property
    def right(self) -> tuple[float, float]:
        """Unit vector to the vehicle's right."""
        return (math.cos(self.heading), -math.sin(self.heading))

    def wrapped_heading(self) -> float:
        """Heading in [0, 2*pi)."""
        return self.heading % math.tau


@dataclass(frozen=True, slots=True)
class Straight:
    """Drive ``length_m`` straight ahead with ``sections`` on."""

    length_m: float
    sections: int = ALL_OFF

    def __post_init__(self) -> None:
        """Raises ValueError for a negative length or mask."""
        if self.length_m < 0 or self.sections < 0:
            raise InvalidValueError(f"invalid straight segment {self}")

    @property
    def length(self) -> float:
        """Path length of the reference point (m)."""
        return self.length_m

    def pose_at(self, start: Pose, s: float) -> Pose:
        """Pose after ``s`` metres of this segment."""
        dx, dy = start.direction
        return Pose(start.x + s * dx, start.y + s * dy, start.heading)


@dataclass(frozen=True, slots=True)
class Arc:
    """Turn ``angle_rad`` (> 0) at ``radius_m`` to the ``turn`` side with ``sections`` on."""

    radius_m: float
    angle_rad: float
    turn: Turn = "right"
    sections: int = ALL_OFF

    def __post_init__(self) -> None:
        """Raises ValueError for a non-positive radius, negative angle or unknown side."""
        if self.radius_m <= 0 or self.angle_rad < 0 or self.sections < 0:
            raise InvalidValueError(f"invalid arc segment {self}")
        if self.turn not in ("left", "right"):
            raise InvalidValueError(f"turn must be 'left' or 'right', got {self.turn!r}")

    @property
    def length(self) -> float:
        """Path length of the reference point (m)."""
        return self.radius_m * self.angle_rad

    def pose_at(self, start: Pose, s: float) -> Pose:
        """Pose after ``s`` metres of this segment."""
        sign = 1.0 if self.turn == "right" else -1.0
        rx, ry = start.right
        # centre of the turn, on the turning side
        cx, cy = start.x + sign * self.radius_m * rx, start.y + sign * self.radius_m * ry
        heading = start.heading + sign * s / self.radius_m
        end = Pose(0.0, 0.0, heading)
        ex, ey = end.right
        return Pose(cx - sign * self.radius_m * ex, cy - sign * self.radius_m * ey, heading)


Segment = Straight | Arc


@dataclass(frozen=True, slots=True)
class PlacedSegment:
    """A segment with its start pose and its start along the whole path."""

    segment: Segment
    start: Pose
    s0: float

    @property
    def s1(self) -> float:
        """Path position at the segment's end."""
        return self.s0 + self.segment.length

    @property
    def end(self) -> Pose:
        """Pose at the segment's end."""
        return self.segment.pose_at(self.start, self.segment.length)

    def pose_at(self, s: float) -> Pose:
        """Pose at path position ``s`` (clamped to this segment)."""
        return self.segment.pose_at(self.start, min(max(s - self.s0, 0.0), self.segment.length))


def place(segments: Iterable[Segment], start: Pose | None = None) -> list[PlacedSegment]:
    """Chain segments from ``start`` (default origin, heading north). Linear cost."""
    pose = start or Pose()
    placed: list[PlacedSegment] = []
    s = 0.0
    for segment in segments:
        item = PlacedSegment(segment, pose, s)
        placed.append(item)
        pose = item.end
        s = item.s1
    return placed


def end_pose(segments: Iterable[Segment], start: Pose | None = None) -> Pose:
    """Pose after driving all ``segments`` from ``start``."""
    placed = place(segments, start)
    return placed[-1].end if placed else (start or Pose())


@dataclass(frozen=True, slots=True)
class Implement:
    """Rigidly mounted implement: ``sections`` of ``section_width_m`` side by side.

    The working line is perpendicular to the heading, ``offset_m`` behind the reference point
    (negative: ahead) and shifted ``lateral_offset_m`` to the right; it is centred by default.
    """

    sections: int = 8
    section_width_m: float = 1.5
    offset_m: float = 0.0
    lateral_offset_m: float = 0.0

    def __post_init__(self) -> None:
        """Raises ValueError for no sections, more than 16 or a non-positive width."""
        if not 1 <= self.sections <= 16 or self.section_width_m <= 0:
            raise InvalidValueError(f"invalid implement {self}")

    @property
    def width_m(self) -> float:
        """Total working width."""
        return self.sections * self.section_width_m

    def section_runs(self, mask: int) -> Iterator[tuple[float, float]]:
        """Lateral extents (m, right positive) of each run of adjacent sections that are on."""
        left_edge = -self.width_m / 2 + self.lateral_offset_m
        i = 0
        while i < self.sections:
            if mask >> i & 1:
                j = i
                while j + 1 < self.sections and mask >> (j + 1) & 1:
                    j += 1
                yield (
                    left_edge + i * self.section_width_m,
                    left_edge + (j + 1) * self.section_width_m,
                )
                i = j + 1
            else:
                i += 1

    def line(
        self, pose: Pose, lateral_from: float, lateral_to: float
    ) -> tuple[tuple[float, float], tuple[float, float]]:
        """End points of the part ``[lateral_from, lateral_to]`` of the working line at ``pose``."""
        dx, dy = pose.direction
        rx, ry = pose.right
        cx, cy = pose.x - self.offset_m * dx, pose.y - self.offset_m * dy
        return (
            (cx + lateral_from * rx, cy + lateral_from * ry),
            (cx + lateral_to * rx, cy + lateral_to * ry),
        )
