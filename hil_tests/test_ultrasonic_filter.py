"""The SIR inverse particle filter against the one-reading cone model, on the real daemon: the
same drives past fence posts and a row of round bales at 1-4 m (``CameraScene.headland_edge``),
seen by the simulator's four cones (the same noise seeds), mapped with
``ultrasonic.model = "filter"`` and with ``"cone"``. The filter converges where the cone model
does not and leaves less false occupied area; its peak position error is on par with the cone
model's. Both clear the cones short of the echoes. See docs/ultrasonic.md ("Filter against
cone"). The same drive with the four sensors as CANopen distance sensors (canopen LocalNodes,
the ECU their NMT master: docs/canopen.md, "CANopen sensors") maps the same scene."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import can
from test_fig3_lidar import read_dump
from test_foundation import claimed

from conftest import Daemon
from fieldgrid.protocol import bus as fgbus
from fieldgrid.sim.camera_world import CameraScene, Cylinder
from fieldgrid.sim.canopen_sensors import DISTANCE_NODE_ID, CanopenDistanceSensor
from fieldgrid.sim.geometry import Straight
from fieldgrid.sim.tractor import Simulator
from fieldgrid.sim.ultrasonic import DEFAULT_MOUNTS, UltrasonicSimulator

RESOLUTION_M = 0.1
DRIVE_M = 32.0
SPEED_MPS = 2.0
SCENE = CameraScene.headland_edge()
SENSORS = "".join(
    f"[[ultrasonic.sensors]]\nmount_x_m = {m.x}\nmount_y_m = {m.y}\n"
    f"mount_yaw_deg = {math.degrees(m.yaw)}\nhalf_angle_deg = {math.degrees(m.half_angle)}\n"
    f"max_range_m = {m.max_range_m}\nsigma_range_m = {m.sigma_range_m}\n"
    f"sigma_range_relative = {m.sigma_range_relative}\n"
    for m in DEFAULT_MOUNTS)


def canopen_sensors() -> str:
    """[[canopen.sensors]]: one distance sensor per mount, its cone the mount's."""
    return "[canopen]\nenabled = true\n" + "".join(
        f"[[canopen.sensors]]\nnode_id = {DISTANCE_NODE_ID + k}\nkind = \"distance\"\n"
        f"ultrasonic_sensor = {k}\n" for k in range(len(DEFAULT_MOUNTS)))


def config(model: str, canopen: bool = False, resolution_m: float = RESOLUTION_M) -> str:
    return (canopen_sensors() if canopen else "") + f"""
[grid]
resolution_m = {resolution_m}
size_cells = {512 if resolution_m >= RESOLUTION_M else 1024}
[[grid.layers]]
name = "processed"
[[grid.layers]]
name = "obstacle"
[ultrasonic]
enabled = true
layer = "obstacle"
model = "{model}"
{SENSORS}"""


CLAIMS_OCCUPIED = round(math.log(0.55 / 0.45) * 1024)  # log-odds of p = 0.55, the grid's scale
OCCUPIED = 2
FREE = 1


def surface_distance(x: float, y: float) -> tuple[float, Cylinder]:
    """Signed distance to the nearest cylinder's surface (negative inside) and that cylinder."""
    best = min(SCENE.cylinders, key=lambda c: math.hypot(x - c.x, y - c.y) - c.radius)
    return math.hypot(x - best.x, y - best.y) - best.radius, best


@dataclass
class Figures:
    peak_error_m: float  # mean over the objects: their highest cell's distance to the surface
    worst_peak_error_m: float
    false_area_m2: float  # p >= 0.55 farther than 0.25 m outside every surface
    converged_per_m: float  # occupied cells within 0.15 m of a surface, per metre driven
    free_share: float  # free cells between the right cone and the bales' faces


_DRIVES: dict[tuple[str, int, bool, float], Figures] = {}
"""Drives already made in this session: a later test reuses them (17 s each)."""


def drive(model: str, seed: int, start_daemon: Callable[..., Daemon],
          open_peer_bus: Callable[[], can.BusABC], tmp_path: Path,
          canopen: bool = False, resolution_m: float = RESOLUTION_M) -> Figures:
    """One drive (or its figures, if made before in this session); ``canopen``: the readings
    sent by CANopen distance sensors, one a mount."""
    key = (model, seed, canopen, resolution_m)
    if key not in _DRIVES:
        _DRIVES[key] = _drive(model, seed, start_daemon, open_peer_bus, tmp_path, canopen,
                              resolution_m)
    return _DRIVES[key]


def _drive(model: str, seed: int, start_daemon: Callable[..., Daemon],
           open_peer_bus: Callable[[], can.BusABC], tmp_path: Path, canopen: bool,
           resolution_m: float) -> Figures:
    dump = tmp_path / f"grid-{model}-{seed}-{resolution_m}-{canopen}.bin"
    d = start_daemon(config(model, canopen, resolution_m),
                     extra_args=["--dump-grid", str(dump)])
    claimed(d)
    channel = {"interface": "udp_multicast", "channel": "239.74.163.3"}
    sensor = fgbus.open_bus(channel)
    sim = Simulator(open_peer_bus(), time_scale=1.0, speed_mps=SPEED_MPS, sync_switches=False)
    cones = UltrasonicSimulator(None if canopen else sensor, scene=SCENE, seed=seed)
    # One bus a sensor, as each has its own controller; closing a sensor shuts its bus.
    nodes = [CanopenDistanceSensor(fgbus.open_bus(channel), DISTANCE_NODE_ID + k,
                                   period_ms=round(cones.stream.period_s * 1000))
             for k in range(len(DEFAULT_MOUNTS) if canopen else 0)]
    if canopen:
        cones.sink = lambda r: nodes[r.sensor].set_distance(r.range_m)
    for node in nodes:
        node.start()  # boot-up: the ECU starts it, its TPDO1 carries the latest reading
    sim.claim_addresses()
    sim.stand(1.0)  # fieldgridd learns its sources first
    cones.start(sim.pose_at_time)
    try:
        sim.drive([Straight(DRIVE_M, 0)])
        sim.stand(0.5)
        cones.stop()
        # The ECU stops while its sensors still beat: closing them first would leave it a
        # heartbeat timeout (1.5 s) to stop in, and a loaded machine can take longer.
        rc = d.stop()
    finally:
        cones.stop()
        for node in nodes:
            node.close()
        sensor.shutdown()
    assert rc == 0
    if canopen:
        m = d.wait_for_line(r"canopen sensors: NMT starts \d+, boot-ups (\d+), heartbeats \d+, "
                            r"losses 0, PDOs (\d+) used (\d+), malformed 0, implausible 0")
        assert int(m[1]) == len(nodes)
        assert int(m[2]) == int(m[3]) >= 4 * 150, m[0]  # 4 sensors at 10 Hz for > 16 s
    assert cones.echoes_sent >= 100, cones.echoes_sent  # 124 seen

    (i0, j0, side, res), layers = read_dump(dump)
    obstacle = layers["obstacle"]
    peak: dict[Cylinder, tuple[int, float]] = {}
    false_cells = converged = strip = strip_free = 0
    for row in range(math.floor(4.0 / res) - j0, math.floor(30.0 / res) - j0):
        for col in range(math.floor(-6.0 / res) - i0, math.floor(6.0 / res) - i0):
            k = row * side + col
            x, y = (i0 + col + 0.5) * res, (j0 + row + 0.5) * res
            dist, cyl = surface_distance(x, y)
            value = obstacle.log_odds[k]
            if dist <= 1.0 and value > peak.get(cyl, (0, 0.0))[0]:
                peak[cyl] = (value, abs(dist))
            if value >= CLAIMS_OCCUPIED and dist > 0.25:
                false_cells += 1
            if obstacle.states[k] == OCCUPIED and dist <= 0.15:
                converged += 1
            if 2.0 <= x <= 2.8 and 10.0 <= y <= 24.0:  # the faces are at x = 3.0
                strip += 1
                strip_free += obstacle.states[k] == FREE
    errors = [peak[c][1] if c in peak else 1.0 for c in SCENE.cylinders]
    return Figures(sum(errors) / len(errors), max(errors), false_cells * res * res,
                   converged / DRIVE_M, strip_free / strip)


def mean(runs: list[Figures]) -> Figures:
    n = len(runs)
    return Figures(sum(f.peak_error_m for f in runs) / n, max(f.worst_peak_error_m for f in runs),
                   sum(f.false_area_m2 for f in runs) / n, sum(f.converged_per_m for f in runs) / n,
                   min(f.free_share for f in runs))


SEEDS = (11, 12)


def test_the_filter_converges_with_less_false_area_than_the_cone_model(
        start_daemon: Callable[..., Daemon], open_peer_bus: Callable[[], can.BusABC],
        tmp_path: Path) -> None:
    cone = mean([drive("cone", s, start_daemon, open_peer_bus, tmp_path) for s in SEEDS])
    filt = mean([drive("filter", s, start_daemon, open_peer_bus, tmp_path) for s in SEEDS])
    print(f"\n{len(SCENE.cylinders)} objects, {DRIVE_M:.0f} m at {SPEED_MPS} m/s, means of "
          f"{len(SEEDS)} drives")
    for name, f in (("cone", cone), ("filter", filt)):
        print(f"{name:6}: peak error {f.peak_error_m:.3f} m (worst {f.worst_peak_error_m:.2f}), "
              f"false occupied {f.false_area_m2:.2f} m2, converged {f.converged_per_m:.2f} "
              f"cells/m, {100 * f.free_share:.0f} % of the strip before the bales free")
    print(f"filter / cone: peak error {filt.peak_error_m / cone.peak_error_m:.2f}, false "
          f"occupied {filt.false_area_m2 / cone.false_area_m2:.2f}")
    # The cone model's arcs never reach the occupied state on this drive; the filter's do.
    assert cone.converged_per_m <= 0.1
    assert filt.converged_per_m >= 0.5
    assert filt.false_area_m2 <= 0.95 * cone.false_area_m2
    # The free-space update: the cones cleared what they looked across, up to the bales.
    assert cone.free_share >= 0.9
    assert filt.free_share >= 0.9
    # Peaks: on par (filter - cone measured -0.022 to +0.026 m over seven runs; the cell
    # quantisation alone is ~0.05 m), within half a cell. docs/ultrasonic.md.
    assert filt.peak_error_m <= cone.peak_error_m + 0.04


def test_canopen_distance_sensors_map_the_scene_as_the_reading_frames_do(
        start_daemon: Callable[..., Daemon], open_peer_bus: Callable[[], can.BusABC],
        tmp_path: Path) -> None:
    frames = drive("filter", SEEDS[0], start_daemon, open_peer_bus, tmp_path)
    canopen = drive("filter", SEEDS[0], start_daemon, open_peer_bus, tmp_path, canopen=True)
    print(f"\nframes : {frames}\ncanopen: {canopen}")
    # Same physics, but each sensor's TPDO carries its latest reading at its own 100 ms timer:
    # a reading is up to a period (0.2 m at 2 m/s) older than its frame's stamp, as on a real
    # event-timer sensor. The map converges, frees the cones and stays near the objects
    # (peak errors measured 0.07-0.12 m against 0.06-0.08 m with frames).
    assert canopen.converged_per_m >= 0.5
    assert canopen.peak_error_m <= 0.2
    assert canopen.false_area_m2 <= 1.5 * frames.false_area_m2 + 0.2
    assert canopen.free_share >= 0.9

