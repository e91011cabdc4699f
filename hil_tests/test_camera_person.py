"""A pass past a standing person, seen by the simulated camera (label images through the IPM
with the Fig. 6 cut-off, detection lists through the Fig. 7 blobs) and mapped by the real
daemon: the human layer holds one compact blob at the person, nothing is stretched behind it.
It passes with the detections off too (the IPM maps the person's pixels into the same layer):
test_camera_detections.py runs the blob ISM alone. See docs/camera.md."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import can
from test_fig3_lidar import read_dump
from test_foundation import claimed

from conftest import Daemon, Recorder
from fieldgrid.protocol import bus as fgbus
from fieldgrid.sim.camera import CameraSimulator
from fieldgrid.sim.camera_world import CameraScene
from fieldgrid.sim.geometry import Straight
from fieldgrid.sim.tractor import Simulator

RESOLUTION_M = 0.1
PERSON = (1.5, 30.0)  # east, north: 1.5 m right of the track, passed at y = 30
CONFIG = f"""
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
name = "human"
[camera]
enabled = true
detections = true
# The blob's range model is the sensor's: the simulated camera's distance noise (CameraNoise:
# 0.05 m + 2 % of the range).
detection_sigma_range_m = 0.05
detection_sigma_range_per_m = 0.02
[[camera.classes]]
id = 1
layer = "ground"
[[camera.classes]]
id = 2
layer = "crop"
[[camera.classes]]
id = 4
layer = "human"
elevated = true
"""
OCCUPIED = 2
UNKNOWN = 0


def test_a_person_is_one_compact_blob_and_nothing_is_stretched_behind_it(
        recorder: Recorder, start_daemon: Callable[..., Daemon],
        open_peer_bus: Callable[[], can.BusABC], tmp_path: Path) -> None:
    dump = tmp_path / "grid.bin"
    d = start_daemon(CONFIG, extra_args=["--dump-grid", str(dump)])
    claimed(d)
    sensor = fgbus.open_bus({"interface": "udp_multicast", "channel": "239.74.163.3"})
    sim = Simulator(open_peer_bus(), time_scale=1.0, sync_switches=False)
    camera = CameraSimulator(sensor, scene=CameraScene.with_people(PERSON), seed=5)
    sim.claim_addresses()
    sim.stand(1.0)  # fieldgridd learns its sources first (8 frames)
    camera.start(sim.pose_at_time)
    try:
        sim.drive([Straight(36.0, 0)])  # 9 s at 4 m/s: from 30 m before the person to 6 m past
        sim.stand(0.5)
    finally:
        camera.stop()
        sensor.shutdown()
    assert d.stop() == 0
    assert camera.images_sent >= 20
    assert camera.lists_sent >= 40

    (i0, j0, side, res), layers = read_dump(dump)
    human = layers["human"].states
    cells: list[tuple[float, float]] = []
    for row in range(side):
        for col in range(side):
            if human[row * side + col] == OCCUPIED:
                cells.append(((i0 + col + 0.5) * res, (j0 + row + 0.5) * res))
    assert cells, "the person was never mapped"
    cx = sum(x for x, _ in cells) / len(cells)
    cy = sum(y for _, y in cells) / len(cells)
    error = math.hypot(cx - PERSON[0], cy - PERSON[1])
    spread = max(math.hypot(x - PERSON[0], y - PERSON[1]) for x, y in cells)
    print(f"\nperson: {len(cells)} occupied human cells, centroid {error:.2f} m from the "
          f"person, farthest cell {spread:.2f} m")
    assert error <= 0.5  # the bound (seen from 15 m, the mapped range, down to 2 m)
    assert spread <= 1.5  # one compact blob, not a streak along the rays

    # Behind the person as seen from 10 m before it: never occupied in the human layer (the
    # cut-off kept it unknown then; later views from the side saw it as ground), and the
    # ground in front of it was seen.
    def state(name: str, x: float, y: float) -> int:
        col = math.floor(x / res) - i0
        row = math.floor(y / res) - j0
        return layers[name].states[row * side + col]

    end = (0.0, PERSON[1] - 10.0 + 1.0)  # the camera (1 m ahead of the reference point)
    ux, uy = PERSON[0] - end[0], PERSON[1] - end[1]
    norm = math.hypot(ux, uy)
    for behind in (1.5, 3.0, 6.0):
        x, y = PERSON[0] + ux / norm * behind, PERSON[1] + uy / norm * behind
        assert state("human", x, y) != OCCUPIED, behind
    seen = [state("ground", PERSON[0] - ux / norm * a, PERSON[1] - uy / norm * a)
            for a in (3.0, 5.0, 8.0)]
    assert all(s != UNKNOWN for s in seen), seen
