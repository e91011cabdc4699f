"""``fieldgrid prior import``: a georeferenced raster into prior tiles of the ECU's map frame."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import TYPE_CHECKING

from fieldgrid.commands import CommandParser

if TYPE_CHECKING:
    from fieldgrid.maps.raster_import import ClassTable, RangeLayer
    from fieldgrid.protocol.geodesy import Geodetic

ENCODINGS = ("probability8", "log_odds16", "mass8")
"""--encoding's values (docs/maps.md, tile file): the first is the default."""


def register(subparsers: argparse._SubParsersAction[CommandParser]) -> None:
    """Add the ``prior`` subcommand (actions: import)."""
    prior = subparsers.add_parser(
        "prior",
        help="prior maps for the ECU's global layers (import: a georeferenced raster -> tiles)",
        description="Prior maps: tiles of the ECU's global layers made before the machine "
        "drives there (docs/maps.md).",
    )
    actions = prior.add_subparsers(
        dest="action", metavar="ACTION", required=True, parser_class=CommandParser,
        help="import (the only action so far)",
    )
    actions.add_parser(
        "import",
        help="reproject a GeoTIFF / PNG + world file into prior tiles of the map frame",
        description=(
            "Reproject a georeferenced raster (GeoTIFF in any CRS, PNG with a world file, or "
            "any raster GDAL reads) into the ECU's map frame (ENU at the datum) at the layer "
            "resolution and write DIR/tiles/<layer>/prior/<tx>_<ty>.tile. A class raster "
            "(--layers TABLE.toml: nearest pixel) gives each layer of the table; a continuous "
            "one (--layer NAME --range MIN MAX: bilinear) gives one layer. Cells outside the "
            "raster or on nodata stay unknown; only tiles with a known cell are written."
        ),
    ).defer_arguments(_add_import_arguments)


def _add_import_arguments(parser: CommandParser) -> None:
    parser.add_argument("raster", type=Path, metavar="FILE",
                        help="the raster (.tif, .png with .pgw/.pngw/.wld, ...)")
    parser.add_argument("--layers", type=Path, metavar="TABLE.toml",
                        help="class raster: the class -> layer table (docs/maps.md)")
    parser.add_argument("--layer", metavar="NAME",
                        help="continuous raster: the layer it becomes (needs --range)")
    parser.add_argument("--range", nargs=2, type=float, metavar=("MIN", "MAX"),
                        help="continuous: values MIN .. MAX map linearly onto --probability "
                        "(clamped beyond; MIN > MAX for a falling ramp)")
    parser.add_argument("--probability", nargs=2, type=float, metavar=("P_LO", "P_HI"),
                        default=None, help="continuous: the probabilities of MIN and MAX "
                        "(default 0.1 0.9)")
    parser.add_argument("--resolution", type=float, required=True, metavar="R",
                        help="the layer's cell size in metres (the ECU's grid resolution)")
    parser.add_argument("--datum", metavar="LAT,LON,HEIGHT",
                        help="the map datum: WGS84 degrees, ellipsoidal metres")
    parser.add_argument("--state-dir", type=Path, metavar="DIR",
                        help="take the datum from the ECU's DIR/map.datum instead")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR",
                        help="write DIR/tiles/<layer>/prior/ (an ECU state directory or a "
                        "folder to copy into one)")
    parser.add_argument("--encoding", default=ENCODINGS[0], metavar="|".join(ENCODINGS),
                        help=f"cell encoding of the tiles (default {ENCODINGS[0]}; mass8 for "
                        "evidence layers)")
    parser.add_argument("--band", type=int, default=1, metavar="N",
                        help="the raster band to read (default 1)")
    parser.add_argument("--crs", metavar="CRS",
                        help="the raster's CRS when it has none or a wrong one (EPSG:32632, "
                        "a WKT or PROJ string)")
    parser.add_argument("--transform", metavar="A,B,C,D,E,F",
                        help="the raster's affine transform when it has none: x = A col + "
                        "B row + C, y = D col + E row + F (C, F: the top-left corner)")
    parser.add_argument("--nodata", type=float, metavar="VALUE",
                        help="a raster value that means no data (default: the raster's own)")
    parser.add_argument("--replace", action="store_true",
                        help="replace the layers' existing prior tiles (others are refused)")
    parser.set_defaults(func=run_import)


def _numbers(text: str, option: str, count: int, form: str) -> list[float]:
    from fieldgrid.errors import InvalidValueError

    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise InvalidValueError(f"{option} {text!r}: use {form}")
    return values


def _datum(args: argparse.Namespace) -> Geodetic:
    from fieldgrid.errors import InvalidValueError
    from fieldgrid.maps.raster_import import DATUM_FILE, check_datum, read_datum_file
    from fieldgrid.protocol.geodesy import Geodetic

    if args.datum is not None and args.state_dir is not None:
        raise InvalidValueError("--datum and --state-dir both give the datum: pass one")
    if args.datum is not None:
        lat, lon, height = _numbers(args.datum, "--datum", 3,
                                    "LAT,LON,HEIGHT in degrees and metres, e.g. 48.1,11.5,520")
        return check_datum(Geodetic(lat, lon, height), "--datum")
    if args.state_dir is not None:
        return read_datum_file(args.state_dir / DATUM_FILE)
    raise InvalidValueError(
        "no datum: pass --datum LAT,LON,HEIGHT or --state-dir DIR (the ECU's map.datum)"
    )


def _rules(args: argparse.Namespace) -> ClassTable | RangeLayer:
    from fieldgrid.errors import InvalidValueError
    from fieldgrid.maps.raster_import import DEFAULT_P_RANGE, RangeLayer, load_class_table
    from fieldgrid.maps.tiles import check_layer_name

    if args.layers is not None:
        if args.layer is not None or args.range is not None or args.probability is not None:
            raise InvalidValueError("--layers (a class raster) takes no --layer, --range or "
                                    "--probability (a continuous raster's)")
        return load_class_table(args.layers)
    if args.layer is None:
        raise InvalidValueError("what is the raster? pass --layers TABLE.toml (classes) or "
                                "--layer NAME --range MIN MAX (continuous values)")
    if args.range is None:
        raise InvalidValueError(f"--layer {args.layer}: pass --range MIN MAX too (the values "
                                "that map onto --probability)")
    check_layer_name(args.layer)
    p_lo, p_hi = args.probability or DEFAULT_P_RANGE
    return RangeLayer(args.layer, args.range[0], args.range[1], p_lo, p_hi)


def run_import(args: argparse.Namespace) -> int:
    """Check every option, import, print the summary."""
    from fieldgrid.errors import InvalidValueError
    from fieldgrid.maps.raster_import import RasterOptions, import_raster
    from fieldgrid.maps.tiles import Encoding

    if args.encoding not in ENCODINGS:
        raise InvalidValueError(
            f"--encoding {args.encoding}: unknown; use one of {', '.join(ENCODINGS)}"
        )
    encoding = Encoding.from_label(args.encoding)
    rules = _rules(args)
    datum = _datum(args)
    out_datum = args.out / "map.datum"
    if args.state_dir is None and out_datum.is_file():  # --out is a state dir with its datum
        from fieldgrid.maps.raster_import import read_datum_file

        theirs = read_datum_file(out_datum)
        if theirs != datum:
            raise InvalidValueError(
                f"--datum {args.datum}: {out_datum} holds another datum ({theirs.latitude_deg}, "
                f"{theirs.longitude_deg}, {theirs.height_m}); pass --state-dir {args.out}"
            )
    transform = None
    if args.transform is not None:
        a, b, c, d, e, f = _numbers(args.transform, "--transform", 6,
                                    "A,B,C,D,E,F: x = A col + B row + C, y = D col + E row + F")
        transform = (a, b, c, d, e, f)
    options = RasterOptions(band=args.band, crs=args.crs, transform=transform,
                            nodata=args.nodata)
    summary = import_raster(args.raster, rules, resolution_m=args.resolution, datum=datum,
                            out_dir=args.out, encoding=encoding, options=options,
                            replace=args.replace)
    print(f"prior import: {args.raster} ({summary.crs}) -> {args.out}/tiles, "
          f"{summary.resolution_m:g} m cells, {summary.encoding.label}, datum "
          f"{datum.latitude_deg:.9f}, {datum.longitude_deg:.9f}, {datum.height_m:.2f} m")
    for layer in summary.layers:
        print(f"prior import: layer {layer.name}: {layer.tiles} tiles, {layer.known_cells} known "
              f"cells ({layer.known_cells * summary.resolution_m ** 2 / 1e4:.2f} ha), "
              f"{layer.bytes} bytes")
    total = sum(s.bytes for s in summary.layers)
    removed = f", {summary.removed} old tiles removed" if summary.removed else ""
    print(f"prior import: {sum(s.tiles for s in summary.layers)} tiles, {total} bytes in "
          f"{summary.seconds:.2f} s{removed}")
    return 0
