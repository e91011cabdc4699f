"""``fieldgrid sim``: drive a scenario onto the bus, the sensor simulators beside it."""

from __future__ import annotations

import argparse
import sys

from fieldgrid.commands import CommandParser


def register(subparsers: argparse._SubParsersAction[CommandParser]) -> None:
    """Add the ``sim`` subcommand."""
    subparsers.add_parser(
        "sim",
        help="drive a tractor + implement scenario onto the bus",
        description="Drive a scenario onto the bus as WBSD, heading, rate of turn, attitude, "
        "GNSS and process data frames.",
    ).defer_arguments(_add_arguments)


def _add_arguments(parser: CommandParser) -> None:
    from fieldgrid.commands import bus_options, scenario_options, sensor_options

    scenario_options.add_scenario_arguments(parser)
    bus_options.add_bus_arguments(parser)
    sensor_options.add_lidar_arguments(parser)
    sensor_options.add_camera_arguments(parser)
    sensor_options.add_scene_arguments(parser)
    sensor_options.add_ultrasonic_arguments(parser)
    sensor_options.add_canopen_arguments(parser)
    parser.set_defaults(func=run)


def _stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    """Drive the scenario with the sensors the options ask for; prints the truth."""
    from fieldgrid.commands.bus_options import open_bus_from_namespace
    from fieldgrid.commands.scenario_options import navigation_from_args, scenario_from_args
    from fieldgrid.commands.sensors import (
        running_camera,
        running_canopen_inclinometer,
        running_lidar,
        running_ultrasonic,
    )
    from fieldgrid.sim.tractor import Simulator

    scenario = scenario_from_args(args)
    with open_bus_from_namespace(args) as bus:
        sim = Simulator(
            bus,
            time_scale=args.time_scale or 1.0,
            speed_mps=args.speed,
            implement=scenario.implement,
            progress=_stderr,
            navigation=navigation_from_args(args),
        )
        try:
            with (
                running_lidar(args, sim.pose_at_time, sim.time_scale, progress=_stderr),
                running_camera(args, sim.pose_at_time, sim.time_scale, progress=_stderr),
                running_ultrasonic(args, sim.pose_at_time, sim.time_scale, progress=_stderr),
                running_canopen_inclinometer(args, progress=_stderr),
            ):
                truth = sim.run_scenario(
                    scenario, lead_in_s=args.lead_in, lead_out_s=args.lead_out
                )
        except KeyboardInterrupt:
            _stderr("sim: interrupted")
            return 130
    print(f"truth: {truth.summary()}")
    return 0
