"""``fieldgrid vt``: the ECU's ISOBUS VT object pool: generate it (``pool``), view it (``show``).

``pool``: the ``.fgvp`` file for an ECU configuration (docs/isobus-vt.md, The object pool);
``show``: a pool's mask and its soft keys as the VT shows them, with the ECU's updates
applied, as a PNG or in the terminal.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path

from fieldgrid.commands import CommandParser
from fieldgrid.errors import InvalidValueError


def register(subparsers: argparse._SubParsersAction[CommandParser]) -> None:
    """Add the ``vt`` subcommand (actions: pool, show)."""
    vt = subparsers.add_parser(
        "vt",
        help="the ECU's ISOBUS VT object pool (generate it from the configuration, view it)",
        description="The object pool the ECU uploads to the tractor's Universal Terminal "
        "(ISO 11783-6; docs/isobus-vt.md).",
    )
    actions = vt.add_subparsers(
        dest="action", metavar="ACTION", required=True, parser_class=CommandParser,
        help="pool or show",
    )
    actions.add_parser(
        "pool",
        help="generate the .fgvp pool file for an ECU configuration",
        description=(
            "Lay out the VT object pool for the ECU's configuration (its sections from "
            "implement.section_widths_m) and write it as a .fgvp file: the header the "
            "firmware checks, then the ISO 11783-6 objects. Prints the objects by type, the "
            "pool's size and its version label. The same configuration gives the same bytes."
        ),
    ).defer_arguments(_add_pool_arguments)
    actions.add_parser(
        "show",
        help="draw a pool's mask and its soft keys as the VT shows them (PNG or terminal)",
        description=(
            "Decode a pool (.fgvp, or a raw .iop pool) and draw its active data mask, or "
            "--mask ID, with its soft keys in a column on the right and the values of "
            "--values FILE.json applied: {\"object id\": value} for Number / String "
            "Variables (the ECU's Change Numeric / String Value) and, for rectangles, the "
            "fill attributes object (Change Attribute AID 5). Writes "
            "--png OUT.png, else prints a coarse view and the texts to the terminal."
        ),
    ).defer_arguments(_add_show_arguments)


def _add_pool_arguments(parser: CommandParser) -> None:
    parser.add_argument("--config", type=Path, metavar="FILE",
                        help="the ECU's TOML configuration (default: the defaults)")
    parser.add_argument("--mask-size", type=int, default=480, metavar="PX",
                        help="the data mask's side it is laid out for, pixels (default 480)")
    parser.add_argument("--picture-side", type=int, default=16, metavar="G",
                        help="coverage picture side in cells, 4 .. 24 (default 16)")
    parser.add_argument("--vt-version", type=int, metavar="N",
                        help="VT version recorded in the header, 3 .. 6 (default: the "
                        "lowest the objects need, 3)")
    parser.add_argument("-o", "--out", type=Path, required=True, metavar="OUT.fgvp",
                        help="the file to write")
    parser.set_defaults(func=_run_pool)


def _add_show_arguments(parser: CommandParser) -> None:
    parser.add_argument("pool", type=Path, metavar="POOL",
                        help="a .fgvp file or a raw object pool (.iop)")
    parser.add_argument("--mask", type=int, metavar="ID",
                        help="the Data Mask or Alarm Mask to draw (default: the active one)")
    parser.add_argument("--values", type=Path, metavar="FILE.json",
                        help="object values to apply: {\"5000\": 12345, \"4100\": 7002}")
    parser.add_argument("--mask-size", type=int, metavar="PX",
                        help="the mask's side, pixels (default: the .fgvp header's, 480 "
                        "for a raw pool)")
    parser.add_argument("--png", type=Path, metavar="OUT.png",
                        help="write a PNG instead of the terminal view")
    parser.set_defaults(func=_run_show)


def _run_pool(args: argparse.Namespace) -> int:
    from fieldgrid.isobus.vt_objects import OBJECT_TYPES, decode_pool
    from fieldgrid.isobus.vt_pool import (
        MAX_POOL_SIZE,
        PoolConfig,
        PoolOptions,
        config_from_toml,
        generate,
    )

    config = config_from_toml(args.config) if args.config else PoolConfig()
    pool = generate(config, PoolOptions(mask_size=args.mask_size,
                                        picture_side=args.picture_side,
                                        vt_version=args.vt_version))
    if not args.out.parent.is_dir():
        raise InvalidValueError(f"{args.out}: its folder does not exist")
    args.out.write_bytes(pool.to_bytes())
    kinds = Counter(type(o).TYPE for o in decode_pool(pool.pool).values())
    for kind in sorted(kinds):
        print(f"{kinds[kind]:5d}  {OBJECT_TYPES[kind].NAME}")
    print(f"{sum(kinds.values())} objects, pool {len(pool.pool)} bytes (at most "
          f"{MAX_POOL_SIZE}), {pool.sections} sections, picture {pool.picture_side} x "
          f"{pool.picture_side}, mask {pool.mask_size} px, VT version {pool.vt_version}, "
          f"label {pool.label}")
    print(f"wrote {args.out}")
    return 0


def _run_show(args: argparse.Namespace) -> int:
    from rich.console import Console

    from fieldgrid.isobus.vt_objects import decode_pool
    from fieldgrid.isobus.vt_pool import read_pool
    from fieldgrid.isobus.vt_render import print_terminal, render

    header, data = read_pool(args.pool)
    objects = decode_pool(data)
    values: dict[int, int | str] = {}
    if args.values:
        try:
            raw = json.loads(args.values.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise InvalidValueError(f"{args.values}: not JSON: {exc}") from None
        if not isinstance(raw, dict) or not all(
                isinstance(v, int | str) and not isinstance(v, bool) for v in raw.values()):
            raise InvalidValueError(f"{args.values}: wanted an object of ID: integer or text")
        try:
            values = {int(k): v for k, v in raw.items()}
        except ValueError:
            raise InvalidValueError(f"{args.values}: a key is not an object ID") from None
    size = args.mask_size or (header.mask_size if header else 480)
    image, texts = render(objects, args.mask, values, mask_size=size)
    if args.png:
        if not args.png.parent.is_dir():
            raise InvalidValueError(f"{args.png}: its folder does not exist")
        image.save(args.png)
        print(f"wrote {args.png}")
    else:
        print_terminal(image, texts, Console(highlight=False))
    if header:
        print(f"label {header.label}, {len(data)} bytes, {len(objects)} objects")
    return 0
