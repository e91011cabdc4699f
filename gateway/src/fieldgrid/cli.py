"""The ``fieldgrid`` command: one entry point, one module per subcommand in fieldgrid.commands.

A subcommand is a module with ``register(subparsers)`` that adds its parser, defers its
arguments (:meth:`fieldgrid.commands.CommandParser.defer_arguments`) and there sets ``func``
(``func(args) -> exit code``); add its import path to :data:`SUBCOMMANDS`. Only this module
and ``__main__`` import the commands.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from fieldgrid import __version__
from fieldgrid.commands import CommandParser
from fieldgrid.errors import FieldgridError

SUBCOMMANDS: tuple[str, ...] = (
    "fieldgrid.commands.sim",
    "fieldgrid.commands.monitor",
    "fieldgrid.commands.demo",
    "fieldgrid.commands.export",
    "fieldgrid.commands.recording",
    "fieldgrid.commands.field",
)


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="fieldgrid",
        description="fieldgrid gateway: simulator, monitor and demo for the fieldgrid ECU.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    subparsers = parser.add_subparsers(
        dest="command", metavar="COMMAND", required=True, parser_class=CommandParser
    )
    for module_name in SUBCOMMANDS:
        importlib.import_module(module_name).register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code (1 for an error, 2 for bad usage, 130 for Ctrl-C)."""
    arguments = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(arguments)
    args.argv = arguments
    try:
        code: int = args.func(args)
    except (FieldgridError, ValueError, KeyError) as exc:
        print(f"fieldgrid {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    return code
