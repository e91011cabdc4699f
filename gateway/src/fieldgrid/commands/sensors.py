"""The sensor simulators run beside ``fieldgrid sim``, as its options describe them.

:func:`running_on_sensor_bus` opens the sensor bus the options name, runs a simulator on it for
a ``with`` block and reports what it sent; ``running_lidar`` / ``running_camera`` /
``running_ultrasonic`` do so when their option (``--lidar``, ...) was given.
:func:`running_canopen_nodes` runs CANopen sensors, each on its own bus instance of the sensor
bus (one controller per sensor): ``running_canopen_inclinometer`` (``--canopen-inclinometer``)
and ``running_ultrasonic`` with ``--canopen-distance``.
"""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Callable, Iterator, Sequence
from typing import Protocol, TypeVar

import can

from fieldgrid.commands.bus_options import bus_config_from_namespace
from fieldgrid.protocol.bus import DEFAULT_SENSOR_GROUP, UDP_MULTICAST, open_bus
from fieldgrid.sim.camera import CameraModel, CameraNoise, CameraSimulator
from fieldgrid.sim.camera_world import CameraScene, Cylinder, Tramlines
from fieldgrid.sim.canopen_sensors import (
    DISTANCE_NODE_ID,
    CanopenDistanceSensor,
    CanopenInclinometer,
    CanopenSensor,
)
from fieldgrid.sim.lidar import LidarNoise, LidarSimulator
from fieldgrid.sim.sensor import PoseSource
from fieldgrid.sim.ultrasonic import DEFAULT_MOUNTS, UltrasonicSimulator


def sensor_bus_config(args: argparse.Namespace) -> dict[str, object]:
    """python-can config of the sensor bus from the parsed options (FD on).

    Raises:
        BusConfigError: no interface for the ISOBUS bus either.
    """
    interface = args.sensor_interface or bus_config_from_namespace(args)["interface"]
    channel = args.sensor_channel
    if channel is None:
        channel = DEFAULT_SENSOR_GROUP if interface == UDP_MULTICAST else "sensor"
    return {"interface": interface, "channel": channel, "fd": True}


class RunnableSensor(Protocol):
    """What :func:`running_on_sensor_bus` runs (:class:`fieldgrid.sim.sensor.SensorSimulator`)."""

    @property
    def address(self) -> int: ...

    def start(self, pose_source: PoseSource) -> None: ...

    def stop(self, timeout: float = 2.0) -> None: ...


S = TypeVar("S", bound=RunnableSensor)
N = TypeVar("N", bound=CanopenSensor)


@contextlib.contextmanager
def running_on_sensor_bus(
    args: argparse.Namespace,
    pose_source: PoseSource,
    make: Callable[[can.BusABC], S],
    *,
    describe: Callable[[S], str],
    summarize: Callable[[S], str],
    progress: Callable[[str], None] | None = None,
) -> Iterator[S]:
    """Open the sensor bus, ``make`` the simulator on it and run it for the ``with`` block.

    ``progress`` (if given) gets ``describe(sim)`` with the bus and the source address before
    the start and ``summarize(sim)`` after the stop. The bus is shut down on every way out,
    also when ``make`` raises (a configuration error).
    """
    config = sensor_bus_config(args)
    bus = open_bus(config)
    try:
        sim = make(bus)
    except BaseException:
        bus.shutdown()
        raise
    if progress is not None:
        progress(
            f"{describe(sim)}, on {config['interface']} {config['channel']}, "
            f"source 0x{sim.address:02X}"
        )
    sim.start(pose_source)
    try:
        yield sim
    finally:
        sim.stop()
        bus.shutdown()
        if progress is not None:
            progress(summarize(sim))


def scene_from_args(args: argparse.Namespace) -> CameraScene:
    """The scene the options describe (defaults for options not registered).

    Raises:
        ValueError: invalid tramlines or crop height.
    """
    tram: Tramlines | None = None
    if not getattr(args, "no_tramlines", False):
        period = getattr(args, "tramline_period", 18.0)
        tram = Tramlines(
            getattr(args, "tramline_x", 0.0),
            getattr(args, "tramline_spacing", 1.8),
            getattr(args, "tramline_width", 0.4),
            period if period > 0 else None,
        )
    people = tuple(Cylinder(x, y) for x, y in getattr(args, "person", []))
    return CameraScene(
        tramlines=tram, crop_height_m=getattr(args, "crop_height", 0.0), cylinders=people
    )


def camera_from_args(
    args: argparse.Namespace, bus: can.BusABC | None, time_scale: float
) -> CameraSimulator:
    """The camera simulator the options describe."""
    noise = CameraNoise.none() if args.camera_no_noise else CameraNoise()
    if args.camera_label_noise:
        noise = CameraNoise(args.camera_label_noise, noise.bbox_sigma_px,
                            noise.distance_sigma_m, noise.distance_sigma_rel)  # fmt: skip
    camera = CameraModel()
    if tuple(args.camera_size) != (camera.width, camera.height):
        camera = camera.scaled(*args.camera_size)
    return CameraSimulator(
        bus,
        scene_from_args(args),
        camera,
        image_rate_hz=0.0 if args.camera_only == "detections" else args.camera_rate,
        detection_rate_hz=0.0 if args.camera_only == "labels" else args.camera_detection_rate,
        time_scale=time_scale,
        seed=args.camera_seed,
        noise=noise,
        address=args.camera_address,
        max_range_m=args.camera_max_range,
        send_distance=not args.camera_no_distance,
    )


def ultrasonic_from_args(
    args: argparse.Namespace, bus: can.BusABC | None, time_scale: float
) -> UltrasonicSimulator:
    """The ultrasonic simulator the options describe."""
    return UltrasonicSimulator(
        bus,
        scene_from_args(args),
        tuple(args.ultrasonic_sensor or DEFAULT_MOUNTS),
        rate_hz=args.ultrasonic_rate,
        time_scale=time_scale,
        seed=args.ultrasonic_seed,
        noise=not args.ultrasonic_no_noise,
        address=args.ultrasonic_address,
    )


@contextlib.contextmanager
def running_lidar(
    args: argparse.Namespace,
    pose_source: PoseSource,
    time_scale: float,
    progress: Callable[[str], None] | None = None,
) -> Iterator[LidarSimulator | None]:
    """Run the LiDAR for the duration of the ``with`` block when ``--lidar`` was given."""
    if not getattr(args, "lidar", False):
        yield None
        return

    def make(bus: can.BusABC) -> LidarSimulator:
        return LidarSimulator(
            bus,
            rate_hz=args.lidar_rate,
            time_scale=time_scale,
            seed=args.lidar_seed,
            address=args.lidar_address,
            noise=LidarNoise.none() if args.lidar_no_noise else LidarNoise(),
            send_classes=not args.lidar_no_classes,
        )

    with running_on_sensor_bus(
        args,
        pose_source,
        make,
        describe=lambda s: f"lidar: {s.geometry.beam_count} beams at {s.rate_hz:g} Hz",
        summarize=lambda s: (
            f"lidar: {s.scans_sent} scans, {s.frames_sent} frames, {s.late} late, "
            f"{s.dropped_late} dropped, {s.send_errors} send errors"
        ),
        progress=progress,
    ) as lidar:
        yield lidar


@contextlib.contextmanager
def running_camera(
    args: argparse.Namespace,
    pose_source: PoseSource,
    time_scale: float,
    progress: Callable[[str], None] | None = None,
) -> Iterator[CameraSimulator | None]:
    """Run the camera for the duration of the ``with`` block when ``--camera`` was given."""
    if not getattr(args, "camera", False):
        yield None
        return
    with running_on_sensor_bus(
        args,
        pose_source,
        lambda bus: camera_from_args(args, bus, time_scale),
        describe=lambda c: (
            f"camera: {c.camera.width}x{c.camera.height} labels at {c.image_rate_hz:g} Hz, "
            f"detections at {c.detection_rate_hz:g} Hz, {len(c.scene.people)} people"
        ),
        summarize=lambda c: (
            f"camera: {c.images_sent} images ({c.image_frames_sent} frames), "
            f"{c.lists_sent} detection lists, {c.late} late, {c.dropped_late} dropped, "
            f"{c.send_errors} send errors"
        ),
        progress=progress,
    ) as camera:
        yield camera


@contextlib.contextmanager
def running_canopen_nodes(
    args: argparse.Namespace,
    make: Callable[[can.BusABC, int], N],
    node_ids: Sequence[int],
    *,
    describe: Callable[[list[N]], str],
    summarize: Callable[[list[N]], str],
    progress: Callable[[str], None] | None = None,
) -> Iterator[list[N]]:
    """``make`` a CANopen sensor per node id, each on its own sensor-bus instance, started.

    ``progress`` as for :func:`running_on_sensor_bus` (the summary after all are closed). Every
    bus is shut down on every way out, also when ``make`` raises.
    """
    config = sensor_bus_config(args)
    with contextlib.ExitStack() as stack:
        nodes: list[N] = []
        for node_id in node_ids:
            bus = open_bus(config)
            try:
                node = make(bus, node_id)
            except BaseException:
                bus.shutdown()
                raise
            stack.callback(node.close)
            nodes.append(node)
        if progress is not None:
            progress(f"{describe(nodes)}, on {config['interface']} {config['channel']}")
        for node in nodes:
            node.start()
        try:
            yield nodes
        finally:
            stack.close()
            if progress is not None:
                progress(summarize(nodes))


def _canopen_counts(nodes: Sequence[CanopenSensor]) -> str:
    return (
        f"{sum(n.pdos_sent for n in nodes)} PDOs, {sum(n.boot_ups_sent for n in nodes)} "
        f"boot-ups, {sum(n.send_errors for n in nodes)} send errors"
    )


@contextlib.contextmanager
def running_canopen_inclinometer(
    args: argparse.Namespace, progress: Callable[[str], None] | None = None
) -> Iterator[CanopenInclinometer | None]:
    """Run the inclinometer for the ``with`` block when ``--canopen-inclinometer`` was given."""
    if getattr(args, "canopen_inclinometer", None) is None:
        yield None
        return

    def make(bus: can.BusABC, node_id: int) -> CanopenInclinometer:
        sensor = CanopenInclinometer(bus, node_id)
        sensor.set_slopes(args.slope_long_deg, args.slope_lat_deg)
        return sensor

    with running_canopen_nodes(
        args,
        make,
        [args.canopen_inclinometer],
        describe=lambda n: (
            f"canopen inclinometer: node {n[0].node_id}, slopes {args.slope_long_deg:g} deg "
            f"long, {args.slope_lat_deg:g} deg lateral"
        ),
        summarize=lambda n: f"canopen inclinometer: {_canopen_counts(n)}",
        progress=progress,
    ) as nodes:
        yield nodes[0]


@contextlib.contextmanager
def _running_canopen_ultrasonic(
    args: argparse.Namespace,
    pose_source: PoseSource,
    time_scale: float,
    progress: Callable[[str], None] | None,
) -> Iterator[UltrasonicSimulator]:
    """The ultrasonic physics, each sensor's readings sent by a CANopen distance sensor."""
    sim = ultrasonic_from_args(args, None, time_scale)
    period_ms = max(1, round(sim.stream.period_s * 1000.0))  # TPDO1 at the reading rate
    with running_canopen_nodes(
        args,
        lambda bus, node_id: CanopenDistanceSensor(bus, node_id, period_ms=period_ms),
        range(DISTANCE_NODE_ID, DISTANCE_NODE_ID + len(sim.mounts)),
        describe=lambda n: (
            f"canopen distance: nodes {n[0].node_id}..{n[-1].node_id}, every {period_ms} ms, "
            f"{len(sim.scene.cylinders)} cylinders"
        ),
        summarize=lambda n: f"canopen distance: {_canopen_counts(n)}",
        progress=progress,
    ) as sensors:
        sim.sink = lambda reading: sensors[reading.sensor].set_distance(reading.range_m)
        sim.start(pose_source)
        try:
            yield sim
        finally:
            sim.stop()


@contextlib.contextmanager
def running_ultrasonic(
    args: argparse.Namespace,
    pose_source: PoseSource,
    time_scale: float,
    progress: Callable[[str], None] | None = None,
) -> Iterator[UltrasonicSimulator | None]:
    """Run the ultrasonic sensors for the ``with`` block when ``--ultrasonic`` was given.

    With ``--canopen-distance`` (which implies ``--ultrasonic``) their readings go out as
    CANopen distance sensors' TPDOs instead of PGN 0xFF23 frames.
    """
    if getattr(args, "canopen_distance", False):
        with _running_canopen_ultrasonic(args, pose_source, time_scale, progress) as sim:
            yield sim
        return
    if not getattr(args, "ultrasonic", False):
        yield None
        return
    with running_on_sensor_bus(
        args,
        pose_source,
        lambda bus: ultrasonic_from_args(args, bus, time_scale),
        describe=lambda u: (
            f"ultrasonic: {len(u.mounts)} sensors at {u.rate_hz:g} Hz, "
            f"{len(u.scene.cylinders)} cylinders"
        ),
        summarize=lambda u: (
            f"ultrasonic: {u.readings_sent} readings ({u.echoes_sent} echoes), {u.late} late, "
            f"{u.dropped_late} dropped, {u.send_errors} send errors"
        ),
        progress=progress,
    ) as sim:
        yield sim
