"""``fieldgrid record`` / ``replay``: bus logs in candump ``.log``, ``.asc`` or ``.blf``."""

from __future__ import annotations

import argparse
import contextlib
import sys
from typing import Any

from fieldgrid.commands import CommandParser


def register(subparsers: argparse._SubParsersAction[CommandParser]) -> None:
    """Add the ``record`` and ``replay`` subcommands."""
    subparsers.add_parser(
        "record",
        help="record every frame on the bus to a .log/.asc/.blf file",
        description="Record every frame heard on the bus (candump .log, Vector .asc or .blf, "
        "by the file's suffix). Unless --no-subscribe, the recorder is a quiet gateway node: "
        "it claims an address and subscribes to the ECU's tile summaries, and logs its own "
        "frames too, so the log exports on its own. The file is flushed every second; "
        "Ctrl-C or SIGTERM ends the recording with the file closed.",
    ).defer_arguments(_add_record_arguments)
    subparsers.add_parser(
        "replay",
        help="send the frames of a .log/.asc/.blf file with their recorded timing",
        description="Replay a bus log: every frame with its id, dlc and data, spaced as "
        "recorded (divided by --speed). Error frames are skipped.",
    ).defer_arguments(_add_replay_arguments)


def _add_record_arguments(record: CommandParser) -> None:
    from fieldgrid.commands.bus_options import add_bus_arguments

    record.add_argument("output", metavar="OUT", help="file to write: OUT.log, OUT.asc or OUT.blf")
    from fieldgrid.commands.bus_options import add_node_arguments

    record.add_argument(
        "--duration", type=float, default=None, metavar="S", help="stop after S seconds"
    )
    record.add_argument(
        "--no-subscribe",
        action="store_true",
        help="only listen: claim no address, subscribe to nothing (the log exports only if "
        "another gateway subscribed meanwhile)",
    )
    add_bus_arguments(record)
    add_node_arguments(record)
    record.set_defaults(func=run_record)


def _add_replay_arguments(replay: CommandParser) -> None:
    from fieldgrid.commands.bus_options import add_bus_arguments

    replay.add_argument("input", metavar="IN", help="file to read: IN.log, IN.asc or IN.blf")
    replay.add_argument(
        "--speed",
        type=float,
        default=1.0,
        metavar="X",
        help="time factor: 2 replays twice as fast, 0 as fast as possible (default 1)",
    )
    replay.add_argument("--loop", action="store_true", help="start over at the end until Ctrl-C")
    replay.add_argument(
        "--skip",
        type=float,
        default=60.0,
        metavar="S",
        help="shorten gaps longer than S seconds to S (default 60)",
    )
    add_bus_arguments(replay)
    replay.set_defaults(func=run_replay)


def run_record(args: argparse.Namespace) -> int:
    """Record until the duration ends, Ctrl-C or SIGTERM; prints the frame count."""
    from fieldgrid.commands.bus_options import node_options_from_namespace, open_bus_from_namespace
    from fieldgrid.errors import check_output_path
    from fieldgrid.operator.recording import Recorder, log_format, stop_on_signals
    from fieldgrid.protocol.node import GatewayNode

    log_format(args.output)  # before opening the bus
    check_output_path(args.output)  # a missing folder is a mistyped path: not created
    options = None if args.no_subscribe else node_options_from_namespace(args)
    with open_bus_from_namespace(args) as bus:
        node = None
        if options is not None:
            node = GatewayNode(bus, options=options, purpose="record")
            node.subscribe()  # sent once the address is claimed and the ECU seen
        recorder = Recorder(
            bus, args.output, node=node, warn=lambda text: print(f"record: {text}", file=sys.stderr)
        )
        with stop_on_signals(recorder.stop):
            frames = recorder.run(args.duration)
    text = f"record: {frames} frames written to {args.output}"
    if node is not None:
        with node.lock:
            core = node.core
            where = "cannot claim" if core.address is None else f"0x{core.address:02X}"
            summaries = core.counters.summaries
        text += f" ({recorder.sent} sent by the recorder at {where}, {summaries} summaries)"
    print(text)
    return 0


def run_replay(args: argparse.Namespace) -> int:
    """Replay the log (a progress bar on a terminal); prints the result on stderr."""
    from rich.console import Console

    from fieldgrid.commands.bus_options import open_bus_from_namespace
    from fieldgrid.operator.recording import LogFile, Replayer, RichProgress, stop_on_signals

    err = sys.stderr
    log = LogFile(args.input)
    total = sum(1 for _ in log)  # before opening the bus: a bad file fails first
    if log.note:
        print(f"replay: warning: {log.note}", file=err)
    with open_bus_from_namespace(args) as bus:
        progress: Any = RichProgress(Console(file=err)) if err.isatty() else None
        replayer = Replayer(
            bus, args.input, speed=args.speed, loop=args.loop, skip_s=args.skip, progress=progress
        )

        def interrupt() -> None:
            # MessageSync may sleep up to --skip seconds: raise to cut the sleep short
            replayer.stop()
            raise KeyboardInterrupt

        with stop_on_signals(interrupt), progress or contextlib.nullcontext():
            result = replayer.run(total)
    print(result.summary(), file=err)
    return 0
