"""Prior import: a georeferenced raster (any CRS) -> prior tiles of the ECU's ``map`` frame.

For every map cell of the raster's footprint the cell centre goes ENU -> WGS84 (the firmware's
own formulas, vectorised) -> the raster's CRS (pyproj) -> a pixel (the raster's affine
transform), so the tiles are the exact ENU lattice of docs/maps.md whatever the raster's
projection. Class rasters are sampled at the nearest pixel, continuous ones bilinearly; a cell
outside the raster or on nodata stays unknown. Only tiles with a known cell are written.
docs/maps.md ("Importing a prior raster") is the user's description.
"""

from __future__ import annotations

import math
import struct
import time
import tomllib
import warnings
import zlib
from collections import deque
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt
import rasterio
from pyproj import CRS, Transformer
from pyproj.exceptions import CRSError
from rasterio.errors import NotGeoreferencedWarning, RasterioIOError
from rasterio.transform import Affine
from rasterio.windows import Window

from fieldgrid.errors import FieldgridError
from fieldgrid.maps.tiles import (
    SIDE,
    Encoding,
    Kind,
    Tile,
    check_layer_name,
    encode_probabilities,
    encode_tile,
    fsync_dir,
    tile_path,
    write_atomically,
)
from fieldgrid.protocol.geodesy import WGS84_A, WGS84_E2, Geodetic, LocalEnu

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

DATUM_FILE = "map.datum"
DATUM_BYTES = 36
DEFAULT_P_IN = 0.9
DEFAULT_P_OUT = 0.2
DEFAULT_P_RANGE = (0.1, 0.9)


class PriorImportError(FieldgridError):
    """A raster, class table, datum or output directory a prior cannot be imported from/to."""


# -- what a raster means ---------------------------------------------------------------------


@dataclass(frozen=True)
class ClassLayer:
    """One layer of a class table: ``classes`` give ``p_in``, other known classes ``p_out``."""

    name: str
    classes: frozenset[float]
    p_in: float = DEFAULT_P_IN
    p_out: float = DEFAULT_P_OUT


@dataclass(frozen=True)
class ClassTable:
    """Class raster -> layers; ``unknown`` class values are treated as nodata."""

    layers: tuple[ClassLayer, ...]
    unknown: frozenset[float] = frozenset()


@dataclass(frozen=True)
class RangeLayer:
    """A continuous raster -> one layer: a value range onto a probability range.

    ``value_min .. value_max`` maps linearly onto ``p_lo .. p_hi``, clamped beyond;
    value_min > value_max makes a falling ramp.
    """

    name: str
    value_min: float
    value_max: float
    p_lo: float = DEFAULT_P_RANGE[0]
    p_hi: float = DEFAULT_P_RANGE[1]

    def __post_init__(self) -> None:
        """Refuse an empty range or a probability outside [0, 1]."""
        check_layer_name(self.name)
        if not (math.isfinite(self.value_min) and math.isfinite(self.value_max)) or (
            self.value_min == self.value_max
        ):
            raise PriorImportError(
                f"range {self.value_min:g} .. {self.value_max:g}: give two different numbers"
            )
        for p in (self.p_lo, self.p_hi):
            _check_probability(p, "probability")

    def probability(self, values: FloatArray) -> FloatArray:
        """The probability of each value."""
        t = np.clip((values - self.value_min) / (self.value_max - self.value_min), 0.0, 1.0)
        return self.p_lo + t * (self.p_hi - self.p_lo)


TILE_INDEX_MIN = -32768
TILE_INDEX_MAX = 32767
"""Tile indices the bus carries (int16 in FG_PriorAck and the prior list report)."""

def _check_probability(p: object, what: str) -> float:
    if isinstance(p, bool) or not isinstance(p, int | float) or not 0.0 <= p <= 1.0:
        raise PriorImportError(f"{what} = {p!r}: must be a number in 0 .. 1")
    return float(p)


def load_class_table(path: str | Path) -> ClassTable:
    """Read a class table (TOML, docs/maps.md).

    The format::

        unknown = [0]                 # optional: class values that mean "no data"
        [layers.crop]
        classes = [1]
        p_in = 0.9                    # optional, default 0.9
        p_out = 0.2                   # optional, default 0.2

    Raises:
        PriorImportError: naming the file and the key that is wrong.
    """
    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise PriorImportError(f"{path}: not TOML ({exc})") from exc
    except UnicodeDecodeError as exc:
        raise PriorImportError(f"{path}: not a text file ({exc.reason})") from exc

    def fail(what: str) -> PriorImportError:
        return PriorImportError(f"{path}: {what}")

    def class_values(value: object, key: str) -> frozenset[float]:
        if not isinstance(value, list) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in value
        ):
            raise fail(f"{key} = {value!r}: must be a list of class values (numbers)")
        return frozenset(float(v) for v in value)

    extra = set(doc) - {"layers", "unknown"}
    if extra:
        raise fail(f"unknown key {sorted(extra)[0]!r}; the keys are 'unknown' and [layers.NAME]")
    unknown = class_values(doc.get("unknown", []), "unknown")
    tables = doc.get("layers")
    if not isinstance(tables, dict) or not tables:
        raise fail("no [layers.NAME] table: name at least one layer and its classes")
    layers = []
    for name, spec in tables.items():
        try:
            check_layer_name(name)
        except FieldgridError as exc:
            raise fail(str(exc)) from exc
        if not isinstance(spec, dict):
            raise fail(f"layers.{name}: must be a table with 'classes'")
        extra = set(spec) - {"classes", "p_in", "p_out"}
        if extra:
            raise fail(f"layers.{name}: unknown key {sorted(extra)[0]!r} "
                       "(the keys are classes, p_in, p_out)")
        if "classes" not in spec:
            raise fail(f"layers.{name}: 'classes' is missing (the class values of this layer)")
        classes = class_values(spec["classes"], f"layers.{name}.classes")
        if not classes:
            raise fail(f"layers.{name}.classes: empty; list at least one class value")
        if classes & unknown:
            raise fail(f"layers.{name}.classes: {sorted(classes & unknown)} also in 'unknown'")
        try:
            p_in = _check_probability(spec.get("p_in", DEFAULT_P_IN), f"layers.{name}.p_in")
            p_out = _check_probability(spec.get("p_out", DEFAULT_P_OUT), f"layers.{name}.p_out")
        except PriorImportError as exc:
            raise fail(str(exc)) from exc
        layers.append(ClassLayer(name, classes, p_in, p_out))
    return ClassTable(tuple(layers), unknown)


# -- the datum -------------------------------------------------------------------------------


def read_datum_file(path: str | Path) -> Geodetic:
    """The map datum in an ECU's ``map.datum`` (format: firmware/io/coverage_store.h).

    Raises:
        PriorImportError: missing, of the wrong size or magic, or damaged (CRC).
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError as exc:
        raise PriorImportError(
            f"{path}: no such file: the ECU has not anchored this map yet; pass --datum"
        ) from exc
    if len(data) != DATUM_BYTES or data[:4] != b"FGDT":
        raise PriorImportError(f"{path}: not a map datum file ({len(data)} bytes)")
    version, size, lat, lon, height, crc = struct.unpack_from("<HHdddI", data, 4)
    if version != 1 or size != DATUM_BYTES:
        raise PriorImportError(f"{path}: map datum version {version}, size {size}: not 1, 36")
    if crc != zlib.crc32(data[:32]):
        raise PriorImportError(f"{path}: damaged (CRC mismatch); the ECU rejects it too")
    return check_datum(Geodetic(lat, lon, height), str(path))


def check_datum(datum: Geodetic, where: str) -> Geodetic:
    """``datum`` when its latitude, longitude and height are plausible."""
    if not (
        -90.0 <= datum.latitude_deg <= 90.0
        and -180.0 <= datum.longitude_deg <= 180.0
        and -1e4 < datum.height_m < 1e5
    ):
        raise PriorImportError(
            f"{where}: datum {datum.latitude_deg}, {datum.longitude_deg}, {datum.height_m} is "
            "not a latitude (-90 .. 90), longitude (-180 .. 180) and height (m)"
        )
    return datum


# -- geodesy on arrays -----------------------------------------------------------------------


def enu_to_lonlat(enu: LocalEnu, x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
    """WGS84 longitude, latitude (deg) of ENU points on the ground near the datum.

    The firmware's formulas (``protocol.geodesy``: rotation, then Vermeille's closed form)
    on arrays. Up is taken as the drop of the ellipsoid below the tangent plane,
    ``-(x^2 + y^2) / 2R``, so the point lies on the ground rather than on the plane (a
    shift of d^3 / 2R^2: 10 um at 1 km, kept for exactness, costs nothing).
    """
    up = -(x * x + y * y) / (2.0 * WGS84_A)
    (e0, e1, e2), (n0, n1, n2), (u0, u1, u2) = enu.rotation
    o = enu.origin_ecef
    ex = o[0] + e0 * x + n0 * y + u0 * up
    ey = o[1] + e1 * x + n1 * y + u1 * up
    ez = o[2] + e2 * x + n2 * y + u2 * up
    # Vermeille 2002, as fieldgrid.protocol.geodesy.ecef_to_geodetic
    e4 = WGS84_E2 * WGS84_E2
    w2 = ex * ex + ey * ey
    p = w2 / (WGS84_A * WGS84_A)
    q = (1.0 - WGS84_E2) / (WGS84_A * WGS84_A) * ez * ez
    r = (p + q - e4) / 6.0
    s = e4 * p * q / (4.0 * r * r * r)
    t = np.cbrt(1.0 + s + np.sqrt(s * (2.0 + s)))
    u = r * (1.0 + t + 1.0 / t)
    v = np.sqrt(u * u + e4 * q)
    wk = WGS84_E2 * (u + v - q) / (2.0 * v)
    k = np.sqrt(u + v + wk * wk) - wk
    d = k * np.sqrt(w2) / (k + WGS84_E2)
    lat = np.degrees(2.0 * np.arctan2(ez, d + np.sqrt(d * d + ez * ez)))
    return np.degrees(np.arctan2(ey, ex)), lat


def lonlat_to_enu(enu: LocalEnu, lon: FloatArray, lat: FloatArray) -> tuple[FloatArray, FloatArray]:
    """ENU east, north (m) of WGS84 points at the datum's height (for the footprint only)."""
    la, lo = np.radians(lat), np.radians(lon)
    n = WGS84_A / np.sqrt(1.0 - WGS84_E2 * np.sin(la) ** 2)
    h = enu.origin.height_m
    o = enu.origin_ecef
    dx = (n + h) * np.cos(la) * np.cos(lo) - o[0]
    dy = (n + h) * np.cos(la) * np.sin(lo) - o[1]
    dz = (n * (1.0 - WGS84_E2) + h) * np.sin(la) - o[2]
    (e0, e1, e2), (n0, n1, n2), _ = enu.rotation
    return e0 * dx + e1 * dy + e2 * dz, n0 * dx + n1 * dy + n2 * dz


# -- the raster ------------------------------------------------------------------------------


@dataclass(frozen=True)
class RasterOptions:
    """How to read the raster: the band, and what replaces (or stands in for) its own data.

    ``crs``, ``transform`` (rasterio's order a, b, c, d, e, f: x = a col + b row + c,
    y = d col + e row + f) and ``nodata`` replace the raster's own when given.
    """

    band: int = 1
    crs: str | None = None
    transform: tuple[float, float, float, float, float, float] | None = None
    nodata: float | None = None


@dataclass
class LayerSummary:
    """What was written for one layer."""

    name: str
    tiles: int = 0
    known_cells: int = 0
    bytes: int = 0


@dataclass
class ImportSummary:
    """What an import wrote (``layers`` in the order asked for) and how long it took."""

    layers: list[LayerSummary]
    encoding: Encoding
    resolution_m: float
    crs: str
    seconds: float = 0.0
    removed: int = 0
    paths: list[Path] = field(default_factory=list, repr=False)


class _Raster:
    """An open raster: its band, CRS, pixel <- CRS transform and validity, windowed."""

    def __init__(self, path: Path, options: RasterOptions) -> None:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", NotGeoreferencedWarning)
                self.dataset = rasterio.open(path)
        except RasterioIOError as exc:
            raise PriorImportError(f"{path}: not a raster GDAL reads ({exc})") from exc
        try:
            self._check(path, options)
        except BaseException:
            self.dataset.close()
            raise

    def _check(self, path: Path, options: RasterOptions) -> None:
        ds = self.dataset
        if not 1 <= options.band <= ds.count:
            raise PriorImportError(f"{path}: --band {options.band}: the raster has bands "
                                   f"1 .. {ds.count}")
        self.band = options.band
        self.crs = options.crs or (ds.crs.to_wkt() if ds.crs else None)
        if self.crs is None:
            raise PriorImportError(
                f"{path}: no CRS (a PNG with a world file has none): pass --crs, e.g. EPSG:32632"
            )
        transform = Affine(*options.transform) if options.transform else ds.transform
        if transform.is_identity or abs(transform.determinant) == 0.0:
            raise PriorImportError(
                f"{path}: not georeferenced (no geotransform, no world file): pass --transform "
                "A,B,C,D,E,F"
            )
        self.transform = transform
        self.inverse = ~transform
        self.width, self.height = ds.width, ds.height
        self.nodata = options.nodata if options.nodata is not None else ds.nodata

    def close(self) -> None:
        self.dataset.close()

    def window(self, c0: int, r0: int, c1: int, r1: int) -> tuple[FloatArray, BoolArray]:
        """Pixels [r0, r1) x [c0, c1) as float64, and where they are valid.

        Valid: not nodata, not masked (alpha, internal mask), not NaN.
        """
        win = Window(c0, r0, c1 - c0, r1 - r0)
        values = self.dataset.read(self.band, window=win).astype(np.float64)
        valid = self.dataset.read_masks(self.band, window=win) != 0
        if self.nodata is not None:
            valid &= values != self.nodata
        return values, valid & ~np.isnan(values)


def _footprint_cells(raster: _Raster, enu: LocalEnu, to_lonlat: Transformer, resolution: float,
                     ) -> tuple[int, int, int, int]:
    """The inclusive map cell range (gi0, gi1, gj0, gj1) of the raster's footprint.

    Its border, 64 points an edge, into ENU, plus a cell of margin.
    """
    t = np.linspace(0.0, 1.0, 65)
    w, h = raster.width, raster.height
    cols = np.concatenate([t * w, np.full_like(t, w), t * w, np.zeros_like(t)])
    rows = np.concatenate([np.zeros_like(t), t * h, np.full_like(t, h), t * h])
    a, b, c, d, e, f = raster.transform[:6]
    lon, lat = to_lonlat.transform(a * cols + b * rows + c, d * cols + e * rows + f)
    x, y = lonlat_to_enu(enu, np.asarray(lon), np.asarray(lat))
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise PriorImportError("the raster's footprint does not transform to WGS84: is its CRS "
                               "right?")
    if max(np.abs(x).max(), np.abs(y).max()) > 50_000.0:
        raise PriorImportError(
            f"the raster lies up to {max(np.abs(x).max(), np.abs(y).max()) / 1000:.0f} km from "
            "the datum: not this field's (wrong --datum or --crs?)"
        )
    return (math.floor(x.min() / resolution) - 1, math.floor(x.max() / resolution) + 1,
            math.floor(y.min() / resolution) - 1, math.floor(y.max() / resolution) + 1)


def _sample(raster: _Raster, cols: FloatArray, rows: FloatArray, bilinear: bool,
            ) -> tuple[FloatArray, BoolArray]:
    """Raster values at fractional pixel positions and whether they are known.

    Nearest: the pixel that holds the point. Bilinear: the four pixel centres around it,
    clamped at the raster's border (a point inside the outer half pixel takes the edge's
    values); unknown when any pixel with a weight is nodata. Outside the raster: unknown.
    """
    inside = (cols >= 0) & (cols < raster.width) & (rows >= 0) & (rows < raster.height)
    values = np.full(cols.shape, np.nan)
    known = np.zeros(cols.shape, dtype=bool)
    if not inside.any():
        return values, known
    cs, rs = cols[inside], rows[inside]
    if bilinear:
        cs, rs = cs - 0.5, rs - 0.5  # pixel centres at integer positions
    c_lo = np.clip(np.floor(cs).astype(np.int64), 0, raster.width - 1)
    r_lo = np.clip(np.floor(rs).astype(np.int64), 0, raster.height - 1)
    c0, r0 = int(c_lo.min()), int(r_lo.min())
    c1 = min(int(c_lo.max()) + 2, raster.width)
    r1 = min(int(r_lo.max()) + 2, raster.height)
    window, valid = raster.window(c0, r0, c1, r1)
    if not bilinear:
        values[inside] = window[r_lo - r0, c_lo - c0]
        known[inside] = valid[r_lo - r0, c_lo - c0]
        return values, known
    # in the outer half pixel (before the first centre, after the last) the edge alone
    fc = np.where((cs < 0) | (c_lo >= raster.width - 1), 0.0, cs - np.floor(cs))
    fr = np.where((rs < 0) | (r_lo >= raster.height - 1), 0.0, rs - np.floor(rs))
    c_hi = np.minimum(c_lo + 1, raster.width - 1)
    r_hi = np.minimum(r_lo + 1, raster.height - 1)
    total = np.zeros(cs.shape)
    ok = np.ones(cs.shape, dtype=bool)
    for rr, cc, weight in ((r_lo, c_lo, (1 - fr) * (1 - fc)), (r_lo, c_hi, (1 - fr) * fc),
                           (r_hi, c_lo, fr * (1 - fc)), (r_hi, c_hi, fr * fc)):
        v, m = window[rr - r0, cc - c0], valid[rr - r0, cc - c0]
        ok &= m | (weight == 0)
        total += np.where(weight == 0, 0.0, v * weight)  # a nodata pixel's value never counts
    values[inside] = total
    known[inside] = ok
    return values, known


def _prior_dirs(out_dir: Path, names: list[str], replace: bool) -> dict[str, list[Path]]:
    """Each layer's existing prior tiles; refused unless ``replace``."""
    if not out_dir.is_dir():
        raise PriorImportError(f"{out_dir}: no such folder; create it first or write elsewhere")
    existing = {}
    for name in names:
        folder = tile_path(out_dir, name, Kind.PRIOR, 0, 0).parent
        existing[name] = sorted(folder.glob("*.tile")) if folder.is_dir() else []
        if existing[name] and not replace:
            raise PriorImportError(
                f"{folder}: holds {len(existing[name])} prior tiles of layer {name!r}; "
                "pass --replace to replace that layer's prior"
            )
    return existing


def _tile_rows(raster: _Raster, enu: LocalEnu, to_crs: Transformer, cells: tuple[int, ...],
               resolution: float, *, bilinear: bool,
               ) -> Iterator[tuple[int, int, FloatArray, BoolArray]]:
    """(ty, tx0, values, known) for each tile row of ``cells`` that holds a known cell.

    ``cells`` is (gi0, gi1, gj0, gj1); a row is 64 x (tiles x 64) cells, a few MB at a time.
    """
    gi0, gi1, gj0, gj1 = cells
    tx0, tx1 = gi0 // SIDE, gi1 // SIDE
    gi = np.arange(tx0 * SIDE, (tx1 + 1) * SIDE, dtype=np.float64)
    a, b, c, d, e, f = raster.inverse[:6]
    for ty in range(gj0 // SIDE, gj1 // SIDE + 1):
        gj = np.arange(ty * SIDE, (ty + 1) * SIDE, dtype=np.float64)
        x, y = np.meshgrid((gi + 0.5) * resolution, (gj + 0.5) * resolution)
        lon, lat = enu_to_lonlat(enu, x, y)
        east, north = (np.asarray(v) for v in to_crs.transform(lon, lat))
        values, known = _sample(raster, a * east + b * north + c, d * east + e * north + f,
                                bilinear)
        if known.any():
            yield ty, tx0, values, known


class _Writer:
    """Atomic tile writes on a few threads, at most ``PENDING`` waiting.

    Each write's fsync waits for a journal commit (about 1.5 ms on ext4 here, three times the
    computing of a tile); concurrent fsyncs share commits, so I/O threads, not more cores,
    make an import several times faster. Order does not matter: every file is whole or absent.
    """

    THREADS = 8
    PENDING = 256

    def __init__(self) -> None:
        self.pool = ThreadPoolExecutor(self.THREADS, thread_name_prefix="tile-writer")
        self.pending: deque[Future[None]] = deque()

    def write(self, path: Path, data: bytes) -> None:
        """Queue ``path``; waits for the oldest write when too many are queued."""
        if len(self.pending) >= self.PENDING:
            self.pending.popleft().result()
        self.pending.append(self.pool.submit(write_atomically, path, data))

    def close(self, *, cancel: bool = False) -> None:
        """Wait for every write (re-raising the first error), or drop the queued ones."""
        while self.pending:
            future = self.pending.popleft()
            if cancel:
                future.cancel()
            else:
                future.result()
        self.pool.shutdown(wait=True)


def import_raster(
    path: str | Path,
    rules: ClassTable | RangeLayer,
    *,
    resolution_m: float,
    datum: Geodetic,
    out_dir: str | Path,
    encoding: Encoding = Encoding.PROBABILITY8,
    options: RasterOptions | None = None,
    replace: bool = False,
) -> ImportSummary:
    """Import ``path`` as prior tiles of the layers ``rules`` name under ``out_dir/tiles/``.

    A :class:`ClassTable` samples the nearest pixel (class values), a :class:`RangeLayer`
    bilinearly. Existing prior tiles of a layer are refused unless ``replace``: then those
    this import did not write are removed (after the new ones are written), so the layer's
    prior is this raster's alone.

    Raises:
        PriorImportError: the raster, its georeferencing, the resolution or the output.
    """
    started = time.perf_counter()
    path, out_dir = Path(path), Path(out_dir)
    if not (math.isfinite(resolution_m) and 0.01 <= resolution_m <= 100.0):
        raise PriorImportError(f"resolution {resolution_m} m: use 0.01 .. 100 m")
    names = [r.name for r in rules.layers] if isinstance(rules, ClassTable) else [rules.name]
    existing = _prior_dirs(out_dir, names, replace)
    raster = _Raster(path, options or RasterOptions())
    writer = _Writer()
    try:
        try:
            crs = CRS.from_user_input(raster.crs)
        except CRSError as exc:
            raise PriorImportError(f"{path}: CRS {raster.crs!r}: {exc}") from exc
        enu = LocalEnu(datum)
        cells = _footprint_cells(raster, enu, Transformer.from_crs(crs, "EPSG:4326",
                                                                   always_xy=True), resolution_m)
        to_crs = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
        summaries = {n: LayerSummary(n) for n in names}
        written: set[Path] = set()
        for name in names:
            tile_path(out_dir, name, Kind.PRIOR, 0, 0).parent.mkdir(parents=True, exist_ok=True)
        for ty, tx0, values, known in _tile_rows(raster, enu, to_crs, cells, resolution_m,
                                                 bilinear=isinstance(rules, RangeLayer)):
            for name, p in _probabilities(rules, values, known):
                for k in range(p.shape[1] // SIDE):
                    if not (TILE_INDEX_MIN <= tx0 + k <= TILE_INDEX_MAX
                            and TILE_INDEX_MIN <= ty <= TILE_INDEX_MAX):
                        raise PriorImportError(
                            f"{path}: tile ({tx0 + k}, {ty}) is beyond the int16 tile indices "
                            f"the ECU's FG_PriorAck and prior list carry (+-32767 tiles of "
                            f"{SIDE * resolution_m:g} m): a coarser resolution or a nearer datum")
                    tile = Tile(layer=name, kind=Kind.PRIOR, encoding=encoding,
                                resolution_m=resolution_m, tx=tx0 + k, ty=ty, datum=datum,
                                payload=encode_probabilities(p[:, k * SIDE : (k + 1) * SIDE],
                                                             encoding))
                    known_cells = tile.known_cells()
                    if known_cells == 0:  # unknown, or 0.5 in log_odds16 / mass8 (the same)
                        continue
                    data = encode_tile(tile)
                    target = tile_path(out_dir, name, Kind.PRIOR, tile.tx, ty)
                    writer.write(target, data)
                    written.add(target)
                    s = summaries[name]
                    s.tiles += 1
                    s.known_cells += known_cells
                    s.bytes += len(data)
        writer.close()  # every tile on disk (an error writing one is raised here)
    finally:
        writer.close(cancel=True)
        raster.close()
    stale = [old for found in existing.values() for old in found if old not in written]
    for old in stale:  # only with replace: else existing is empty
        old.unlink(missing_ok=True)
    for name in names:
        fsync_dir(tile_path(out_dir, name, Kind.PRIOR, 0, 0).parent)
    return ImportSummary(
        layers=list(summaries.values()), encoding=encoding, resolution_m=resolution_m,
        crs=crs.to_string(), seconds=time.perf_counter() - started, removed=len(stale),
        paths=list(written),
    )


def _probabilities(rules: ClassTable | RangeLayer, values: FloatArray,
                   known: BoolArray) -> Iterator[tuple[str, FloatArray]]:
    """(layer, probability with NaN where unknown) for each layer ``rules`` names."""
    if isinstance(rules, RangeLayer):
        yield rules.name, np.where(known, rules.probability(values), np.nan)
        return
    if rules.unknown:
        known = known & ~np.isin(values, sorted(rules.unknown))
    for layer in rules.layers:
        member = np.isin(values, sorted(layer.classes))
        yield layer.name, np.where(known, np.where(member, layer.p_in, layer.p_out), np.nan)
