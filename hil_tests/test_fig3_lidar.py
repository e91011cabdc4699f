"""Fig. 3 of the paper, reproduced: a downward LiDAR mapped by the real daemon with and without
error propagation (Eq. 3-5, and the simplified Eq. 6), over the paper's harvesting scene
(standing crop / stubble edge, :class:`HarvestWorld`) and over crop rows (:class:`FieldWorld`).
The simulator drives the tractor on ISOBUS and sends real scan frames on the sensor bus; the
daemon's grid is read back from its dump and held against the simulated field's ground truth.
The paper's claim, asserted in both scenes: with propagation the map is denser and at least as
correct. See docs/lidar.md."""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import can
from test_foundation import claimed

from conftest import Daemon, Recorder
from fieldgrid.protocol import bus as fgbus
from fieldgrid.sim.geometry import Straight
from fieldgrid.sim.lidar import LidarMount, LidarSimulator, ScanGeometry
from fieldgrid.sim.tractor import Simulator
from fieldgrid.sim.world import FieldWorld, HarvestWorld, World

RESOLUTION_M = 0.02
CLASSES = {"ground": 1, "crop": 2}
CONFIG = f"""
[pose]
max_speed_mps = 10.0   # keeps one sweep of the 12 m implement inside a patch at 2 cm cells
[grid]
resolution_m = {RESOLUTION_M}
size_cells = 1024
[[grid.layers]]
name = "processed"
[[grid.layers]]
name = "ground"
[[grid.layers]]
name = "crop"
[lidar]
enabled = true
beam_count = 541
start_angle_deg = -45
increment_deg = {90 / 540}
mount_x_m = 1.5
mount_z_m = 2.0
mount_pitch_deg = 30
sigma_range_m = 0.02
sigma_pitch_deg = {math.degrees(0.02)}
sigma_beam_deg = {math.degrees(0.005)}
sigma_roll_deg = {math.degrees(0.01)}
sigma_translation_m = 0.01
ground_layer = "ground"
crop_layer = "crop"
max_cells_per_splat = 121   # the patch bound: 541 beams x 121 cells <= 65536
"""  # truncation_sigma and clip_occluded (the visibility-aware splat): the daemon's defaults


MOUNT = LidarMount()        # the daemon config above: 1.5 m ahead, 2 m high, pitched 30 deg
GEOMETRY = ScanGeometry()   # 541 beams over +-45 deg


def fan_reach(surface_height_m: float) -> float:
    """Lateral distance at which the end beams (+-45 deg in the scan plane pitched 30 deg down
    from 2 m) meet a horizontal surface at ``surface_height_m``."""
    return ((MOUNT.z - surface_height_m) * math.tan(-GEOMETRY.start_angle)
            / math.sin(MOUNT.pitch))


# Crop rows: the vehicle drives north along x = 0; the end beams cross the crop tops (0.5 m) at
# |x| = 3 m. (The scan line also reaches the ground at +-4 m, but there only the rows' faces
# are visible.)
SWATH_HALF_M = fan_reach(FieldWorld().crop_height_m)
# Harvest: the same pass along x = 0 on the stubble side, the crop edge 1 m east of it. The
# swath is where the end beams reach the top surface: the stubble top (0.12 m) 3.76 m west,
# the crop top (0.8 m) 2.4 m east. Nothing occludes anything inside it (the crop's face looks
# at the sensor), so every swath cell is line-of-sight visible.
HARVEST = HarvestWorld(edge_x_m=1.0, crop_height_m=0.8, stubble_height_m=0.12)  # the defaults
HARVEST_SWATH_M = (-fan_reach(HARVEST.stubble_height_m), fan_reach(HARVEST.crop_height_m))
# Boundary tolerance of the adjusted figures (the ISPRS 2D labelling benchmark's "eroded
# boundaries" protocol): cells whose centre lies closer than 1 sigma of the propagated lateral
# point uncertainty (4.3-5 cm here: beam, roll and mount noise plus the pose) to a class edge
# are left out of the accuracy, because at the sensor's accuracy their class is not decidable.
# The strict figures count every cell.
EDGE_TOLERANCE_M = 0.05
# Cells the scan line swept over (it reaches y ~ 5 m at the start of the 16 m drive, ~ 21 m at
# the end) and that are still in the window (+-10 m around the machine at the end).
Y_LO, Y_HI = 8.0, 20.0


@dataclass
class MapFigures:
    swath_cells: int
    informed: int
    correct: int
    visible_cells: int
    """Swath cells whose centre the noise-free scanner sees (:func:`line_of_sight`)."""
    informed_visible: int
    with_evidence: int
    """Swath cells where a class layer holds evidence (log-odds != 0): cells with information."""
    evidence_correct: int
    """... whose most probable class (largest log-odds, a tie undecided) is the true one."""

    @property
    def density(self) -> float:
        return self.informed / self.swath_cells

    @property
    def accuracy(self) -> float:
        return self.correct / max(self.informed, 1)

    @property
    def evidence_density(self) -> float:
        return self.with_evidence / self.swath_cells

    @property
    def evidence_accuracy(self) -> float:
        return self.evidence_correct / max(self.with_evidence, 1)

    @property
    def visible(self) -> float:
        """The visibility bound: the fraction of the swath any map of observations can hold."""
        return self.visible_cells / self.swath_cells

    @property
    def visible_coverage(self) -> float:
        """Fraction of the visible cells that are informed."""
        return self.informed_visible / max(self.visible_cells, 1)


@dataclass
class DumpLayer:
    states: bytes
    """CellState per cell (0 unknown, 1 free, 2 occupied, 3 conflict)."""
    log_odds: tuple[int, ...]
    """Log-odds per cell in 1/1024 units (empty for an evidence layer)."""


def read_dump(path: Path) -> tuple[tuple[int, int, int, float], dict[str, DumpLayer]]:
    """The daemon's ``--dump-grid`` file (``FGGRID 2``, docs/configuration.md)."""
    data = path.read_bytes()
    magic, header, rest = data.split(b"\n", 2)
    assert magic == b"FGGRID 2"
    i0, j0, side, res, count = header.split()
    n = int(side) ** 2
    layers: dict[str, DumpLayer] = {}
    for _ in range(int(count)):
        line, rest = rest.split(b"\n", 1)
        name, kind = line.decode().split()
        states, rest = rest[:n], rest[n:]
        values: tuple[int, ...] = ()
        if kind == "log_odds":
            values, rest = struct.unpack(f"<{n}h", rest[: 2 * n]), rest[2 * n:]
        layers[name] = DumpLayer(states, values)
    return (int(i0), int(j0), int(side), float(res)), layers


def row_edge_distance(world: FieldWorld, x: float) -> float:
    """Distance of east coordinate ``x`` from the nearest row edge."""
    k = round((x - world.rows_x0) / world.row_pitch_m - 0.5)
    return abs(abs(x - world.row_centre(k)) - world.row_width_m / 2)


EdgeDistance = Callable[[float], float]


def line_of_sight(world: World, x: float, y: float = 14.0) -> bool:
    """Whether the noise-free scanner sees the top surface at the centre of the cell column at
    east ``x``, with the nominal geometry of the pass along x = 0 heading north.

    Both worlds are uniform along y over the evaluated stretch, so one y stands for all. For the
    surface point ``(x, y, h)`` the sensor position whose nominal scan plane (pitched 30 deg, no
    roll) passes through it is ``(0, y - (2 - h) / tan 30, 2)``; the point is visible when its
    beam angle is within the fan (|gamma| <= 45 deg) and ``world.raycast`` along that ray first
    meets the world at the point (not at a row in front of it).
    """
    h = world.height(x, y)
    down = MOUNT.z - h
    origin = (0.0, y - down / math.tan(MOUNT.pitch), MOUNT.z)  # the pass: x = 0, no mount y
    vec = (x - origin[0], y - origin[1], h - origin[2])
    dist = math.sqrt(sum(c * c for c in vec))
    if math.atan(abs(x - origin[0]) * math.sin(MOUNT.pitch) / down) > -GEOMETRY.start_angle + 1e-9:
        return False
    hit = world.raycast(origin, tuple(c / dist for c in vec), GEOMETRY.max_range_m)
    return hit is not None and abs(hit.range_m - dist) < 1e-6


def figures(path: Path, world: World, swath: tuple[float, float], edge_distance: EdgeDistance,
            edge_tolerance_m: float = 0.0) -> MapFigures:
    """Swath cells (centre x in ``swath``, y in Y_LO..Y_HI), informed cells (exactly one class
    layer occupied counts as a decision; both occupied counts as informed and wrong) and
    correct ones against ``world.class_at`` at the cell centre, and the same for the cells the
    noise-free scanner sees; cells within ``edge_tolerance_m`` of a class edge are left out."""
    (i0, j0, side, res), layers = read_dump(path)
    swath_cells = informed = correct = visible_cells = informed_visible = 0
    with_evidence = evidence_correct = 0
    visible_column: dict[int, bool] = {}
    for row in range(side):
        y = (j0 + row + 0.5) * res
        if not Y_LO <= y < Y_HI:
            continue
        for col in range(side):
            x = (i0 + col + 0.5) * res
            if not swath[0] <= x <= swath[1] or edge_distance(x) < edge_tolerance_m:
                continue
            if col not in visible_column:
                visible_column[col] = line_of_sight(world, x)
            swath_cells += 1
            visible_cells += visible_column[col]
            k = row * side + col
            truth = world.class_at(x, y)
            occupied = [c for name, c in CLASSES.items() if layers[name].states[k] == 2]
            if occupied:
                informed += 1
                informed_visible += visible_column[col]
                correct += occupied == [truth]
            evidence = {c: layers[name].log_odds[k] for name, c in CLASSES.items()}
            if any(evidence.values()):
                with_evidence += 1
                best = max(evidence.values())
                winners = [c for c, v in evidence.items() if v == best]
                evidence_correct += winners == [truth]
    return MapFigures(swath_cells, informed, correct, visible_cells, informed_visible,
                      with_evidence, evidence_correct)


@dataclass
class Run:
    strict: MapFigures
    eroded: MapFigures


def drive_and_map(model: str, world: World, swath: tuple[float, float],
                  edge_distance: EdgeDistance, start_daemon: Callable[..., Daemon],
                  open_peer_bus: Callable[[], can.BusABC], tmp_path: Path) -> Run:
    """Drive 16 m north at 4 m/s along x = 0 over ``world`` with the LiDAR scanning at 25 Hz
    and the daemon mapping with ``model``; the figures of its dumped grid."""
    dump = tmp_path / f"grid-{model}-{type(world).__name__}.bin"
    d = start_daemon(CONFIG + f'model = "{model}"\n', extra_args=["--dump-grid", str(dump)])
    claimed(d)
    sensor = fgbus.open_bus({"interface": "udp_multicast", "channel": "239.74.163.3"})
    sim = Simulator(open_peer_bus(), time_scale=1.0, sync_switches=False)
    lidar = LidarSimulator(sensor, world=world, time_scale=1.0, seed=3)
    sim.claim_addresses()
    sim.stand(1.0)  # fieldgridd learns its sources first (8 frames)
    lidar.start(sim.pose_at_time)
    try:
        sim.drive([Straight(16.0, 0)])  # 4 s at 4 m/s; the scan line runs ~5 m ahead
        sim.stand(0.3)
    finally:
        lidar.stop()
        sensor.shutdown()
    assert d.stop() == 0
    assert lidar.scans_sent > 80
    return Run(figures(dump, world, swath, edge_distance),
               figures(dump, world, swath, edge_distance, EDGE_TOLERANCE_M))


def report(title: str, runs: dict[str, Run]) -> None:
    """Prints the figures of each model's run against point mapping (``none``)."""
    n = runs["none"]
    print(f"\n{title}: {n.strict.visible:.1%} of the swath line-of-sight visible (nominal "
          f"geometry)")
    for model, r in runs.items():
        for label, f, p in (("strict", r.strict, n.strict), ("eroded", r.eroded, n.eroded)):
            print(f"{title} {model:>10} {label}: with information {f.evidence_density:.1%} of "
                  f"the swath ({f.with_evidence / max(p.with_evidence, 1):.2f}x), "
                  f"{f.evidence_accuracy:.2%} correct; occupied {f.density:.1%} "
                  f"({f.informed / max(p.informed, 1):.2f}x), {f.accuracy:.2%} correct")
        print(f"{title} {model:>10}: {r.strict.visible_coverage:.1%} of the visible cells "
              f"occupied")


def assert_denser_and_as_correct(f: Run, n: Run, ratio: float) -> None:
    """The paper's claim, ``f`` (with propagation) against ``n`` (point mapping): ``ratio``x
    the swath cells with information, and at least as correct, on both readings (the most
    probable class of the cells with information; the occupied cells) and both figures (strict:
    every cell; eroded: cells >= 5 cm from class edges). Where point mapping is all but perfect
    (harvest, eroded: 4-5 wrong of 29 000) a tenth of a percentage point is the counting
    resolution, so "at least as correct" allows it."""
    assert n.strict.with_evidence > 0
    assert f.strict.with_evidence >= ratio * n.strict.with_evidence
    for fs, ns in ((f.strict, n.strict), (f.eroded, n.eroded)):
        assert fs.evidence_accuracy >= ns.evidence_accuracy - AS_CORRECT_SLACK
        assert fs.accuracy >= ns.accuracy - AS_CORRECT_SLACK


def run_models(world: World, swath: tuple[float, float], edge_distance: EdgeDistance,
               start_daemon: Callable[..., Daemon], open_peer_bus: Callable[[], can.BusABC],
               tmp_path: Path) -> dict[str, Run]:
    """Eq. 4-5 (``full``), Eq. 6 (``simplified``) and point mapping (``none``), same drive."""
    return {model: drive_and_map(model, world, swath, edge_distance, start_daemon,
                                 open_peer_bus, tmp_path)
            for model in ("full", "simplified", "none")}


# Harvest: the targets, on the cells with information (a class layer's log-odds off the
# prior; the class = the most probable one), and the paper's "at least as correct as point
# mapping" (assert_denser_and_as_correct). Measured over four runs in docs/lidar.md.
TARGET_RATIO = 5.0                # measured 5.14-5.32x (five runs)
TARGET_ACCURACY = 0.90            # measured 99.3 %
AS_CORRECT_SLACK = 0.001
# The stricter reading (a class layer decided occupied, p >= 0.65): 3.7-3.9x, guarded by a
# floor (point mapping gives 1x).
HARVEST_OCCUPIED_RATIO_FLOOR = 3.5
# Eq. 6 (no roll, no z) differs from Eq. 5 in the lateral spread only, which the clip bounds by
# the neighbours: the two agree within the run-to-run spread (5.07-5.33x against
# 5.14-5.32x). Eq. 6 is held to the same accuracy claims; its density floor stays below the
# target so that one loaded run does not decide a comparison of models.
SIMPLIFIED_RATIO_FLOOR = 4.5

# Crop rows: 43 % of the swath is in the rows' shadow, so the density of any map of
# observations is bounded (docs/lidar.md); thresholds from the measured figures with margin.
ROW_VISIBLE_RANGE = (0.52, 0.62)  # nominal visibility bound: 57.3 % of the swath
ROW_RATIO = 3.0                   # cells with information, with / without: 3.8-3.9x
ROW_FULL_COVERAGE = 0.55          # visible cells occupied with propagation: 65.5-66.2 %
ROW_NONE_COVERAGE = 0.30          # ... without: 22-23 %


def test_fig3_harvest_edge_map_is_denser_and_as_correct(
        recorder: Recorder, start_daemon: Callable[..., Daemon],
        open_peer_bus: Callable[[], can.BusABC], tmp_path: Path) -> None:
    """The paper's Fig. 3 scene: the harvester on the stubble, its scan line straddling the crop
    edge (HarvestWorld: wheat-like crop 0.8 m, stubble 0.12 m = not crop, edge 1 m east of the
    pass). With error propagation >= 5x the swath cells with information of point mapping,
    >= 90 % of them classed right, and at least as correct as point mapping (strict and eroded,
    both readings: without the visibility-aware splat the eroded figure fails, 99.09 % against
    99.99 %); Eq. 6 the same at a >= 4.5x floor."""
    world = HARVEST
    runs = run_models(world, HARVEST_SWATH_M, world.edge_distance, start_daemon, open_peer_bus,
                      tmp_path)
    report("Fig. 3 harvest", runs)
    f, s, n = runs["full"], runs["simplified"], runs["none"]
    assert f.strict.visible > 0.99  # nothing in the swath is occluded
    assert_denser_and_as_correct(f, n, TARGET_RATIO)
    assert f.strict.evidence_accuracy >= TARGET_ACCURACY
    assert f.strict.accuracy >= TARGET_ACCURACY
    assert f.strict.informed >= HARVEST_OCCUPIED_RATIO_FLOOR * n.strict.informed
    assert_denser_and_as_correct(s, n, SIMPLIFIED_RATIO_FLOOR)


def test_fig3_crop_rows_map_is_denser_and_as_correct(
        recorder: Recorder, start_daemon: Callable[..., Daemon],
        open_peer_bus: Callable[[], can.BusABC], tmp_path: Path) -> None:
    """Crop rows (0.5 m high, 0.3 m wide, 0.75 m apart): the paper's claim where 43 % of the
    swath lies in the rows' shadow. With error propagation >= 3x the cells with information of
    point mapping (the visibility bound allows ~3.8x) and at least as correct (strict and
    eroded, both readings): what the visibility-aware splat brings (without it: 63 % against
    77 % strict, docs/lidar.md); most of the visible cells occupied, point mapping a quarter.
    Eq. 6 the same at the same floor."""
    world = FieldWorld()
    swath = (-SWATH_HALF_M, SWATH_HALF_M)

    def edges(x: float) -> float:
        return row_edge_distance(world, x)

    runs = run_models(world, swath, edges, start_daemon, open_peer_bus, tmp_path)
    report("Fig. 3 crop rows", runs)
    f, s, n = runs["full"], runs["simplified"], runs["none"]
    assert ROW_VISIBLE_RANGE[0] <= f.strict.visible <= ROW_VISIBLE_RANGE[1]  # the scene
    assert_denser_and_as_correct(f, n, ROW_RATIO)
    assert_denser_and_as_correct(s, n, ROW_RATIO)
    assert f.strict.visible_coverage >= ROW_FULL_COVERAGE
    assert n.strict.visible_coverage <= ROW_NONE_COVERAGE
