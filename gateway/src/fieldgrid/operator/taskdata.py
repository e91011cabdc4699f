"""``fieldgrid export --taskdata``: the ECU's processed area as ISO 11783-10 TaskData (ISO-XML).

Writes ``DIR/TASKDATA/TASKDATA.XML`` (ISO 11783-10 version 4.3, the schema revision
``ISO11783_TaskFile_V4-3.xsd``) and, for the grid form, ``DIR/TASKDATA/GRD00000.BIN``:

* the root ``ISO11783_TaskData`` (VersionMajor 4, VersionMinor 3, DataTransferOrigin 2: from
  the machine side, MICS), TaskControllerManufacturer ``fieldgrid``;
* ``DVC`` the ECU (its J1939 NAME as ClientNAME) with one ``DET`` (type 1, device) and a
  ``DPD`` for DDI 116 (0x0074, Total Area, m², trigger "total"), so the task's total can name
  the element it belongs to;
* one ``TSK`` (TaskStatus 4, completed: a documentation of work done) holding

  - ``TZN`` 0 "not processed" and ``TZN`` 1 "processed", each with a ``PDV`` of DDI 141
    (0x008D, Actual Work State: 0 = off, 1 = on); code 0 is the task's default and
    out-of-field zone (H, J);
  - polygons form: one ``TZN`` per treated polygon (codes 2, 3, ...: the schema allows one
    ``PLN`` a zone), each with Actual Work State 1 and a ``PLN`` of type 2 (treatment zone)
    whose ``LSG`` type 1 is the exterior ring and type 2 each hole, closed, ``PNT`` type 2
    with C north, D east in WGS84 degrees (9 decimals);
  - grid form: a ``GRD`` of type 1: one byte a cell holding the treatment zone code (1
    processed, 0 not), row-major from the south-west corner (row 0 the southernmost, column 0
    the westernmost), cells of equal size in degrees (C north, D east), the cell centres
    sampled in the ECU's map;
  - ``DAN`` allocating the device (its NAME) to the task;
  - ``TIM`` type 4 (effective) over the summaries' time span with a ``DLV`` of DDI 116: the
    processed area in m², the figure ``fieldgrid export`` prints (summary cells of state 1 or 2).

Written with the standard library's ElementTree, no hand-built strings. Without a datum (map
not anchored) there are no WGS84 coordinates: :class:`~fieldgrid.operator.export.ExportError`.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

import numpy as np
from shapely.geometry import Polygon

from fieldgrid import __version__
from fieldgrid.errors import InvalidValueError
from fieldgrid.operator.export import (
    ExportError,
    ExportInfo,
    _iso,
    _require_layout,
    cell_polygons,
    coverage_rows,
)
from fieldgrid.protocol.geodesy import WGS84_A, WGS84_E2, Geodetic, LocalEnu
from fieldgrid.protocol.mirror import TileMirror
from fieldgrid.protocol.summaries import COVERAGE_OVERLAP, COVERAGE_PROCESSED

Form = Literal["polygons", "grid", "both"]
FORMS: tuple[Form, ...] = ("polygons", "grid", "both")

VERSION_MAJOR = 4
VERSION_MINOR = 3
"""The schema revision written and validated against (ISO11783_TaskFile_V4-3.xsd)."""
DATA_TRANSFER_ORIGIN_MICS = 2
TASK_STATUS_COMPLETED = 4
TIME_TYPE_EFFECTIVE = 4
POLYGON_TYPE_TREATMENT_ZONE = 2
LINE_STRING_EXTERIOR = 1
LINE_STRING_INTERIOR = 2
POINT_TYPE_OTHER = 2
GRID_TYPE_1 = 1
DDI_TOTAL_AREA = 0x0074
"""DDI 116, Total Area, m² (resolution 1)."""
DDI_ACTUAL_WORK_STATE = 0x008D
"""DDI 141, Actual Work State: 0 off (not worked), 1 on (worked)."""
ZONE_NOT_PROCESSED = 0
ZONE_PROCESSED = 1
FIRST_POLYGON_ZONE = 2
MAX_ZONE_CODE = 254
DEVICE_ID = "DVC1"
ELEMENT_ID = "DET1"
TASK_ID = "TSK1"
GRID_NAME = "GRD00000"
GRID_FILE = GRID_NAME + ".BIN"
"""ISO 11783-10 file names are upper case 8.3."""
UNKNOWN_NAME = "0000000000000000"
STRUCTURE_LABEL = "00000000000000"
"""7 bytes: the ECU has no device object pool, so no structure label to quote."""
LOCALIZATION_LABEL = "FF000000006E65"
"""7 bytes as TaskData writes them (reserved FF first, language code last): 'en', metric."""
DECIMALS = 9
MAX_GRID_CELLS = 50_000_000


@dataclass(frozen=True, slots=True)
class GridInfo:
    """The grid written: its south-west corner and cell size in degrees, its size, its codes."""

    min_north_deg: float
    min_east_deg: float
    cell_north_deg: float
    cell_east_deg: float
    columns: int
    rows: int
    cell_m: float
    codes: np.ndarray[Any, np.dtype[np.uint8]]
    """(rows, columns), row 0 the southernmost."""

    @property
    def processed_cells(self) -> int:
        """Cells coded processed."""
        return int(np.count_nonzero(self.codes == ZONE_PROCESSED))


@dataclass(frozen=True, slots=True)
class TaskDataInfo:
    """What :func:`write_taskdata` wrote."""

    xml_path: Path
    processed_m2: float
    polygons: int
    grid: GridInfo | None
    grid_path: Path | None


# ---------------------------------------------------------------------- geometry
def _radii(lat_deg: float, height_m: float) -> tuple[float, float]:
    """Meridian and prime-vertical radii of curvature (m) at a latitude, ``height_m`` up."""
    s = math.sin(math.radians(lat_deg))
    w = 1.0 - WGS84_E2 * s * s
    return WGS84_A * (1.0 - WGS84_E2) / w**1.5 + height_m, WGS84_A / math.sqrt(w) + height_m


def _enu_of(enu: LocalEnu, lat_deg: Any, lon_deg: Any, height_m: float) -> tuple[Any, Any]:
    """East, north (m) of geodetic positions: geodesy.py's formulas over numpy arrays."""
    lat = np.radians(lat_deg)
    lon = np.radians(lon_deg)
    s, c = np.sin(lat), np.cos(lat)
    n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * s * s)
    dx = (n + height_m) * c * np.cos(lon) - enu.origin_ecef[0]
    dy = (n + height_m) * c * np.sin(lon) - enu.origin_ecef[1]
    dz = (n * (1.0 - WGS84_E2) + height_m) * s - enu.origin_ecef[2]
    e, nn, _u = enu.rotation
    return (
        e[0] * dx + e[1] * dy + e[2] * dz,
        nn[0] * dx + nn[1] * dy + nn[2] * dz,
    )


def _floor9(value: float) -> float:
    scale = float(10**DECIMALS)
    return math.floor(value * scale) / scale


def coverage_grid(mirror: TileMirror, cell_m: float | None = None) -> GridInfo | None:
    """The processed area as a grid of equal-degree cells (None: nothing processed).

    The grid spans the processed cells' bounding box; its cells are ``cell_m`` (default: the
    summary cell) on a side at the grid's middle latitude, its south-west corner on a cell
    corner of the map. Each cell's code is the state of the map cell under its centre:
    processed (state 1 or 2) or not. At the map's cell size and near the datum the centres
    fall in the map's cells one to one, so the processed count is the map's.

    Raises:
        ExportError: no layout or no datum; the grid would have more than ``MAX_GRID_CELLS``.
        InvalidValueError: ``cell_m`` not positive.
    """
    layout = _require_layout(mirror)
    datum = _require_datum(layout)
    s = layout.summary_cell_m
    size = s if cell_m is None else cell_m
    if not size > 0:
        raise InvalidValueError(f"--taskdata-cell must be positive, got {size}")
    rows_runs = coverage_rows(mirror, (COVERAGE_PROCESSED, COVERAGE_OVERLAP))
    if not rows_runs:
        return None
    ox, oy = layout.coverage_cell_origin(0, 0)
    u_lo = min(r[0][0] for r in rows_runs.values())
    u_hi = max(r[-1][1] for r in rows_runs.values())
    v_lo, v_hi = min(rows_runs), max(rows_runs) + 1
    enu = LocalEnu(datum)
    corners = [
        enu.to_geodetic((ox + u * s, oy + v * s, 0.0)) for u in (u_lo, u_hi) for v in (v_lo, v_hi)
    ]
    lat0 = _floor9(min(g.latitude_deg for g in corners))
    lon0 = _floor9(min(g.longitude_deg for g in corners))
    lat1 = max(g.latitude_deg for g in corners)
    lon1 = max(g.longitude_deg for g in corners)
    # metres at the datum's height, where the map's tangent plane is
    m_radius, n_radius = _radii(0.5 * (lat0 + lat1), datum.height_m)
    dlat = math.degrees(size / m_radius)
    dlon = math.degrees(size / (n_radius * math.cos(math.radians(0.5 * (lat0 + lat1)))))
    # the box in whole cells; a sliver under 1 % of a cell (the meridians converge over the
    # box, and the 9 decimals of the corner) adds none
    rows = max(1, math.ceil((lat1 - lat0) / dlat - 0.01))
    columns = max(1, math.ceil((lon1 - lon0) / dlon - 0.01))
    if rows * columns > MAX_GRID_CELLS:
        raise ExportError(
            f"the TaskData grid would have {rows} x {columns} cells at {size:g} m; "
            f"pass a larger --taskdata-cell"
        )
    lats = lat0 + (np.arange(rows) + 0.5) * dlat
    lons = lon0 + (np.arange(columns) + 0.5) * dlon
    lat_grid, lon_grid = np.meshgrid(lats, lons, indexing="ij")
    x, y = _enu_of(enu, lat_grid, lon_grid, datum.height_m)
    u = np.floor((x - ox) / s).astype(np.int64)
    v = np.floor((y - oy) / s).astype(np.int64)
    processed = _processed_cells(mirror)
    codes = np.zeros((rows, columns), dtype=np.uint8)
    if processed:
        keys = u * (1 << 32) + v
        wanted = np.fromiter(((pu << 32) + pv for pu, pv in processed), dtype=np.int64)
        codes[np.isin(keys, wanted)] = ZONE_PROCESSED
    return GridInfo(lat0, lon0, dlat, dlon, columns, rows, size, codes)


def _processed_cells(mirror: TileMirror) -> set[tuple[int, int]]:
    out: set[tuple[int, int]] = set()
    for v, runs in coverage_rows(mirror, (COVERAGE_PROCESSED, COVERAGE_OVERLAP)).items():
        for u0, u1 in runs:
            out.update((u, v) for u in range(u0, u1))
    return out


def _require_datum(layout: Any) -> Geodetic:
    datum: Geodetic | None = layout.datum
    if datum is None:
        raise ExportError(
            "the map is not anchored (the Layout has no datum): TaskData needs WGS84 "
            "coordinates; export a PNG instead"
        )
    return datum


def coverage_polygons_wgs84(mirror: TileMirror) -> list[tuple[Polygon, float]]:
    """The processed outlines as (lon/lat polygon, area in m²), largest first.

    Raises:
        ExportError: no layout or no datum.
    """
    layout = _require_layout(mirror)
    enu = LocalEnu(_require_datum(layout))
    s = layout.summary_cell_m
    ox, oy = layout.coverage_cell_origin(0, 0)
    cells = cell_polygons(coverage_rows(mirror, (COVERAGE_PROCESSED, COVERAGE_OVERLAP)))

    def ring(coords: Any) -> list[tuple[float, float]]:
        out = []
        for u, v in coords:
            g = enu.to_geodetic((ox + float(u) * s, oy + float(v) * s, 0.0))
            out.append((g.longitude_deg, g.latitude_deg))
        return out

    polys = [
        (Polygon(ring(p.exterior.coords), [ring(h.coords) for h in p.interiors]), p.area * s * s)
        for p in cells.geoms
    ]
    return sorted(polys, key=lambda pa: -pa[1])


# ---------------------------------------------------------------------- XML
def _deg(value: float) -> str:
    return f"{value:.{DECIMALS}f}"


def _size(value: float) -> str:
    """A cell size in degrees as a plain xs:double (no exponent), 15 decimals."""
    return f"{value:.15f}"


def _sub(parent: ET.Element, tag: str, **attrs: str) -> ET.Element:
    return ET.SubElement(parent, tag, attrs)


def _zone(task: ET.Element, code: int, name: str, work_state: int) -> ET.Element:
    zone = _sub(task, "TZN", A=str(code), B=name[:32])
    _sub(zone, "PDV", A=f"{DDI_ACTUAL_WORK_STATE:04X}", B=str(work_state))
    return zone


def _polygon(zone: ET.Element, poly: Polygon, area_m2: float, k: int) -> None:
    pln = _sub(
        zone,
        "PLN",
        A=str(POLYGON_TYPE_TREATMENT_ZONE),
        B=f"processed {k}",
        C=str(round(area_m2)),
        E=f"PLN{k}",
    )
    for kind, coords in (
        (LINE_STRING_EXTERIOR, poly.exterior.coords),
        *((LINE_STRING_INTERIOR, h.coords) for h in poly.interiors),
    ):
        lsg = _sub(pln, "LSG", A=str(kind))
        for lon, lat in coords:  # closed: the first point again last
            _sub(lsg, "PNT", A=str(POINT_TYPE_OTHER), C=_deg(lat), D=_deg(lon))


def taskdata_tree(
    mirror: TileMirror,
    info: ExportInfo | None = None,
    *,
    form: Form = "both",
    cell_m: float | None = None,
    now_s: float | None = None,
) -> tuple[ET.ElementTree[ET.Element], GridInfo | None, int]:
    """The TASKDATA.XML tree, the grid (None: none written) and the number of polygons.

    ``now_s``: the time of the task when ``info`` has no time span (default: now).

    Raises:
        ExportError: no layout, no datum, more polygons than treatment zone codes, a grid too
            large.
        InvalidValueError: unknown ``form``, ``cell_m`` not positive.
    """
    if form not in FORMS:
        raise InvalidValueError(f"--taskdata-form must be one of {', '.join(FORMS)}, got {form}")
    layout = _require_layout(mirror)
    _require_datum(layout)
    info = info or ExportInfo()
    processed_m2, _overlap = mirror.coverage_area_m2()
    polygons = coverage_polygons_wgs84(mirror) if form in ("polygons", "both") else []
    if len(polygons) > MAX_ZONE_CODE - FIRST_POLYGON_ZONE + 1:
        raise ExportError(
            f"{len(polygons)} treated polygons, but a task has codes for only "
            f"{MAX_ZONE_CODE - FIRST_POLYGON_ZONE + 1} polygon zones: "
            "pass --taskdata-form grid"
        )
    if cell_m is not None and not cell_m > 0:
        raise InvalidValueError(f"--taskdata-cell must be positive, got {cell_m}")
    grid = coverage_grid(mirror, cell_m) if form in ("grid", "both") else None
    version = __version__[:32]
    root = ET.Element(
        "ISO11783_TaskData",
        {
            "VersionMajor": str(VERSION_MAJOR),
            "VersionMinor": str(VERSION_MINOR),
            "ManagementSoftwareManufacturer": "fieldgrid",
            "ManagementSoftwareVersion": version,
            "TaskControllerManufacturer": "fieldgrid",
            "TaskControllerVersion": version,
            "DataTransferOrigin": str(DATA_TRANSFER_ORIGIN_MICS),
        },
    )
    name = UNKNOWN_NAME if info.ecu_name is None else f"{info.ecu_name:016X}"
    ecu = "?" if info.ecu is None else f"0x{info.ecu:02X}"
    device = _sub(
        root,
        "DVC",
        A=DEVICE_ID,
        B=f"fieldgrid ECU {ecu}",
        C=version,
        D=name,
        F=STRUCTURE_LABEL,
        G=LOCALIZATION_LABEL,
    )
    element = _sub(device, "DET", A=ELEMENT_ID, B="1", C="1", D="fieldgrid ECU", E="0", F="0")
    _sub(element, "DOR", A="2")
    _sub(
        device,
        "DPD",
        A="2",
        B=f"{DDI_TOTAL_AREA:04X}",
        C="1",  # member of the default set
        D="16",  # trigger: total
        E="Total Area",
    )
    span = info.time_span()
    if span is None:
        start = stop = _iso(datetime.now(UTC).timestamp() if now_s is None else now_s)
    else:
        start, stop = span
    task = _sub(
        root,
        "TSK",
        A=TASK_ID,
        B=f"fieldgrid coverage {start[:10]}",
        G=str(TASK_STATUS_COMPLETED),
        H=str(ZONE_NOT_PROCESSED),
        J=str(ZONE_NOT_PROCESSED),
    )
    _zone(task, ZONE_NOT_PROCESSED, "not processed", 0)
    _zone(task, ZONE_PROCESSED, "processed", 1)
    for k, (poly, area) in enumerate(polygons, start=1):
        zone = _zone(task, FIRST_POLYGON_ZONE + k - 1, f"processed {k}", 1)
        _polygon(zone, poly, area, k)
    time = _sub(task, "TIM", A=start, B=stop, D=str(TIME_TYPE_EFFECTIVE))
    _sub(time, "DLV", A=f"{DDI_TOTAL_AREA:04X}", B=str(round(processed_m2)), C=ELEMENT_ID)
    _sub(task, "DAN", A=name, C=DEVICE_ID)
    if grid is not None:
        _sub(
            task,
            "GRD",
            A=_deg(grid.min_north_deg),
            B=_deg(grid.min_east_deg),
            C=_size(grid.cell_north_deg),
            D=_size(grid.cell_east_deg),
            E=str(grid.columns),
            F=str(grid.rows),
            G=GRID_NAME,
            H=str(grid.rows * grid.columns),
            I=str(GRID_TYPE_1),
        )
    tree: ET.ElementTree[ET.Element] = ET.ElementTree(root)
    ET.indent(tree)
    return tree, grid, len(polygons)


def write_taskdata(
    mirror: TileMirror,
    folder: str | Path,
    info: ExportInfo | None = None,
    *,
    form: Form = "both",
    cell_m: float | None = None,
    built: tuple[ET.ElementTree[ET.Element], GridInfo | None, int] | None = None,
) -> TaskDataInfo:
    """Write ``folder/TASKDATA/TASKDATA.XML`` (and ``GRD00000.BIN``); see the module doc.

    ``folder`` must exist; its ``TASKDATA`` subfolder is created. A grid file left by an
    earlier export is removed when no grid is written. ``built``: what :func:`taskdata_tree`
    returned for these arguments (default: made).

    Raises:
        ExportError, InvalidValueError: as :func:`taskdata_tree`.
        OSError: the files cannot be written.
    """
    if built is None:
        built = taskdata_tree(mirror, info, form=form, cell_m=cell_m)
    tree, grid, polygons = built
    out = Path(folder) / "TASKDATA"
    out.mkdir(exist_ok=True)
    xml_path = out / "TASKDATA.XML"
    tree.write(xml_path, encoding="UTF-8", xml_declaration=True)
    grid_path = out / GRID_FILE
    if grid is None:
        grid_path.unlink(missing_ok=True)
    else:
        grid_path.write_bytes(np.ascontiguousarray(grid.codes, dtype=np.uint8).tobytes())
    processed, _overlap = mirror.coverage_area_m2()
    return TaskDataInfo(xml_path, processed, polygons, grid, None if grid is None else grid_path)


__all__ = [
    "FORMS",
    "GridInfo",
    "TaskDataInfo",
    "coverage_grid",
    "coverage_polygons_wgs84",
    "taskdata_tree",
    "write_taskdata",
]
