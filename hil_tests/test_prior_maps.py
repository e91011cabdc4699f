"""Prior maps (Fig. 12) end to end: a class raster of crop, tramlines, an obstacle and a field
boundary in UTM is imported with ``fieldgrid prior import``, delivered to the running ECU over
the private bus with ``fieldgrid prior send``, the machine drives across it, and the layers of
the ECU's local grid equal the raster resampled into the map frame, except within one cell of a
class edge. The same scene in another CRS (Web Mercator, other pixels), placed as files in the
state directory, lands at the same place.

The reference is computed here, independently of the importer: each map cell's centre goes
ENU -> WGS84 -> the raster's CRS through PROJ's own topocentric pipeline, and the scene is
evaluated at the ENU point the raster's pixel centre comes from."""

from __future__ import annotations

import struct
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import can
import numpy as np
import numpy.typing as npt
import pytest
from test_foundation import TIME_SCALE, claimed, settle

from conftest import Daemon, Recorder
from fieldgrid.operator.export import live_mirror
from fieldgrid.operator.layer_png import render_layer_png
from fieldgrid.sim.geometry import Straight, all_on
from fieldgrid.sim.tractor import Simulator

rasterio = pytest.importorskip("rasterio")
pyproj = pytest.importorskip("pyproj")
from affine import Affine  # noqa: E402  (rasterio's dependency)

DATUM = (52.0, 10.0, 100.0)  # the simulator's GNSS origin: the map frame is ENU here
RES = 0.2  # the grid's cells and the layers' tiles
NODATA, CROP, TRAMLINE, OBSTACLE = 0, 1, 2, 3
LAYERS = {"crop": (CROP, 0.9, 0.2), "tramline": (TRAMLINE, 0.8, 0.15),
          "obstacle": (OBSTACLE, 0.95, 0.2)}
TABLE = "".join(f"[layers.{name}]\nclasses = [{c}]\np_in = {p_in}\np_out = {p_out}\n"
                for name, (c, p_in, p_out) in LAYERS.items())
CONFIG = f"""
[pose]
origin_latitude_deg = {DATUM[0]}
origin_longitude_deg = {DATUM[1]}
origin_height_m = {DATUM[2]}
[grid]
resolution_m = {RES}
[[grid.layers]]
name = "processed"
""" + "".join(f'[[grid.layers]]\nname = "{n}"\n[[global_map.layers]]\nlayer = "{n}"\n'
              "write = false\n" for n in LAYERS)
Grid = npt.NDArray[np.float64]


def scene(x: Grid, y: Grid) -> npt.NDArray[np.uint8]:
    """The class at ENU points (metres from the datum): a field with a boundary, tramlines
    every 9 m, an obstacle of 2.5 m radius."""
    field = (x > -18.0) & (x < 16.0) & (y > -10.0) & (y < 80.0) & (y < 70.0 + 0.5 * x)
    c = np.full(x.shape, CROP, dtype=np.uint8)
    c[np.mod(x + 1.3, 9.0) < 0.6] = TRAMLINE
    c[(x - 6.0) ** 2 + (y - 45.0) ** 2 < 2.5**2] = OBSTACLE
    c[~field] = NODATA
    return c


class Projection:
    """ENU at the datum <-> a CRS, through PROJ alone (not the gateway's code)."""

    def __init__(self, crs: str) -> None:
        topo = (f"+proj=topocentric +ellps=WGS84 +lat_0={DATUM[0]} +lon_0={DATUM[1]} "
                f"+h_0={DATUM[2]}")
        self.lonlat_to_enu = pyproj.Transformer.from_pipeline(
            "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
            f"+step +proj=cart +ellps=WGS84 +step {topo}")
        self.enu_to_lonlat = pyproj.Transformer.from_pipeline(
            f"+proj=pipeline +step +inv {topo} +step +inv +proj=cart +ellps=WGS84 "
            "+step +proj=unitconvert +xy_in=rad +xy_out=deg")
        self.to_crs = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)
        self.from_crs = pyproj.Transformer.from_crs(crs, "EPSG:4326", always_xy=True)

    def enu_to_xy(self, x: Grid, y: Grid) -> tuple[Grid, Grid]:
        lon, lat, _ = self.enu_to_lonlat.transform(x, y, np.zeros_like(x))
        e, n = self.to_crs.transform(lon, lat)
        return np.asarray(e), np.asarray(n)

    def xy_to_enu(self, e: Grid, n: Grid) -> tuple[Grid, Grid]:
        lon, lat = self.from_crs.transform(e, n)
        x, y, _ = self.lonlat_to_enu.transform(lon, lat, np.full_like(lon, DATUM[2]))
        return np.asarray(x), np.asarray(y)


def make_raster(path: Path, crs: str, pixel: float) -> None:
    """A north-up GeoTIFF of the scene in ``crs`` over ENU [-25, 25] x [-15, 85] m."""
    proj = Projection(crs)
    cx = np.array([-25.0, 25.0, 25.0, -25.0])
    cy = np.array([-15.0, -15.0, 85.0, 85.0])
    e, n = proj.enu_to_xy(cx, cy)
    left, top = float(e.min()), float(n.max())
    width = int(np.ceil((e.max() - left) / pixel))
    height = int(np.ceil((top - n.min()) / pixel))
    t = Affine(pixel, 0.0, left, 0.0, -pixel, top)
    cols, rows = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    x, y = proj.xy_to_enu(t.a * cols + t.c, t.e * rows + t.f)
    with rasterio.open(path, "w", driver="GTiff", width=width, height=height, count=1,
                       dtype="uint8", crs=crs, transform=t, nodata=NODATA) as dst:
        dst.write(scene(x, y), 1)


def import_prior(tmp: Path, raster: Path, state: Path) -> str:
    (tmp / "classes.toml").write_text(TABLE)
    state.mkdir(parents=True, exist_ok=True)
    out = subprocess.run(
        [sys.executable, "-m", "fieldgrid", "prior", "import", str(raster), "--layers",
         str(tmp / "classes.toml"), "--resolution", str(RES), "--datum",
         ",".join(str(v) for v in DATUM), "--out", str(state)],
        capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return out.stdout


def read_dump(path: Path) -> tuple[int, int, int, dict[str, npt.NDArray[np.int16]]]:
    """fieldgridd --dump-grid (FGGRID 2): the window's first cell, side and each log_odds layer."""
    data = path.read_bytes()
    lines = data.split(b"\n", 2)
    assert lines[0] == b"FGGRID 2"
    i0, j0, side, _res, count = lines[1].split()
    side_n = int(side)
    rest = lines[2]
    layers = {}
    for _ in range(int(count)):
        head, rest = rest.split(b"\n", 1)
        name, kind = head.decode().split()
        rest = rest[side_n * side_n:]  # the states
        if kind == "log_odds":
            n = side_n * side_n
            layers[name] = np.array(struct.unpack(f"<{n}h", rest[: 2 * n]),
                                    dtype=np.int16).reshape(side_n, side_n)
            rest = rest[2 * n:]
    return int(i0), int(j0), side_n, layers


def drive_across(start_daemon: Callable[..., Daemon], open_peer_bus: Callable[[], can.BusABC],
                 recorder: Recorder, state: Path, dump: Path,
                 standing: Callable[[], None] | None = None,
                 first: Callable[[], None] | None = None) -> Daemon:
    """The machine drives 50 m north from the datum (the simulator's origin) over the field;
    ``first()`` runs once the daemon is up, ``standing()`` while it stands at the end."""
    d = start_daemon(CONFIG, state_dir=state, extra_args=["--dump-grid", str(dump)])
    d.wait_for_line(r"global layers: 3 in ")
    claimed(d)
    if first is not None:
        first()
    sim = Simulator(open_peer_bus(), time_scale=TIME_SCALE)
    sim.claim_addresses()
    sim.stand(1.0)
    sim.drive([Straight(50.0, all_on(8))])
    settle(sim, recorder)
    if standing is not None:
        standing()
    assert d.stop() == 0
    return d


def expected_and_edges(i0: int, j0: int, side: int) -> tuple[npt.NDArray[np.uint8], Grid]:
    """The scene's class at each window cell's centre (odom = map here: the drive starts at the
    datum heading north) and whether a class edge is within one cell."""
    ii, jj = np.meshgrid(np.arange(side) + i0, np.arange(side) + j0)
    x, y = (ii + 0.5) * RES, (jj + 0.5) * RES
    classes = scene(x, y)
    edge = np.zeros(classes.shape, dtype=bool)
    for dx in (-RES, 0.0, RES):
        for dy in (-RES, 0.0, RES):
            edge |= scene(x + dx, y + dy) != classes
    return classes, edge


def probability(log_odds: npt.NDArray[np.int16]) -> Grid:
    return 1.0 / (1.0 + np.exp(-log_odds.astype(np.float64) / 1024.0))


@pytest.fixture(scope="module")
def rasters(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("rasters")
    made = {"utm": tmp / "field_utm32n.tif", "mercator": tmp / "field_3857.tif"}
    make_raster(made["utm"], "EPSG:32632", 0.1)
    make_raster(made["mercator"], "EPSG:3857", 0.13)  # 0.08 m on the ground at 52 N
    return made


def test_a_utm_class_raster_enters_the_grid_as_the_machine_drives_across_it(
        rasters: dict[str, Path], start_daemon: Callable[..., Daemon],
        open_peer_bus: Callable[[], can.BusABC], recorder: Recorder, tmp_path: Path,
        request: pytest.FixtureRequest) -> None:
    imported = tmp_path / "imported"
    summary = import_prior(tmp_path, rasters["utm"], imported)
    print(summary)
    state = tmp_path / "state"

    def send() -> None:
        """The operator's delivery over the bus, to the running ECU."""
        channel = request.config.getoption("--can")
        interface, _, rest = channel.partition(":")
        started = time.monotonic()
        out = subprocess.run([sys.executable, "-m", "fieldgrid", "prior", "send", str(imported),
                              "-i", interface, "-c", rest.split(",")[0], "--timeout", "5"],
                             capture_output=True, text=True, timeout=600)
        assert out.returncode == 0, out.stderr
        print(f"prior send: {time.monotonic() - started:.1f} s", out.stdout.strip()[-200:])

    dump = tmp_path / "grid.dump"
    exported: dict[str, tuple[int, int]] = {}

    def export_layers() -> None:
        """What an operator's `fieldgrid export --png --layer NAME` sees of the priors: its
        occupied 8 x 8-cell tiles against those of the scene that hold a cell of the class."""
        for name in ("tramline", "obstacle"):
            mirror, _ = live_mirror(open_peer_bus(), timeout_s=20.0, layer=name)
            counts = render_layer_png(mirror, name, tmp_path / f"{name}.png").counts
            assert mirror.window is not None
            ti0, tj0, tiles_side = mirror.window  # in 8 x 8-cell tiles
            i0, j0, side = 8 * ti0, 8 * tj0, 8 * tiles_side
            classes, _ = expected_and_edges(i0, j0, side)
            ii, jj = np.meshgrid(np.arange(side) + i0, np.arange(side) + j0)
            mask = classes == LAYERS[name][0]
            tiles = set(zip((ii[mask] // 8).tolist(), (jj[mask] // 8).tolist(), strict=True))
            exported[name] = (counts[2], len(tiles))

    d = drive_across(start_daemon, open_peer_bus, recorder, state, dump, export_layers, send)
    for p in (imported / "tiles").rglob("*.tile"):  # delivered whole, byte for byte
        assert (state / p.relative_to(imported)).read_bytes() == p.read_bytes(), p
    print("occupied tiles exported / in the scene:", exported)
    for name, (got, want) in exported.items():
        assert want > 10, name
        assert abs(got - want) <= max(2, want // 20), (name, got, want)
    line = next(x for x in d.lines if "global layers: tiles loaded" in x)
    print(line)
    loaded = int(line.split("tiles loaded ")[1].split(",")[0])
    assert loaded >= 3 * 8, line  # the window's neighbourhood, three layers
    assert "corrupt 0, foreign 0" in line, line
    assert "errors 0" in line, line
    i0, j0, side, layers = read_dump(dump)
    classes, edge = expected_and_edges(i0, j0, side)
    known = classes != NODATA
    for name, (cls, p_in, p_out) in LAYERS.items():
        p = probability(layers[name])
        want = np.where(~known, 0.5, np.where(classes == cls, p_in, p_out))
        wrong = (np.abs(p - want) > 0.005) & ~edge
        checked = int((~edge & (classes == cls)).sum())
        print(f"{name}: {checked} cells of the class, {int((~edge).sum())} away from edges, "
              f"{int(wrong.sum())} wrong, {int(edge.sum())} within a cell of an edge")
        assert checked > {"crop": 20000, "tramline": 800, "obstacle": 150}[name], name
        assert int(wrong.sum()) == 0, (name, np.argwhere(wrong)[:5])


def test_the_same_scene_in_another_crs_lands_at_the_same_place(
        rasters: dict[str, Path], start_daemon: Callable[..., Daemon],
        open_peer_bus: Callable[[], can.BusABC], recorder: Recorder, tmp_path: Path) -> None:
    dumps = {}
    for name in ("utm", "mercator"):
        state = tmp_path / f"state-{name}"
        import_prior(tmp_path, rasters[name], state)
        dumps[name] = tmp_path / f"{name}.dump"
        drive_across(start_daemon, open_peer_bus, recorder, state, dumps[name])
    a = read_dump(dumps["utm"])
    b = read_dump(dumps["mercator"])
    # The two drives may end a row apart: compare the cells both windows hold.
    i0, j0 = max(a[0], b[0]), max(a[1], b[1])
    i1, j1 = min(a[0], b[0]) + a[2], min(a[1], b[1]) + a[2]
    assert i1 - i0 > 200, (a[:3], b[:3])
    assert j1 - j0 > 200, (a[:3], b[:3])

    def common(d: tuple[int, int, int, dict[str, npt.NDArray[np.int16]]],
               name: str) -> npt.NDArray[np.int16]:
        return d[3][name][j0 - d[1]: j1 - d[1], i0 - d[0]: i1 - d[0]]

    _, edge = expected_and_edges(i0, j0, a[2])
    edge = edge[: j1 - j0, : i1 - i0]
    for name in LAYERS:
        va, vb = common(a, name), common(b, name)
        differ = (va != vb) & ~edge
        print(f"{name}: {int(differ.sum())} cells differ away from edges, "
              f"{int(((va != vb) & edge).sum())} at edges")
        assert int(differ.sum()) == 0, name
        assert int((va != 0).sum()) > 10000
