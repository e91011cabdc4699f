"""Ground truth: the processed area and overlap a path should produce.

Each segment's footprint is the region swept by the working line of the sections that are on.
It is computed by scan lines: rows ``resolution_m`` apart (y), exact interval ends in x. Within
one segment a point counts once (a tight turn that sweeps a point twice is not overlap);
across segments every covering segment counts, so *overlap* is the area covered by two or more
segments and *processed* the area covered by at least one. Straight segments are exact up to
the row sampling; arcs are swept in steps of ``arc_step_rad`` (the footprint of each step is a
quadrilateral filled even-odd, which is also right where the working line crosses the turn
centre).

Cost: proportional to (rows covered) x (segments + arc steps); about 0.1 s for the ``field``
scenario at 1 cm.
"""

from __future__ import annotations

import itertools
import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from fieldgrid.area import format_summary
from fieldgrid.errors import InvalidValueError
from fieldgrid.sim.geometry import Arc, Implement, PlacedSegment, Pose, Segment, place

Point = tuple[float, float]
Interval = tuple[float, float]


@dataclass(frozen=True, slots=True)
class Truth:
    """Processed area (covered at least once) and overlap (covered twice or more), m²."""

    processed_m2: float
    overlap_m2: float

    @property
    def processed_ha(self) -> float:
        """Processed area in hectares."""
        return self.processed_m2 / 10_000.0

    @property
    def overlap_percent(self) -> float:
        """Overlap as a percentage of the processed area (0 when nothing is processed)."""
        return 100.0 * self.overlap_m2 / self.processed_m2 if self.processed_m2 else 0.0

    def summary(self) -> str:
        """One line such as ``processed 2200.0 m² (0.2200 ha), overlap 200.0 m² (9.1 %)``."""
        return format_summary(self.processed_m2, self.overlap_m2)


def _polygon_rows(poly: Sequence[Point], res: float, out: dict[int, list[Interval]]) -> None:
    ys = [p[1] for p in poly]
    j0 = math.ceil(min(ys) / res - 0.5)
    j1 = math.floor(max(ys) / res - 0.5)
    edges = list(zip(poly, [*poly[1:], poly[0]], strict=True))
    for j in range(j0, j1 + 1):
        yc = (j + 0.5) * res
        xs: list[float] = []
        for (x1, y1), (x2, y2) in edges:
            if (y1 <= yc < y2) or (y2 <= yc < y1):
                xs.append(x1 + (yc - y1) * (x2 - x1) / (y2 - y1))
        xs.sort()
        for k in range(0, len(xs) - 1, 2):
            if xs[k + 1] > xs[k]:
                out[j].append((xs[k], xs[k + 1]))


def _union(intervals: list[Interval]) -> list[Interval]:
    intervals.sort()
    merged: list[Interval] = []
    for a, b in intervals:
        if merged and a <= merged[-1][1]:
            if b > merged[-1][1]:
                merged[-1] = (merged[-1][0], b)
        else:
            merged.append((a, b))
    return merged


def _segment_rows(
    placed: PlacedSegment, implement: Implement, res: float, arc_step_rad: float
) -> dict[int, list[Interval]]:
    segment = placed.segment
    rows: dict[int, list[Interval]] = defaultdict(list)
    if segment.sections == 0 or segment.length <= 0:
        return rows
    steps = 1
    if isinstance(segment, Arc):
        steps = max(1, math.ceil(segment.angle_rad / arc_step_rad))
    poses: list[Pose] = [
        segment.pose_at(placed.start, segment.length * k / steps) for k in range(steps + 1)
    ]
    for lat0, lat1 in implement.section_runs(segment.sections):
        for p, q in itertools.pairwise(poses):
            a0, b0 = implement.line(p, lat0, lat1)
            a1, b1 = implement.line(q, lat0, lat1)
            _polygon_rows((a0, b0, b1, a1), res, rows)
    return {j: _union(v) for j, v in rows.items()}


def compute_truth(
    segments: Iterable[Segment],
    implement: Implement | None = None,
    *,
    start: Pose | None = None,
    resolution_m: float = 0.01,
    arc_step_rad: float = math.radians(0.25),
) -> Truth:
    """Processed area and overlap of driving ``segments`` with ``implement``.

    Raises:
        ValueError: ``resolution_m`` or ``arc_step_rad`` not positive.
    """
    if resolution_m <= 0 or arc_step_rad <= 0:
        raise InvalidValueError("resolution_m and arc_step_rad must be positive")
    implement = implement or Implement()
    events: dict[int, list[tuple[float, int]]] = defaultdict(list)
    for placed in place(segments, start):
        for j, intervals in _segment_rows(placed, implement, resolution_m, arc_step_rad).items():
            for a, b in intervals:
                events[j].append((a, 1))
                events[j].append((b, -1))
    processed = overlap = 0.0
    for row in events.values():
        row.sort()
        depth = 0
        last = 0.0
        for x, step in row:
            if depth >= 1:
                processed += x - last
            if depth >= 2:
                overlap += x - last
            depth += step
            last = x
    return Truth(processed * resolution_m, overlap * resolution_m)
