"""``fieldgrid export``: the ECU's processed-area map as PNG and GeoJSON.

The coverage layer (layer 0) of a :class:`~fieldgrid.protocol.mirror.TileMirror` is written as

* a PNG (north up): not processed transparent, processed green, overlap orange, a scale bar
  with its length in metres and a north arrow on white boxes (:func:`render_png`);
* a GeoJSON FeatureCollection (RFC 7946): one Feature "processed" (states 1 and 2) and one
  "overlap" (state 2), each a MultiPolygon in WGS84 lon/lat through the layout's datum and
  :class:`~fieldgrid.protocol.geodesy.LocalEnu`, with ``area_m2`` (:func:`coverage_geojson`). The
  polygons are the traced outlines of the cell regions (holes included), so they are valid
  simple polygons and not one per cell. Without a datum (map not anchored) there is no
  GeoJSON: :class:`ExportError`.

The mirror comes from a recorded bus log (:func:`mirror_from_log`: python-can's ``LogReader``,
passive TP/ETP reassembly, one mirror per ECU -> subscriber pair, the busiest one is
exported) or, live, from a :class:`~fieldgrid.protocol.node.GatewayNode` that claims an address,
subscribes to the coverage layer and waits for the end of the refresh (:func:`live_mirror`).
"""

from __future__ import annotations

import copy
import itertools
import json
import math
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
from PIL import Image, ImageDraw, ImageFont
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

from fieldgrid.errors import FieldgridError, MessageDecodeError
from fieldgrid.protocol import j1939
from fieldgrid.protocol.geodesy import LocalEnu
from fieldgrid.protocol.mirror import TileMirror
from fieldgrid.protocol.node import GatewayNode, NodeOptions
from fieldgrid.protocol.summaries import (
    BLOCK_SIDE,
    CMD_SUBSCRIBE,
    COVERAGE_OVERLAP,
    COVERAGE_PROCESSED,
    LAYER_COVERAGE,
    MAX_TRANSFER,
    decode_summary,
)
from fieldgrid.protocol.transport import TransportReceiver

PROCESSED_RGBA = (0, 160, 0, 255)
OVERLAP_RGBA = (255, 140, 0, 255)
BACKGROUND_RGBA = (0, 0, 0, 0)
BOX_RGBA = (255, 255, 255, 230)
INK_RGBA = (0, 0, 0, 255)
MAX_IMAGE_PX = 10000
"""Largest PNG side; a coarser ``--scale-m-per-px`` makes a larger field fit."""
MIN_WIDTH_PX = 220
MIN_HEIGHT_PX = 60
"""Of the map area; the legend strip is below it."""
LEGEND_PX = 50
"""Height of the legend strip under the map (scale bar, north arrow): it hides no cell."""
MARGIN_CELLS = 2
COORDINATE_DECIMALS = 9
"""Degrees: 1e-9 deg is 0.1 mm."""


class ExportError(FieldgridError):
    """The export cannot be made (no layout, no datum for GeoJSON, no refresh in time)."""


Rect = tuple[int, int, int, int]
"""Summary-cell rectangle ``(u0, v0, u1, v1)``: cells u0 <= u < u1, v0 <= v < v1."""
Ring = list[tuple[int, int]]
"""Closed ring of summary-cell corners (first vertex repeated at the end)."""


# ---------------------------------------------------------------------- cell geometry
def coverage_rows(mirror: TileMirror, states: tuple[int, ...]) -> dict[int, list[tuple[int, int]]]:
    """Runs of coverage summary cells whose state is in ``states``.

    Returns v -> sorted [(u0, u1), ...], cells u0 <= u < u1. O(cells in non-zero blocks).
    """
    cells: dict[int, list[int]] = {}
    for (bx, by), raw in mirror.blocks(LAYER_COVERAGE).items():
        for k in range(BLOCK_SIDE * BLOCK_SIDE):
            if (raw[k >> 2] >> (2 * (k & 3))) & 3 in states:
                cells.setdefault(BLOCK_SIDE * by + (k >> 3), []).append(BLOCK_SIDE * bx + (k & 7))
    rows: dict[int, list[tuple[int, int]]] = {}
    for v, us in cells.items():
        us.sort()
        runs: list[tuple[int, int]] = []
        start = prev = us[0]
        for u in us[1:]:
            if u != prev + 1:
                runs.append((start, prev + 1))
                start = u
            prev = u
        runs.append((start, prev + 1))
        rows[v] = runs
    return dict(sorted(rows.items()))


def merge_rectangles(rows: dict[int, list[tuple[int, int]]]) -> list[Rect]:
    """Rectangles covering the runs exactly.

    Each run is extended over the following rows that have the very same run. O(runs).
    """
    open_rects: dict[tuple[int, int], int] = {}  # run -> first row
    out: list[Rect] = []
    previous_v: int | None = None
    for v, runs in rows.items():
        current = set(runs)
        contiguous = previous_v is not None and v == previous_v + 1
        for run, v0 in list(open_rects.items()):
            if not contiguous or run not in current:
                assert previous_v is not None  # open rectangles exist after the first row
                out.append((run[0], v0, run[1], previous_v + 1))
                del open_rects[run]
        for run in runs:
            open_rects.setdefault(run, v)
        previous_v = v
    for run, v0 in open_rects.items():
        assert previous_v is not None
        out.append((run[0], v0, run[1], previous_v + 1))
    return sorted(out, key=lambda r: (r[1], r[0]))


_LEFT_OF = {(1, 0): (0, 1), (0, 1): (-1, 0), (-1, 0): (0, -1), (0, -1): (1, 0)}


def _boundary_edges(rows: dict[int, list[tuple[int, int]]]) -> list[tuple[int, int, int, int]]:
    """Directed boundary edges (x0, y0, x1, y1), filled cells on the left. O(runs)."""
    edges: list[tuple[int, int, int, int]] = []
    for v, runs in rows.items():
        for u0, u1 in runs:
            edges.append((u0, v + 1, u0, v))  # west side, going south
            edges.append((u1, v, u1, v + 1))  # east side, going north
    # horizontal boundaries at y = v between row v - 1 (below) and row v (above): a sweep
    # over the run ends of both rows; (below, above) = (0, 1) is an edge going east (bottom
    # of the cells above), (1, 0) one going west; a change of the pair ends a segment.
    for y in sorted(set(rows) | {v + 1 for v in rows}):
        deltas: dict[int, list[int]] = {}
        for which, runs in ((0, rows.get(y - 1, [])), (1, rows.get(y, []))):
            for a, c in runs:
                deltas.setdefault(a, [0, 0])[which] += 1
                deltas.setdefault(c, [0, 0])[which] -= 1
        below = above = 0
        segment: tuple[int, int] | None = None  # (start x, direction)
        for x in sorted(deltas):
            below += deltas[x][0]
            above += deltas[x][1]
            direction = 1 if (above and not below) else (-1 if (below and not above) else 0)
            if segment is not None and segment[1] != direction:
                _close(edges, segment, x, y)
                segment = None
            if segment is None and direction:
                segment = (x, direction)
    return edges


def _close(
    edges: list[tuple[int, int, int, int]], segment: tuple[int, int], x: int, y: int
) -> None:
    start, direction = segment
    if direction > 0:
        edges.append((start, y, x, y))  # bottom of the cells above, going east
    else:
        edges.append((x, y, start, y))  # top of the cells below, going west


def trace_rings(rows: dict[int, list[tuple[int, int]]]) -> list[Ring]:
    """Outline rings of the cells in ``rows``, every ring simple.

    Filled cells are on the left: outer rings run counter-clockwise, holes clockwise;
    collinear vertices are removed. At a vertex where two filled cells touch diagonally the
    ring turns left, so touching regions get rings of their own (they touch at a point); a
    hole ring that touches itself there is split into simple holes. O(runs log runs).
    """
    edges = _boundary_edges(rows)
    outgoing: dict[tuple[int, int], list[int]] = {}
    for i, (x0, y0, _x1, _y1) in enumerate(edges):
        outgoing.setdefault((x0, y0), []).append(i)
    used = [False] * len(edges)
    rings: list[Ring] = []
    for first in range(len(edges)):
        if used[first]:
            continue
        ring: Ring = [(edges[first][0], edges[first][1])]
        i = first
        while True:
            used[i] = True
            x0, y0, x1, y1 = edges[i]
            ring.append((x1, y1))
            options = [j for j in outgoing[(x1, y1)] if not used[j]]
            if not options or (x1, y1) == ring[0]:
                break
            if len(options) > 1:
                d = (_sign(x1 - x0), _sign(y1 - y0))
                left = _LEFT_OF[d]
                options.sort(key=lambda j: _direction(edges[j]) != left)
            i = options[0]
        rings.extend(_split_simple(_simplify(ring)))
    return rings


def _sign(v: int) -> int:
    return (v > 0) - (v < 0)


def _direction(edge: tuple[int, int, int, int]) -> tuple[int, int]:
    return _sign(edge[2] - edge[0]), _sign(edge[3] - edge[1])


def _simplify(ring: Ring) -> Ring:
    """Drop vertices between collinear edges (the ring stays closed)."""
    pts = ring[:-1]
    out: list[tuple[int, int]] = []
    n = len(pts)
    for k in range(n):
        px, py = pts[k - 1]
        x, y = pts[k]
        nx, ny = pts[(k + 1) % n]
        if (x - px) * (ny - y) - (y - py) * (nx - x) != 0:
            out.append((x, y))
    return [*out, out[0]]


def _split_simple(ring: Ring) -> list[Ring]:
    """Split a ring that visits a vertex twice into simple rings."""
    out: list[Ring] = []
    stack: list[tuple[int, int]] = []
    seen: dict[tuple[int, int], int] = {}
    for p in ring[:-1]:
        if p in seen:
            k = seen[p]
            loop = stack[k:]
            for q in loop[1:]:
                del seen[q]
            del stack[k + 1 :]
            out.append(_simplify([*loop, loop[0]]))
        else:
            seen[p] = len(stack)
            stack.append(p)
    if len(stack) >= 3:
        out.append(_simplify([*stack, stack[0]]))
    return out


def ring_area(ring: Ring | list[tuple[float, float]]) -> float:
    """Signed area (shoelace): positive counter-clockwise."""
    return 0.5 * sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in itertools.pairwise(ring))


def point_in_ring(point: tuple[float, float], ring: Ring) -> bool:
    """Even-odd test of ``point`` against a closed ring (not for points on the ring)."""
    x, y = point
    inside = False
    for (x0, y0), (x1, y1) in itertools.pairwise(ring):
        if (y0 > y) != (y1 > y) and x < x0 + (y - y0) * (x1 - x0) / (y1 - y0):
            inside = not inside
    return inside


def _hole_sample(hole: Ring) -> tuple[float, float]:
    """Centre of an empty cell inside a hole: right of its first edge (filled is left)."""
    (x0, y0), (x1, y1) = hole[0], hole[1]
    dx, dy = _sign(x1 - x0), _sign(y1 - y0)
    # right of direction (dx, dy) is (dy, -dx)
    return x0 + 0.5 * dx + 0.5 * dy, y0 + 0.5 * dy - 0.5 * dx


def polygons(rows: dict[int, list[tuple[int, int]]]) -> list[list[Ring]]:
    """Polygons (outer ring, then its holes) of the cells in ``rows``, in cell corners."""
    rings = trace_rings(rows)
    shells = [r for r in rings if ring_area(r) > 0]
    holes = [r for r in rings if ring_area(r) < 0]
    boxes = [
        (min(x for x, _ in s), min(y for _, y in s), max(x for x, _ in s), max(y for _, y in s))
        for s in shells
    ]
    areas = [ring_area(s) for s in shells]
    result: list[list[Ring]] = [[s] for s in shells]
    for hole in holes:
        px, py = _hole_sample(hole)
        best: int | None = None
        for k, (x0, y0, x1, y1) in enumerate(boxes):
            smaller = best is None or areas[k] < areas[best]
            if smaller and x0 < px < x1 and y0 < py < y1 and point_in_ring((px, py), shells[k]):
                best = k
        if best is not None:  # always: a hole lies inside some outline
            result[best].append(hole)
    return result


# ---------------------------------------------------------------------- GeoJSON
def _require_layout(mirror: TileMirror) -> Any:
    if mirror.layout is None:
        raise ExportError("no Layout message received: the map geometry is unknown")
    return mirror.layout


def coverage_geojson(mirror: TileMirror) -> dict[str, Any]:
    """RFC 7946 FeatureCollection of the processed and overlap areas (see the module doc).

    Raises:
        ExportError: no layout, or the map is not anchored (no datum).
    """
    layout = _require_layout(mirror)
    datum = layout.datum
    if datum is None:
        raise ExportError(
            "the map is not anchored (the Layout has no datum): GeoJSON needs WGS84 "
            "coordinates; export a PNG instead"
        )
    enu = LocalEnu(datum)
    s = layout.summary_cell_m
    ox, oy = layout.coverage_cell_origin(0, 0)
    cache: dict[tuple[int, int], list[float]] = {}

    def lonlat(p: tuple[int, int]) -> list[float]:
        got = cache.get(p)
        if got is None:
            g = enu.to_geodetic((ox + p[0] * s, oy + p[1] * s, 0.0))
            got = [
                round(g.longitude_deg, COORDINATE_DECIMALS),
                round(g.latitude_deg, COORDINATE_DECIMALS),
            ]
            cache[p] = got
        return got

    features = []
    processed, overlap = mirror.coverage_area_m2()
    for name, states, area in (
        ("processed", (COVERAGE_PROCESSED, COVERAGE_OVERLAP), processed),
        ("overlap", (COVERAGE_OVERLAP,), overlap),
    ):
        polys = polygons(coverage_rows(mirror, states))
        features.append(
            {
                "type": "Feature",
                "properties": {
                    "class": name,
                    "area_m2": area,
                    "area_ha": area / 10000.0,
                    "cell_m": s,
                    "polygons": len(polys),
                },
                "geometry": {
                    "type": "MultiPolygon",
                    "coordinates": [[[lonlat(p) for p in ring] for ring in poly] for poly in polys],
                },
            }
        )
    return {"type": "FeatureCollection", "features": features}


def write_geojson(mirror: TileMirror, path: str | Path) -> dict[str, Any]:
    """Write :func:`coverage_geojson` to ``path``; returns it. Raises as it and ``OSError``."""
    doc = coverage_geojson(mirror)
    Path(path).write_text(json.dumps(doc, separators=(",", ":")) + "\n", encoding="utf-8")
    return doc


# ---------------------------------------------------------------------- PNG
@dataclass(frozen=True, slots=True)
class RenderInfo:
    """Where things are in a rendered PNG.

    ``x0_m``, ``y1_m``: map-frame coordinates of the image's north-west corner.
    """

    width: int
    height: int
    """Of the whole image: the map area, then the legend strip."""
    map_height: int
    m_per_px: float
    x0_m: float
    y1_m: float
    scale_bar_m: float
    scale_bar_px: int
    scale_bar_box: tuple[int, int, int, int]
    """(left, top, right, bottom) of the bar itself, inclusive pixels."""
    north_arrow_box: tuple[int, int, int, int]

    def pixel_of(self, x_m: float, y_m: float) -> tuple[int, int]:
        """(column, row) of the pixel holding map-frame point (x, y)."""
        return (
            math.floor((x_m - self.x0_m) / self.m_per_px),
            math.floor((self.y1_m - y_m) / self.m_per_px),
        )


def nice_length(limit_m: float) -> float:
    """Largest 1, 2 or 5 x 10^k metres not above ``limit_m`` (at least 1e-3)."""
    if limit_m <= 1e-3:
        return 1e-3
    k = math.floor(math.log10(limit_m))
    for f in (5, 2, 1):
        v = f * 10.0**k
        if v <= limit_m * (1 + 1e-12):
            return v
    return 10.0**k


def length_text(metres: float) -> str:
    if metres >= 1000:
        return f"{metres / 1000:g} km"
    return f"{metres:g} m"


def render_png(mirror: TileMirror, path: str | Path, m_per_px: float | None = None) -> RenderInfo:
    """Render the coverage layer to a PNG (north up) and return where things are.

    ``m_per_px`` defaults to the summary cell size. The image covers the processed area with
    a margin of 2 cells, at least ``MIN_WIDTH_PX`` x ``MIN_HEIGHT_PX``; a white legend strip of
    ``LEGEND_PX`` below it holds the scale bar and the north arrow.

    Raises:
        ExportError: no layout; the image would be over ``MAX_IMAGE_PX`` on a side.
        ValueError: ``m_per_px`` not positive.
        OSError: the file cannot be written.
    """
    layout = _require_layout(mirror)
    s = layout.summary_cell_m
    mpp = s if m_per_px is None else m_per_px
    if not mpp > 0:
        raise ValueError(f"metres per pixel must be positive, got {mpp}")
    ox, oy = layout.coverage_cell_origin(0, 0)
    processed_rows = coverage_rows(mirror, (COVERAGE_PROCESSED,))
    overlap_rows = coverage_rows(mirror, (COVERAGE_OVERLAP,))
    us = [u for runs in (*processed_rows.values(), *overlap_rows.values()) for u in sum(runs, ())]
    vs = [*processed_rows, *overlap_rows]
    if us:
        u_lo, u_hi = min(us) - MARGIN_CELLS, max(us) + MARGIN_CELLS
        v_lo, v_hi = min(vs) - MARGIN_CELLS, max(vs) + 1 + MARGIN_CELLS
    else:
        u_lo = u_hi = v_lo = v_hi = 0
    # the image edges on multiples of a pixel from the cell grid (crisp cells when a cell is
    # a whole number of pixels), enlarged evenly to the minimum size
    x0 = ox + math.floor((u_lo * s) / mpp) * mpp
    y1 = oy + math.ceil((v_hi * s) / mpp) * mpp
    width = math.ceil((ox + u_hi * s - x0) / mpp - 1e-9)
    height = math.ceil((y1 - (oy + v_lo * s)) / mpp - 1e-9)
    if width < MIN_WIDTH_PX:
        x0 -= ((MIN_WIDTH_PX - width) // 2) * mpp
        width = MIN_WIDTH_PX
    if height < MIN_HEIGHT_PX:
        y1 += ((MIN_HEIGHT_PX - height) // 2) * mpp
        height = MIN_HEIGHT_PX
    if width > MAX_IMAGE_PX or height > MAX_IMAGE_PX:
        raise ExportError(
            f"the image would be {width} x {height} px at {mpp:g} m/px; "
            f"pass a larger --scale-m-per-px (at most {MAX_IMAGE_PX} px a side)"
        )
    image = Image.new("RGBA", (width, height + LEGEND_PX), BACKGROUND_RGBA)
    draw = ImageDraw.Draw(image)
    draw.rectangle((0, height, width - 1, height + LEGEND_PX - 1), fill=BOX_RGBA)
    for rows, colour in ((processed_rows, PROCESSED_RGBA), (overlap_rows, OVERLAP_RGBA)):
        for u0, v0, u1, v1 in merge_rectangles(rows):
            # every pixel a rectangle touches (exact edges when a cell is whole pixels; a cell
            # smaller than a pixel still paints the pixel it lies in)
            left = math.floor((ox + u0 * s - x0) / mpp + 1e-9)
            right = max(left + 1, math.ceil((ox + u1 * s - x0) / mpp - 1e-9))
            top = math.floor((y1 - (oy + v1 * s)) / mpp + 1e-9)
            bottom = max(top + 1, math.ceil((y1 - (oy + v0 * s)) / mpp - 1e-9))
            draw.rectangle((left, top, right - 1, bottom - 1), fill=colour)
    bar_box, bar_m, bar_px = _scale_bar(draw, width, height + LEGEND_PX, mpp)
    arrow_box = _north_arrow(draw, width, height)
    image.save(path, format="PNG")
    return RenderInfo(
        width, height + LEGEND_PX, height, mpp, x0, y1, bar_m, bar_px, bar_box, arrow_box
    )


def _font(size: int) -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    try:
        return ImageFont.load_default(size)
    except (TypeError, OSError):  # pillow without FreeType: the bitmap font
        return ImageFont.load_default()


def _scale_bar(
    draw: ImageDraw.ImageDraw, width: int, height: int, mpp: float
) -> tuple[tuple[int, int, int, int], float, int]:
    metres = nice_length(0.3 * width * mpp)
    px = max(1, round(metres / mpp))
    font = _font(12)
    text = length_text(metres)
    tb = draw.textbbox((0, 0), text, font=font)
    left, bottom = 10, height - 10
    bar_top, bar_bottom = bottom - 6, bottom - 3
    draw.rectangle((left, bar_top, left + px - 1, bar_bottom), fill=INK_RGBA)
    for x in (left, left + px - 1):  # end ticks
        draw.line((x, bar_top - 4, x, bar_bottom), fill=INK_RGBA, width=1)
    draw.text((left, bar_top - 6 - (tb[3] - tb[1]) - tb[1]), text, fill=INK_RGBA, font=font)
    return (left, bar_top, left + px - 1, bar_bottom), metres, px


def _north_arrow(draw: ImageDraw.ImageDraw, width: int, top: int) -> tuple[int, int, int, int]:
    """An arrow pointing up with an "N", at the right end of the legend strip."""
    right = width - 10
    box = (right - 30, top + 4, right, top + LEGEND_PX - 4)
    cx = right - 22
    draw.polygon(
        [(cx, top + 6), (cx - 7, top + 40), (cx, top + 33), (cx + 7, top + 40)], fill=INK_RGBA
    )
    font = _font(14)
    tb = draw.textbbox((0, 0), "N", font=font)
    draw.text((right - 10 - tb[0], top + 16 - tb[1]), "N", fill=INK_RGBA, font=font)
    return box


# ---------------------------------------------------------------------- from a log
@dataclass
class LogResult:
    """What :func:`mirror_from_log` found."""

    mirror: TileMirror | None
    """The exported mirror (None: no summaries in the log)."""
    ecu: int | None = None
    subscriber: int | None = None
    frames: int = 0
    summaries: int = 0
    decode_errors: int = 0
    pairs: dict[tuple[int, int], TileMirror] = field(default_factory=dict)
    """Every ECU -> subscriber pair seen, with its mirror."""
    transport: TransportReceiver | None = None


def _reader_position(reader: Any) -> int | None:
    f = getattr(reader, "file", None)
    f = getattr(f, "buffer", f)  # text readers: the byte position of the buffer
    try:
        return int(f.tell()) if f is not None else None
    except (OSError, ValueError, AttributeError):
        return None


def _iter_log(path: str | Path, progress: bool) -> Iterator[can.Message]:
    reader = can.LogReader(str(path))
    size = os.path.getsize(path)
    if not progress:
        yield from reader
        return
    with Progress(
        TextColumn("reading {task.description}"),
        BarColumn(),
        TextColumn("{task.percentage:>3.0f}%"),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        transient=True,
    ) as bar:
        task = bar.add_task(Path(path).name, total=size)
        for n, msg in enumerate(reader):
            if n % 2000 == 0:
                position = _reader_position(reader)
                if position is not None:
                    bar.update(task, completed=position)
            yield msg


def mirror_from_log(
    path: str | Path,
    *,
    ecu: int | None = None,
    subscriber: int | None = None,
    progress: bool = False,
) -> LogResult:
    """Rebuild the tile mirror from a bus log (``.log`` candump, ``.asc``, ``.blf``, ...).

    Transfers are reassembled passively (timestamps of the log as the clock); every
    Proprietary A summary from an ECU to a subscriber feeds that pair's mirror, whose layer
    mask follows the subscribe commands seen. The pair exported is the given one, else the
    one with a layout and the most coverage blocks (then the most summaries).

    Raises:
        OSError, ValueError: python-can cannot read the file (unknown suffix, bad content).
    """
    rx = TransportReceiver(None)
    result = LogResult(None, transport=rx)
    masks: dict[tuple[int, int], int] = {}
    for msg in _iter_log(path, progress):
        result.frames += 1
        now = float(msg.timestamp)
        if msg.is_extended_id and not msg.is_remote_frame and len(msg.data) == 8:
            ident = j1939.unpack_id(msg.arbitration_id & 0x1FFFFFFF)
            if ident.pgn == j1939.PGN_PROPRIETARY_A and msg.data[0] == CMD_SUBSCRIBE:
                key = (ident.destination, ident.source)
                masks[key] = msg.data[4] | (msg.data[5] << 8)
                if key in result.pairs:
                    result.pairs[key].layers = masks[key]
        rx.feed(msg, now)
        rx.poll(now)
        for m in rx.messages():
            if m.pgn != j1939.PGN_PROPRIETARY_A:
                continue
            if (ecu is not None and m.source != ecu) or (
                subscriber is not None and m.destination != subscriber
            ):
                continue
            try:
                summary = decode_summary(m.data)
            except MessageDecodeError:
                result.decode_errors += 1
                continue
            key = (m.source, m.destination)
            mirror = result.pairs.get(key)
            if mirror is None:
                mirror = result.pairs[key] = TileMirror(layers=masks.get(key, 0xFFFF))
            mirror.apply(summary, m.source)
            result.summaries += 1
    candidates = [(k, mi) for k, mi in result.pairs.items() if mi.layout is not None]
    if candidates:
        (result.ecu, result.subscriber), result.mirror = max(
            candidates,
            key=lambda kv: (len(kv[1].blocks(LAYER_COVERAGE)), kv[1].messages),
        )
    return result


def live_mirror(
    bus: can.BusABC,
    *,
    ecu: int | None = None,
    timeout_s: float = 30.0,
    options: NodeOptions | None = None,
) -> tuple[TileMirror, int | None]:
    """The coverage layer mirrored live: claim an address, subscribe, wait for a full refresh.

    Returns a copy of the mirror and the ECU's address; unsubscribes and stops the node
    (``options``: its NAME and address).

    Raises:
        ExportError: no address could be claimed, or no refresh ended within ``timeout_s``.
    """
    mirror = TileMirror(layers=1 << LAYER_COVERAGE)
    node = GatewayNode(bus, mirror=mirror, options=options, purpose="export")
    try:
        node.start()
        if not node.wait_claimed(2.0):
            raise ExportError("could not claim an address on the bus")
        node.subscribe(ecu, MAX_TRANSFER, 1 << LAYER_COVERAGE)
        done = node.wait_for(lambda _c: mirror.refreshes_completed > 0, timeout_s)
        node.unsubscribe()
        with node.lock:
            snapshot = copy.deepcopy(mirror)
            found = node.core.ecu_address
    finally:
        node.stop()
    if not done:
        where = "no ECU seen" if found is None else f"ECU 0x{found:02X}"
        raise ExportError(f"no full refresh within {timeout_s:g} s ({where})")
    return snapshot, found
