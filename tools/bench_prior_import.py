#!/usr/bin/env python3
"""Time `fieldgrid prior import` of a 50 ha class raster at 0.1 m (docs/maps.md's figure).

Makes a synthetic drone-style class raster in UTM (EPSG:32632): a SIZE x SIZE m field (710 m:
50.4 ha) at PIXEL m, crop with tramlines every 24 m, 40 obstacle discs, nodata beyond a cut
corner; imports it at RESOLUTION m into three layers (crop, tramline, obstacle) and prints the
time taken and the tiles, known cells and bytes of each layer, then each layer's wire form
(what `prior send` puts on the bus: bytes a tile, the share of the raw, the encoding time).
Run it on an idle core:

    taskset -c 0 nice -n 19 .venv/bin/python tools/bench_prior_import.py [--encoding E] [--no-fsync]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import rasterio
from pyproj import Transformer
from rasterio.windows import Window

from fieldgrid.maps.raster_import import import_raster, load_class_table
from fieldgrid.maps.tiles import Encoding
from fieldgrid.maps.wire import RUN_MAGIC, wire_form
from fieldgrid.protocol.geodesy import Geodetic

DATUM = Geodetic(48.1, 10.8, 500.0)
TABLE = """
[layers.crop]
classes = [1]
[layers.tramline]
classes = [2]
p_in = 0.8
p_out = 0.1
[layers.obstacle]
classes = [3]
p_in = 0.95
p_out = 0.05
"""


def make_raster(path: Path, size_m: float, pixel_m: float) -> int:
    """Write the class raster (tiled, deflate: as a drone pipeline would); its pixel count."""
    east0, north0 = Transformer.from_crs("EPSG:4326", "EPSG:32632", always_xy=True).transform(
        DATUM.longitude_deg, DATUM.latitude_deg
    )
    n = round(size_m / pixel_m)
    left, top = east0 - size_m / 2, north0 + size_m / 2
    rng = np.random.default_rng(7)
    poles = rng.uniform(-size_m / 2, size_m / 2, (40, 2))
    profile = {
        "driver": "GTiff", "width": n, "height": n, "count": 1, "dtype": "uint8",
        "crs": "EPSG:32632", "nodata": 0, "tiled": True, "compress": "deflate",
        "transform": rasterio.transform.from_origin(left, top, pixel_m, pixel_m),
    }
    with rasterio.open(path, "w", **profile) as dst:
        for r0 in range(0, n, 512):
            rows = min(512, n - r0)
            x = (np.arange(n) + 0.5) * pixel_m - size_m / 2
            y = size_m / 2 - (np.arange(r0, r0 + rows) + 0.5)[:, None] * pixel_m
            classes = np.ones((rows, n), dtype=np.uint8)
            classes[:, np.mod(x, 24.0) < 0.5] = 2
            for px, py in poles:
                classes[(x - px) ** 2 + (y - py) ** 2 < 1.5**2] = 3
            classes[x + y > 0.8 * size_m] = 0  # a cut corner: nodata
            dst.write(classes, 1, window=Window(0, r0, n, rows))
    return n * n


def main() -> None:
    """Make the raster, import it, print the figures."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=float, default=710.0, help="field side, m")
    parser.add_argument("--pixel", type=float, default=0.1, help="raster pixel, m")
    parser.add_argument("--resolution", type=float, default=0.1, help="map cell, m")
    parser.add_argument("--encoding", default="probability8",
                        choices=[e.label for e in Encoding], help="tile encoding")
    parser.add_argument("--no-fsync", action="store_true",
                        help="skip the tiles' fsync (to see what the computing alone costs)")
    parser.add_argument("--dir", type=Path, default=None,
                        help="work folder (default: a temporary one, removed after)")
    args = parser.parse_args()
    if args.no_fsync:
        os.fsync = lambda fd: None
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        work = Path(tmp)
        started = time.perf_counter()
        pixels = make_raster(work / "classes.tif", args.size, args.pixel)
        made = time.perf_counter() - started
        (work / "classes.toml").write_text(TABLE)
        out = work / "state"
        out.mkdir()
        summary = import_raster(
            work / "classes.tif", load_class_table(work / "classes.toml"),
            resolution_m=args.resolution, datum=DATUM, out_dir=out,
            encoding=Encoding.from_label(args.encoding),
        )
        raster_mb = (work / "classes.tif").stat().st_size / 1e6
        print(f"raster: {args.size:g} m x {args.size:g} m ({args.size**2 / 1e4:.1f} ha) at "
              f"{args.pixel:g} m, {pixels / 1e6:.1f} Mpixel, UTM 32N, {raster_mb:.1f} MB "
              f"(deflate), made in {made:.1f} s")
        cells = sum(s.known_cells for s in summary.layers) / len(summary.layers)
        fsync = "no fsync" if args.no_fsync else "fsync each tile"
        print(f"import: {args.resolution:g} m cells, {summary.encoding.label}, {fsync}, "
              f"{len(summary.layers)} layers, {summary.seconds:.1f} s "
              f"({cells * len(summary.layers) / summary.seconds / 1e6:.2f} M layer-cells/s)")
        for s in summary.layers:
            print(f"  {s.name:9s} {s.tiles:6d} tiles {s.known_cells / 1e6:6.1f} M known cells "
                  f"{s.bytes / 1e6:7.1f} MB ({s.bytes / s.tiles:.0f} B a tile)")
        total = sum(s.bytes for s in summary.layers)
        print(f"  total     {sum(s.tiles for s in summary.layers):6d} tiles "
              f"{total / 1e6:.1f} MB")
        print("wire form (prior send: run-length when shorter, docs/maps.md):")
        for s in summary.layers:
            files = [p.read_bytes() for p in (out / "tiles" / s.name / "prior").glob("*.tile")]
            started = time.perf_counter()
            forms = [wire_form(f) for f in files]
            took = time.perf_counter() - started
            wire = sum(len(f) for f in forms)
            runs = sum(f[:4] == RUN_MAGIC for f in forms)
            print(f"  {s.name:9s} {wire / len(forms):7.0f} B a tile on the wire "
                  f"(raw {s.bytes / s.tiles:.0f}), {wire / 1e6:6.2f} MB, "
                  f"{100 * wire / s.bytes:5.2f} % of the raw, {runs} of {len(forms)} "
                  f"run-length, encoded in {took:.2f} s ({1e6 * took / len(forms):.0f} us a tile)")


if __name__ == "__main__":
    main()
