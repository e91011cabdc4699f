"""The scenario and navigation options of ``fieldgrid sim`` and ``fieldgrid demo``."""

from __future__ import annotations

import argparse

from fieldgrid.protocol.geodesy import Geodetic
from fieldgrid.sim.navigation import DEFAULT_GNSS_ORIGIN, NavigationConfig
from fieldgrid.sim.scenarios import SCENARIOS, Scenario, get_scenario


def add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    """Scenario options shared by ``sim`` and ``demo``."""
    group = parser.add_argument_group("scenario")
    group.add_argument(
        "--scenario",
        choices=sorted(SCENARIOS),
        default="field",
        help="what to drive: field (passes with turns, overlap) or straight (one pass) (field)",
    )
    group.add_argument("--speed", type=float, default=4.0, help="scenario speed, m/s (4)")
    group.add_argument(
        "--time-scale",
        type=float,
        default=None,
        help="wall-time speed-up; 4 = ticks every 25 ms, 4x faster motion (speed x time scale "
        "must stay within the daemon's pose.max_speed_mps, 20 m/s by default)",
    )
    group.add_argument("--phases", type=int, default=None, help="drive only the first N phases")
    group.add_argument(
        "--length", type=float, default=100.0, help="pass length of the straight scenario, m"
    )
    group.add_argument("--lead-in", type=float, default=1.0, help="standing time first, s")
    group.add_argument("--lead-out", type=float, default=1.0, help="standing time last, s")
    nav = parser.add_argument_group(
        "navigation",
        "besides the heading, the navigation node 0x1C sends rate of turn 127251, attitude "
        "127257 and position rapid 129025 every tick and GNSS position data 129029 (fast "
        "packet) every 10th tick",
    )
    nav.add_argument(
        "--no-navigation",
        action="store_true",
        help="send the heading only (no rate of turn, attitude or GNSS)",
    )
    nav.add_argument(
        "--no-gnss", action="store_true", help="no position rapid 129025 and no 129029"
    )
    nav.add_argument(
        "--gnss-origin",
        type=_geodetic_arg,
        default=DEFAULT_GNSS_ORIGIN,
        metavar="LAT,LON[,H]",
        help="WGS84 position of the local frame's origin, degrees and metres "
        "(default 52.0,10.0,100; write --gnss-origin=-33.5,-70.2 for a leading minus)",
    )
    nav.add_argument(
        "--gnss-sigma",
        type=float,
        default=0.0,
        metavar="M",
        help="Gaussian noise on east and north of every fix, m (default 0: exact)",
    )
    nav.add_argument("--gnss-seed", type=int, default=0, help="seed of the GNSS noise (0)")


def _geodetic_arg(text: str) -> Geodetic:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"not LAT,LON[,H]: {text!r}") from None
    if len(values) not in (2, 3):
        raise argparse.ArgumentTypeError(f"not LAT,LON[,H]: {text!r}")
    lat, lon = values[0], values[1]
    height = values[2] if len(values) == 3 else DEFAULT_GNSS_ORIGIN.height_m
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        raise argparse.ArgumentTypeError(f"latitude / longitude out of range: {text!r}")
    return Geodetic(lat, lon, height)


def navigation_from_args(args: argparse.Namespace) -> NavigationConfig | None:
    """The navigation frames the options ask for; None for ``--no-navigation``.

    Raises ValueError for a negative ``--gnss-sigma``.
    """
    if args.no_navigation:
        return None
    return NavigationConfig(
        origin=args.gnss_origin,
        gnss=not args.no_gnss,
        gnss_sigma_m=args.gnss_sigma,
        seed=args.gnss_seed,
    )


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """Build the scenario the options name. Raises ValueError for --phases < 1."""
    scenario = (
        get_scenario("straight", length_m=args.length)
        if args.scenario == "straight"
        else get_scenario(args.scenario)
    )
    if args.phases is not None:
        scenario = scenario.first(args.phases)
    return scenario
