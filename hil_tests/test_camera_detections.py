"""Bounding boxes (Fig. 7) through the real daemon, detection lists only: the simulated camera
sends no label image (``--camera-only detections``), so nothing but the blob ISM can map the
people (test_camera_person.py passes with detections off: its IPM sees the person too).

- standing, two people 5 m and 14 m from the camera: each is one blob at its place whose
  spread is the blob ISM's range-dependent covariance (sigma_r = a + b r), the nearer tighter;
- a pass past a person from 30 m before it: the blobs of every list from 15 m down to the
  person's side make one blob at it.

See docs/camera.md ("In the daemon")."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import can
from test_fig3_lidar import read_dump
from test_foundation import claimed

from conftest import Daemon
from fieldgrid.protocol import bus as fgbus
from fieldgrid.sim.camera import CameraSimulator
from fieldgrid.sim.camera_world import CameraScene
from fieldgrid.sim.geometry import Straight
from fieldgrid.sim.tractor import Simulator

# The blob's range model is the simulated detector's distance noise (CameraNoise: 0.05 m + 2 %).
# probability 0.55: a list's blob peaks at log-odds 0.18, so the dozen lists of the standing
# test stay below the clamp (3.48) and the blob keeps the ISM's shape.
CONFIG = """
[grid]
resolution_m = 0.1
size_cells = 512
[[grid.layers]]
name = "processed"
[[grid.layers]]
name = "human"
[camera]
enabled = true
detections = true
detection_sigma_range_m = 0.05
detection_sigma_range_per_m = 0.02
[[camera.classes]]
id = 4
layer = "human"
probability = 0.55
elevated = true
"""
OCCUPIED = 2
CAMERA_Y = 1.0  # the camera 1 m ahead of the reference point, which starts at (0, 0)


def run(start_daemon: Callable[..., Daemon], open_peer_bus: Callable[[], can.BusABC],
        tmp_path: Path, people: tuple[tuple[float, float], ...], drive_m: float,
        stand_s: float) -> tuple[tuple[int, int, int, float], tuple[int, ...], bytes]:
    """Detections only of ``people``: stand ``stand_s`` then drive ``drive_m`` north.
    Returns the human layer of the grid dump: (i0, j0, side, res), log-odds, states."""
    dump = tmp_path / "grid.bin"
    d = start_daemon(CONFIG, extra_args=["--dump-grid", str(dump)])
    claimed(d)
    sensor = fgbus.open_bus({"interface": "udp_multicast", "channel": "239.74.163.3"})
    sim = Simulator(open_peer_bus(), time_scale=1.0, sync_switches=False)
    camera = CameraSimulator(sensor, scene=CameraScene.with_people(*people), seed=11,
                             image_rate_hz=0.0)
    sim.claim_addresses()
    sim.stand(1.0)  # fieldgridd learns its sources first
    camera.start(sim.pose_at_time)
    try:
        if stand_s:
            sim.stand(stand_s)
        if drive_m:
            sim.drive([Straight(drive_m, 0)])
    finally:
        camera.stop()
        sensor.shutdown()
    sim.stand(0.3)
    assert d.stop() == 0
    sim.stop()
    assert camera.images_sent == 0
    print(f"\ncamera: {camera.lists_sent} detection lists, {camera.dropped_late} dropped late")
    assert camera.lists_sent >= 8
    (i0, j0, side, res), layers = read_dump(dump)
    return (i0, j0, side, res), layers["human"].log_odds, layers["human"].states


def cells_near(window: tuple[int, int, int, float], log_odds: tuple[int, ...], states: bytes,
               at: tuple[float, float], radius: float) -> list[tuple[float, float, int, bool]]:
    """(x, y, log-odds, occupied) of the cells with log-odds > 0 within ``radius`` of ``at``."""
    i0, j0, side, res = window
    out = []
    for row in range(side):
        for col in range(side):
            lo = log_odds[row * side + col]
            x, y = (i0 + col + 0.5) * res, (j0 + row + 0.5) * res
            if lo > 0 and math.hypot(x - at[0], y - at[1]) <= radius:
                out.append((x, y, lo, states[row * side + col] == OCCUPIED))
    return out


def test_standing_detections_are_blobs_tighter_when_nearer(
        start_daemon: Callable[..., Daemon], open_peer_bus: Callable[[], can.BusABC],
        tmp_path: Path) -> None:
    near, far = (-0.5, 6.0), (1.5, 15.0)  # 5.0 and 14.1 m from the camera's nadir
    window, log_odds, states = run(start_daemon, open_peer_bus, tmp_path, (near, far),
                                   drive_m=0.0, stand_s=1.2)
    spread = {}
    for person in (near, far):
        cells = cells_near(window, log_odds, states, person, 3.0)
        assert any(occ for *_, occ in cells), f"the person at {person} was never mapped"
        w = sum(lo for _, _, lo, _ in cells)
        cx = sum(x * lo for x, _, lo, _ in cells) / w
        cy = sum(y * lo for _, y, lo, _ in cells) / w
        r = math.hypot(person[0], person[1] - CAMERA_Y)
        ux, uy = person[0] / r, (person[1] - CAMERA_Y) / r  # along the range
        along = math.sqrt(sum(lo * ((x - cx) * ux + (y - cy) * uy) ** 2
                              for x, y, lo, _ in cells) / w)
        across = math.sqrt(sum(lo * ((x - cx) * uy - (y - cy) * ux) ** 2
                               for x, y, lo, _ in cells) / w)
        error = math.hypot(cx - person[0], cy - person[1])
        # The ISM's range sigma with the 0.5 m cylinder's disc, the weighted spread of its
        # truncated splat (0.94 sigma, daemon_test.cc) and the cells' own: the blob of one list.
        sigma_r = 0.05 + 0.02 * r
        model = math.sqrt(0.94**2 * (sigma_r**2 + 0.5**2 / 16) + 0.1**2 / 12)
        print(f"person {r:.1f} m from the camera: centroid {error:.3f} m off, spread along "
              f"the range {along:.3f} m (one list's blob {model:.3f}, sigma_r {sigma_r:.3f}), "
              f"across {across:.3f} m, {sum(o for *_, o in cells)} cells occupied")
        assert error <= 0.25
        # The lists' distance noise (sigma_r itself, seeded) widens the fused blob: by sqrt(2)
        # where it is as wide as the blob (at 14 m; seen: 1.34 x at 5 m, 1.28 x at 14 m).
        assert model * 0.9 <= along <= model * 1.6
        spread[person] = (along, across)
    assert spread[near][0] < 0.7 * spread[far][0]  # nearer: tighter along the range
    assert spread[near][1] < spread[far][1]  # and across


def test_a_pass_maps_the_detected_person_as_one_blob(
        start_daemon: Callable[..., Daemon], open_peer_bus: Callable[[], can.BusABC],
        tmp_path: Path) -> None:
    person = (1.5, 30.0)  # as test_camera_person.py: 1.5 m right of the track, passed at y = 30
    window, _, states = run(start_daemon, open_peer_bus, tmp_path, (person,),
                            drive_m=36.0, stand_s=0.0)
    i0, j0, side, res = window
    occupied = [((i0 + k % side + 0.5) * res, (j0 + k // side + 0.5) * res)
                for k, s in enumerate(states) if s == OCCUPIED]
    assert occupied, "the person was never mapped"
    cx = sum(x for x, _ in occupied) / len(occupied)
    cy = sum(y for _, y in occupied) / len(occupied)
    error = math.hypot(cx - person[0], cy - person[1])
    reach = max(math.hypot(x - person[0], y - person[1]) for x, y in occupied)
    print(f"pass: {len(occupied)} occupied human cells, centroid {error:.2f} m from the person "
          f"({cy - person[1]:+.2f} m north), farthest cell {reach:.2f} m")
    # Seen: 0.01 m (standing: 0.03-0.06 m). 0.41 m behind the person while the pose left the
    # simulator's instant start unplaced (docs/pose.md, "Known limits").
    assert error <= 0.25
    assert reach <= 1.5  # one blob: the 3-sigma ellipse of the far lists at most
