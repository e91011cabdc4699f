"""``fieldgrid export``: the ECU's processed area as PNG, GeoJSON, Shapefile, GPKG, TaskData."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from fieldgrid.commands import CommandParser

SUFFIXES = {
    "png": (".png",),
    "geojson": (".geojson", ".json"),
    "shp": (".shp",),
    "gpkg": (".gpkg",),
}
"""What each output option accepts: a file named otherwise would lie about its content."""


def register(subparsers: argparse._SubParsersAction[CommandParser]) -> None:
    """Add the ``export`` subcommand."""
    subparsers.add_parser(
        "export",
        help="write the processed-area map (PNG, GeoJSON, Shapefile, GeoPackage, ISO-XML "
        "TaskData) from a log or the bus",
        description=(
            "Rebuild the ECU's coverage map from its tile summaries and write it as a PNG, "
            "GeoJSON, Shapefile, GeoPackage and/or ISO 11783-10 TaskData. With --log, from a "
            "recorded bus log (.log, .asc, .blf); without, live: claim an address, subscribe, "
            "wait for a full refresh, export, exit."
        ),
    ).defer_arguments(_add_arguments)


def _add_arguments(parser: CommandParser) -> None:
    from fieldgrid.commands.bus_options import add_bus_arguments, add_node_arguments

    parser.add_argument("--log", metavar="FILE", help="bus log to read (.log, .asc, .blf)")
    parser.add_argument("--png", metavar="OUT.png", help="write the coverage map as PNG")
    parser.add_argument(
        "--geojson", metavar="OUT.geojson", help="write its outlines as GeoJSON (WGS84)"
    )
    parser.add_argument(
        "--shp",
        metavar="OUT.shp",
        help="write its outlines as an ESRI Shapefile (WGS84; .shp .shx .dbf .prj .cpg)",
    )
    parser.add_argument(
        "--gpkg",
        metavar="OUT.gpkg",
        help="write its outlines as a GeoPackage (WGS84, layer 'coverage')",
    )
    parser.add_argument(
        "--taskdata",
        metavar="DIR",
        help="write ISO 11783-10 TaskData (ISO-XML 4.3): DIR/TASKDATA/TASKDATA.XML, one "
        "completed task with the processed area as treatment-zone polygons and/or a grid "
        "(GRD00000.BIN), and its total area (DDI 116); DIR must exist",
    )
    parser.add_argument(
        "--taskdata-form",
        choices=("polygons", "grid", "both"),
        default="both",
        help="--taskdata: the treated zone as polygons, a grid, or both (default both)",
    )
    parser.add_argument(
        "--taskdata-cell",
        type=float,
        default=None,
        metavar="M",
        help="--taskdata: grid cell size in metres (default: the map's summary cell)",
    )
    parser.add_argument(
        "--layer",
        metavar="NAME",
        help="--png draws this local grid layer (grid.layers, e.g. the contradicting IPM's "
        "conflict layer) over the ECU's window instead of the coverage map: one 2-bit state "
        "per 8 x 8-cell tile, 4 px a tile (live: subscribes to that layer too)",
    )
    parser.add_argument(
        "--scale",
        "--scale-m-per-px",
        dest="scale_m_per_px",
        type=float,
        default=None,
        metavar="M_PER_PX",
        help="PNG scale in metres per pixel (default: whole pixels per summary cell, "
        "at least 1000 px on the long side)",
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


def _check_outputs(args: argparse.Namespace) -> None:
    """Refuse a wrong suffix or a missing folder before a long log is read."""
    from fieldgrid.errors import InvalidValueError, OutputPathError, check_output_path
    from fieldgrid.operator.export import ExportError

    for option, suffixes in SUFFIXES.items():
        path = getattr(args, option)
        if path is None:
            continue
        if Path(path).suffix.lower() not in suffixes:
            raise ExportError(
                f"--{option} {path}: name the file {' or '.join(suffixes)} "
                f"(it is written as {option.upper()})"
            )
        check_output_path(path)
    if args.taskdata is not None and not Path(args.taskdata).is_dir():
        raise OutputPathError(
            f"--taskdata {args.taskdata}: not a folder; create it first (TASKDATA/ is "
            "written in it)"
        )
    if args.taskdata_cell is not None and not args.taskdata_cell > 0:
        raise InvalidValueError(f"--taskdata-cell must be positive, got {args.taskdata_cell}")


def run(args: argparse.Namespace) -> int:
    """Rebuild the mirror (from ``--log`` or live) and write what was asked for."""
    from fieldgrid.area import format_summary
    from fieldgrid.commands.bus_options import node_options_from_namespace, open_bus_from_namespace
    from fieldgrid.operator.export import (
        ExportError,
        coverage_features,
        length_text,
        live_mirror,
        mirror_from_log,
        render_png,
        write_geojson,
        write_vector,
    )

    if not (args.png or args.geojson or args.shp or args.gpkg or args.taskdata):
        raise ExportError(
            "nothing to write: pass --png, --geojson, --shp, --gpkg and/or --taskdata"
        )
    if args.layer and not args.png:
        raise ExportError("--layer draws a PNG: pass --png")
    _check_outputs(args)
    if args.log:
        result = mirror_from_log(
            args.log,
            ecu=args.ecu,
            subscriber=args.subscriber,
            progress=not args.no_progress and sys.stderr.isatty(),
        )
        if result.note:
            print(f"export: warning: {result.note}", file=sys.stderr)
        if result.mirror is None:
            raise ExportError(
                f"{args.log}: no tile summaries with a Layout among {result.frames} frames "
                f"({result.summaries} summaries)"
            )
        mirror, info = result.mirror, result.info
        source = (
            f"{result.summaries} summaries, ECU 0x{result.ecu:02X} -> 0x{result.subscriber:02X}"
        )
    else:
        options = node_options_from_namespace(args)
        with open_bus_from_namespace(args) as bus:
            mirror, info = live_mirror(
                bus, ecu=args.ecu, timeout_s=args.timeout, options=options, layer=args.layer
            )
        source = f"live, ECU 0x{info.ecu:02X}" if info.ecu is not None else "live"
    processed, overlap = mirror.coverage_area_m2()
    print(f"export: {format_summary(processed, overlap)} ({source})")
    print(f"export: {info.name_text()}, {info.time_text()}")
    assert mirror.layout is not None  # a mirror is exported only with its layout
    print(f"export: note: {info.area_note(processed, mirror.layout.summary_cell_m)}")
    # the outlines first: an unanchored map fails here, before any file is written
    features = coverage_features(mirror, info) if args.geojson or args.shp or args.gpkg else []
    # the TaskData tree too: too many polygons or too large a grid fail before any file
    taskdata = _taskdata_tree(args, mirror, info) if args.taskdata else None
    if args.png and args.layer:
        from fieldgrid.operator.layer_png import render_layer_png

        layer = render_layer_png(mirror, args.layer, args.png)
        states = ((1, "free"), (2, "occupied"), (3, "conflict"))
        counts = ", ".join(f"{what} {layer.counts[s]}" for s, what in states)
        print(
            f"export: wrote {args.png} (layer {args.layer}, {layer.width} x {layer.height} px, "
            f"{layer.tile_m:g} m a tile; tiles: {counts})"
        )
    elif args.png:
        drawn = render_png(mirror, args.png, args.scale_m_per_px, info)
        print(
            f"export: wrote {args.png} ({drawn.width} x {drawn.height} px, "
            f"{drawn.m_per_px:g} m/px, scale bar {length_text(drawn.scale_bar_m)})"
        )
    if args.geojson:
        doc = write_geojson(mirror, args.geojson, info, features)
        counts = ", ".join(
            f"{f['properties']['class']} {f['properties']['polygons']}" for f in doc["features"]
        )
        print(f"export: wrote {args.geojson} (polygons: {counts})")
    for path in (args.shp, args.gpkg):
        if path:
            write_vector(mirror, path, info, features)
            counts = ", ".join(f"{f.name} {f.properties['polygons']}" for f in features)
            print(f"export: wrote {path} (polygons: {counts})")
    if taskdata is not None:
        _write_taskdata(args, mirror, info, taskdata)
    return 0


def _taskdata_tree(args: argparse.Namespace, mirror: Any, info: Any) -> Any:
    from fieldgrid.operator.taskdata import taskdata_tree

    return taskdata_tree(mirror, info, form=args.taskdata_form, cell_m=args.taskdata_cell)


def _write_taskdata(args: argparse.Namespace, mirror: Any, info: Any, built: Any) -> None:
    from fieldgrid.operator.taskdata import write_taskdata

    written = write_taskdata(
        mirror,
        args.taskdata,
        info,
        form=args.taskdata_form,
        cell_m=args.taskdata_cell,
        built=built,
    )
    what = [f"total area {written.processed_m2:.0f} m²"]
    if args.taskdata_form != "grid":
        what.append(f"{written.polygons} treatment-zone polygons")
    if written.grid is not None:
        g = written.grid
        what.append(
            f"grid {g.columns} x {g.rows} cells of {g.cell_m:g} m, "
            f"{g.processed_cells} processed ({written.grid_path})"
        )
    print(f"export: wrote {written.xml_path} ({', '.join(what)})")
