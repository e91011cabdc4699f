"""fieldgrid prior import and the tile file format (docs/maps.md).

The scene: a field around a datum in southern Germany (UTM zone 32, 1.8 deg east of its central
meridian, so the UTM grid is turned ~1.3 deg against ENU), drawn in the map frame: crop,
tramlines every 18 m, a pole's disc, nodata outside the boundary. Its rasters are made here:
every pixel centre goes through PROJ (topocentric, cart: an implementation independent of the
gateway's geodesy) back to ENU and takes the scene's class there. Each imported cell is then
checked against the raster pixel PROJ puts its centre in, and against the scene itself except
within one cell of a class edge (a pixel's class is its centre's: edges move by up to a pixel).
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest
import rasterio
from hypothesis import given
from hypothesis import strategies as st
from PIL import Image
from pyproj import Transformer
from rasterio.transform import Affine

from fieldgrid import cli
from fieldgrid.maps import raster_import
from fieldgrid.maps.raster_import import (
    ClassLayer,
    ClassTable,
    ImportSummary,
    PriorImportError,
    RangeLayer,
    RasterOptions,
    import_raster,
    load_class_table,
    read_datum_file,
)
from fieldgrid.maps.tiles import (
    HEADER_BYTES,
    SIDE,
    Encoding,
    Kind,
    Tile,
    TileFormatError,
    decode_probabilities,
    decode_tile,
    encode_tile,
    log_odds16_to_probability,
    mass8_to_probability,
    probability_to_log_odds16,
    probability_to_mass8,
    probability_to_q8,
    q8_to_probability,
    read_tile,
    tile_path,
    write_atomically,
)
from fieldgrid.protocol.geodesy import Geodetic

DATUM = Geodetic(48.1, 10.8, 500.0)
UTM = "EPSG:32632"
RES = 0.5  # map cells
PIXEL = 0.4  # UTM raster pixels
NODATA, CROP, TRAMLINE, OBSTACLE = 0, 1, 2, 3
TABLE = """
[layers.crop]
classes = [1]
p_in = 0.9
p_out = 0.2
[layers.tramline]
classes = [2]
p_in = 0.8
p_out = 0.1
[layers.obstacle]
classes = [3]
"""
LAYERS = {
    "crop": (CROP, 0.9, 0.2), "tramline": (TRAMLINE, 0.8, 0.1), "obstacle": (OBSTACLE, 0.9, 0.2)
}
"""Each layer of TABLE: its class, p_in, p_out (obstacle: the defaults)."""
Grid = npt.NDArray[np.float64]
Imported = tuple[Path, Path, ImportSummary]
"""The UTM scene's raster, the folder its import wrote, its summary."""


def scene(x: Grid, y: Grid) -> npt.NDArray[np.uint8]:
    """The class at ENU points (m from the datum)."""
    field = (x > -60) & (x < 70) & (y > -40) & (y < 50) & (x + y < 90)
    classes = np.full(x.shape, CROP, dtype=np.uint8)
    classes[np.mod(x, 18.0) < 1.2] = TRAMLINE
    classes[(x - 20.0) ** 2 + (y - 10.0) ** 2 < 4.0**2] = OBSTACLE
    classes[~field] = NODATA
    return classes


class Projection:
    """ENU <-> a CRS through PROJ alone (not the gateway's code)."""

    def __init__(self, crs: str) -> None:
        self.crs = crs
        topo = (
            "+proj=topocentric +ellps=WGS84 "
            f"+lat_0={DATUM.latitude_deg} +lon_0={DATUM.longitude_deg} +h_0={DATUM.height_m}"
        )
        self.enu_to_lonlat = Transformer.from_pipeline(
            f"+proj=pipeline +step +inv {topo} +step +inv +proj=cart +ellps=WGS84 "
            "+step +proj=unitconvert +xy_in=rad +xy_out=deg"
        )
        self.lonlat_to_enu = Transformer.from_pipeline(
            "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
            f"+step +proj=cart +ellps=WGS84 +step {topo}"
        )
        self.to_crs = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
        self.from_crs = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)

    def enu_to_xy(self, x: Grid, y: Grid) -> tuple[Grid, Grid]:
        lon, lat, _ = self.enu_to_lonlat.transform(x, y, np.zeros_like(x))
        east, north = self.to_crs.transform(lon, lat)
        return np.asarray(east), np.asarray(north)

    def xy_to_enu(self, east: Grid, north: Grid) -> tuple[Grid, Grid]:
        lon, lat = self.from_crs.transform(east, north)
        x, y, _ = self.lonlat_to_enu.transform(lon, lat, np.full_like(lon, DATUM.height_m))
        return np.asarray(x), np.asarray(y)


def apply(t: Affine, u: Grid, v: Grid) -> tuple[Grid, Grid]:
    """An affine transform on arrays (affine 3 deprecates ``*``, affine 2 has no ``@``)."""
    a, b, c, d, e, f = t[:6]
    return a * u + b * v + c, d * u + e * v + f


def make_raster(path: Path, crs: str, pixel: float, *, driver: str = "GTiff",
                values: Callable[[Grid, Grid, Grid, Grid], Grid] | None = None,
                dtype: str = "uint8", nodata: float | None = NODATA,
                ) -> tuple[npt.NDArray[np.generic], Affine]:
    """A north-up raster of the scene (or of ``values(x, y, east, north)``) in ``crs``,
    covering ENU [-75, 85] x [-55, 65] m, ``pixel`` in the CRS's units."""
    proj = Projection(crs)
    corners = np.array([[-75.0, -55.0], [85.0, -55.0], [85.0, 65.0], [-75.0, 65.0]])
    east, north = proj.enu_to_xy(corners[:, 0], corners[:, 1])
    left, top = east.min(), north.max()
    width = int(np.ceil((east.max() - left) / pixel))
    height = int(np.ceil((top - north.min()) / pixel))
    transform = Affine(pixel, 0.0, left, 0.0, -pixel, top)
    cols, rows = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    ce, cn = apply(transform, cols, rows)
    x, y = proj.xy_to_enu(np.asarray(ce), np.asarray(cn))
    data = (scene(x, y) if values is None else values(x, y, ce, cn)).astype(dtype)
    if driver == "GTiff":
        with rasterio.open(path, "w", driver="GTiff", width=width, height=height, count=1,
                           dtype=dtype, crs=crs, transform=transform, nodata=nodata) as dst:
            dst.write(data, 1)
    return data, transform


def decode_layer(out: Path, layer: str) -> tuple[dict[tuple[int, int], Grid], Grid, int, int]:
    """The layer's prior tiles as one probability grid (NaN unknown) and its lowest cell."""
    tiles = {}
    for p in sorted((out / "tiles" / layer / "prior").glob("*.tile")):
        tile = read_tile(p)
        assert (tile.kind, tile.datum, tile.resolution_m) == (Kind.PRIOR, DATUM, RES)
        assert p.name == f"{tile.tx}_{tile.ty}.tile"
        tiles[tile.tx, tile.ty] = decode_probabilities(tile.payload, tile.encoding)
    tx0 = min(t[0] for t in tiles)
    ty0 = min(t[1] for t in tiles)
    w = (max(t[0] for t in tiles) - tx0 + 1) * SIDE
    h = (max(t[1] for t in tiles) - ty0 + 1) * SIDE
    grid = np.full((h, w), np.nan)
    for (tx, ty), cells in tiles.items():
        j, i = (ty - ty0) * SIDE, (tx - tx0) * SIDE
        grid[j : j + SIDE, i : i + SIDE] = cells
    return tiles, grid, tx0 * SIDE, ty0 * SIDE


def centres(grid: Grid, gi0: int, gj0: int) -> tuple[Grid, Grid]:
    h, w = grid.shape
    x, y = np.meshgrid((np.arange(w) + gi0 + 0.5) * RES, (np.arange(h) + gj0 + 0.5) * RES)
    return x, y


def near_edge(classes: npt.NDArray[np.generic]) -> npt.NDArray[np.bool_]:
    """Cells with a differently classed neighbour (8-neighbourhood)."""
    padded = np.pad(classes, 1, mode="edge")
    edge = np.zeros(classes.shape, dtype=bool)
    h, w = classes.shape
    for dj in (-1, 0, 1):
        for di in (-1, 0, 1):
            edge |= padded[1 + dj : 1 + dj + h, 1 + di : 1 + di + w] != classes
    return edge


def expected(classes: npt.NDArray[np.generic], layer: str) -> Grid:
    value, p_in, p_out = LAYERS[layer]
    return np.where(classes == NODATA, np.nan, np.where(classes == value, p_in, p_out))


@pytest.fixture(scope="module")
def utm_import(tmp_path_factory: pytest.TempPathFactory) -> Imported:
    tmp = tmp_path_factory.mktemp("utm")
    raster = tmp / "field_utm.tif"
    make_raster(raster, UTM, PIXEL)
    (tmp / "classes.toml").write_text(TABLE)
    out = tmp / "state"
    out.mkdir()
    summary = import_raster(raster, load_class_table(tmp / "classes.toml"), resolution_m=RES,
                            datum=DATUM, out_dir=out)
    return raster, out, summary


def test_each_cell_is_the_raster_pixel_under_its_centre(utm_import: Imported,
                                                       ) -> None:
    raster, out, _ = utm_import
    with rasterio.open(raster) as src:
        data, inverse = src.read(1), ~src.transform
    proj = Projection(UTM)
    for layer in LAYERS:
        _, grid, gi0, gj0 = decode_layer(out, layer)
        x, y = centres(grid, gi0, gj0)
        cols, rows = apply(inverse, *proj.enu_to_xy(x, y))
        c, r = np.floor(cols).astype(int), np.floor(rows).astype(int)
        inside = (c >= 0) & (c < data.shape[1]) & (r >= 0) & (r < data.shape[0])
        pixel = np.full(grid.shape, NODATA, dtype=np.uint8)
        pixel[inside] = data[r[inside], c[inside]]
        want = expected(pixel, layer)
        # PROJ's and the gateway's geodesy differ by nanometres: only a centre on a pixel
        # border could fall either way, so the one-cell margin of the class edges is skipped
        check = ~near_edge(pixel)
        assert np.array_equal(np.isnan(grid[check]), np.isnan(want[check])), layer
        known = check & ~np.isnan(want)
        assert np.abs(grid[known] - want[known]).max() <= 0.5 / 254, layer
        assert known.sum() > 30_000  # the field, nearly all of it


def test_cells_match_the_scene_and_only_tiles_with_known_cells_are_written(
    utm_import: Imported,
) -> None:
    _, out, summary = utm_import
    for layer in LAYERS:
        tiles, grid, gi0, gj0 = decode_layer(out, layer)
        truth = scene(*centres(grid, gi0, gj0))
        want = expected(truth, layer)
        check = ~near_edge(truth)
        assert np.array_equal(np.isnan(grid[check]), np.isnan(want[check]))
        known = check & ~np.isnan(want)
        assert np.abs(grid[known] - want[known]).max() <= 0.5 / 254
        # the field spans x -60 .. 70, y -40 .. 50: cells -120 .. 139, -80 .. 99 at 0.5 m;
        # tile (2, 1) (x 64 .. 96, y 32 .. 64) lies beyond the cut corner x + y < 90
        assert set(tiles) == {(tx, ty) for tx in range(-2, 3) for ty in range(-2, 2)} - {(2, 1)}
        assert all((~np.isnan(p)).any() for p in tiles.values())
    assert [s.name for s in summary.layers] == ["crop", "tramline", "obstacle"]
    for s in summary.layers:
        _, grid, _, _ = decode_layer(out, s.name)
        assert s.known_cells == np.count_nonzero(~np.isnan(grid))
        assert s.bytes == s.tiles * (HEADER_BYTES + SIDE * SIDE + 4)
        # the field's area: 130 x 90 m less the cut corner (a triangle of 30 x 30 m)
        assert abs(s.known_cells * RES**2 - (130 * 90 - 450)) < 10


def test_another_crs_lands_in_the_same_place(utm_import: Imported,
                                             tmp_path: Path) -> None:
    _, out, _ = utm_import
    for crs, pixel in (("EPSG:4326", 0.4 / 111_200), ("EPSG:3857", 0.6)):
        raster = tmp_path / f"field_{crs[5:]}.tif"
        make_raster(raster, crs, pixel)
        other = tmp_path / crs[5:]
        other.mkdir()
        import_raster(raster, load_class_table_text(tmp_path, TABLE), resolution_m=RES,
                      datum=DATUM, out_dir=other)
        for layer in LAYERS:
            tiles_a, a, gi0, gj0 = decode_layer(out, layer)
            tiles_b, b, gi0_b, gj0_b = decode_layer(other, layer)
            assert (set(tiles_a), gi0, gj0) == (set(tiles_b), gi0_b, gj0_b)
            truth = scene(*centres(a, gi0, gj0))
            check = ~near_edge(truth)
            same = np.isclose(a, b, equal_nan=True)
            assert same[check].all(), (crs, layer)
            assert same.mean() > 0.97  # the edges: tramlines, pole, boundary


def load_class_table_text(tmp: Path, text: str) -> ClassTable:
    (tmp / "t.toml").write_text(text)
    return load_class_table(tmp / "t.toml")


def _world_file(transform: Affine) -> str:
    """A world file: a, d, b, e, then the centre (not the corner) of the top-left pixel."""
    a, b, c, d, e, f = transform[:6]
    return "\n".join(f"{v:.10f}" for v in (a, d, b, e, c + a / 2 + b / 2, f + d / 2 + e / 2))


@pytest.mark.parametrize("suffix", [".pgw", ".pngw", ".wld"])
def test_png_with_a_world_file_is_the_geotiff(utm_import: Imported,
                                              tmp_path: Path, suffix: str) -> None:
    raster, out, _ = utm_import
    with rasterio.open(raster) as src:
        data, transform = src.read(1), src.transform
    png = tmp_path / "field.png"
    Image.fromarray(data).save(png)
    png.with_suffix(suffix).write_text(_world_file(transform))
    result = tmp_path / "png"
    result.mkdir()
    table = load_class_table_text(tmp_path, 'unknown = [0]\n' + TABLE)
    with pytest.raises(PriorImportError, match=r"no CRS .* pass --crs"):
        import_raster(png, table, resolution_m=RES, datum=DATUM, out_dir=result)
    import_raster(png, table, resolution_m=RES, datum=DATUM, out_dir=result,
                  options=RasterOptions(crs=UTM))
    for layer in LAYERS:
        assert _tile_bytes(result, layer) == _tile_bytes(out, layer)


def _tile_bytes(out: Path, layer: str) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in (out / "tiles" / layer / "prior").glob("*.tile")}


def test_png_with_a_transform_on_the_command_line(utm_import: Imported,
                                                  tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    raster, out, _ = utm_import
    with rasterio.open(raster) as src:
        data, transform = src.read(1), src.transform
    png = tmp_path / "bare.png"
    Image.fromarray(data).save(png)
    (tmp_path / "t.toml").write_text(TABLE)
    argv = ["prior", "import", str(png), "--layers", str(tmp_path / "t.toml"), "--resolution",
            str(RES), "--datum", "48.1,10.8,500", "--out", str(tmp_path), "--crs", UTM,
            "--nodata", "0"]
    assert cli.main(argv) == 1
    assert "not georeferenced (no geotransform, no world file): pass --transform" in \
        capsys.readouterr().err
    code = cli.main([*argv, "--transform", ",".join(f"{v!r}" for v in transform[:6])])
    assert code == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith(f"prior import: {png} (EPSG:32632) -> {tmp_path}/tiles, 0.5 m")
    assert lines[1].startswith("prior import: layer crop: 19 tiles, ")
    assert lines[-1].startswith("prior import: 57 tiles, 237348 bytes in ")
    for layer in LAYERS:
        assert _tile_bytes(tmp_path, layer) == _tile_bytes(out, layer)


def _ramp(x: Grid, y: Grid, east: Grid, north: Grid) -> Grid:
    """A plane in UTM metres, with a nodata hole (NaN) around ENU (30, -20)."""
    value = (east - east.mean()) + 0.5 * (north - north.mean())
    return np.where(np.hypot(x - 30.0, y + 20.0) < 5.0, np.nan, value)


def test_bilinear_reproduces_a_linear_ramp(tmp_path: Path) -> None:
    raster = tmp_path / "ramp.tif"
    data, transform = make_raster(raster, UTM, PIXEL, values=_ramp, dtype="float32",
                                  nodata=np.nan)
    lo, hi = float(np.nanmin(data)), float(np.nanmax(data))
    rule = RangeLayer("yield", lo, hi, 0.05, 0.95)
    summary = import_raster(raster, rule, resolution_m=RES, datum=DATUM, out_dir=tmp_path,
                            encoding=Encoding.LOG_ODDS16)
    assert summary.layers[0].tiles > 0
    tiles = {}
    for p in (tmp_path / "tiles" / "yield" / "prior").glob("*.tile"):
        tile = read_tile(p)
        assert tile.encoding is Encoding.LOG_ODDS16
        tiles[tile.tx, tile.ty] = tile
    proj = Projection(UTM)
    inverse = ~transform
    errors = []
    unknown_in_hole = 0
    for (tx, ty), tile in tiles.items():
        gi, gj = np.meshgrid(np.arange(SIDE) + tx * SIDE, np.arange(SIDE) + ty * SIDE)
        x, y = (gi + 0.5) * RES, (gj + 0.5) * RES
        east, north = proj.enu_to_xy(x, y)
        cols, rows = apply(inverse, east, north)
        inner = (cols > 1) & (cols < data.shape[1] - 1) & (rows > 1) & (rows < data.shape[0] - 1)
        hole = np.hypot(x - 30.0, y + 20.0)
        got = log_odds16_to_probability(tile.payload)
        known = tile.payload != 0
        unknown_in_hole += int(np.count_nonzero(~known & (hole < 4.5)))
        assert not (known & (hole < 4.5)).any()  # every cell in the hole is unknown
        far = inner & (hole > 6.0)
        want = rule.probability(_plane(data, transform, east, north))
        # log_odds16's 0 is unknown and 0.5 alike: where the ramp crosses 0.5 it reads unknown
        half = np.abs(np.log(want / (1 - want))) < 0.5 / 1024
        assert known[far & ~half].all()
        errors.append(np.abs(got[far] - want[far]).max(initial=0.0))
    assert unknown_in_hole > 200
    # log_odds16 quantisation: < 1/2048 in logit, < 1.3e-4 in p; nearest sampling would be
    # off by up to half a pixel's step (0.2 m x 0.0054 / m = 1e-3)
    assert max(errors) < 2e-4


def _plane(data: npt.NDArray[np.generic], transform: Affine, east: Grid, north: Grid) -> Grid:
    """_ramp's plane at UTM points: its means are those of the pixel centres (north-up)."""
    mean_east = transform.c + transform.a * data.shape[1] / 2
    mean_north = transform.f + transform.e * data.shape[0] / 2
    return np.asarray((east - mean_east) + 0.5 * (north - mean_north), dtype=np.float64)


# -- the tile format -------------------------------------------------------------------------


def _payload(encoding: Encoding, seed: int) -> npt.NDArray[np.generic]:
    rng = np.random.default_rng(seed)
    if encoding is Encoding.LOG_ODDS16:
        return rng.integers(-32768, 32768, (SIDE, SIDE)).astype(np.int16)
    if encoding is Encoding.PROBABILITY8:
        return rng.integers(0, 256, (SIDE, SIDE)).astype(np.uint8)
    o = rng.integers(0, 256, (SIDE, SIDE))
    f = rng.integers(0, 256, (SIDE, SIDE)) % (256 - o)
    return np.stack([o, f], axis=-1).astype(np.uint8)


def _tile(encoding: Encoding = Encoding.PROBABILITY8, seed: int = 1, **kw: object) -> Tile:
    fields: dict[str, object] = {
        "layer": "crop", "kind": Kind.PRIOR, "encoding": encoding, "resolution_m": 0.1,
        "tx": -3, "ty": 12, "datum": DATUM, "payload": _payload(encoding, seed),
    }
    fields.update(kw)
    return Tile(**fields)  # type: ignore[arg-type]


def test_a_tile_beyond_the_bus_indices_is_refused(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    # FG_PriorAck and the prior list carry int16 tile indices: the import refuses beyond them
    # (here the bound is lowered so that the test raster crosses it).
    raster = tmp_path / "field.tif"
    make_raster(raster, UTM, PIXEL)
    monkeypatch.setattr(raster_import, "TILE_INDEX_MAX", 1)
    with pytest.raises(PriorImportError, match=r"beyond the int16 tile indices"):
        import_raster(raster, RangeLayer("yield", 0, 10), resolution_m=RES, datum=DATUM,
                      out_dir=tmp_path)


@given(
    encoding=st.sampled_from(list(Encoding)),
    kind=st.sampled_from(list(Kind)),
    seed=st.integers(0, 2**32 - 1),
    tx=st.integers(-(2**31), 2**31 - 1),
    ty=st.integers(-(2**31), 2**31 - 1),
    sequence=st.integers(0, 2**64 - 1),
    layer=st.from_regex(r"[a-z0-9_][a-z0-9_.-]{0,22}", fullmatch=True),
    lat=st.floats(-90, 90),
    resolution=st.floats(0.01, 100),
)
def test_tile_round_trip(*, encoding: Encoding, kind: Kind, seed: int, tx: int, ty: int,
                         sequence: int, layer: str, lat: float, resolution: float) -> None:
    tile = _tile(encoding, seed, kind=kind, tx=tx, ty=ty, sequence=sequence, layer=layer,
                 datum=Geodetic(lat, -179.5, -12.25), resolution_m=resolution)
    data = encode_tile(tile)
    assert len(data) == HEADER_BYTES + encoding.payload_bytes + 4
    back = decode_tile(data, layer)
    assert (back.layer, back.kind, back.encoding, back.tx, back.ty, back.sequence) == (
        layer, kind, encoding, tx, ty, sequence)
    assert (back.datum, back.resolution_m, back.layer_crc) == (
        tile.datum, resolution, zlib.crc32(layer.encode()))
    assert np.array_equal(back.payload, tile.payload)
    assert decode_tile(data).layer is None  # without the name: its CRC only
    assert encode_tile(decode_tile(data)) == data


def test_tile_bytes_follow_the_documented_layout() -> None:
    payload = np.zeros((SIDE, SIDE), dtype=np.int16)
    payload[1, 2] = -1024  # cj = 1, ci = 2: index 1 * 64 + 2
    data = encode_tile(_tile(Encoding.LOG_ODDS16, payload=payload, sequence=7, kind=Kind.SEEN))
    assert data[:4] == b"FGTL"
    assert struct.unpack_from("<HHBBHdiidddIQ", data, 4) == (
        1, 64, 1, 2, 64, 0.1, -3, 12, 48.1, 10.8, 500.0, zlib.crc32(b"crop"), 7)
    assert struct.unpack_from("<h", data, 64 + 2 * (1 * 64 + 2))[0] == -1024
    assert struct.unpack_from("<I", data, len(data) - 4)[0] == zlib.crc32(data[:-4])


def _recrc(data: bytes) -> bytes:
    return data[:-4] + struct.pack("<I", zlib.crc32(data[:-4]))


def _patch(data: bytes, offset: int, fmt: str, value: object, recrc: bool = True) -> bytes:
    patched = bytearray(data)
    struct.pack_into(fmt, patched, offset, value)
    return _recrc(bytes(patched)) if recrc else bytes(patched)


GOOD = encode_tile(_tile(Encoding.MASS8))


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (GOOD[:40], "40 bytes: too short for a tile"),
        (b"GTL1" + GOOD[4:], "bad magic b'GTL1': not a tile file"),
        (_patch(GOOD, 4, "<H", 2), "tile version 2: this gateway reads version 1"),
        (_patch(GOOD, 6, "<H", 72), "tile header size 72: version 1 has 64"),
        (_patch(GOOD, 8, "<B", 4), "tile encoding 4: unknown"),
        (_patch(GOOD, 10, "<H", 32), "tile side 32: version 1 tiles are 64 cells a side"),
        (GOOD[:-1], "tile size 8259 bytes: a mass8 tile is 8260 bytes"),
        (GOOD + b"\0", "tile size 8261 bytes: a mass8 tile is 8260 bytes"),
        (_patch(GOOD, 8, "<B", 2), "tile size 8260 bytes: a probability8 tile is 4164 bytes"),
        (_patch(GOOD, 100, "<B", GOOD[100] ^ 1, recrc=False), "tile CRC mismatch"),
        (_patch(GOOD, 9, "<B", 3), "tile kind 3: unknown"),
        (_patch(GOOD, 12, "<d", -0.1), "tile resolution -0.1: not a positive number"),
        (_patch(GOOD, 12, "<d", float("nan")), "tile resolution nan: not a positive number"),
        (_recrc(GOOD[:64] + bytes([200, 100]) + GOOD[66:]), "m\\(O\\) \\+ m\\(F\\) over 255"),
    ],
)
def test_decode_errors(data: bytes, message: str) -> None:
    with pytest.raises(TileFormatError, match=message):
        decode_tile(data)


def test_decode_checks_the_layer_name() -> None:
    with pytest.raises(TileFormatError, match="not layer 'tramline'"):
        decode_tile(GOOD, "tramline")
    assert decode_tile(GOOD, "crop").layer == "crop"


@given(offset=st.integers(0, len(GOOD) - 1), flip=st.integers(1, 255))
def test_any_damaged_byte_is_an_error(offset: int, flip: int) -> None:
    damaged = bytearray(GOOD)
    damaged[offset] ^= flip
    with pytest.raises(TileFormatError):
        decode_tile(bytes(damaged))


def test_encode_refuses_what_the_format_cannot_hold() -> None:
    with pytest.raises(TileFormatError, match="payload is uint8 \\(64, 64\\)"):
        encode_tile(_tile(Encoding.PROBABILITY8, payload=np.zeros((64, 63), np.uint8)))
    with pytest.raises(TileFormatError, match="over 255"):
        encode_tile(_tile(Encoding.MASS8, payload=np.full((64, 64, 2), 128, np.uint8)))
    with pytest.raises(TileFormatError, match="tile \\(2147483648, 12\\)"):
        encode_tile(_tile(tx=2**31))
    with pytest.raises(TileFormatError, match="not that of layer 'crop'"):
        _tile(layer_crc=5)


def test_tile_paths_and_atomic_writes(tmp_path: Path) -> None:
    path = tile_path(tmp_path, "crop", Kind.PRIOR, -3, 12)
    assert path == tmp_path / "tiles" / "crop" / "prior" / "-3_12.tile"
    assert tile_path(tmp_path, "crop", Kind.SEEN, 0, -1).name == "0_-1.tile"
    path.parent.mkdir(parents=True)
    write_atomically(path, GOOD)
    write_atomically(path, GOOD[:100])  # replaced whole
    assert path.read_bytes() == GOOD[:100]
    assert sorted(p.name for p in path.parent.iterdir()) == ["-3_12.tile"]  # no .tmp left
    with pytest.raises(TileFormatError, match=f"{path}: tile size 100"):
        read_tile(path)
    for bad in ("", "../x", ".hidden", "a/b", "x" * 24):
        with pytest.raises(ValueError, match="layer name"):
            tile_path(tmp_path, bad, Kind.PRIOR, 0, 0)


def test_cell_encodings() -> None:
    q = np.arange(256)
    assert np.array_equal(probability_to_q8(q8_to_probability(q)), q)  # exact both ways
    assert np.isnan(q8_to_probability(0))
    assert probability_to_q8([0.5, 0.0, 1.0, np.nan, -1, 2]).tolist() == [128, 1, 255, 0, 1, 255]
    lo = probability_to_log_odds16([0.5, 0.0, 1.0, np.nan, 0.75, 0.25])
    assert lo.tolist() == [0, -32767, 32767, 0, 1125, -1125]  # ln 3 = 1.0986 -> 1125
    assert abs(log_odds16_to_probability(1125) - 0.75) < 1e-3
    m = probability_to_mass8([0.9, 0.2, 0.5, np.nan, 1.0])
    assert m.tolist() == [[204, 0], [0, 153], [0, 0], [0, 0], [255, 0]]
    back = mass8_to_probability(m)
    assert np.allclose(back[[0, 1, 4]], [0.9, 0.2, 1.0], atol=1 / 255)
    assert np.isnan(back[[2, 3]]).all()


def test_mass8_import_is_pignistic(utm_import: Imported, tmp_path: Path) -> None:
    raster, _, _ = utm_import
    table = ClassTable((ClassLayer("obstacle", frozenset({3.0}), 0.9, 0.2),))
    import_raster(raster, table, resolution_m=RES, datum=DATUM, out_dir=tmp_path,
                  encoding=Encoding.MASS8)
    pairs: set[tuple[int, int]] = set()
    for p in (tmp_path / "tiles" / "obstacle" / "prior").glob("*.tile"):
        tile = read_tile(p)
        pairs |= {(o, f) for o, f in tile.payload.reshape(-1, 2).tolist()}
    assert pairs == {(0, 0), (204, 0), (0, 153)}  # unknown; in: m(O) = 0.8; out: m(F) = 0.6


# -- datum, table, command line --------------------------------------------------------------


def datum_bytes(lat: float, lon: float, h: float) -> bytes:
    body = b"FGDT" + struct.pack("<HHddd", 1, 36, lat, lon, h)
    return body + struct.pack("<I", zlib.crc32(body))


def test_the_datum_from_a_state_dir_is_the_datum(utm_import: Imported,
                                                 tmp_path: Path) -> None:
    raster, out, _ = utm_import
    (tmp_path / "map.datum").write_bytes(datum_bytes(48.1, 10.8, 500.0))
    (tmp_path / "t.toml").write_text(TABLE)
    assert read_datum_file(tmp_path / "map.datum") == DATUM
    assert cli.main(["prior", "import", str(raster), "--layers", str(tmp_path / "t.toml"),
                     "--resolution", "0.5", "--state-dir", str(tmp_path), "--out",
                     str(tmp_path)]) == 0
    for layer in LAYERS:
        assert _tile_bytes(tmp_path, layer) == _tile_bytes(out, layer)


def test_replace(utm_import: Imported, tmp_path: Path,
                 capsys: pytest.CaptureFixture[str]) -> None:
    raster, _, _ = utm_import
    stale = tile_path(tmp_path, "crop", Kind.PRIOR, 40, 40)
    stale.parent.mkdir(parents=True)
    stale.write_bytes(GOOD)
    (tmp_path / "t.toml").write_text(TABLE)
    argv = ["prior", "import", str(raster), "--layers", str(tmp_path / "t.toml"),
            "--resolution", "0.5", "--datum", "48.1,10.8,500", "--out", str(tmp_path)]
    assert cli.main(argv) == 1
    assert capsys.readouterr().err == (
        f"fieldgrid prior: error: {stale.parent}: holds 1 prior tiles of layer 'crop'; "
        "pass --replace to replace that layer's prior\n")
    assert cli.main([*argv, "--replace"]) == 0
    assert "1 old tiles removed" in capsys.readouterr().out
    assert not stale.exists()
    assert len(list(stale.parent.glob("*.tile"))) == 19


BAD_TABLES = [
    ("not toml", "[layers.crop\n", "not TOML"),
    ("no layers", "unknown = [0]\n", "no \\[layers.NAME\\] table"),
    ("unknown key", "colour = 1\n[layers.crop]\nclasses = [1]\n", "unknown key 'colour'"),
    ("no classes", "[layers.crop]\np_in = 0.9\n", "layers.crop: 'classes' is missing"),
    ("bad classes", "[layers.crop]\nclasses = 'one'\n", "layers.crop.classes = 'one': must be"),
    ("bad p", "[layers.crop]\nclasses = [1]\np_in = 1.5\n", "layers.crop.p_in = 1.5: must be"),
    ("layer key", "[layers.crop]\nclasses = [1]\npin = 0.9\n", "layers.crop: unknown key 'pin'"),
    ("bad name", "[layers.'../x']\nclasses = [1]\n", "layer name '../x'"),
    ("both", "unknown = [1]\n[layers.crop]\nclasses = [1]\n",
     "layers.crop.classes: \\[1.0\\] also in 'unknown'"),
]


@pytest.mark.parametrize(("case", "text", "message"), BAD_TABLES, ids=[c[0] for c in BAD_TABLES])
def test_bad_tables(tmp_path: Path, case: str, text: str, message: str) -> None:
    (tmp_path / "t.toml").write_text(text)
    with pytest.raises(PriorImportError, match=f"{tmp_path}/t.toml: {message}"):
        load_class_table(tmp_path / "t.toml")


def _cli_matrix(tmp: Path, raster: Path) -> list[tuple[list[str], str]]:
    (tmp / "t.toml").write_text(TABLE)
    (tmp / "bad.toml").write_text("[layers.crop]\n")
    (tmp / "state").mkdir()
    (tmp / "state" / "map.datum").write_bytes(datum_bytes(48.1, 10.8, 500)[:-1] + b"\0")
    (tmp / "empty").mkdir()
    (tmp / "text.tif").write_text("not a raster")
    base = ["prior", "import", str(raster), "--resolution", "0.5", "--out", str(tmp)]
    table = ["--layers", str(tmp / "t.toml")]
    datum = ["--datum", "48.1,10.8,500"]
    return [
        ([*base, *table], "no datum: pass --datum LAT,LON,HEIGHT or --state-dir DIR (the ECU's "
         "map.datum)"),
        ([*base, *table, "--datum", "48.1,10.8"], "--datum '48.1,10.8': use LAT,LON,HEIGHT in "
         "degrees and metres, e.g. 48.1,11.5,520"),
        ([*base, *table, "--datum", "148.1,10.8,5"], "--datum: datum 148.1, 10.8, 5.0 is not a "
         "latitude (-90 .. 90)"),
        ([*base, *table, *datum, "--state-dir", str(tmp)], "--datum and --state-dir both"),
        ([*base, *table, "--state-dir", str(tmp / "state")],
         f"{tmp}/state/map.datum: damaged (CRC mismatch); the ECU rejects it too"),
        ([*base, *table, "--state-dir", str(tmp / "empty")],
         f"{tmp}/empty/map.datum: no such file: the ECU has not anchored this map yet; "
         "pass --datum"),
        ([*base, "--layers", str(tmp / "bad.toml"), *datum],
         f"{tmp}/bad.toml: layers.crop: 'classes' is missing"),
        ([*base, *table, *datum, "--encoding", "float32"],
         "--encoding float32: unknown; use one of probability8, log_odds16, mass8"),
        ([*base, *datum], "what is the raster? pass --layers TABLE.toml (classes) or --layer "
         "NAME --range MIN MAX (continuous values)"),
        ([*base, *datum, "--layer", "yield"], "--layer yield: pass --range MIN MAX too"),
        ([*base, *datum, "--layer", "yield", "--range", "3", "3"],
         "range 3 .. 3: give two different numbers"),
        ([*base, *datum, "--layer", "yield", "--range", "0", "9", "--probability", "0", "2"],
         "probability = 2.0: must be a number in 0 .. 1"),
        ([*base, *table, *datum, "--layer", "yield"], "--layers (a class raster) takes no"),
        ([*base, *table, *datum, "--resolution", "0"], "resolution 0.0 m: use 0.01 .. 100 m"),
        ([*base[:-1], str(tmp / "missing"), *table, *datum],
         f"{tmp}/missing: no such folder; create it first or write elsewhere"),
        ([*base, *table, *datum, "--band", "2"],
         f"{raster}: --band 2: the raster has bands 1 .. 1"),
        ([*base, *table, "--datum", "47.1,10.8,500"], "the raster lies up to 111 km from the "
         "datum: not this field's (wrong --datum or --crs?)"),
        ([*base, *table, *datum, "--crs", "EPSG:99999"], f"{raster}: CRS 'EPSG:99999'"),
        (["prior", "import", str(tmp / "text.tif"), *base[3:], *table, *datum],
         f"{tmp}/text.tif: not a raster GDAL reads"),
        (["prior", "import", str(tmp / "nope.tif"), *base[3:], *table, *datum],
         f"{tmp}/nope.tif: not a raster GDAL reads"),
    ]


def test_cli_errors_are_one_line(utm_import: Imported, tmp_path: Path,
                                 capsys: pytest.CaptureFixture[str]) -> None:
    raster, _, _ = utm_import
    for argv, message in _cli_matrix(tmp_path, raster):
        assert cli.main(argv) == 1, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1, err
        assert err.startswith(f"fieldgrid prior: error: {message}"), (argv, err)
    assert not (tmp_path / "tiles").exists() or not any((tmp_path / "tiles").rglob("*.tile"))


def test_out_state_dir_with_another_datum_is_refused(utm_import: Imported,
                                                    tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    raster, _, _ = utm_import
    (tmp_path / "map.datum").write_bytes(datum_bytes(48.1, 10.8001, 500.0))
    (tmp_path / "t.toml").write_text(TABLE)
    assert cli.main(["prior", "import", str(raster), "--layers", str(tmp_path / "t.toml"),
                     "--resolution", "0.5", "--datum", "48.1,10.8,500", "--out",
                     str(tmp_path)]) == 1
    assert f"holds another datum (48.1, 10.8001, 500.0); pass --state-dir {tmp_path}" in \
        capsys.readouterr().err


def test_the_importer_uses_the_firmware_geodesy() -> None:
    """The vectorised ENU -> WGS84 is the scalar one of protocol.geodesy, to the ulp."""
    from fieldgrid.protocol.geodesy import LocalEnu

    enu = LocalEnu(DATUM)
    x, y = np.array([0.0, 355.0, -700.0]), np.array([0.0, -120.0, 710.0])
    lon, lat = raster_import.enu_to_lonlat(enu, x, y)
    for i in range(3):
        g = enu.to_geodetic((x[i], y[i], -(x[i] ** 2 + y[i] ** 2) / (2 * 6378137.0)))
        assert abs(g.latitude_deg - lat[i]) < 1e-12
        assert abs(g.longitude_deg - lon[i]) < 1e-12
