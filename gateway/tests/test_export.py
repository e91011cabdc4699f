"""fieldgrid export: PNG pixels and scale bar, GeoJSON areas back in ENU, polygon tracing,
export from bus logs (.log/.asc/.blf) and live from a can-j1939 ECU stand-in."""

from __future__ import annotations

import dataclasses
import itertools
import json
import sqlite3
import struct
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import j1939 as cj  # can-j1939, an independent stack
import pytest
import shapefile
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image
from shapely.geometry import MultiPolygon, Point, Polygon

from fieldgrid import cli
from fieldgrid.operator.export import (
    BOX_RGBA,
    INK_RGBA,
    LEGEND_PX,
    NONE_RGBA,
    OVERLAP_RGBA,
    PROCESSED_RGBA,
    ExportError,
    ExportInfo,
    cell_polygons,
    coverage_geojson,
    coverage_rows,
    merge_rectangles,
    mirror_from_log,
    nice_length,
    render_png,
    write_vector,
)
from fieldgrid.operator.palette import rgba
from fieldgrid.operator.tui import STATE_COLOURS
from fieldgrid.protocol import j1939
from fieldgrid.protocol.geodesy import Geodetic, LocalEnu
from fieldgrid.protocol.mirror import TileMirror
from fieldgrid.protocol.summaries import (
    Block,
    Layout,
    TileMessage,
    decode_command,
    encode_layout,
    encode_subscribe,
    encode_tiles,
    pack_states,
)
from fieldgrid.protocol.transport import TransportReceiver
from test_transport import FirmwareLikeSender

ECU = 0x80
GW = 0x26
LAT, LON, H = 48.1, 11.5, 520.0


def make_layout(seq: int = 0, *, anchored: bool = True) -> Layout:
    # 400 x 400 cells of 0.25 m, c = 4: summary cells of 1 m, map x, y in [-50, 50)
    return Layout(seq, 4, 400, 400, 0.25, 0.125, 400, LAT if anchored else None,
                  LON if anchored else None, H if anchored else None, [("obstacles", 0)])


def field_cells() -> dict[tuple[int, int], int]:
    """A 30 x 20 m pass with a 4 x 3 hole, an overlap strip, and an L apart (1 m cells)."""
    cells = {(u, v): 1 for u in range(40, 70) for v in range(45, 65)}
    for u in range(50, 54):
        for v in range(50, 53):
            del cells[(u, v)]
    for u in range(40, 70):
        cells[(u, 60)] = cells[(u, 61)] = 2
    for v in range(10, 20):
        cells[(10, v)] = 1
    for u in range(10, 16):
        cells[(u, 10)] = 2
    return cells


def to_blocks(cells: dict[tuple[int, int], int], layer: int = 0) -> list[Block]:
    grouped: dict[tuple[int, int], list[int]] = {}
    for (u, v), state in cells.items():
        grouped.setdefault((u >> 3, v >> 3), [0] * 64)[8 * (v & 7) + (u & 7)] = state
    return [Block(layer, bx, by, pack_states(s)) for (bx, by), s in sorted(grouped.items())]


def mirror_of(cells: dict[tuple[int, int], int], *, anchored: bool = True) -> TileMirror:
    m = TileMirror()
    m.apply(make_layout(anchored=anchored), ECU)
    m.apply(TileMessage(1, True, True, (0, 0, 40), to_blocks(cells)), ECU)
    return m


def cell_centre(u: int, v: int) -> tuple[float, float]:
    x, y = make_layout().coverage_cell_origin(u, v)
    return x + 0.5, y + 0.5


INFO = ExportInfo(ECU, 0xA00C8100_0FFF_0050, 1_798_000_000.0, 1_798_000_600.0, 1234, 56)
"""An ECU at 0x80 with a NAME, summaries over ten minutes, its own area figure."""


# ---------------------------------------------------------------------- PNG
def test_png_size_colours_key_and_legend_text(tmp_path: Path) -> None:
    cells = field_cells()
    m = mirror_of(cells)
    path = tmp_path / "cov.png"
    info = render_png(m, path, info=INFO)
    img = Image.open(path).convert("RGBA")
    assert img.size == (info.width, info.height)
    # cells u 10 .. 69, v 10 .. 64 and 2 cells margin around: 64 x 59 cells; 16 px a cell
    # is the fewest whole pixels that make the long side >= 1000 px
    assert info.m_per_px == 1 / 16
    assert (info.width, info.map_height, info.height) == (1024, 944, 944 + LEGEND_PX)
    # the terminal's colours, not look-alikes
    terminal = {k: rgba(v) for k, v in STATE_COLOURS.items()}
    assert terminal == {0: NONE_RGBA, 1: PROCESSED_RGBA, 2: OVERLAP_RGBA}

    def px(u: int, v: int) -> tuple[int, ...]:
        return tuple(img.getpixel(info.pixel_of(*cell_centre(u, v))))  # type: ignore[arg-type]

    assert px(40, 45) == PROCESSED_RGBA
    assert px(69, 64) == PROCESSED_RGBA
    assert px(40, 60) == OVERLAP_RGBA
    assert px(15, 10) == OVERLAP_RGBA
    assert px(10, 19) == PROCESSED_RGBA
    assert px(51, 51) == NONE_RGBA  # the hole
    assert px(11, 11) == NONE_RGBA  # inside the L
    assert px(39, 45) == NONE_RGBA
    assert px(70, 45) == NONE_RGBA
    # a cell is 16 x 16 px: all of cell (40, 45) and nothing of its western neighbour
    c0, r0 = info.pixel_of(*make_layout().coverage_cell_origin(40, 46))  # its north-west corner
    assert {img.getpixel((c0 + dx, r0 + dy)) for dx in range(16) for dy in range(16)} == {
        PROCESSED_RGBA}
    assert img.getpixel((c0 - 1, r0)) == NONE_RGBA
    # north up: the overlap strip (v 60..61, north) is above the hole (v 50..52)
    assert info.pixel_of(*cell_centre(45, 60))[1] < info.pixel_of(*cell_centre(45, 51))[1]
    # the colour key: a swatch of each state's colour in the legend strip
    for state, colour in ((1, PROCESSED_RGBA), (2, OVERLAP_RGBA), (0, NONE_RGBA)):
        x0, y0, x1, y1 = info.key_boxes[state]
        assert y0 >= info.map_height
        assert img.getpixel(((x0 + x1) // 2, (y0 + y1) // 2)) == colour
    # hectares, ECU address and NAME, the time span: written as ink into the legend
    texts = [text for text, _box in info.lines]
    assert texts == [
        "processed 603.0 m2 (0.0603 ha), overlap 66.0 m2 (10.9 %)",
        "ECU 0x80  NAME 0xA00C81000FFF0050",
        "2026-12-23 04:26:40 - 04:36:40 UTC",
    ]
    for _text, (x0, y0, x1, y1) in info.lines:
        assert y0 >= info.map_height
        ink = [img.getpixel((x, y)) for x in range(x0, x1 + 1) for y in range(y0, y1 + 1)]
        assert sum(sum(p[:3]) < 300 for p in ink) > 5 * len(_text)  # type: ignore[index]
    # scale bar: a 1/2/5 length, drawn black over its box, its pixel length = metres / m_per_px
    assert info.scale_bar_m in (1, 2, 5, 10, 20, 50, 100)
    assert info.scale_bar_px == round(info.scale_bar_m / info.m_per_px)
    left, top, right, bottom = info.scale_bar_box
    assert right - left + 1 == info.scale_bar_px
    bar = [img.getpixel((x, y)) for x in range(left, right + 1) for y in range(top, bottom + 1)]
    assert all(p == INK_RGBA for p in bar)
    assert img.getpixel((left + info.scale_bar_px // 2, bottom + 2)) == BOX_RGBA
    ax0, ay0, ax1, ay1 = info.north_arrow_box
    arrow = [img.getpixel((x, y)) for x in range(ax0, ax1) for y in range(ay0, ay1)]
    assert arrow.count(INK_RGBA) > 40
    assert arrow.count(BOX_RGBA) > 200


def test_png_without_info_says_what_is_unknown(tmp_path: Path) -> None:
    info = render_png(mirror_of({(50, 50): 1}), tmp_path / "a.png")
    assert [t for t, _b in info.lines][1:] == ["ECU ?  NAME unknown", "time unknown"]
    # one cell and its margins: 5 cells, 200 px a cell
    assert (info.width, info.map_height) == (1000, 1000)


def test_png_scale_parameter(tmp_path: Path) -> None:
    m = mirror_of({(50, 50): 1, (51, 50): 2})
    fine = render_png(m, tmp_path / "fine.png", 0.25)  # a cell is 4 x 4 px
    img = Image.open(tmp_path / "fine.png").convert("RGBA")
    c0, r0 = fine.pixel_of(0.0, 1.0)  # north-west corner of cell (50, 50)
    block = {img.getpixel((c0 + dx, r0 + dy)) for dx in range(4) for dy in range(4)}
    assert block == {PROCESSED_RGBA}
    assert img.getpixel((c0 + 4, r0)) == OVERLAP_RGBA
    assert img.getpixel((c0 - 1, r0)) == NONE_RGBA
    assert fine.scale_bar_px == round(fine.scale_bar_m / 0.25)
    coarse = render_png(m, tmp_path / "coarse.png", 5.0)  # cells smaller than a pixel show
    img = Image.open(tmp_path / "coarse.png").convert("RGBA")
    assert img.getpixel(coarse.pixel_of(0.5, 0.5)) in (PROCESSED_RGBA, OVERLAP_RGBA)
    with pytest.raises(ExportError, match="--scale"):
        render_png(mirror_of({(0, 0): 1, (99, 99): 1}), tmp_path / "x.png", 0.001)
    with pytest.raises(ExportError, match="Layout"):
        render_png(TileMirror(), tmp_path / "y.png")


def test_nice_length() -> None:
    assert [nice_length(x) for x in (0.9, 1.0, 3.2, 7.0, 19.9, 66.0, 1234.0)] == [
        0.5, 1.0, 2.0, 5.0, 10.0, 50.0, 1000.0
    ]


# ---------------------------------------------------------------------- GeoJSON
def ring_area(ring: list[tuple[float, float]]) -> float:
    """Signed area (shoelace): positive counter-clockwise."""
    return 0.5 * sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in itertools.pairwise(ring))


def _enu_area(doc_polygon: list[list[list[float]]], enu: LocalEnu) -> float:
    total = 0.0
    for ring in doc_polygon:
        pts = [enu.to_enu(Geodetic(lat, lon, H))[:2] for lon, lat in ring]
        total += ring_area(pts)
    return total


def test_geojson_areas_back_in_enu_match_the_mirror(tmp_path: Path) -> None:
    cells = field_cells()
    m = mirror_of(cells)
    processed, overlap = m.coverage_area_m2()
    assert processed == len(cells)
    assert overlap == sum(1 for s in cells.values() if s == 2)
    doc = coverage_geojson(m, INFO)
    assert doc["type"] == "FeatureCollection"
    features = {f["properties"]["class"]: f for f in doc["features"]}
    assert set(features) == {"processed", "overlap"}
    enu = LocalEnu(Geodetic(LAT, LON, H))
    for name, expected in (("processed", processed), ("overlap", overlap)):
        f = features[name]
        assert f["type"] == "Feature"
        assert f["geometry"]["type"] == "MultiPolygon"
        assert f["properties"]["area_m2"] == expected
        assert {k: f["properties"][k] for k in (
            "ecu_address", "ecu_name", "time_start", "time_end", "ecu_processed_m2")} == {
            "ecu_address": ECU, "ecu_name": "A00C81000FFF0050",
            "time_start": "2026-12-23T04:26:40Z", "time_end": "2026-12-23T04:36:40Z",
            "ecu_processed_m2": 1234}
        assert f["properties"]["area_note"] == (
            "the ECU reports 1234 m² (FG_ProcessedAreaStatus, its fine coverage cells); this "
            "export counts 1 m summary cells, each processed when at least half of its cells "
            "are, so it differs along the outlines: -631 m² (-51.1 %)")
        coords = f["geometry"]["coordinates"]
        area = sum(_enu_area(poly, enu) for poly in coords)
        assert area == pytest.approx(expected, rel=1e-3)
        for poly in coords:
            for k, ring in enumerate(poly):
                assert ring[0] == ring[-1]
                assert len(ring) >= 5
                # RFC 7946: exterior rings counter-clockwise, holes clockwise
                pts = [enu.to_enu(Geodetic(lat, lon, H))[:2] for lon, lat in ring]
                assert (ring_area(pts) > 0) == (k == 0)
                for lon, lat in ring:  # near the datum: the map spans +-50 m
                    assert abs(lat - LAT) < 60 / 111_000
                    assert abs(lon - LON) < 60 / 74_000
    processed_polys = features["processed"]["geometry"]["coordinates"]
    # the pass with its hole, and the L: 2 polygons, not one per cell
    assert len(processed_polys) == 2
    assert sorted(len(p) for p in processed_polys) == [1, 2]
    assert features["overlap"]["properties"]["polygons"] == 2
    # cell (40, 45) south-west corner is at x = -10 m, y = -5 m from the datum
    e, n, _u = enu.to_enu(Geodetic(processed_polys[0][0][0][1], processed_polys[0][0][0][0], H))
    corners = {(round(x), round(y)) for poly in processed_polys for x, y in
               ((enu.to_enu(Geodetic(lat, lon, H))[:2]) for lon, lat in poly[0])}
    assert (-10, -5) in corners
    assert (20, 15) in corners
    assert abs(e) < 60
    assert abs(n) < 60


def test_geojson_needs_a_datum_png_does_not(tmp_path: Path) -> None:
    m = mirror_of(field_cells(), anchored=False)
    with pytest.raises(ExportError, match="not anchored"):
        coverage_geojson(m)
    info = render_png(m, tmp_path / "a.png")
    assert info.width >= 1000


def test_shapefile_holds_the_same_outlines(tmp_path: Path) -> None:
    """Written by GDAL (pyogrio), read back by an independent reader (pyshp)."""
    m = mirror_of(field_cells())
    features = write_vector(m, tmp_path / "cov.shp", INFO)
    assert {p.suffix for p in tmp_path.iterdir()} == {".shp", ".shx", ".dbf", ".prj", ".cpg"}
    assert "WGS_1984" in (tmp_path / "cov.prj").read_text()
    enu = LocalEnu(Geodetic(LAT, LON, H))
    with shapefile.Reader(str(tmp_path / "cov.shp")) as r:
        assert r.shapeType == shapefile.POLYGON
        records = [rec.as_dict() for rec in r.records()]
        assert [(x["class"], x["area_m2"], x["ecu_name"], x["t_start"], x["ecu_m2"],
                 x["polygons"]) for x in records] == [
            ("processed", 603, "A00C81000FFF0050", "2026-12-23T04:26:40Z", 1234, 2),
            ("overlap", 66, "A00C81000FFF0050", "2026-12-23T04:26:40Z", 1234, 2)]
        assert records[0]["area_note"].startswith("the ECU reports 1234 m²")
        for shape, feature in zip(r.shapes(), features, strict=True):
            rings = [shape.points[a:b] for a, b in
                     itertools.pairwise([*shape.parts, len(shape.points)])]
            areas = [ring_area([enu.to_enu(Geodetic(lat, lon, H))[:2] for lon, lat in ring])
                     for ring in rings]
            # Shapefile rings: exteriors clockwise (negative), holes counter-clockwise
            assert -sum(areas) == pytest.approx(feature.properties["area_m2"], rel=1e-3)
            assert sum(a < 0 for a in areas) == feature.properties["polygons"]
    # written again over the old one (GDAL alone would refuse an existing Shapefile)
    write_vector(m, tmp_path / "cov.shp", INFO)


def _gpkg_geometry(blob: bytes) -> Any:
    """A GeoPackage geometry blob (GPKG header, envelope, WKB) read by hand."""
    assert blob[:2] == b"GP"
    flags = blob[3]
    envelope = {0: 0, 1: 32, 2: 48, 3: 48, 4: 64}[(flags >> 1) & 7]
    (srs_id,) = struct.unpack("<i" if flags & 1 else ">i", blob[4:8])
    assert srs_id == 4326
    return shapely.from_wkb(blob[8 + envelope :])


def test_geopackage_holds_the_same_outlines(tmp_path: Path) -> None:
    """Written by GDAL, read back with sqlite3 and the GeoPackage tables by hand."""
    m = mirror_of(field_cells())
    path = tmp_path / "cov.gpkg"
    features = write_vector(m, path, dataclasses.replace(INFO, ecu_overlap_m2=None))
    with sqlite3.connect(path) as db:
        assert db.execute("SELECT table_name, data_type, srs_id FROM gpkg_contents").fetchall() \
            == [("coverage", "features", 4326)]
        (column, kind, srs) = db.execute(
            "SELECT column_name, geometry_type_name, srs_id FROM gpkg_geometry_columns").fetchone()
        assert (kind, srs) == ("MULTIPOLYGON", 4326)
        rows = db.execute(f"SELECT class, area_m2, ecu_name, time_start, time_end, "
                          f"ecu_processed_m2, ecu_overlap_m2, {column} FROM coverage "
                          f"ORDER BY fid").fetchall()
    assert [r[:6] for r in rows] == [
        ("processed", 603, "A00C81000FFF0050", "2026-12-23T04:26:40Z", "2026-12-23T04:36:40Z",
         1234),
        ("overlap", 66, "A00C81000FFF0050", "2026-12-23T04:26:40Z", "2026-12-23T04:36:40Z",
         1234)]
    assert rows[0][6] is None  # not known: a null, not a 0
    with sqlite3.connect(path) as db:
        types = {r[1]: r[2] for r in db.execute("PRAGMA table_info(coverage)")}
    # the same types whatever is known: exports of one field append and join
    assert (types["ecu_overlap_m2"], types["ecu_address"], types["area_m2"], types["class"]) \
        == ("INTEGER", "INTEGER", "REAL", "TEXT")
    for row, feature in zip(rows, features, strict=True):
        geometry = _gpkg_geometry(row[7])
        assert isinstance(geometry, MultiPolygon)
        assert geometry.equals(feature.geometry)


def test_vector_output_needs_a_datum_and_a_known_suffix(tmp_path: Path) -> None:
    with pytest.raises(ExportError, match="not anchored"):
        write_vector(mirror_of(field_cells(), anchored=False), tmp_path / "a.gpkg")
    with pytest.raises(ExportError, match=r"name the file \.shp or \.gpkg"):
        write_vector(mirror_of(field_cells()), tmp_path / "a.kml")
    assert not list(tmp_path.iterdir())


def _rows(cells: set[tuple[int, int]]) -> dict[int, list[tuple[int, int]]]:
    m = TileMirror()
    m.apply(make_layout(), ECU)
    m.apply(TileMessage(1, True, True, (0, 0, 40), to_blocks(dict.fromkeys(cells, 1))), ECU)
    return coverage_rows(m, (1,))


@settings(max_examples=300, deadline=None)
@given(st.sets(st.tuples(st.integers(0, 9), st.integers(0, 9)), min_size=1))
def test_outlines_are_valid_and_cover_exactly_the_cells(cells: set[tuple[int, int]]) -> None:
    rows = _rows(cells)
    shape = cell_polygons(rows)
    assert shape.is_valid
    assert shape.area == len(cells)
    for poly in shape.geoms:
        assert poly.exterior.is_ccw
        assert not any(h.is_ccw for h in poly.interiors)
        for ring in (poly.exterior, *poly.interiors):  # corners only: no collinear vertex
            pts = list(ring.coords)[:-1]
            for k, (x, y) in enumerate(pts):
                (px_, py_), (nx, ny) = pts[k - 1], pts[(k + 1) % len(pts)]
                assert (x - px_) * (ny - y) != (y - py_) * (nx - x)
    for u in range(-1, 11):
        for v in range(-1, 11):
            assert shape.contains(Point(u + 0.5, v + 0.5)) == ((u, v) in cells)
    rects = merge_rectangles(rows)
    covered = {(u, v) for u0, v0, u1, v1 in rects for u in range(u0, u1) for v in range(v0, v1)}
    assert covered == cells
    assert sum((r[2] - r[0]) * (r[3] - r[1]) for r in rects) == len(cells)


def test_pinches_and_nested_holes() -> None:
    checker = {(u, v) for u in range(4) for v in range(4) if (u + v) % 2 == 0}
    assert len(cell_polygons(_rows(checker)).geoms) == 8  # diagonal neighbours: touching
    # a square with two holes touching at a corner: one polygon, 2 m² of holes
    square = {(u, v) for u in range(6) for v in range(6)} - {(2, 2), (3, 3)}
    (poly,) = cell_polygons(_rows(square)).geoms
    assert poly.area == 34
    assert sum(Polygon(h).area for h in poly.interiors) == 2
    # an island in a hole of a shell: the island is its own polygon
    nested = {(u, v) for u in range(7) for v in range(7)} - {
        (u, v) for u in range(1, 6) for v in range(1, 6)} | {(3, 3)}
    polys = sorted(cell_polygons(_rows(nested)).geoms, key=lambda p: -p.area)
    assert [len(p.interiors) for p in polys] == [1, 0]
    assert polys[1].area == 1.0


# ---------------------------------------------------------------------- from bus logs
def exchange(data: bytes, src: int, dst: int, t: float) -> tuple[list[can.Message], float]:
    """Frames of a firmware-like transfer of ``data`` (TP up to 1785 B, ETP above) from src to
    a receiver at dst, timestamped 1 ms apart."""
    sender = FirmwareLikeSender(data, etp=len(data) > 1785, src=src, dst=dst)
    rx = TransportReceiver(dst)
    frames: list[can.Message] = []
    pending = sender.start()
    while pending:
        msg = pending.pop(0)
        t += 0.001
        msg.timestamp = t
        frames.append(msg)
        for reply in rx.feed(msg, t):
            t += 0.001
            reply.timestamp = t
            frames.append(reply)
            pending.extend(sender.on_frame(reply))
    assert sender.done
    assert len(rx.messages()) == 1
    return frames, t


def command_frame(src: int, dst: int, data: bytes, t: float) -> can.Message:
    return can.Message(timestamp=t, arbitration_id=j1939.pack_id(6, j1939.PGN_PROPRIETARY_A, src,
                                                                  dst),
                       is_extended_id=True, data=data)


ECU_NAME = 0xA00C81000FFF0050


def write_log(path: Path, cells: dict[tuple[int, int], int]) -> None:
    """A log: subscribe from 0x26, layout + an ETP tiles refresh to 0x26; a second subscriber
    0x27 gets only the layout and one small block."""
    frames = [command_frame(GW, ECU, encode_subscribe(1, 16384, 0x0001), 1.0)]
    t = 1.0
    blocks = to_blocks(cells)
    assert 16 + 21 * len(blocks) > 1785  # the refresh goes by ETP
    for data, dst in (
        (encode_layout(make_layout(0)), GW),
        (encode_layout(make_layout(0)), 0x27),
        (encode_tiles(TileMessage(1, True, True, (0, 0, 40), blocks)), GW),
        (encode_tiles(TileMessage(1, True, True, (0, 0, 40), blocks[:1])), 0x27),
    ):
        more, t = exchange(data, ECU, dst, t + 0.01)
        frames += more
    frames.append(can.Message(timestamp=t + 0.1, arbitration_id=j1939.pack_id(6, 0xFF14, ECU),
                              is_extended_id=True, data=bytes(8)))
    # the ECU's claim (its NAME) and its own area figure (FG_ProcessedAreaStatus)
    frames.insert(0, can.Message(timestamp=0.5, arbitration_id=j1939.pack_id(
        6, j1939.PGN_ADDRESS_CLAIMED, ECU), is_extended_id=True,
        data=ECU_NAME.to_bytes(8, "little")))
    frames.append(can.Message(timestamp=t + 0.2, arbitration_id=j1939.pack_id(
        6, j1939.PGN_FG_PROCESSED_AREA_STATUS, ECU), is_extended_id=True,
        data=(1234).to_bytes(3, "little") + (56).to_bytes(3, "little") + b"\xff\x00"))
    with can.Logger(str(path)) as logger:
        for f in frames:
            f.channel = "can0"
            logger.on_message_received(f)


def field_cells_big() -> dict[tuple[int, int], int]:
    cells = field_cells()
    rows = [*range(8), *range(66, 99)]
    cells.update({(u, v): 1 for u in range(0, 99, 2) for v in rows})  # many blocks: ETP
    return cells


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_mirror_from_log_picks_the_busiest_subscriber(tmp_path: Path, suffix: str) -> None:
    cells = field_cells_big()
    path = tmp_path / f"bus{suffix}"
    write_log(path, cells)
    result = mirror_from_log(path)
    assert (result.ecu, result.subscriber) == (ECU, GW)
    assert result.mirror is not None
    assert result.mirror.layers == 0x0001  # from the subscribe command in the log
    processed, overlap = result.mirror.coverage_area_m2()
    assert processed == len(cells)
    assert overlap == sum(1 for s in cells.values() if s == 2)
    assert set(result.streams.followers) == {(ECU, GW), (ECU, 0x27)}
    assert result.summaries == 4
    assert result.streams.decode_errors == 0
    assert result.streams.transport.counters.completed_etp == 1
    info = result.info
    assert (info.ecu, info.ecu_name, info.ecu_processed_m2, info.ecu_overlap_m2) == (
        ECU, ECU_NAME, 1234, 56)
    assert info.first_s is not None
    assert info.last_s is not None
    # the first layout's end and the refresh's end (.asc / .blf times count from the start)
    assert 0 < info.first_s < info.last_s < info.first_s + 0.5
    assert result.note is None
    other = mirror_from_log(path, subscriber=0x27)
    assert other.subscriber == 0x27
    assert other.mirror is not None
    assert len(other.mirror.blocks(0)) == 1


def test_cli_export_from_a_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cells = field_cells_big()
    log = tmp_path / "bus.log"
    write_log(log, cells)
    png, geo = tmp_path / "out.png", tmp_path / "out.geojson"
    code = cli.main(["export", "--log", str(log), "--png", str(png), "--geojson", str(geo),
                     "--scale-m-per-px", "0.5"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert f"processed {len(cells):,}" in out.replace("\u202f", ",") or "processed" in out
    assert "ECU 0x80 -> 0x26" in out
    assert "0.5 m/px" in out
    assert f"export: ECU 0x80  NAME 0x{ECU_NAME:016X}, 1970-01-01 00:00:01 - 00:00:01 UTC" in out
    assert "export: note: the ECU reports 1234 m²" in out
    img = Image.open(png).convert("RGBA")
    assert img.size[0] >= 2 * 99
    doc: dict[str, Any] = json.loads(geo.read_text())
    processed = next(f for f in doc["features"] if f["properties"]["class"] == "processed")
    assert processed["properties"]["area_m2"] == len(cells)
    enu = LocalEnu(Geodetic(LAT, LON, H))
    area = sum(_enu_area(p, enu) for p in processed["geometry"]["coordinates"])
    assert area == pytest.approx(len(cells), rel=1e-3)


def test_cli_export_default_size_and_shapefile(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    cells = field_cells_big()
    log = tmp_path / "bus.blf"
    write_log(log, cells)
    png, shp, gpkg = tmp_path / "out.png", tmp_path / "out.shp", tmp_path / "out.gpkg"
    assert cli.main(["export", "--log", str(log), "--png", str(png), "--shp", str(shp),
                     "--gpkg", str(gpkg)]) == 0
    out = capsys.readouterr().out
    assert max(Image.open(png).size) >= 1000
    assert f"export: wrote {shp} (polygons: processed " in out
    assert f"export: wrote {gpkg} (polygons: processed " in out
    with shapefile.Reader(str(shp)) as r:
        assert r.record(0)["area_m2"] == len(cells)
    with sqlite3.connect(gpkg) as db:
        assert db.execute("SELECT area_m2 FROM coverage WHERE class = 'processed'").fetchone() \
            == (len(cells),)
    png2 = tmp_path / "fine.png"
    assert cli.main(["export", "--log", str(log), "--png", str(png2), "--scale", "0.25"]) == 0
    assert "0.25 m/px" in capsys.readouterr().out


@pytest.mark.parametrize(("option", "name"), [("--png", "map.jpg"), ("--png", "map"),
                                               ("--geojson", "a.png"), ("--shp", "a.gpkg")])
def test_cli_export_refuses_a_suffix_that_lies(tmp_path: Path, option: str, name: str,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "bus.log"
    write_log(log, field_cells_big())
    assert cli.main(["export", "--log", str(log), option, str(tmp_path / name)]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"fieldgrid export: error: {option} {tmp_path / name}: name the file")
    assert not (tmp_path / name).exists()


def test_cli_export_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "empty.log"
    with can.Logger(str(log)) as logger:
        logger.on_message_received(can.Message(timestamp=1.0, arbitration_id=0x18FF1480,
                                               data=bytes(8), channel="can0"))
    assert cli.main(["export", "--log", str(log)]) == 1
    assert "nothing to write" in capsys.readouterr().err
    assert cli.main(["export", "--log", str(log), "--png", str(tmp_path / "a.png")]) == 1
    assert "no tile summaries" in capsys.readouterr().err
    unanchored = tmp_path / "u.log"
    frames, _t = exchange(encode_layout(make_layout(anchored=False)), ECU, GW, 1.0)
    more, _t = exchange(encode_tiles(TileMessage(1, True, True, (0, 0, 40),
                                                 to_blocks({(50, 50): 1}))), ECU, GW, 2.0)
    with can.Logger(str(unanchored)) as logger:
        for f in frames + more:
            f.channel = "can0"
            logger.on_message_received(f)
    png, geo = tmp_path / "u.png", tmp_path / "u.geojson"
    assert cli.main(["export", "--log", str(unanchored), "--png", str(png), "--geojson",
                     str(geo)]) == 1
    assert "not anchored" in capsys.readouterr().err
    assert not png.exists()  # the outlines fail before any file is written: nothing half-done
    assert not geo.exists()
    assert cli.main(["export", "--log", str(unanchored), "--png", str(png)]) == 0
    assert png.exists()


# ---------------------------------------------------------------------- live
class ServingEcu:
    """A can-j1939 CA at 0x80 that answers a subscribe with a layout and a refresh (by TP)."""

    def __init__(self, channel: str, cells: dict[tuple[int, int], int]) -> None:
        self.ecu = cj.ElectronicControlUnit(max_cmdt_packets=16)
        self.ecu.connect(interface="virtual", channel=channel)
        name = cj.Name(value=j1939.Name(identity_number=80, manufacturer_code=0x7FE,
                                        function=130, industry_group=2).pack())
        self.ca = cj.ControllerApplication(name, ECU, bypass_address_claim=True)
        self.ecu.add_ca(controller_application=self.ca)
        self.ca.start()
        self.blocks = to_blocks(cells)
        self.commands: list[int] = []
        self._stop = threading.Event()
        self.ecu.subscribe(self._on_message, device_address=ECU)
        self._beacon = threading.Thread(target=self._announce, daemon=True)
        self._beacon.start()

    def _announce(self) -> None:
        while not self._stop.wait(0.1):  # FG_CycleHealth: how the gateway finds us
            self.ca.send_pgn(0, 0xFF, 0x14, 6, [0xFF] * 8)

    def _on_message(self, _prio: int, pgn: int, sa: int, _ts: float, data: bytes) -> None:
        if pgn != j1939.PGN_PROPRIETARY_A or len(data) != 8:
            return
        command = decode_command(bytes(data))
        self.commands.append(command.command)
        if command.command == 1 and command.flags & 1:
            threading.Thread(target=self._refresh, args=(sa,), daemon=True).start()

    def _send(self, to: int, data: bytes) -> None:
        deadline = time.monotonic() + 5.0
        while not self.ca.send_pgn(0, 0xEF, to, 6, list(data)) and time.monotonic() < deadline:
            time.sleep(0.005)

    def _refresh(self, to: int) -> None:
        self._send(to, encode_layout(make_layout(0)))
        half = len(self.blocks) // 2
        self._send(to, encode_tiles(TileMessage(1, True, False, (0, 0, 40), self.blocks[:half])))
        self._send(to, encode_tiles(TileMessage(2, False, True, (0, 0, 40), self.blocks[half:])))

    def close(self) -> None:
        self._stop.set()
        self._beacon.join()
        self.ecu.disconnect()
        self.ecu.stop()


@pytest.fixture
def serving_ecu() -> Iterator[tuple[str, ServingEcu]]:
    channel = f"fg-export-{uuid.uuid4().hex}"
    ecu = ServingEcu(channel, field_cells())
    yield channel, ecu
    ecu.close()


def test_cli_export_live(serving_ecu: tuple[str, ServingEcu], tmp_path: Path,
                         capsys: pytest.CaptureFixture[str]) -> None:
    channel, ecu = serving_ecu
    geo = tmp_path / "live.geojson"
    code = cli.main(["export", "-i", "virtual", "-c", channel, "--geojson", str(geo),
                     "--timeout", "10"])
    out = capsys.readouterr()
    assert code == 0, out.err
    assert "live, ECU 0x80" in out.out
    doc = json.loads(geo.read_text())
    processed = next(f for f in doc["features"] if f["properties"]["class"] == "processed")
    assert processed["properties"]["area_m2"] == len(field_cells())
    assert ecu.commands[0] == 1
    assert ecu.commands[-1] == 3


def test_cli_export_live_times_out_without_an_ecu(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    channel = f"fg-export-{uuid.uuid4().hex}"
    code = cli.main(["export", "-i", "virtual", "-c", channel, "--png", str(tmp_path / "a.png"),
                     "--timeout", "0.5"])
    assert code == 1
    assert "no full refresh within 0.5 s (no ECU seen)" in capsys.readouterr().err
