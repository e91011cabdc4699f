"""The sensor simulators' options of ``fieldgrid sim``: LiDAR, camera, scene, ultrasonic, CANopen.

The sensor bus options are the LiDAR group's; the scene (people, tramlines, crop) is one group
that the camera and the ultrasonic sensors share.
"""

from __future__ import annotations

import argparse
import math
from typing import TYPE_CHECKING

from fieldgrid.protocol import camera_frames as cf
from fieldgrid.protocol import sensor_frames as sf
from fieldgrid.protocol.bus import DEFAULT_SENSOR_GROUP

if TYPE_CHECKING:
    from fieldgrid.sim.ultrasonic import UltrasonicMount


def add_lidar_arguments(parser: argparse.ArgumentParser) -> None:
    """``--lidar`` and the sensor-bus options (used by ``fieldgrid sim``)."""
    group = parser.add_argument_group("lidar (sensor bus)")
    group.add_argument(
        "--lidar", action="store_true", help="also run the downward LiDAR on the sensor bus"
    )
    group.add_argument(
        "--sensor-interface",
        default=None,
        help="python-can interface of the sensor bus (default: the ISOBUS bus's interface)",
    )
    group.add_argument(
        "--sensor-channel",
        default=None,
        help=f"sensor bus channel (default for udp_multicast: {DEFAULT_SENSOR_GROUP})",
    )
    group.add_argument("--lidar-rate", type=float, default=25.0, help="scans/s (25)")
    group.add_argument("--lidar-seed", type=int, default=0, help="noise seed (0)")
    group.add_argument(
        "--lidar-address", type=lambda s: int(s, 0), default=sf.DEFAULT_LIDAR_ADDRESS,
        metavar="ADDR", help="source address of its frames on the sensor bus (%(default)#04x)",
    )  # fmt: skip
    group.add_argument("--lidar-no-noise", action="store_true", help="exact ranges")
    group.add_argument(
        "--lidar-no-classes", action="store_true", help="send class 0 (classify by height)"
    )


def _point_arg(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"not X,Y: {text!r}") from None
    return (x, y)


def _size_arg(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"not WxH: {text!r}") from None
    if not (1 <= w <= cf.MAX_LABEL_WIDTH and 1 <= h <= cf.MAX_LABEL_HEIGHT):
        raise argparse.ArgumentTypeError(f"label image {text} not within 160x120")
    return (w, h)


def add_camera_arguments(parser: argparse.ArgumentParser) -> None:
    """``--camera`` and its options (the sensor bus is the LiDAR's, the scene its own group).

    The sensor-bus options (``--sensor-interface``, ``--sensor-channel``) are registered by
    :func:`add_lidar_arguments`, the scene by :func:`add_scene_arguments`.
    """
    group = parser.add_argument_group("camera (sensor bus)")
    group.add_argument(
        "--camera", action="store_true",
        help="also send label images (PGN 0xFF21) and detections (0xFF22) on the sensor bus",
    )  # fmt: skip
    group.add_argument("--camera-rate", type=float, default=5.0, help="label images/s (5)")
    group.add_argument(
        "--camera-detection-rate", type=float, default=10.0, help="detection lists/s (10)"
    )
    group.add_argument(
        "--camera-only", choices=("labels", "detections"), default=None,
        help="send only this stream (the other's rate is 0): detections alone exercise the "
        "blob ISM (Fig. 7) without the IPM seeing the people, labels alone the IPMs",
    )  # fmt: skip
    group.add_argument("--camera-seed", type=int, default=0, help="noise seed (0)")
    group.add_argument(
        "--camera-address", type=lambda s: int(s, 0), default=cf.DEFAULT_CAMERA_ADDRESS,
        metavar="ADDR", help="source address of its frames on the sensor bus (%(default)#04x)",
    )  # fmt: skip
    group.add_argument("--camera-no-noise", action="store_true", help="exact boxes, distances")
    group.add_argument(
        "--camera-label-noise", type=float, default=0.0, metavar="P",
        help="probability a label pixel is replaced by another class (0)",
    )  # fmt: skip
    group.add_argument(
        "--camera-size", type=_size_arg, default=(160, 120), metavar="WxH",
        help="label image size, intrinsics scaled from 160x120 (e.g. 80x60: 4x cheaper)",
    )  # fmt: skip
    group.add_argument(
        "--camera-max-range", type=float, default=50.0, help="label 0 beyond this range, m"
    )
    group.add_argument(
        "--camera-no-distance", action="store_true", help="detections without a distance"
    )


def add_scene_arguments(parser: argparse.ArgumentParser) -> None:
    """The scene the camera and the ultrasonic sensors see: people, tramlines, crop height."""
    group = parser.add_argument_group("camera / ultrasonic scene")
    group.add_argument(
        "--person", type=_point_arg, action="append", default=[], metavar="X,Y",
        help="a standing person (cylinder r 0.25 m, 1.8 m) at map X,Y (east, north), "
        "repeatable; write --person=-2,40 for a leading minus",
    )  # fmt: skip
    group.add_argument(
        "--crop-height", type=float, default=0.0,
        help="crop canopy height, m (0: flat labels; > 0 for the contradicting IPM)",
    )  # fmt: skip
    group.add_argument(
        "--tramline-x", type=float, default=0.0, help="east of a tramline pair's centre (0)"
    )
    group.add_argument("--tramline-spacing", type=float, default=1.8, help="track spacing, m")
    group.add_argument("--tramline-width", type=float, default=0.4, help="track width, m")
    group.add_argument(
        "--tramline-period", type=float, default=18.0,
        help="pairs repeat every this many m east-west (0: a single pair)",
    )  # fmt: skip
    group.add_argument("--no-tramlines", action="store_true", help="crop without tramlines")


def _mount_arg(text: str) -> UltrasonicMount:
    # the simulator's own mount class (its checks), loaded only when the option is given
    from fieldgrid.sim.ultrasonic import UltrasonicMount

    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"not X,Y,YAW_DEG[,HALF_DEG[,MAX_M]]: {text!r}") from None
    if not 3 <= len(values) <= 5:
        raise argparse.ArgumentTypeError(f"not X,Y,YAW_DEG[,HALF_DEG[,MAX_M]]: {text!r}")
    half = math.radians(values[3]) if len(values) > 3 else math.radians(20.0)
    max_range = values[4] if len(values) > 4 else 4.0
    try:
        return UltrasonicMount(values[0], values[1], math.radians(values[2]), half, max_range)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_ultrasonic_arguments(parser: argparse.ArgumentParser) -> None:
    """``--ultrasonic`` and its options (the sensor bus and the scene are shared)."""
    group = parser.add_argument_group("ultrasonic (sensor bus)")
    group.add_argument(
        "--ultrasonic", action="store_true",
        help="also send ultrasonic readings (PGN 0xFF23) of the scene's people on the sensor bus",
    )  # fmt: skip
    group.add_argument("--ultrasonic-rate", type=float, default=10.0, help="readings/s (10)")
    group.add_argument("--ultrasonic-seed", type=int, default=0, help="noise seed (0)")
    group.add_argument(
        "--ultrasonic-address", type=lambda s: int(s, 0), default=cf.DEFAULT_ULTRASONIC_ADDRESS,
        metavar="ADDR", help="source address of its frames on the sensor bus (%(default)#04x)",
    )  # fmt: skip
    group.add_argument("--ultrasonic-no-noise", action="store_true", help="exact ranges")
    group.add_argument(
        "--ultrasonic-sensor", type=_mount_arg, action="append", default=None,
        metavar="X,Y,YAW_DEG[,HALF_DEG[,MAX_M]]",
        help="a sensor (repeatable, index = order; default: 2 forward at x 3.5, y +-0.5 and "
        "2 sideways at x 2.0, y +-1.0; 20 deg, 4 m)",
    )  # fmt: skip


def add_canopen_arguments(parser: argparse.ArgumentParser) -> None:
    """The simulated CANopen sensors (docs/gateway.md): inclinometer, distance sensors.

    The node ids are ``fieldgrid.sim.canopen_sensors``'s defaults, written out: help loads no
    simulator (tests/test_layout.py; tests/test_canopen_sensors.py runs them with these).
    """
    group = parser.add_argument_group("CANopen sensors (sensor bus)")
    group.add_argument(
        "--canopen-inclinometer", type=lambda s: int(s, 0), nargs="?", default=None,
        const=32, metavar="NODE_ID",
        help="also run a CiA 410 inclinometer (TPDO1: 6010h, 6020h) at this node id "
        "(default %(const)s) on the sensor bus",
    )  # fmt: skip
    group.add_argument(
        "--slope-long-deg", type=float, default=0.0,
        help="the inclinometer's longitudinal slope, deg, positive nose up (0)",
    )  # fmt: skip
    group.add_argument(
        "--slope-lat-deg", type=float, default=0.0,
        help="the inclinometer's lateral slope, deg, positive left side up (0)",
    )  # fmt: skip
    group.add_argument(
        "--canopen-distance", action="store_true",
        help="send each ultrasonic sensor's range as a CANopen distance sensor (TPDO1: 9130h "
        "sub 1, mm) from node ids 33, 34, ... instead of "
        "PGN 0xFF23 (implies --ultrasonic; its sensors, rate and noise)",
    )  # fmt: skip
