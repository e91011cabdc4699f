"""Operator monitor: decode the fieldgrid ECU's messages and show its state live.

The ECU is recognised by the source address of its FG_ messages (processed-area status,
diagnostics, bus health): no address is hard-coded, and heartbeats (which every ISO 11783
node sends) count only from that address. Its
NAME comes from the AddressClaimed with that source address; an AddressClaimed from 254 with
the ECU's NAME (or before any ECU is known) shows "cannot claim".

:class:`MonitorState` is the pure, clock-free part (feed it frames); :class:`Monitor` reads
a bus and renders.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TextIO

import can

from fieldgrid import j1939
from fieldgrid.bus import add_bus_arguments, open_bus_from_namespace
from fieldgrid.errors import MessageDecodeError
from fieldgrid.messages import DecodedFrame, MessageCodec
from fieldgrid.truth import format_summary

ECU_MESSAGES = ("FG_ProcessedAreaStatus", "FG_Diagnostics", "FG_BusHealth")
"""Messages that identify the ECU."""
HEARTBEAT = "Heartbeat"
ADDRESS_CLAIMED = "AddressClaimed"
AREA_NOT_AVAILABLE = 0xFFFFFF
HEARTBEAT_INITIAL = 251
HEARTBEAT_WRAP = 251  # 0..250
DEFAULT_SECTION_COUNT = 8


@dataclass
class MonitorState:
    """What the monitor knows about the ECU. ``feed`` costs O(1) per frame."""

    ecu_address: int | None = None
    names: dict[int, j1939.Name] = field(default_factory=dict)
    """NAME claimed by each source address seen."""
    cannot_claim: j1939.Name | None = None
    heartbeat_sequence: int | None = None
    heartbeat_count: int = 0
    heartbeat_gaps: int = 0
    """Heartbeats whose sequence did not follow the previous one."""
    heartbeat_period_s: float | None = None
    """Smoothed interval between the ECU's heartbeats."""
    last_heartbeat_at: float | None = None
    processed_m2: float | None = None
    overlap_m2: float | None = None
    sections_on: list[int] = field(default_factory=list)
    section_count: int = DEFAULT_SECTION_COUNT
    diagnostics: dict[str, float | int | str] = field(default_factory=dict)
    bus_health: dict[str, float | int | str] = field(default_factory=dict)
    frames_decoded: int = 0
    frames_malformed: int = 0

    @property
    def ecu_name(self) -> j1939.Name | None:
        """NAME claimed at the ECU's address, if seen."""
        return None if self.ecu_address is None else self.names.get(self.ecu_address)

    def _is_ecu(self, frame: DecodedFrame) -> bool:
        if frame.name in ECU_MESSAGES:
            self.ecu_address = frame.source
            return True
        if frame.name == HEARTBEAT:
            # Every ISO 11783 node sends heartbeats: only the one from the address the
            # fieldgrid messages come from is the ECU's.
            return self.ecu_address is not None and frame.source == self.ecu_address
        if frame.name == ADDRESS_CLAIMED:
            return self._claim(frame)
        return False

    def _claim(self, frame: DecodedFrame) -> bool:
        try:
            name = j1939.Name.from_signals(frame.signals)
        except (KeyError, ValueError):
            return False
        if frame.source == j1939.NULL_ADDRESS:
            ecu_name = self.ecu_name
            if ecu_name is None or ecu_name == name:
                self.cannot_claim = name
                if ecu_name is not None:
                    self.ecu_address = None
                return True
            return False
        self.names[frame.source] = name
        if self.cannot_claim == name:
            self.cannot_claim = None
            self.ecu_address = frame.source
        return frame.source == self.ecu_address

    def feed(self, frame: DecodedFrame) -> bool:
        """Update from one decoded frame; True when it was the ECU's (or its claim)."""
        if not self._is_ecu(frame):
            return False
        self.frames_decoded += 1
        signals = frame.signals
        if frame.name == HEARTBEAT and "HeartbeatSequence" in signals:
            self._heartbeat(int(signals["HeartbeatSequence"]), frame.timestamp)
        elif frame.name == "FG_ProcessedAreaStatus":
            area = int(signals["ProcessedArea"])
            overlap = int(signals["OverlapArea"])
            self.processed_m2 = None if area == AREA_NOT_AVAILABLE else float(area)
            self.overlap_m2 = None if overlap == AREA_NOT_AVAILABLE else float(overlap)
            self.sections_on = [int(signals[f"SectionOn_{i}"]) for i in range(1, 17)]
        elif frame.name == "FG_BusHealth":
            self.bus_health = dict(signals)
        elif frame.name == "FG_Diagnostics":
            self.diagnostics = dict(signals)
            count = int(signals["SectionCount"])
            if 1 <= count <= 16:
                self.section_count = count
        return True

    def _heartbeat(self, sequence: int, timestamp: float) -> None:
        previous = self.heartbeat_sequence
        if previous is not None and sequence != HEARTBEAT_INITIAL:
            expected = 0 if previous == HEARTBEAT_INITIAL else (previous + 1) % HEARTBEAT_WRAP
            if sequence != expected:
                self.heartbeat_gaps += 1
        if self.last_heartbeat_at is not None and timestamp > self.last_heartbeat_at:
            interval = timestamp - self.last_heartbeat_at
            self.heartbeat_period_s = (
                interval
                if self.heartbeat_period_s is None
                else 0.8 * self.heartbeat_period_s + 0.2 * interval
            )
        self.last_heartbeat_at = timestamp
        self.heartbeat_sequence = sequence
        self.heartbeat_count += 1

    # ------------------------------------------------------------------ rendering
    def section_bar(self) -> str:
        """``[##..####]``: section 1 leftmost, # on, . off, ? unknown."""
        if not self.sections_on:
            return "[" + "?" * self.section_count + "]"
        return (
            "[" + "".join("#" if on else "." for on in self.sections_on[: self.section_count]) + "]"
        )

    def status_lines(self) -> list[str]:
        """The live status block."""
        if self.ecu_address is not None:
            name = self.ecu_name
            ecu = f"ECU 0x{self.ecu_address:02X} NAME {name if name else '(no claim seen)'}"
        elif self.cannot_claim is not None:
            ecu = f"ECU cannot claim an address (NAME {self.cannot_claim})"
        else:
            ecu = "ECU not seen yet"
        if self.heartbeat_sequence is None:
            hb = "heartbeat -"
        else:
            period = (
                "-"
                if self.heartbeat_period_s is None
                else f"{self.heartbeat_period_s * 1000:.0f} ms"
            )
            hb = (
                f"heartbeat seq {self.heartbeat_sequence:3d} period {period} "
                f"({self.heartbeat_count} seen, {self.heartbeat_gaps} gaps)"
            )
        area = "processed n/a" if self.processed_m2 is None else self.summary_text()
        diag = self.diagnostics
        if diag:
            d = (
                f"rx malformed {diag.get('RxMalformed')} n/a {diag.get('RxNotAvailable')} "
                f"unknown {diag.get('RxUnknownPgn')} overruns {diag.get('DeadlineOverruns')} "
                f"pose {'ok' if diag.get('PoseValid') else 'invalid'} "
                f"mapping {'on' if diag.get('MappingActive') else 'off'}"
                + (" STORAGE FAULT" if diag.get("StorageFault") else "")
            )
        else:
            d = "diagnostics -"
        health = self.bus_health
        if health:
            d += (
                f" | bus rx-overflow {health.get('RxOverflow')} tx-failed {health.get('TxFailed')}"
                f" foreign-src {health.get('RxForeignSource')}"
            )
        return [ecu, hb, f"{area}  sections {self.section_bar()}", d]

    def summary_text(self) -> str:
        """``processed X m² (Y ha), overlap Z m² (P %)`` (0 where not known)."""
        return format_summary(self.processed_m2 or 0.0, self.overlap_m2 or 0.0)


def frame_to_json(frame: DecodedFrame) -> dict[str, Any]:
    """JSON-ready dict of one decoded ECU frame."""
    return {
        "t": frame.timestamp,
        "name": frame.name,
        "source": frame.source,
        "pgn": frame.id.pgn,
        "signals": frame.signals,
    }


class Monitor:
    """Read ``bus``, keep a :class:`MonitorState`, render it.

    Args:
        bus: the bus to listen on (only read).
        codec: DBC codec (default: the fieldgrid DBC).
        out: where status and JSON go.
        mode: ``"live"`` (redrawn block, for a terminal), ``"lines"`` (a status line every
            ``interval_s``), ``"json"`` (one object per ECU frame) or ``"quiet"``.
    """

    def __init__(
        self,
        bus: can.BusABC,
        *,
        codec: MessageCodec | None = None,
        out: TextIO | None = None,
        mode: str = "live",
        interval_s: float = 0.5,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        """Set up; reads nothing yet."""
        if mode not in ("live", "lines", "json", "quiet"):
            raise ValueError(f"unknown monitor mode {mode!r}")
        self.bus = bus
        self.codec = codec or MessageCodec()
        self.out = out if out is not None else sys.stdout
        self.mode = mode
        self.interval_s = interval_s
        self.state = MonitorState()
        self._clock = clock
        self._stop = threading.Event()
        self._drawn_lines = 0

    def stop(self) -> None:
        """Make :meth:`run` return soon (thread safe)."""
        self._stop.set()

    def handle(self, msg: can.Message) -> DecodedFrame | None:
        """Decode and feed one frame; returns it when it was the ECU's."""
        try:
            frame = self.codec.decode_frame(msg)
        except MessageDecodeError:
            # fieldgridd sends the heartbeat as 8 bytes (0xFF padded, like common ISOBUS
            # stacks); a node sending only the sequence byte decodes too
            frame = None
            if msg.arbitration_id >> 8 & 0x3FFFF == j1939.PGN_HEARTBEAT and msg.data:
                frame = self.codec.decode_frame(msg, allow_truncated=True)
            if frame is None:
                self.state.frames_malformed += 1
                return None
        if frame is None or not self.state.feed(frame):
            return None
        if self.mode == "json":
            self.out.write(json.dumps(frame_to_json(frame)) + "\n")
            self.out.flush()
        return frame

    def render(self) -> None:
        """Draw the status block once (live: in place on a terminal)."""
        lines = self.state.status_lines()
        if self.mode == "live":
            if self._drawn_lines:
                self.out.write(f"\x1b[{self._drawn_lines}F")
            self.out.write("".join(f"\x1b[2K{line}\n" for line in lines))
            self._drawn_lines = len(lines)
        elif self.mode == "lines":
            self.out.write("monitor: " + " | ".join(lines) + "\n")
        self.out.flush()

    def run(self, duration_s: float | None = None) -> MonitorState:
        """Listen until ``duration_s`` passed (None: until :meth:`stop`) and return the state.

        Raises: what the bus's ``recv`` raises (``can.CanOperationError``).
        """
        start = self._clock()
        next_render = start
        while not self._stop.is_set():
            now = self._clock()
            if duration_s is not None and now - start >= duration_s:
                break
            if self.mode in ("live", "lines") and now >= next_render:
                self.render()
                next_render = now + self.interval_s
            msg = self.bus.recv(0.05)
            if msg is not None:
                self.handle(msg)
        if self.mode in ("live", "lines"):
            self.render()
        return self.state

    def summary(self) -> str:
        """``summary: processed ... m² (... ha), overlap ... m² (... %)``."""
        return f"summary: {self.state.summary_text()}"


# ---------------------------------------------------------------------- CLI
def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``monitor`` subcommand."""
    parser = subparsers.add_parser(
        "monitor",
        help="show the ECU's processed area, sections and health live",
        description="Decode the fieldgrid ECU's messages and show its state.",
    )
    parser.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="stop after S seconds (default: until Ctrl-C)",
    )
    parser.add_argument(
        "--json", action="store_true", help="one JSON object per decoded ECU message on stdout"
    )
    parser.add_argument(
        "--lines",
        action="store_true",
        help="print a status line every --interval s instead of redrawing",
    )
    parser.add_argument("--interval", type=float, default=0.5, help="status refresh, s")
    add_bus_arguments(parser)
    parser.set_defaults(func=_main)


def _main(args: argparse.Namespace) -> int:
    if args.json:
        mode = "json"
    elif args.lines or not sys.stdout.isatty():
        mode = "lines"
    else:
        mode = "live"
    with open_bus_from_namespace(args) as bus:
        monitor = Monitor(bus, mode=mode, interval_s=args.interval)
        with contextlib.suppress(KeyboardInterrupt):
            monitor.run(args.duration)
    print(monitor.summary(), file=sys.stderr if args.json else sys.stdout)
    return 0
