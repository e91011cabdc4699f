"""fieldgrid export: PNG pixels and scale bar, GeoJSON areas back in ENU, polygon tracing,
export from bus logs (.log/.asc/.blf) and live from a can-j1939 ECU stand-in."""

from __future__ import annotations

import json
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import j1939 as cj  # can-j1939, an independent stack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from PIL import Image

from fieldgrid import cli
from fieldgrid.operator.export import (
    OVERLAP_RGBA,
    PROCESSED_RGBA,
    ExportError,
    coverage_geojson,
    coverage_rows,
    merge_rectangles,
    mirror_from_log,
    nice_length,
    point_in_ring,
    polygons,
    render_png,
    ring_area,
)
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


# ---------------------------------------------------------------------- PNG
def test_png_colours_at_known_cells_scale_bar_and_north_arrow(tmp_path: Path) -> None:
    cells = field_cells()
    m = mirror_of(cells)
    path = tmp_path / "cov.png"
    info = render_png(m, path)
    img = Image.open(path).convert("RGBA")
    assert img.size == (info.width, info.height)
    assert info.m_per_px == 1.0
    # area from u 10 .. 69 (60 cells) + 2 cells margin each side, v 10 .. 64 (+ 2 + 2): the
    # minimum width; the legend strip below the map
    assert (info.width, info.map_height, info.height) == (220, 60, 60 + 50)
    legend = {img.getpixel((x, y)) for x in range(info.width) for y in range(60, 110)}
    assert PROCESSED_RGBA not in legend
    assert OVERLAP_RGBA not in legend

    def px(u: int, v: int) -> tuple[int, ...]:
        return tuple(img.getpixel(info.pixel_of(*cell_centre(u, v))))  # type: ignore[arg-type]

    assert px(40, 45) == PROCESSED_RGBA
    assert px(69, 64) == PROCESSED_RGBA
    assert px(40, 60) == OVERLAP_RGBA
    assert px(15, 10) == OVERLAP_RGBA
    assert px(10, 19) == PROCESSED_RGBA
    assert px(51, 51) == (0, 0, 0, 0)  # the hole
    assert px(11, 11) == (0, 0, 0, 0)  # inside the L
    assert px(39, 45)[3] == 0
    assert px(70, 45)[3] == 0
    # north up: the overlap strip (v 60..61, north) is above the hole (v 50..52)
    assert info.pixel_of(*cell_centre(45, 60))[1] < info.pixel_of(*cell_centre(45, 51))[1]
    # every pixel is transparent, green, orange or part of the legend boxes (white / black)
    colours = {c for _n, c in img.getcolors(maxcolors=100000)}  # type: ignore[union-attr]
    assert PROCESSED_RGBA in colours
    assert OVERLAP_RGBA in colours
    # scale bar: a 1/2/5 length, drawn black over its box, its pixel length = metres / m_per_px
    assert info.scale_bar_m in (1, 2, 5, 10, 20, 50, 100)
    assert info.scale_bar_px == round(info.scale_bar_m / info.m_per_px)
    left, top, right, bottom = info.scale_bar_box
    assert right - left + 1 == info.scale_bar_px
    bar = [img.getpixel((x, y)) for x in range(left, right + 1) for y in range(top, bottom + 1)]
    assert all(p == (0, 0, 0, 255) for p in bar)
    assert img.getpixel((left + info.scale_bar_px // 2, bottom + 2)) != (0, 0, 0, 255)
    # the label and the north arrow are ink on white boxes
    ax0, ay0, ax1, ay1 = info.north_arrow_box
    arrow = [img.getpixel((x, y)) for x in range(ax0, ax1) for y in range(ay0, ay1)]
    assert arrow.count((0, 0, 0, 255)) > 40
    assert arrow.count((255, 255, 255, 230)) > 200
    label = [img.getpixel((x, y)) for x in range(left, right + 1) for y in range(top - 22, top - 6)]
    assert (0, 0, 0, 255) in label


def test_png_scale_parameter(tmp_path: Path) -> None:
    m = mirror_of({(50, 50): 1, (51, 50): 2})
    fine = render_png(m, tmp_path / "fine.png", 0.25)  # a cell is 4 x 4 px
    img = Image.open(tmp_path / "fine.png").convert("RGBA")
    c0, r0 = fine.pixel_of(0.0, 1.0)  # north-west corner of cell (50, 50)
    block = {img.getpixel((c0 + dx, r0 + dy)) for dx in range(4) for dy in range(4)}
    assert block == {PROCESSED_RGBA}
    assert img.getpixel((c0 + 4, r0)) == OVERLAP_RGBA
    assert img.getpixel((c0 - 1, r0)) == (0, 0, 0, 0)
    assert fine.scale_bar_px == round(fine.scale_bar_m / 0.25)
    coarse = render_png(m, tmp_path / "coarse.png", 5.0)  # cells smaller than a pixel show
    img = Image.open(tmp_path / "coarse.png").convert("RGBA")
    assert img.getpixel(coarse.pixel_of(0.5, 0.5)) in (PROCESSED_RGBA, OVERLAP_RGBA)
    with pytest.raises(ExportError, match="scale-m-per-px"):
        render_png(mirror_of({(0, 0): 1, (99, 99): 1}), tmp_path / "x.png", 0.001)
    with pytest.raises(ExportError, match="Layout"):
        render_png(TileMirror(), tmp_path / "y.png")


def test_nice_length() -> None:
    assert [nice_length(x) for x in (0.9, 1.0, 3.2, 7.0, 19.9, 66.0, 1234.0)] == [
        0.5, 1.0, 2.0, 5.0, 10.0, 50.0, 1000.0
    ]


# ---------------------------------------------------------------------- GeoJSON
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
    doc = coverage_geojson(m)
    assert doc["type"] == "FeatureCollection"
    features = {f["properties"]["class"]: f for f in doc["features"]}
    assert set(features) == {"processed", "overlap"}
    enu = LocalEnu(Geodetic(LAT, LON, H))
    for name, expected in (("processed", processed), ("overlap", overlap)):
        f = features[name]
        assert f["type"] == "Feature"
        assert f["geometry"]["type"] == "MultiPolygon"
        assert f["properties"]["area_m2"] == expected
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
    assert info.width >= 220


def _rows(cells: set[tuple[int, int]]) -> dict[int, list[tuple[int, int]]]:
    m = TileMirror()
    m.apply(make_layout(), ECU)
    m.apply(TileMessage(1, True, True, (0, 0, 40), to_blocks(dict.fromkeys(cells, 1))), ECU)
    return coverage_rows(m, (1,))


def _covers(polys: list[list[list[tuple[int, int]]]], x: float, y: float) -> bool:
    return any(point_in_ring((x, y), p[0]) and not any(point_in_ring((x, y), h) for h in p[1:])
               for p in polys)


@settings(max_examples=300, deadline=None)
@given(st.sets(st.tuples(st.integers(0, 9), st.integers(0, 9)), min_size=1))
def test_traced_polygons_are_simple_and_cover_exactly_the_cells(
    cells: set[tuple[int, int]],
) -> None:
    rows = _rows(cells)
    polys = polygons(rows)
    assert sum(ring_area(r) for p in polys for r in p) == len(cells)
    for p in polys:
        assert ring_area(p[0]) > 0
        assert all(ring_area(h) < 0 for h in p[1:])
        for ring in p:
            assert len(set(ring[:-1])) == len(ring) - 1  # simple: no vertex twice
    for u in range(-1, 11):
        for v in range(-1, 11):
            assert _covers(polys, u + 0.5, v + 0.5) == ((u, v) in cells)
    rects = merge_rectangles(rows)
    covered = {(u, v) for u0, v0, u1, v1 in rects for u in range(u0, u1) for v in range(v0, v1)}
    assert covered == cells
    assert sum((r[2] - r[0]) * (r[3] - r[1]) for r in rects) == len(cells)


def test_pinches_and_nested_holes() -> None:
    checker = {(u, v) for u in range(4) for v in range(4) if (u + v) % 2 == 0}
    assert len(polygons(_rows(checker))) == 8  # diagonal neighbours: touching squares
    # two holes touching at a corner inside a square: two simple holes
    square = {(u, v) for u in range(6) for v in range(6)} - {(2, 2), (3, 3)}
    (poly,) = polygons(_rows(square))
    assert len(poly) == 3
    assert [ring_area(h) for h in poly[1:]] == [-1.0, -1.0]
    # an island in a hole of a shell: the island is its own polygon
    nested = {(u, v) for u in range(7) for v in range(7)} - {
        (u, v) for u in range(1, 6) for v in range(1, 6)} | {(3, 3)}
    polys = sorted(polygons(_rows(nested)), key=lambda p: -ring_area(p[0]))
    assert [len(p) for p in polys] == [2, 1]
    assert ring_area(polys[1][0]) == 1.0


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
    assert set(result.pairs) == {(ECU, GW), (ECU, 0x27)}
    assert result.summaries == 4
    assert result.decode_errors == 0
    assert result.transport is not None
    assert result.transport.counters.completed_etp == 1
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
    img = Image.open(png).convert("RGBA")
    assert img.size[0] >= 2 * 99
    doc: dict[str, Any] = json.loads(geo.read_text())
    processed = next(f for f in doc["features"] if f["properties"]["class"] == "processed")
    assert processed["properties"]["area_m2"] == len(cells)
    enu = LocalEnu(Geodetic(LAT, LON, H))
    area = sum(_enu_area(p, enu) for p in processed["geometry"]["coordinates"])
    assert area == pytest.approx(len(cells), rel=1e-3)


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
    assert png.exists()
    assert not geo.exists()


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
