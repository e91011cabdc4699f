"""``fieldgrid gnss-bridge``: a serial GNSS receiver's NMEA 0183 onto the bus as NMEA 2000."""

from __future__ import annotations

import argparse
import sys

from fieldgrid.commands import CommandParser


def register(subparsers: argparse._SubParsersAction[CommandParser]) -> None:
    """Add the ``gnss-bridge`` subcommand."""
    subparsers.add_parser(
        "gnss-bridge",
        help="send a serial GNSS receiver's fixes (NMEA 0183) onto the bus as NMEA 2000",
        description=(
            "Read NMEA 0183 sentences (GGA, RMC, VTG, HDT, THS, GST) from a serial port and "
            "send PositionRapid 129025, GNSS Position Data 129029, COG & SOG 129026 and "
            "Vehicle Heading 127250 onto the bus, from an address the bridge claims: fixes "
            "for an ECU without a serial line. Bad sentences are counted and dropped. Exit "
            "status 1 when no sentence was heard."
        ),
    ).defer_arguments(_add_arguments)


def _add_arguments(parser: CommandParser) -> None:
    from fieldgrid.commands.bus_options import add_bus_arguments, add_node_arguments

    parser.add_argument(
        "--port", required=True, metavar="TTY", help="the receiver's serial port (/dev/ttyUSB0)"
    )
    parser.add_argument(
        "--baud", type=int, default=115200, metavar="N", help="its baud rate (default 115200)"
    )
    parser.add_argument(
        "--duration", type=float, default=None, metavar="S",
        help="stop after S seconds (default: until Ctrl-C)",
    )
    add_bus_arguments(parser)
    add_node_arguments(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Bridge until the duration ends or Ctrl-C; print the counters on stderr."""
    import serial

    from fieldgrid.commands.bus_options import node_options_from_namespace, open_bus_from_namespace
    from fieldgrid.operator.gnss_bridge import BridgeError, run_bridge
    from fieldgrid.protocol.node import GatewayNode

    options = node_options_from_namespace(args)
    try:
        port = serial.serial_for_url(args.port, baudrate=args.baud, timeout=0.1)
    except (serial.SerialException, ValueError) as exc:
        raise BridgeError(
            f"{args.port}: cannot open the GNSS port ({exc}); check that the receiver is "
            "plugged in, the port's name and that this user may open it (group dialout)"
        ) from exc
    with port:  # closed whatever fails after it
        bus = open_bus_from_namespace(args)
        try:
            node = GatewayNode(bus, options=options, purpose="gnss-bridge")
        except BaseException:
            bus.shutdown()  # else the node shuts it (once: slcan's shutdown is not idempotent)
            raise
        with node:
            counters = run_bridge(node, port, port_name=args.port, duration_s=args.duration)
    print(counters.line(), file=sys.stderr)
    if counters.sentences == 0:
        print(f"fieldgrid gnss-bridge: no NMEA sentence heard on {args.port}: check the baud "
              "rate and that the receiver outputs NMEA 0183", file=sys.stderr)
        return 1
    return 0
