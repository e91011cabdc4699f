"""``fieldgrid decode``: a bus log's frames decoded by the DBC, matched by PGN.

The DBC's ids carry example source addresses; the ECU's address can change (an address
contention, another configuration), and a PDU1 frame carries its destination. So frames are
looked up by PGN alone (:meth:`fieldgrid.protocol.messages.MessageCodec.decode_frame`) and
every source decodes. Multi-packet messages (tile summaries, a DM1 with several faults) are
not single DBC frames and are counted, not decoded.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from fieldgrid.commands import CommandParser


def register(subparsers: argparse._SubParsersAction[CommandParser]) -> None:
    """Add the ``decode`` subcommand."""
    subparsers.add_parser(
        "decode",
        help="print a bus log's frames decoded by the DBC (matched by PGN, any address)",
        description="Decode every frame of a bus log (.log, .asc, .blf) that the DBC defines, "
        "matched by its PGN, whatever the source address: one line per frame (time, source, "
        "message, signals), or JSON lines. Not-available values print as their name.",
    ).defer_arguments(_add_arguments)


def _add_arguments(parser: CommandParser) -> None:
    parser.add_argument("input", metavar="LOG", help="bus log to read: .log, .asc or .blf")
    parser.add_argument(
        "--message",
        action="append",
        default=None,
        metavar="NAME",
        help="only this DBC message (repeatable), e.g. FG_ProcessedAreaStatus",
    )
    parser.add_argument(
        "--source",
        type=lambda v: int(v, 0),
        default=None,
        metavar="ADDR",
        help="only frames from this source address (e.g. 0x80)",
    )
    parser.add_argument("--json", action="store_true", help="one JSON object per frame")
    parser.add_argument(
        "--raw", action="store_true", help="scaled numbers also for named values (no choices)"
    )
    parser.set_defaults(func=run)


def _value(value: Any) -> Any:
    """A signal value as JSON or text shows it: a named value by its name."""
    return value if isinstance(value, int | float) else str(value)


def run(args: argparse.Namespace) -> int:
    """Decode and print; a count line on stderr at the end."""
    from fieldgrid.errors import InvalidValueError, MessageDecodeError
    from fieldgrid.operator.recording import LogFile
    from fieldgrid.protocol.messages import MessageCodec

    codec = MessageCodec()
    for name in args.message or ():
        if name not in codec.names:
            raise InvalidValueError(f"--message {name}: no such message in {codec.path}")
    log = LogFile(args.input)
    decoded = unknown = bad = 0
    out = sys.stdout
    for msg in log:
        try:
            frame = codec.decode_frame(msg, decode_choices=not args.raw)
        except MessageDecodeError:
            bad += 1
            continue
        if frame is None:
            unknown += 1
            continue
        if (args.source is not None and frame.source != args.source) or (
            args.message and frame.name not in args.message
        ):
            continue
        decoded += 1
        signals = {k: _value(v) for k, v in frame.signals.items()}
        if args.json:
            record = {"t": frame.timestamp, "source": frame.source, "name": frame.name}
            out.write(json.dumps({**record, "signals": signals}) + "\n")
        else:
            text = " ".join(f"{k}={v}" for k, v in signals.items())
            out.write(f"{frame.timestamp:.6f} 0x{frame.source:02X} {frame.name} {text}\n")
    if log.note:
        print(f"decode: warning: {log.note}", file=sys.stderr)
    print(
        f"decode: {log.frames} frames, {decoded} decoded, {unknown} not single DBC frames, "
        f"{bad} undecodable",
        file=sys.stderr,
    )
    return 0
