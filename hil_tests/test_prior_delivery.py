"""Prior tiles delivered over the bus against the real daemon: a class raster in UTM imported
with `fieldgrid prior import`, sent with `fieldgrid prior send` to fieldgridd on the private
bus, the send killed half-way and run again (only the missing tiles go), `fieldgrid prior list`
showing them, and the files in the ECU's state directory equal to the imported ones byte for
byte. Prints the delivery rate measured on the virtual bus (docs/maps.md, Delivery over the
bus)."""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from test_foundation import claimed

from conftest import Daemon

rasterio = pytest.importorskip("rasterio")
pyproj = pytest.importorskip("pyproj")

DATUM = (48.1, 10.8, 500.0)
RESOLUTION = 0.25  # 16 m tiles
CONFIG = f"""
[pose]
origin_latitude_deg = {DATUM[0]}
origin_longitude_deg = {DATUM[1]}
origin_height_m = {DATUM[2]}
[[grid.layers]]
name = "processed"
[[grid.layers]]
name = "crop"
[[global_map.layers]]
layer = "crop"
write = false
resolution_m = {RESOLUTION}
"""


def make_raster(path: Path) -> None:
    """A class raster in UTM 32N around the datum, 0.5 m pixels: crop strips (1) every 10 m
    between bare soil (2), 150 m x 60 m."""
    to_utm = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:32632", always_xy=True)
    e0, n0 = to_utm.transform(DATUM[1], DATUM[0])
    pixel = 0.5
    width, height = 300, 120
    left, top = e0 - 70.0, n0 + 30.0
    cols = np.arange(width) + 0.5
    strips = ((cols * pixel // 5.0) % 2 == 0).astype(np.uint8)
    data = np.tile(np.where(strips == 1, 1, 2).astype(np.uint8), (height, 1))
    transform = rasterio.Affine(pixel, 0.0, left, 0.0, -pixel, top)
    with rasterio.open(path, "w", driver="GTiff", width=width, height=height, count=1,
                       dtype="uint8", crs="EPSG:32632", transform=transform, nodata=0) as dst:
        dst.write(data, 1)


def fieldgrid(request: pytest.FixtureRequest, *args: str) -> list[str]:
    channel = request.config.getoption("--can")
    interface, _, rest = channel.partition(":")
    return [sys.executable, "-m", "fieldgrid", *args, "-i", interface, "-c", rest.split(",")[0]]


def test_prior_tiles_are_delivered_resumably_and_listed(
        request: pytest.FixtureRequest, start_daemon: Callable[..., Daemon],
        tmp_path: Path) -> None:
    raster = tmp_path / "field.tif"
    make_raster(raster)
    (tmp_path / "classes.toml").write_text("[layers.crop]\nclasses = [1]\n")
    out = tmp_path / "import"
    out.mkdir()
    subprocess.run([sys.executable, "-m", "fieldgrid", "prior", "import", str(raster),
                    "--layers", str(tmp_path / "classes.toml"), "--resolution", str(RESOLUTION),
                    "--datum", ",".join(map(str, DATUM)), "--out", str(out)],
                   check=True, capture_output=True, text=True, timeout=120)
    imported = {p.name: p.read_bytes() for p in (out / "tiles/crop/prior").glob("*.tile")}
    assert len(imported) >= 20

    state = tmp_path / "state"
    d = start_daemon(CONFIG, state_dir=state)
    claimed(d)
    prior_dir = state / "tiles" / "crop" / "prior"

    # The first send is killed once about half of the tiles are on the ECU's disk.
    first = subprocess.Popen(fieldgrid(request, "prior", "send", str(out), "--timeout", "5"),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline and first.poll() is None:
        if prior_dir.is_dir() and len(list(prior_dir.glob("*.tile"))) >= len(imported) // 2:
            break
        time.sleep(0.02)
    assert first.poll() is None, first.communicate()
    first.send_signal(signal.SIGKILL)
    first.wait(timeout=10)
    held = len(list(prior_dir.glob("*.tile")))
    assert len(imported) // 2 <= held < len(imported)

    second = subprocess.run(fieldgrid(request, "prior", "send", str(out), "--timeout", "5"),
                            capture_output=True, text=True, timeout=120, check=False)
    assert second.returncode == 0, second.stderr
    m = re.search(r"layer crop \(ECU layer 0\): (\d+) tiles, (\d+) held by the ECU, (\d+) to "
                  r"send", second.stdout)
    assert m is not None, second.stdout
    total, skipped, sent = map(int, m.groups())
    assert total == len(imported)
    assert skipped >= held  # what was on disk (a tile written as the send died counts too)
    assert sent == total - skipped
    rate = re.search(r"in ([\d.]+) s \(([\d.]+) kB/s, ([\d.]+) tiles/s\)", second.stdout)
    assert rate is not None, second.stdout
    wire = re.search(r"on the wire (\d+) bytes, ([\d.]+) % of the raw \((\d+) tiles run-length, "
                     r"(\d+) raw\), ([\d.]+) kB/s; (\d+) frames, ([\d.]+) % of 250 kbit/s",
                     second.stdout)
    assert wire is not None, second.stdout
    assert int(wire[3]) == sent  # strips: every tile has long runs
    assert int(wire[4]) == 0
    share = float(wire[7])
    print(f"\nprior delivery on the virtual bus: {sent} tiles of 4164 B in {rate[1]} s "
          f"({rate[3]} tiles/s): {wire[1]} bytes on the wire ({wire[2]} % of the raw), "
          f"{wire[6]} frames, {share} % of 250 kbit/s")
    # The ECU holds the sender to global_map.delivery_bus_percent (10 %): what it counts (the
    # sender's frames) plus our CTS / EoMA / acks (about one frame in 8 here) and the bucket's
    # first second spread over the run.
    assert share <= 10.0 * 1.15 + 100.0 * 25_000 / 250_000 / float(rate[1]), second.stdout

    listed = subprocess.run(fieldgrid(request, "prior", "list", "--dir", str(out), "--timeout",
                                      "5"),
                            capture_output=True, text=True, timeout=60, check=False)
    assert listed.returncode == 0, listed.stderr
    assert re.search(rf"layer 0 crop \(CRC 0x[0-9A-F]{{8}}\): {len(imported)} prior tiles",
                     listed.stdout), listed.stdout

    on_ecu = {p.name: p.read_bytes() for p in prior_dir.glob("*.tile")}
    assert on_ecu == imported
    assert not list(prior_dir.glob("*.tmp"))
    assert d.stop() == 0
    m = d.wait_for_line(r"prior tiles over the bus: received (\d+) \(run-length (\d+)\), "
                        r"stored \d+, refused 0; held for the bus share (\d+) times")
    assert m[1] == m[2]
    assert int(m[3]) > 0, m[0]
