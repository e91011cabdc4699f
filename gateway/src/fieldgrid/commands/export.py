"""``fieldgrid export``: the ECU's processed-area map as PNG and GeoJSON, from a log or live."""

from __future__ import annotations

import argparse
import sys

from fieldgrid.commands import CommandParser


def register(subparsers: argparse._SubParsersAction[CommandParser]) -> None:
    """Add the ``export`` subcommand."""
    subparsers.add_parser(
        "export",
        help="write the processed-area map (PNG, GeoJSON) from a bus log or the live bus",
        description=(
            "Rebuild the ECU's coverage map from its tile summaries and write it as a PNG "
            "and/or GeoJSON. With --log, from a recorded bus log (.log, .asc, .blf); without, "
            "live: claim an address, subscribe, wait for a full refresh, export, exit."
        ),
    ).defer_arguments(_add_arguments)


def _add_arguments(parser: CommandParser) -> None:
    from fieldgrid.commands.bus_options import add_bus_arguments, add_node_arguments

    parser.add_argument("--log", metavar="FILE", help="bus log to read (python-can LogReader)")
    parser.add_argument("--png", metavar="OUT.png", help="write the coverage map as PNG")
    parser.add_argument("--geojson", metavar="OUT.geojson", help="write it as GeoJSON")
    parser.add_argument(
        "--scale-m-per-px",
        type=float,
        default=None,
        metavar="N",
        help="PNG scale (default: one summary cell per pixel)",
    )
    parser.add_argument(
        "--ecu",
        type=lambda v: int(v, 0),
        default=None,
        metavar="ADDR",
        help="ECU source address (default: the one found)",
    )
    parser.add_argument(
        "--subscriber",
        type=lambda v: int(v, 0),
        default=None,
        metavar="ADDR",
        help="log: export what this subscriber received (default: the busiest)",
    )
    parser.add_argument(
        "--timeout",
        type=float,
        default=30.0,
        metavar="S",
        help="live: give up when no refresh ended within S seconds (default 30)",
    )
    parser.add_argument(
        "--no-progress", action="store_true", help="no progress bar while reading a log"
    )
    add_bus_arguments(parser)
    add_node_arguments(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Rebuild the mirror (from ``--log`` or live) and write what was asked for."""
    from fieldgrid.area import format_summary
    from fieldgrid.commands.bus_options import node_options_from_namespace, open_bus_from_namespace
    from fieldgrid.operator.export import (
        ExportError,
        length_text,
        live_mirror,
        mirror_from_log,
        render_png,
        write_geojson,
    )

    if not args.png and not args.geojson:
        raise ExportError("nothing to write: pass --png and/or --geojson")
    if args.log:
        result = mirror_from_log(
            args.log,
            ecu=args.ecu,
            subscriber=args.subscriber,
            progress=not args.no_progress and sys.stderr.isatty(),
        )
        if result.mirror is None:
            raise ExportError(
                f"{args.log}: no tile summaries with a Layout among {result.frames} frames "
                f"({result.summaries} summaries)"
            )
        mirror = result.mirror
        source = (
            f"{result.summaries} summaries, ECU 0x{result.ecu:02X} -> 0x{result.subscriber:02X}"
        )
    else:
        options = node_options_from_namespace(args)
        with open_bus_from_namespace(args) as bus:
            mirror, ecu = live_mirror(bus, ecu=args.ecu, timeout_s=args.timeout, options=options)
        source = f"live, ECU 0x{ecu:02X}" if ecu is not None else "live"
    processed, overlap = mirror.coverage_area_m2()
    print(f"export: {format_summary(processed, overlap)} ({source})")
    if args.png:
        info = render_png(mirror, args.png, args.scale_m_per_px)
        print(
            f"export: wrote {args.png} ({info.width} x {info.height} px, "
            f"{info.m_per_px:g} m/px, scale bar {length_text(info.scale_bar_m)})"
        )
    if args.geojson:
        doc = write_geojson(mirror, args.geojson)
        counts = ", ".join(
            f"{f['properties']['class']} {f['properties']['polygons']}" for f in doc["features"]
        )
        print(f"export: wrote {args.geojson} (polygons: {counts})")
    return 0
