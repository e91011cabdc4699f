"""``fieldgrid export``: the ECU's processed-area map as PNG, GeoJSON, Shapefile, GeoPackage.

The coverage layer (layer 0) of a :class:`~fieldgrid.protocol.mirror.TileMirror` is written as

* a PNG (north up) in the operator terminal's colours (:mod:`fieldgrid.operator.palette`),
  at least ``DEFAULT_LONG_SIDE_PX`` on its long side unless a scale is given, with a legend
  strip: colour key, hectares, the ECU's address and NAME, the time span of the summaries,
  a scale bar and a north arrow (:func:`render_png`);
* a GeoJSON FeatureCollection (RFC 7946): one Feature "processed" (states 1 and 2) and one
  "overlap" (state 2), each a MultiPolygon in WGS84 lon/lat through the layout's datum and
  :class:`~fieldgrid.protocol.geodesy.LocalEnu`, with its area, the ECU's NAME, the time span
  and the ECU's own area figure (:func:`coverage_geojson`);
* an ESRI Shapefile or a GeoPackage of the same two features (:func:`write_vector`, GDAL/OGR
  through pyogrio).

The outlines are the union of the cells' rectangles (shapely), so they are valid polygons
with their holes, not one per cell. Without a datum (map not anchored) there are no WGS84
coordinates, so no GeoJSON, Shapefile or GeoPackage: :class:`ExportError`.

The mirror comes from a recorded bus log (:func:`mirror_from_log`: passive TP/ETP
reassembly, one mirror per ECU -> subscriber stream, the busiest one is exported) or, live,
from a :class:`~fieldgrid.protocol.node.GatewayNode` that claims an address, subscribes to
the coverage layer and waits for the end of the refresh (:func:`live_mirror`).
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import can
import numpy as np
import pyogrio
import pyogrio.errors
import shapely
from PIL import Image, ImageDraw, ImageFont
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.polygon import orient

from fieldgrid.area import format_summary
from fieldgrid.errors import FieldgridError, InvalidValueError
from fieldgrid.operator.palette import COVERAGE_COLOURS, COVERAGE_LABELS, rgba
from fieldgrid.operator.recording import LogFile
from fieldgrid.protocol import j1939
from fieldgrid.protocol.geodesy import LocalEnu
from fieldgrid.protocol.mirror import PassiveStreams, TileMirror
from fieldgrid.protocol.node import GatewayNode, NodeOptions
from fieldgrid.protocol.summaries import (
    ALL_LAYERS,
    BLOCK_SIDE,
    COVERAGE_OVERLAP,
    COVERAGE_PROCESSED,
    LAYER_COVERAGE,
    MAX_TRANSFER,
)

NONE_RGBA = rgba(COVERAGE_COLOURS[0])
PROCESSED_RGBA = rgba(COVERAGE_COLOURS[COVERAGE_PROCESSED])
OVERLAP_RGBA = rgba(COVERAGE_COLOURS[COVERAGE_OVERLAP])
STATE_RGBA = {0: NONE_RGBA, COVERAGE_PROCESSED: PROCESSED_RGBA, COVERAGE_OVERLAP: OVERLAP_RGBA}
BOX_RGBA = (255, 255, 255, 255)
INK_RGBA = (0, 0, 0, 255)
DEFAULT_LONG_SIDE_PX = 1000
"""The default scale: whole pixels per summary cell, the map's long side at least this."""
MAX_IMAGE_PX = 10000
"""Largest PNG side; a coarser scale makes a larger field fit."""
MIN_WIDTH_PX = 520
"""Of the map area: the legend's key and text lines fit."""
MIN_HEIGHT_PX = 60
LEGEND_PX = 130
"""Height of the legend strip under the map: it hides no cell."""
MARGIN_CELLS = 2
COORDINATE_DECIMALS = 9
"""Degrees: 1e-9 deg is 0.1 mm."""
NOT_AVAILABLE_24 = 0xFFFFFF


class ExportError(FieldgridError):
    """The export cannot be made (no layout, no datum for WGS84, no refresh in time)."""


Rect = tuple[int, int, int, int]
"""Summary-cell rectangle ``(u0, v0, u1, v1)``: cells u0 <= u < u1, v0 <= v < v1."""


# ---------------------------------------------------------------------- what is exported
@dataclass
class ExportInfo:
    """Who and when: the ECU's address, NAME and own area figure, the summaries' time span."""

    ecu: int | None = None
    ecu_name: int | None = None
    """The packed J1939 NAME the ECU claimed its address with (None: no claim heard)."""
    first_s: float | None = None
    """Timestamp (s since the epoch) of the first summary exported; live: the export's time."""
    last_s: float | None = None
    ecu_processed_m2: int | None = None
    """The last FG_ProcessedAreaStatus from the ECU (None: none heard, or not available)."""
    ecu_overlap_m2: int | None = None

    def name_text(self) -> str:
        """``ECU 0x80 NAME 0x...`` with what is known."""
        ecu = "ECU ?" if self.ecu is None else f"ECU 0x{self.ecu:02X}"
        name = "NAME unknown" if self.ecu_name is None else f"NAME 0x{self.ecu_name:016X}"
        return f"{ecu}  {name}"

    def time_span(self) -> tuple[str, str] | None:
        """First and last summary time, ISO 8601 UTC; None when not known."""
        if self.first_s is None or self.last_s is None:
            return None
        return _iso(self.first_s), _iso(self.last_s)

    def time_text(self) -> str:
        """``2026-12-24 05:00:03 - 05:10:00 UTC``."""
        span = self.time_span()
        if span is None:
            return "time unknown"
        first, last = (t.replace("T", " ").removesuffix("Z") for t in span)
        if first[:10] == last[:10]:
            last = last[11:]
        return f"{first} - {last} UTC"

    def area_note(self, processed_m2: float, cell_m: float) -> str:
        """Why the exported area and the ECU's figure differ (or that the figure is missing)."""
        if self.ecu_processed_m2 is None:
            return "the ECU's own figure (FG_ProcessedAreaStatus) is not in the source"
        diff = processed_m2 - self.ecu_processed_m2
        pct = 100.0 * diff / self.ecu_processed_m2 if self.ecu_processed_m2 else 0.0
        return (
            f"the ECU reports {self.ecu_processed_m2} m² (FG_ProcessedAreaStatus, its fine "
            f"coverage cells); this export counts {cell_m:g} m summary cells, each processed "
            f"when at least half of its cells are, so it differs along the outlines: "
            f"{diff:+.0f} m² ({pct:+.1f} %)"
        )


def _iso(t: float) -> str:
    return datetime.fromtimestamp(t, UTC).isoformat(timespec="seconds").replace("+00:00", "Z")


class EcuFacts:
    """Per source address, the last NAME claimed and the last processed-area status heard."""

    def __init__(self) -> None:
        """Nothing heard yet."""
        self.names = j1939.AddressTable()
        self.areas: dict[int, tuple[int | None, int | None]] = {}

    def feed(self, msg: can.Message) -> None:
        """Take an AddressClaimed or FG_ProcessedAreaStatus frame; ignore every other."""
        if not msg.is_extended_id or msg.is_remote_frame or len(msg.data) != 8:
            return
        ident = j1939.unpack_id(msg.arbitration_id & 0x1FFFFFFF)
        data = bytes(msg.data)
        if ident.pgn == j1939.PGN_ADDRESS_CLAIMED:
            self.names.claim(ident.source, j1939.Name.from_bytes(data))
        elif ident.pgn == j1939.PGN_FG_PROCESSED_AREA_STATUS:
            processed = int.from_bytes(data[0:3], "little")
            overlap = int.from_bytes(data[3:6], "little")
            self.areas[ident.source] = (
                None if processed == NOT_AVAILABLE_24 else processed,
                None if overlap == NOT_AVAILABLE_24 else overlap,
            )

    def info(self, ecu: int | None, first_s: float | None, last_s: float | None) -> ExportInfo:
        """What is known of ``ecu``."""
        processed, overlap = self.areas.get(ecu, (None, None)) if ecu is not None else (None, None)
        name = self.names.get(ecu)
        return ExportInfo(
            ecu, None if name is None else name.pack(), first_s, last_s, processed, overlap
        )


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


def cell_polygons(rows: dict[int, list[tuple[int, int]]]) -> MultiPolygon:
    """The outlines of the cells in ``rows`` (in cell corners): the union of their rectangles.

    Exteriors run counter-clockwise, holes clockwise, without collinear vertices.

    Cells that touch only diagonally are separate polygons that share a corner (valid).
    """
    boxes = [shapely.box(*rect) for rect in merge_rectangles(rows)]
    if not boxes:
        return MultiPolygon()
    union = shapely.union_all(boxes).simplify(0)  # tolerance 0 drops only collinear points
    parts = list(union.geoms) if isinstance(union, MultiPolygon) else [union]
    return MultiPolygon([orient(p, 1.0) for p in parts if isinstance(p, Polygon)])


# ---------------------------------------------------------------------- GeoJSON, Shapefile, GPKG
def _require_layout(mirror: TileMirror) -> Any:
    if mirror.layout is None:
        raise ExportError("no Layout message received: the map geometry is unknown")
    return mirror.layout


@dataclass(frozen=True, slots=True)
class Feature:
    """One exported class in WGS84: its outlines (lon/lat) and its properties."""

    name: str
    geometry: MultiPolygon
    properties: dict[str, Any]


def coverage_features(mirror: TileMirror, info: ExportInfo | None = None) -> list[Feature]:
    """The "processed" and "overlap" features in lon/lat (see the module doc).

    Raises:
        ExportError: no layout, or the map is not anchored (no datum).
    """
    layout = _require_layout(mirror)
    datum = layout.datum
    if datum is None:
        raise ExportError(
            "the map is not anchored (the Layout has no datum): GeoJSON, Shapefile and "
            "GeoPackage need WGS84 coordinates; export a PNG instead"
        )
    info = info or ExportInfo()
    enu = LocalEnu(datum)
    s = layout.summary_cell_m
    ox, oy = layout.coverage_cell_origin(0, 0)

    def lonlat(corners: Any) -> Any:  # (N, 2) cell corners -> (N, 2) lon, lat
        out = []
        for u, v in corners:
            g = enu.to_geodetic((ox + float(u) * s, oy + float(v) * s, 0.0))
            out.append(
                (
                    round(g.longitude_deg, COORDINATE_DECIMALS),
                    round(g.latitude_deg, COORDINATE_DECIMALS),
                )
            )
        return np.array(out, dtype=float).reshape(-1, 2)  # shapely 2.0 takes an array only

    span = info.time_span()
    processed, overlap = mirror.coverage_area_m2()
    common = {
        "cell_m": s,
        "ecu_address": info.ecu,
        "ecu_name": None if info.ecu_name is None else f"{info.ecu_name:016X}",
        "time_start": span[0] if span else None,
        "time_end": span[1] if span else None,
        "ecu_processed_m2": info.ecu_processed_m2,
        "ecu_overlap_m2": info.ecu_overlap_m2,
        "area_note": info.area_note(processed, s),
    }
    features = []
    for name, states, area in (
        ("processed", (COVERAGE_PROCESSED, COVERAGE_OVERLAP), processed),
        ("overlap", (COVERAGE_OVERLAP,), overlap),
    ):
        cells = cell_polygons(coverage_rows(mirror, states))
        geometry = shapely.transform(cells, lonlat)
        properties = {
            "class": name,
            "area_m2": area,
            "area_ha": area / 10000.0,
            "polygons": len(cells.geoms),
            **common,
        }
        features.append(Feature(name, geometry, properties))
    return features


def _rings(polygon: Polygon) -> list[list[list[float]]]:
    return [[list(c) for c in ring.coords] for ring in (polygon.exterior, *polygon.interiors)]


def coverage_geojson(
    mirror: TileMirror, info: ExportInfo | None = None, features: list[Feature] | None = None
) -> dict[str, Any]:
    """RFC 7946 FeatureCollection of the processed and overlap areas.

    ``features`` as made by :func:`coverage_features` (default: made). Raises as it.
    """
    features = coverage_features(mirror, info) if features is None else features
    return {
        "type": "FeatureCollection",
        "features": [
            {
                "type": "Feature",
                "properties": f.properties,
                "geometry": {
                    "type": "MultiPolygon",
                    "coordinates": [_rings(p) for p in f.geometry.geoms],
                },
            }
            for f in features
        ],
    }


def write_geojson(
    mirror: TileMirror,
    path: str | Path,
    info: ExportInfo | None = None,
    features: list[Feature] | None = None,
) -> dict[str, Any]:
    """Write :func:`coverage_geojson` to ``path``; returns it. Raises as it and ``OSError``."""
    doc = coverage_geojson(mirror, info, features)
    Path(path).write_text(json.dumps(doc, separators=(",", ":")) + "\n", encoding="utf-8")
    return doc


VECTOR_DRIVERS = {".shp": "ESRI Shapefile", ".gpkg": "GPKG"}
"""The vector formats written through GDAL/OGR (pyogrio), by the output's suffix."""
SHAPEFILE_FIELDS = {
    "class": "class",
    "area_m2": "area_m2",
    "area_ha": "area_ha",
    "polygons": "polygons",
    "cell_m": "cell_m",
    "ecu_address": "ecu_addr",
    "ecu_name": "ecu_name",
    "time_start": "t_start",
    "time_end": "t_end",
    "ecu_processed_m2": "ecu_m2",
    "ecu_overlap_m2": "ecu_ovl_m2",
    "area_note": "area_note",
}
"""GeoJSON property -> DBF field name (at most 10 characters); a GeoPackage keeps the former."""
FIELD_TYPES: dict[str, Any] = {
    "class": object,
    "area_m2": np.float64,
    "area_ha": np.float64,
    "polygons": np.int64,
    "cell_m": np.float64,
    "ecu_address": np.int64,
    "ecu_name": object,
    "time_start": object,
    "time_end": object,
    "ecu_processed_m2": np.int64,
    "ecu_overlap_m2": np.int64,
    "area_note": object,
}
"""The vector outputs' columns, in order, and their types (object: text)."""


def write_vector(
    mirror: TileMirror,
    path: str | Path,
    info: ExportInfo | None = None,
    features: list[Feature] | None = None,
) -> list[Feature]:
    """Write the features as an ESRI Shapefile (``.shp``) or a GeoPackage (``.gpkg``).

    One MultiPolygon record per class in layer ``coverage``, on EPSG:4326 (lon/lat), with the
    GeoJSON's properties (:data:`SHAPEFILE_FIELDS` names them in a Shapefile's DBF; a value
    not known is a null). GDAL/OGR writes the format (pyogrio): a Shapefile gets its ``.shx``
    ``.dbf`` ``.prj`` ``.cpg``, rings in its own orientation, and a class without outlines (no
    overlap) a null shape. ``features`` as made by :func:`coverage_features` (default: made).

    Raises:
        ExportError: not a ``.shp`` or ``.gpkg`` name, or as :func:`coverage_features`.
        OSError: the file cannot be written.
    """
    out = Path(path)
    driver = VECTOR_DRIVERS.get(out.suffix.lower())
    if driver is None:
        raise ExportError(f"{out}: name the file .shp or .gpkg (the vector format)")
    features = coverage_features(mirror, info) if features is None else features
    names = list(FIELD_TYPES)
    columns: list[Any] = []
    masks: list[Any] = []
    for name in names:
        # one type a column whatever the values (a null is the mask's): exports of one field
        # append and join in a GIS
        kind = FIELD_TYPES[name]
        values = [f.properties[name] for f in features]
        filler: Any = "" if kind is object else 0
        columns.append(np.array([filler if v is None else v for v in values], dtype=kind))
        masks.append(np.array([v is None for v in values]) if None in values else None)
    if driver == "ESRI Shapefile":
        names = [SHAPEFILE_FIELDS[n] for n in names]
        for stale in (".shp", ".shx", ".dbf", ".prj", ".cpg"):  # GDAL refuses to overwrite
            out.with_suffix(stale).unlink(missing_ok=True)
    else:
        out.unlink(missing_ok=True)
    geometry = np.array([shapely.to_wkb(f.geometry) for f in features], dtype=object)
    try:
        pyogrio.raw.write(
            str(out),
            geometry,
            columns,
            names,
            field_mask=masks,
            layer="coverage",
            driver=driver,
            geometry_type="MultiPolygon",
            crs="EPSG:4326",
        )
    except pyogrio.errors.DataSourceError as e:
        raise OSError(f"{out}: {e}") from e
    return features


# ---------------------------------------------------------------------- PNG
Box = tuple[int, int, int, int]
"""(left, top, right, bottom), inclusive pixels."""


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
    scale_bar_box: Box
    """The bar itself."""
    north_arrow_box: Box
    key_boxes: dict[int, Box]
    """Coverage state -> its colour swatch in the key."""
    lines: tuple[tuple[str, Box], ...]
    """The legend's text lines (area, ECU and NAME, time span) and where each is drawn."""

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
    """``500 m``, ``2 km``."""
    if metres >= 1000:
        return f"{metres / 1000:g} km"
    return f"{metres:g} m"


def default_m_per_px(cell_m: float, long_side_cells: int) -> float:
    """Metres per pixel for whole pixels per summary cell, long side >= DEFAULT_LONG_SIDE_PX.

    The fewest pixels per cell that reach it; one per cell for a field that is larger.
    """
    return cell_m / max(1, math.ceil(DEFAULT_LONG_SIDE_PX / max(1, long_side_cells)))


def render_png(
    mirror: TileMirror,
    path: str | Path,
    m_per_px: float | None = None,
    info: ExportInfo | None = None,
) -> RenderInfo:
    """Render the coverage layer to a PNG (north up) and return where things are.

    ``m_per_px`` defaults to :func:`default_m_per_px`. The image covers the processed area
    with a margin of 2 cells, at least ``MIN_WIDTH_PX`` x ``MIN_HEIGHT_PX``; a white legend
    strip of ``LEGEND_PX`` below it holds the colour key, the area, ``info``'s ECU, NAME and
    time span, the scale bar and the north arrow.

    Raises:
        ExportError: no layout; the image would be over ``MAX_IMAGE_PX`` on a side.
        ValueError: ``m_per_px`` not positive.
        OSError: the file cannot be written.
    """
    layout = _require_layout(mirror)
    info = info or ExportInfo()
    s = layout.summary_cell_m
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
    mpp = default_m_per_px(s, max(u_hi - u_lo, v_hi - v_lo)) if m_per_px is None else m_per_px
    if not mpp > 0:
        raise InvalidValueError(f"metres per pixel must be positive, got {mpp}")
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
            f"pass a larger --scale (m/px, at most {MAX_IMAGE_PX} px a side)"
        )
    image = Image.new("RGBA", (width, height + LEGEND_PX), NONE_RGBA)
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
    key = _key(draw, height)
    processed, overlap = mirror.coverage_area_m2()
    area = format_summary(processed, overlap).replace("m²", "m2")  # the built-in font has no ²
    lines = _text_lines(draw, height + 30, (area, info.name_text(), info.time_text()))
    bar_box, bar_m, bar_px = _scale_bar(draw, width, height + LEGEND_PX, mpp)
    arrow_box = _north_arrow(draw, width, height)
    image.save(path, format="PNG")
    return RenderInfo(
        width,
        height + LEGEND_PX,
        height,
        mpp,
        x0,
        y1,
        bar_m,
        bar_px,
        bar_box,
        arrow_box,
        key,
        lines,
    )


def _font(size: int) -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    try:
        return ImageFont.load_default(size)
    except (TypeError, OSError):  # pillow without FreeType: the bitmap font
        return ImageFont.load_default()


def _key(draw: ImageDraw.ImageDraw, top: int) -> dict[int, Box]:
    """Swatches and words for processed, overlap and not processed, in one row."""
    font = _font(12)
    boxes: dict[int, Box] = {}
    x = 10
    for state in (COVERAGE_PROCESSED, COVERAGE_OVERLAP, 0):
        box = (x, top + 8, x + 13, top + 21)
        draw.rectangle(box, fill=STATE_RGBA[state], outline=INK_RGBA)
        boxes[state] = box
        draw.text((x + 20, top + 8), COVERAGE_LABELS[state], fill=INK_RGBA, font=font)
        x += 20 + round(draw.textlength(COVERAGE_LABELS[state], font=font)) + 24
    return boxes


def _text_lines(
    draw: ImageDraw.ImageDraw, top: int, texts: tuple[str, ...]
) -> tuple[tuple[str, Box], ...]:
    font = _font(12)
    out = []
    for k, text in enumerate(texts):
        x, y = 10, top + 18 * k
        left, upper, right, lower = draw.textbbox((x, y), text, font=font)
        draw.text((x, y), text, fill=INK_RGBA, font=font)
        out.append((text, (int(left), int(upper), int(right), int(lower))))
    return tuple(out)


def _scale_bar(
    draw: ImageDraw.ImageDraw, width: int, height: int, mpp: float
) -> tuple[Box, float, int]:
    metres = nice_length(0.3 * width * mpp)
    px = max(1, round(metres / mpp))
    font = _font(12)
    text = length_text(metres)
    tb = draw.textbbox((0, 0), text, font=font)
    left, bottom = width - 60 - px, height - 10
    bar_top, bar_bottom = bottom - 6, bottom - 3
    draw.rectangle((left, bar_top, left + px - 1, bar_bottom), fill=INK_RGBA)
    for x in (left, left + px - 1):  # end ticks
        draw.line((x, bar_top - 4, x, bar_bottom), fill=INK_RGBA, width=1)
    draw.text((left, bar_top - 6 - (tb[3] - tb[1]) - tb[1]), text, fill=INK_RGBA, font=font)
    return (left, bar_top, left + px - 1, bar_bottom), metres, px


def _north_arrow(draw: ImageDraw.ImageDraw, width: int, top: int) -> Box:
    """An arrow pointing up with an "N", at the right end of the legend strip."""
    right = width - 10
    box = (right - 30, top + 4, right, top + 44)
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
    streams: PassiveStreams = field(default_factory=PassiveStreams)
    """Every ECU -> subscriber stream heard, with its mirror, and the transport receiver."""
    info: ExportInfo = field(default_factory=ExportInfo)
    """The exported stream's ECU NAME, time span and own area figure."""
    note: str | None = None
    """Set when the log was incomplete (a BLF cut off): what was read of it."""

    @property
    def summaries(self) -> int:
        """Summaries applied, every stream."""
        return self.streams.summaries


def _iter_log(log: LogFile, progress: bool) -> Iterator[can.Message]:
    if not progress:
        yield from log
        return
    with Progress(
        TextColumn("reading {task.description}"),
        BarColumn(),
        TextColumn("{task.percentage:>3.0f}%"),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        transient=True,
    ) as bar:
        task = bar.add_task(log.path.name, total=log.size)
        for n, msg in enumerate(log):
            if n % 2000 == 0:
                position = log.position()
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
    """Rebuild the tile mirror from a bus log (``.log`` candump, ``.asc``, ``.blf``).

    Transfers are reassembled passively (:class:`~fieldgrid.protocol.mirror.PassiveStreams`,
    the log's timestamps as the clock); every ECU -> subscriber stream of summaries feeds its
    own mirror, whose layer mask follows the subscribe commands seen. The stream exported is
    the given one, else the one with a layout and the most coverage blocks (then the most
    summaries).

    Raises:
        LogReadError: the file cannot be read (see :class:`~fieldgrid.operator.recording.LogFile`).
    """
    log = LogFile(path)
    facts = EcuFacts()
    result = LogResult(None, streams=PassiveStreams(ecu=ecu, subscriber=subscriber))
    for msg in _iter_log(log, progress):
        result.frames += 1
        now = float(msg.timestamp)
        facts.feed(msg)
        result.streams.feed(msg, now)
        result.streams.poll(now)
    result.note = log.note
    chosen = result.streams.busiest()
    if chosen is not None and chosen.stream is not None:
        result.mirror = chosen.mirror
        result.ecu, result.subscriber = chosen.stream
        result.info = facts.info(result.ecu, chosen.first_at, chosen.last_at)
    return result


def live_mirror(
    bus: can.BusABC,
    *,
    ecu: int | None = None,
    timeout_s: float = 30.0,
    options: NodeOptions | None = None,
    layer: str | None = None,
) -> tuple[TileMirror, ExportInfo]:
    """The coverage layer mirrored live: claim an address, subscribe, wait for a full refresh.

    ``layer``: the local layer of that name too (all layers are subscribed, as the layout
    that names them comes with the refresh).

    Returns a copy of the mirror and what is known of the ECU (its time span is the
    refresh's: from the subscribe to its end); unsubscribes and stops the node
    (``options``: its NAME and address).

    Raises:
        ExportError: no address could be claimed, or no refresh ended within ``timeout_s``.
    """
    layers = 1 << LAYER_COVERAGE if layer is None else ALL_LAYERS
    mirror = TileMirror(layers=layers)
    facts = EcuFacts()
    node = GatewayNode(bus, mirror=mirror, options=options, purpose="export")
    node.add_frame_listener(facts.feed)
    try:
        node.start()
        if not node.wait_claimed(2.0):
            problem = node.core.problem
            raise ExportError(
                "could not claim an address on the bus" + (f": {problem}" if problem else "")
            )
        started = datetime.now(UTC).timestamp()
        node.subscribe(ecu, MAX_TRANSFER, layers)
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
    return snapshot, facts.info(found, started, datetime.now(UTC).timestamp())
