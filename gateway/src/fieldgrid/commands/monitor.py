"""``fieldgrid monitor``: the ECU's state, in the operator terminal or as plain text / JSON."""

from __future__ import annotations

import argparse
import contextlib
import sys
from typing import TYPE_CHECKING

from fieldgrid.commands import CommandParser

if TYPE_CHECKING:
    from fieldgrid.operator.monitor import Monitor


def register(subparsers: argparse._SubParsersAction[CommandParser]) -> None:
    """Add the ``monitor`` subcommand."""
    subparsers.add_parser(
        "monitor",
        help="show the ECU's processed area, sections and health live",
        description="Decode the fieldgrid ECU's messages and show its state. Exit status 1 "
        "when nothing was heard from the ECU.",
    ).defer_arguments(_add_arguments)


def _add_arguments(parser: CommandParser) -> None:
    from fieldgrid.commands.bus_options import add_bus_arguments, add_node_arguments

    parser.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="stop after S seconds (default: until Ctrl-C); implies --plain",
    )
    parser.add_argument(
        "--plain",
        action="store_true",
        help="plain text (a block redrawn in place on a terminal) instead of the full-screen "
        "operator terminal; the default when stdout is not a terminal",
    )
    parser.add_argument(
        "--json",
        action="store_true",
        help="one JSON object per decoded ECU message on stdout (null for a value that is "
        "not available or an error)",
    )
    parser.add_argument(
        "--lines",
        action="store_true",
        help="print a status line every --interval s instead of redrawing",
    )
    parser.add_argument("--interval", type=float, default=0.5, help="status refresh, s")
    parser.add_argument(
        "--listen-only",
        action="store_true",
        help="operator terminal: do not claim an address nor subscribe to the ECU's tiles "
        "(the map only from its transfers to another gateway); the plain modes always only "
        "listen",
    )
    add_bus_arguments(parser)
    add_node_arguments(parser)
    parser.set_defaults(func=run)


NO_ECU_EXIT = 1


def _no_ecu(monitor: Monitor) -> int:
    """0 when the ECU was heard; else say so on stderr and return :data:`NO_ECU_EXIT`."""
    if monitor.ecu_seen:
        return 0
    where = str(getattr(monitor.bus, "channel_info", "") or "the bus")
    print(
        f"fieldgrid monitor: no ECU seen on {where}: check the interface and channel, the "
        "bitrate, and that fieldgridd runs",
        file=sys.stderr,
    )
    return NO_ECU_EXIT


def run(args: argparse.Namespace) -> int:
    """Monitor until the duration ends or Ctrl-C; prints the summary line.

    Exit status 1 (and a line on stderr) when no frame of the ECU was heard.
    """
    from fieldgrid.commands.bus_options import open_bus_from_namespace
    from fieldgrid.operator.monitor import Monitor

    if args.json:
        mode = "json"
    elif args.lines or not sys.stdout.isatty():
        mode = "lines"
    elif args.plain or args.duration is not None:
        mode = "live"
    else:
        return _run_tui(args)
    with open_bus_from_namespace(args) as bus:
        monitor = Monitor(bus, mode=mode, interval_s=args.interval)
        with contextlib.suppress(KeyboardInterrupt):
            monitor.run(args.duration)
    print(monitor.summary(), file=sys.stderr if args.json else sys.stdout)
    return _no_ecu(monitor)


def _run_tui(args: argparse.Namespace) -> int:
    # textual is imported only here: the plain modes (HIL tests, demo) start faster
    from fieldgrid.commands.bus_options import node_options_from_namespace, open_bus_from_namespace
    from fieldgrid.operator.monitor import Monitor
    from fieldgrid.operator.tui import run_tui

    with open_bus_from_namespace(args) as bus:
        monitor = Monitor(bus, mode="quiet")
        run_tui(monitor, subscribe=not args.listen_only, options=node_options_from_namespace(args))
    print(monitor.summary())
    return _no_ecu(monitor)
