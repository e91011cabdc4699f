"""Contradicting IPM (Eq. 8, Fig. 9) through the real daemon: the simulated camera drives from
the headland into a 0.5 m crop along a tramline pair; its label images (no detections) are
mapped under the ground and the crop plane, and the conflict layer marks the tracks:

- along the driven stretch the cells near the tracks are in conflict, none 0.8 m or more away,
  both tracks in every 0.8 m tile row of the tile summaries the gateway mirrors (and in the
  layer's PNG export and its FG_LayerStats);
- Eq. 8's discount: the tracks seen only from 12.5-15 m ahead (where sigma_d of the crop plane
  exceeds 2.5 L) show as weak conflict, p in (0.5, 0.6), not as marked; with alpha = 1 one view
  marks them (p 0.74).

See docs/camera.md ("In the daemon")."""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import can
from PIL import Image
from test_fig3_lidar import read_dump
from test_foundation import claimed
from test_summaries import gateway, mirror_of

from conftest import Daemon, Recorder
from fieldgrid.operator.layer_png import LAYER_COLOURS, LayerImage, layer_id, render_layer_png
from fieldgrid.operator.palette import rgba
from fieldgrid.protocol import bus as fgbus
from fieldgrid.protocol import j1939
from fieldgrid.protocol.messages import MessageCodec
from fieldgrid.protocol.mirror import compare_views, read_tile_dump
from fieldgrid.protocol.summaries import cell_state
from fieldgrid.sim.camera import CameraSimulator
from fieldgrid.sim.camera_world import CameraScene
from fieldgrid.sim.geometry import Straight
from fieldgrid.sim.tractor import Simulator

RESOLUTION_M = 0.1
CROP_Y0 = 20.0  # the crop starts 19 m ahead of the camera: its edge is seen from afar
CROP_HEIGHT_M = 0.5
DRIVE_M = 40.0  # y 0 .. 40
CAMERA_END_Y = DRIVE_M + 1.0  # the camera is 1 m ahead of the reference point
TRACKS = (-0.9, 0.9)  # track centre lines (the pair on x = 0, 1.8 m apart, 0.4 m wide)
CONFLICT_P = 0.6
OCCUPIED = 2
ECU = 0x80
codec = MessageCodec()  # the unit test's threshold: the conflict layer's "occupied"


def config(sigma_crop_m: float = 0.15, sigma_ground_m: float = 0.05) -> str:
    return f"""
[grid]
resolution_m = {RESOLUTION_M}
size_cells = 512
[[grid.layers]]
name = "processed"
[[grid.layers]]
name = "ground"
[[grid.layers]]
name = "crop"
[[grid.layers]]
name = "crop_ev"
kind = "evidence"
[[grid.layers]]
name = "conflict"
occupied_probability = {CONFLICT_P}
[camera]
enabled = true
contradicting = true
crop_height_m = {CROP_HEIGHT_M}
sigma_crop_m = {sigma_crop_m}
sigma_ground_m = {sigma_ground_m}
evidence_layer = "crop_ev"
conflict_layer = "conflict"
[[camera.classes]]
id = 1
layer = "ground"
surface = "ground"
[[camera.classes]]
id = 2
layer = "crop"
surface = "crop"
"""


def to_tracks(x: float, y: float) -> float:
    """Distance of (x, y) from the nearest track centre line (the tracks begin at CROP_Y0)."""
    return min(math.hypot(x - t, max(0.0, CROP_Y0 - y)) for t in TRACKS)


def settle(sim: Simulator, recorder: Recorder, timeout_s: float = 60.0) -> None:
    """Stand until the ECU has sent every changed tile: its FG_CycleHealth says no block is
    pending and no transport data left it for 1.5 s (the transfers share a 5 % bus budget)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        sim.stand(0.5)
        now = time.time()
        health = recorder.select(j1939.PGN_FG_CYCLE_HEALTH, ECU, since=now - 1.5)
        decoded = codec.decode(health[-1]) if health else None
        sending = [m for pgn in (j1939.PGN_TP_DT, j1939.PGN_ETP_DT)
                   for m in recorder.select(pgn, ECU, since=now - 1.5)]
        if decoded is not None and decoded[1]["BlocksPending"] == 0 and not sending:
            return
    raise AssertionError(f"the ECU still sends tiles after {timeout_s} s")


@dataclass
class Drive:
    cells: list[tuple[float, float, float]]  # x, y and conflict probability of written cells
    tiles: set[tuple[int, int]]  # the mirror's occupied conflict tiles (u, v)
    tile_m: float
    png: LayerImage
    png_path: Path
    occupied_stats: int  # the conflict layer's last FG_LayerStats OccupiedCells


def drive(start_daemon: Callable[..., Daemon], open_peer_bus: Callable[[], can.BusABC],
          recorder: Recorder, tmp_path: Path, config_text: str) -> Drive:
    grid_dump, tile_dump = tmp_path / "grid.bin", tmp_path / "tiles.bin"
    d = start_daemon(config_text,
                     extra_args=["--dump-grid", str(grid_dump), "--dump-tiles", str(tile_dump)])
    claimed(d)
    sensor = fgbus.open_bus({"interface": "udp_multicast", "channel": "239.74.163.3"})
    sim = Simulator(open_peer_bus(), time_scale=1.0, sync_switches=False)
    scene = CameraScene(crop_y0=CROP_Y0, crop_height_m=CROP_HEIGHT_M)
    camera = CameraSimulator(sensor, scene=scene, detection_rate_hz=0.0, seed=7)
    sim.claim_addresses()
    png = tmp_path / "conflict.png"
    with gateway(open_peer_bus) as node:
        sim.stand(1.0)  # fieldgridd learns its sources first
        camera.start(sim.pose_at_time)
        try:
            sim.drive([Straight(DRIVE_M, 0)])
        finally:  # no images from the standing machine: the far stretch is seen while driving
            camera.stop()
            sensor.shutdown()
        settle(sim, recorder)
        assert d.stop() == 0
        with node.lock:
            mirror = copy.deepcopy(mirror_of(node))
            gaps = node.counters.sequence_gaps
    sim.stop()
    print(f"\ncamera: {camera.images_sent} images sent, {camera.dropped_late} dropped late")
    assert camera.images_sent >= 25
    assert camera.lists_sent == 0  # label images only: the detections are another test's

    # The gateway mirrors the ECU's own tile view, conflict layer included.
    _, window, ecu_view = read_tile_dump(tile_dump)
    mirrored = mirror.view()
    diff = compare_views(ecu_view, mirrored, window=window)
    assert not diff, "\n".join(diff)
    assert gaps == 0
    assert mirror.layout is not None
    layer = layer_id(mirror, "conflict")
    tiles = {(8 * bx + u, 8 * by + v) for (bx, by), states in mirror.blocks(layer).items()
             for v in range(8) for u in range(8) if cell_state(states, u, v) == OCCUPIED}
    image = render_layer_png(mirror, "conflict", png)
    stats = [codec.decode(m) for m in recorder.select(j1939.PGN_FG_LAYER_STATS, ECU)]
    occupied = [int(s[1]["OccupiedCells"]) for s in stats
                if s is not None and int(s[1]["LayerIndex"]) == layer - 1]
    assert occupied, "no FG_LayerStats of the conflict layer"

    (i0, j0, side, res), layers = read_dump(grid_dump)
    conflict = layers["conflict"].log_odds
    cells = []
    for row in range(side):
        for col in range(side):
            lo = conflict[row * side + col]
            if lo != 0:  # written
                p = 1.0 / (1.0 + math.exp(-lo / 1024.0))
                cells.append(((i0 + col + 0.5) * res, (j0 + row + 0.5) * res, p))
    return Drive(cells, tiles, 8 * mirror.layout.local_resolution_m, image, png, occupied[-1])


def test_the_conflict_layer_marks_the_tramlines(
        recorder: Recorder, start_daemon: Callable[..., Daemon],
        open_peer_bus: Callable[[], can.BusABC], tmp_path: Path) -> None:
    r = drive(start_daemon, open_peer_bus, recorder, tmp_path, config())
    # The driven stretch, from 2 m into the crop to where the camera stopped, 3 m either side.
    stretch = [(x, y, p) for x, y, p in r.cells
               if CROP_Y0 + 2.0 <= y < CAMERA_END_Y and abs(x) <= 3.0]
    near = [p for x, y, p in stretch if to_tracks(x, y) <= 0.6]
    far = [p for x, y, p in stretch if to_tracks(x, y) >= 0.8]
    assert near, "the conflict layer was not written along the drive"
    near_c = sum(p > CONFLICT_P for p in near) / len(near)
    far_c = sum(p > CONFLICT_P for p in far)
    marked = [(x, y) for x, y, p in stretch if p > CONFLICT_P]
    assert marked, "no conflict along the tramlines"
    reach = max(to_tracks(x, y) for x, y in marked)
    # Eq. 8: the tracks seen only from 12.5-15 m ahead of where the camera stopped.
    distant = [p for x, y, p in r.cells
               if CAMERA_END_Y + 12.5 <= y < CAMERA_END_Y + 15.0 and to_tracks(x, y) <= 0.6]
    assert distant, "the conflict layer was not written 12.5-15 m ahead"
    distant_weak = sum(0.5 < p <= CONFLICT_P for p in distant) / len(distant)
    distant_marked = sum(p > CONFLICT_P for p in distant) / len(distant)
    print(f"conflict (p > {CONFLICT_P}) along the drive: {100 * near_c:.1f} % of {len(near)} "
          f"cells within 0.6 m of a track, {far_c} of {len(far)} cells 0.8 m or more away; "
          f"farthest marked cell {reach:.2f} m from a track centre line")
    print(f"tracks seen only from 12.5-15 m: {100 * distant_marked:.1f} % of {len(distant)} "
          f"cells marked, {100 * distant_weak:.1f} % weak conflict (0.5 < p <= {CONFLICT_P})")
    assert 0.12 <= near_c <= 0.40
    assert far_c == 0
    assert len(far) > 5000  # the crop between and beside the tracks was seen
    assert distant_weak >= 0.10  # the contradiction is seen at range ...
    assert distant_marked <= 0.02  # ... and discounted by its depth uncertainty (Eq. 8)

    # The tile summaries the gateway mirrors: every 0.8 m tile row of the stretch shows both
    # tracks (tile columns -2, -1 west, 0, 1 east: x -1.6 .. 1.6), nothing beside them.
    rows = range(math.ceil((CROP_Y0 + 2.0) / r.tile_m), math.floor(CAMERA_END_Y / r.tile_m))
    west = sum((-2, v) in r.tiles or (-1, v) in r.tiles for v in rows)
    east = sum((0, v) in r.tiles or (1, v) in r.tiles for v in rows)
    beside = sorted((u, v) for u, v in r.tiles if v in rows and not -2 <= u <= 1)
    distant_tiles = sorted((u, v) for u, v in r.tiles
                           if CAMERA_END_Y + 12.5 <= v * r.tile_m < CAMERA_END_Y + 15.0)
    print(f"tiles: the west track in {west}, the east in {east} of {len(rows)} tile rows, "
          f"{len(beside)} tiles beside them, {len(distant_tiles)} in the distant stretch; "
          f"export {r.png_path.name}: {r.png.width} x {r.png.height} px, {r.png.counts[2]} "
          f"occupied tiles; FG_LayerStats: {r.occupied_stats} occupied cells")
    assert west == east == len(rows)
    assert not beside, beside
    assert not distant_tiles, distant_tiles
    # The export draws exactly the mirrored tiles (occupied: red), the operator's view.
    assert r.png.counts[2] == len(r.tiles)
    with Image.open(r.png_path) as png:
        i0, j0, side = r.png.window
        def pixel(u: int, v: int) -> tuple[int, ...]:
            return tuple(png.getpixel((4 * (u - i0) + 2, 4 * (side - 1 - (v - j0)) + 2)))
        v = rows[len(rows) // 2]
        red = rgba(LAYER_COLOURS[OCCUPIED])
        assert red in (pixel(-2, v), pixel(-1, v))  # the west track
        assert red in (pixel(0, v), pixel(1, v))  # the east track
        assert red not in (pixel(-4, v), pixel(3, v))  # the crop beside
    assert r.occupied_stats >= len(marked)
