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
from fieldgrid.errors import error_line

SUBCOMMANDS: tuple[str, ...] = (
    "fieldgrid.commands.sim",
    "fieldgrid.commands.monitor",
    "fieldgrid.commands.demo",
    "fieldgrid.commands.export",
    "fieldgrid.commands.recording",
    "fieldgrid.commands.decode",
    "fieldgrid.commands.field",
    "fieldgrid.commands.gnss_bridge",
    "fieldgrid.commands.config",
    "fieldgrid.commands.prior",
    "fieldgrid.commands.vt",
)


class _CommandListFormatter(argparse.HelpFormatter):
    """argparse's formatter, but the help column leaves room for the commands' indent.

    argparse measures the command names without the indent it prints them with, so a name
    longer than the others by less than the indent (``gnss-bridge``) broke onto its own line.
    """

    def add_argument(self, action: argparse.Action) -> None:
        """As argparse, then widen the column by the commands' indent."""
        super().add_argument(action)
        names = [c.dest for c in getattr(action, "_choices_actions", [])]
        if names and action.help is not argparse.SUPPRESS:
            indented = max(map(len, names)) + self._current_indent + self._indent_increment
            self._action_max_length = max(self._action_max_length, indented)


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="fieldgrid",
        formatter_class=_CommandListFormatter,
        description="fieldgrid gateway: the operator's and integrator's tools for the fieldgrid "
        "mapping ECU on an ISOBUS (J1939).",
        epilog="`fieldgrid COMMAND --help` shows a command's options. Every command that uses "
        "a bus takes python-can's -i/--interface -c/--channel -b/--bitrate flags.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    subparsers = parser.add_subparsers(
        dest="command", metavar="COMMAND", required=True, parser_class=CommandParser
    )
    for module_name in SUBCOMMANDS:
        importlib.import_module(module_name).register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code (1 for an error, 2 for bad usage, 130 for Ctrl-C).

    An error a user can fix (:func:`fieldgrid.errors.error_line`) is one line on stderr,
    ``fieldgrid COMMAND: error: ...``, never a traceback.
    """
    arguments = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(arguments)
    args.argv = arguments
    try:
        code: int = args.func(args)
    except KeyboardInterrupt:
        return 130
    except Exception as exc:
        line = error_line(exc, bus_name(args))
        if line is None:  # a bug: keep the traceback
            raise
        print(f"fieldgrid {args.command}: error: {line}", file=sys.stderr)
        return 1
    return code


def bus_name(args: argparse.Namespace) -> str:
    """``bus socketcan can0`` from the parsed bus flags; what a config file gave is unnamed."""
    given = (getattr(args, "interface", None), getattr(args, "channel", None))
    named = [str(v) for v in given if v is not None]
    return "bus " + " ".join(named) if named else "the CAN bus"
