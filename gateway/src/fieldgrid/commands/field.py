"""``fieldgrid field new``: the ECU archives its processed-area map and starts a new field."""

from __future__ import annotations

import argparse

from fieldgrid.commands import CommandParser


def register(subparsers: argparse._SubParsersAction[CommandParser]) -> None:
    """Add the ``field`` subcommand."""
    field = subparsers.add_parser(
        "field",
        help="field / job commands to the ECU (new: archive the map, start a new field)",
        description="Field / job commands to the ECU.",
    )
    actions = field.add_subparsers(
        dest="action", metavar="ACTION", required=True, parser_class=CommandParser
    )
    actions.add_parser(
        "new",
        help="archive the ECU's processed-area map and start an empty one",
        description=(
            "Send the new field command: the ECU keeps its current processed-area map as an "
            "archive on its own storage and starts the new field with an empty map. Prints the "
            "ECU's answer (the archive's number, or why it refused). Exit status: 0 "
            "acknowledged, 1 refused or no answer."
        ),
    ).defer_arguments(_add_arguments)


def _add_arguments(parser: CommandParser) -> None:
    from fieldgrid.commands.bus_options import add_bus_arguments

    parser.add_argument(
        "--ecu",
        type=lambda v: int(v, 0),
        default=None,
        metavar="ADDR",
        help="ECU source address (default: the one found on the bus)",
    )
    parser.add_argument(
        "--timeout",
        type=float,
        default=5.0,
        metavar="S",
        help="seconds to wait for the ECU and for its answer (default 5)",
    )
    add_bus_arguments(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Send the command, print the answer: 0 for an ACK, 1 for a NACK (no answer raises)."""
    from fieldgrid.commands.bus_options import open_bus_from_namespace
    from fieldgrid.protocol.field_command import start_new_field
    from fieldgrid.protocol.node import GatewayNode

    with GatewayNode(open_bus_from_namespace(args)) as node:
        answer = start_new_field(node, ecu=args.ecu, timeout=args.timeout)
    print(answer.text())
    return 0 if answer.accepted else 1
