"""``fieldgrid record`` / ``fieldgrid replay``: bus logs in candump ``.log``, ``.asc`` or ``.blf``.

:class:`Recorder` writes every frame heard on a bus through python-can's :class:`can.Logger`
(the format follows the file suffix), flushed every second. It may run a gateway node that
subscribes to the ECU (``fieldgrid record`` does unless ``--no-subscribe``): then the node's
own frames are logged too (as Tx), so the log holds whole transfers of the ECU's tile
summaries and exports on its own.

:class:`LogFile` reads a log through python-can's readers, with one-line errors that name
the file (and line) and a note for a BLF that was cut off. :class:`Replayer` sends every
frame of a log (id, flags, dlc, data) with the recorded timing through
:class:`can.MessageSync`, the time between frames divided by a speed factor. Error frames
are not sent (no bus can transmit one); they are counted as skipped.
"""

from __future__ import annotations

import contextlib
import copy
import os
import queue
import signal
import struct
import sys
import threading
import time
import zlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any, TextIO

import can
from can.io.blf import BLFParseError, BLFReader
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from fieldgrid.errors import InvalidValueError, LogReadError

if TYPE_CHECKING:
    from fieldgrid.protocol.node import GatewayNode

SUFFIXES = (".log", ".asc", ".blf")
"""Log formats: candump ``-L`` text, Vector ASCII, Vector binary."""
NUMBERED_CHANNEL_SUFFIXES = (".asc", ".blf")
"""Formats that number channels (1, 2, ...) instead of naming them."""
RECV_POLL_S = 0.1
"""Longest wait in ``recv``: how soon a stop request is noticed while the bus is quiet."""
FLUSH_INTERVAL_S = 1.0
"""A recording killed outright (SIGKILL, power cut) loses at most this much of its end."""


def log_format(path: str | Path) -> str:
    """The suffix of ``path`` (``.log``, ``.asc`` or ``.blf``), lower case.

    Raises:
        ValueError: another suffix.
    """
    suffix = Path(path).suffix.lower()
    if suffix not in SUFFIXES:
        raise InvalidValueError(
            f"{path}: unsupported log format {suffix or '(none)'!r}; use one of "
            + ", ".join(SUFFIXES)
        )
    return suffix


@contextlib.contextmanager
def stop_on_signals(stop: Callable[[], None]) -> Iterator[None]:
    """Call ``stop`` on SIGINT or SIGTERM while inside the block; restores the old handlers.

    Outside the main thread (where Python cannot install handlers) this does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(_signum: int, _frame: FrameType | None) -> None:
        stop()

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


# ---------------------------------------------------------------------- record
class Recorder:
    """Write every frame heard on ``bus`` to ``path`` (format by suffix), flushed every second.

    Without ``node`` the recorder only listens. With one (a
    :class:`~fieldgrid.protocol.node.GatewayNode` on ``bus``, subscribed or not, not started)
    it runs that node for the recording and logs every frame the node receives and every
    frame it sends (marked Tx: no bus hands a node its own frames back), so the transfers of
    a subscription to it can be reassembled from the log; the node is unsubscribed and stopped
    at the end (the bus stays open).

    The file is flushed (and synced to disk) at least every ``flush_interval_s``, BLF's open
    container included (python-can's BLFWriter otherwise holds up to
    ``max_container_size``, 128 KiB, before it writes anything): a recording killed outright
    keeps everything but its last ``flush_interval_s``.

    Args:
        bus: the bus to listen on (only read; not shut down here).
        path: ``.log``, ``.asc`` or ``.blf`` file, overwritten.
        node: the gateway node to run, or None.
        flush_interval_s: longest time a written frame stays in memory.
        warn: called with each new address-claim problem of the node (one line).
        clock: monotonic clock for ``duration_s`` and the flushes.

    Raises (constructor): ValueError for an unsupported suffix or a non-positive interval.
    """

    def __init__(
        self,
        bus: can.BusABC,
        path: str | Path,
        *,
        node: GatewayNode | None = None,
        flush_interval_s: float = FLUSH_INTERVAL_S,
        warn: Callable[[str], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        """Check the format; opens nothing yet."""
        if not flush_interval_s > 0:
            raise InvalidValueError(f"flush_interval_s must be > 0, not {flush_interval_s}")
        self.bus = bus
        self.path = Path(path)
        self.format = log_format(self.path)
        self.node = node
        self.flush_interval_s = flush_interval_s
        self.frames = 0
        """Frames written so far (monotonic)."""
        self.sent = 0
        """Of those, frames the node sent."""
        self.flushes = 0
        self._warn = warn
        self._clock = clock
        self._stop = threading.Event()
        self._heard: queue.SimpleQueue[can.Message] = queue.SimpleQueue()
        if node is not None:
            node.add_frame_listener(self._heard.put)
            node.add_transmit_listener(self._heard.put)

    def stop(self) -> None:
        """Make :meth:`run` return within about ``RECV_POLL_S`` (thread and signal safe)."""
        self._stop.set()

    def _prepare(self, msg: can.Message) -> can.Message:
        # ASC and BLF number their channels: python-can turns a named channel into the
        # digits it ends with (udp_multicast's "239.74.163.2" would become channel 3), so
        # a single-bus recording is written as channel 1. candump logs keep the name unless
        # it would break the line's fields.
        # A copy when it changes: the node's listeners share the frame.
        channel = msg.channel
        if self.format in NUMBERED_CHANNEL_SUFFIXES:
            drop = not isinstance(channel, int)
        else:
            drop = isinstance(channel, str) and (not channel or any(c.isspace() for c in channel))
        if not drop or channel is None:
            return msg
        written = copy.copy(msg)
        written.channel = None
        return written

    def _next(self, timeout: float) -> can.Message | None:
        if self.node is None:
            return self.bus.recv(timeout)
        try:
            return self._heard.get(timeout=timeout)
        except queue.Empty:
            return None

    def _flush(self, writer: can.io.generic.MessageWriter) -> None:
        if isinstance(writer, can.BLFWriter):
            writer._flush()  # private, but the only way to write BLF's open container
        file = getattr(writer, "file", None)
        if file is not None:
            file.flush()
            os.fsync(file.fileno())
        self.flushes += 1

    def _check_node(self, reported: str | None) -> str | None:
        assert self.node is not None
        with self.node.lock:
            problem = self.node.core.problem
        if problem != reported and problem is not None and self._warn is not None:
            self._warn(problem)
        return problem

    def run(self, duration_s: float | None = None) -> int:
        """Record until ``duration_s`` passed or :meth:`stop`; returns the frame count.

        The file is complete and closed when this returns (also when ``recv`` raises).

        Raises: what the bus's ``recv`` raises (in the node's thread too), OSError when the
        file cannot be written.
        """
        start = self._clock()
        next_flush = start + self.flush_interval_s
        reported: str | None = None
        with can.Logger(self.path) as logger:
            if self.node is not None:
                self.node.start()
            try:
                while not self._stop.is_set():
                    now = self._clock()
                    if now >= next_flush:
                        self._flush(logger)
                        next_flush = now + self.flush_interval_s
                    timeout = min(RECV_POLL_S, max(0.0, next_flush - now))
                    if duration_s is not None:
                        left = duration_s - (now - start)
                        if left <= 0:
                            break
                        timeout = min(timeout, left)
                    msg = self._next(timeout)
                    if msg is not None:
                        logger(self._prepare(msg))
                        self.frames += 1
                        self.sent += not msg.is_rx
                    if self.node is not None:
                        if self.node.failure is not None:
                            raise self.node.failure
                        reported = self._check_node(reported)
            finally:
                if self.node is not None:
                    self.node.unsubscribe()
                    self.node.stop()
                    while not self._heard.empty():  # what came before the thread stopped
                        msg = self._heard.get_nowait()
                        logger(self._prepare(msg))
                        self.frames += 1
                        self.sent += not msg.is_rx
        return self.frames


# ---------------------------------------------------------------------- reading
TEXT_FORMATS = {".log": ("candump -L", "'(TIME) IFACE ID#DATA'"), ".asc": ("Vector ASC", "")}
"""Text log suffix -> (format name, what a line looks like) for the one-line errors."""


class _CountedLines:
    """A text file whose line iteration counts lines, so a parse error can name its line."""

    def __init__(self, file: TextIO) -> None:
        self._file = file
        self.number = 0
        """Lines handed out so far: the one being parsed, 1 based."""
        self.text = ""

    def __iter__(self) -> _CountedLines:
        return self

    def __next__(self) -> str:
        self.text = next(self._file)
        self.number += 1
        return self.text

    def __getattr__(self, name: str) -> Any:  # read, write, close, closed: python-can's use
        return getattr(self._file, name)


class LogFile:
    """One bus log (``.log``, ``.asc``, ``.blf``): iterate it for its messages, in file order.

    Every fault a user can meet is a :class:`LogReadError` of one line that names the file
    (and for a text log the line): a missing or empty file, a file that is not of its
    suffix's format, a line that does not parse. A BLF whose end is missing (a recording cut
    off, a copy broken off) is not an error: its frames up to the break are read, and after
    the pass :attr:`note` says what its header promised and what was there.

    Raises (constructor): LogReadError for an unsupported suffix, a missing file or a folder.
    """

    def __init__(self, path: str | Path) -> None:
        """Check the suffix and that the file is there; reads nothing yet."""
        self.path = Path(path)
        try:
            self.format = log_format(self.path)
        except ValueError as exc:
            raise LogReadError(str(exc)) from None
        if self.path.is_dir():
            raise LogReadError(f"{self.path}: is a folder, not a bus log")
        if not self.path.exists():
            raise LogReadError(f"{self.path}: no such file; check the path")
        self.size = self.path.stat().st_size
        self.frames = 0
        """Messages handed out by the last pass."""
        self.note: str | None = None
        """Set by a complete pass over an incomplete BLF (see the class doc)."""
        self._file: Any = None

    def position(self) -> int | None:
        """Bytes of the file read so far (for a progress bar), None when not known."""
        f = getattr(self._file, "buffer", self._file)  # a text file: its byte buffer
        try:
            return int(f.tell()) if f is not None and not f.closed else None
        except (OSError, ValueError, AttributeError):
            return None

    def __iter__(self) -> Iterator[can.Message]:
        """The messages; every pass reads the file again."""
        self.frames = 0
        self.note = None
        if self.format == ".blf":
            yield from self._blf()
        else:
            yield from self._text()

    def _text(self) -> Iterator[can.Message]:
        kind, shape = TEXT_FORMATS[self.format]
        reader_type = can.io.CanutilsLogReader if self.format == ".log" else can.io.ASCReader
        with self.path.open(encoding="utf-8") as raw:
            lines = _CountedLines(raw)
            self._file = raw
            try:
                for msg in reader_type(lines):
                    self.frames += 1
                    yield msg
            except UnicodeDecodeError:
                raise LogReadError(
                    f"{self.path} line {lines.number + 1}: not text: this is no {kind} log "
                    "(a binary file? a .blf renamed?)"
                ) from None
            except (ValueError, IndexError, KeyError) as exc:
                expected = f"; a line looks like {shape}" if shape else ""
                raise LogReadError(
                    f"{self.path} line {lines.number}: not a {kind} line "
                    f"({lines.text.strip()[:60]!r}: {exc}){expected}"
                ) from None
            finally:
                self._file = None

    def _blf(self) -> Iterator[can.Message]:
        if self.size == 0:
            raise LogReadError(
                f"{self.path}: empty (0 bytes), not a BLF log: was the recording stopped "
                "before it wrote its header?"
            )
        try:
            reader = BLFReader(str(self.path))
        except (BLFParseError, struct.error) as exc:
            what = "too short for" if isinstance(exc, struct.error) else "does not start with"
            raise LogReadError(
                f"{self.path}: not a BLF log ({self.size} bytes, {what} a BLF file header); "
                "pass a Vector .blf log, or name the file after its real format"
            ) from None
        broken: str | None = None
        with reader:
            self._file = reader.file
            try:
                for msg in reader:
                    self.frames += 1
                    yield msg
            except (BLFParseError, struct.error, zlib.error) as exc:
                broken = f"damaged after frame {self.frames} ({exc})"
            finally:
                self._file = None
        # python-can ends quietly at a cut: the header (written when the recording closed
        # the file) says how much there should be
        if broken or self.frames != reader.object_count or self.size != reader.file_size:
            self.note = (
                f"{self.path}: incomplete BLF ({broken or 'cut off'}: its header promises "
                f"{reader.object_count} frames in {reader.file_size} bytes, the file has "
                f"{self.size} bytes); used the {self.frames} frames it holds"
            )


def read_log(path: str | Path) -> Iterator[can.Message]:
    """Every message of the log at ``path``, in file order (closes the file at the end).

    Raises: LogReadError (see :class:`LogFile`).
    """
    yield from LogFile(path)


def count_frames(path: str | Path) -> int:
    """Number of messages in the log at ``path`` (one pass over the file). Raises as LogFile."""
    return sum(1 for _ in LogFile(path))


# ---------------------------------------------------------------------- replay
def outgoing(msg: can.Message, timestamp: float) -> can.Message:
    """A copy of a logged ``msg`` to send: id, flags, dlc and data; no channel, no direction."""
    return can.Message(
        timestamp=timestamp,
        arbitration_id=msg.arbitration_id,
        is_extended_id=msg.is_extended_id,
        is_remote_frame=msg.is_remote_frame,
        is_error_frame=msg.is_error_frame,
        is_fd=msg.is_fd,
        bitrate_switch=msg.bitrate_switch,
        error_state_indicator=msg.error_state_indicator,
        dlc=msg.dlc,
        data=bytes(msg.data),
    )


def scaled(messages: Iterable[can.Message], speed: float) -> Iterator[can.Message]:
    """Outgoing copies of ``messages`` whose time since the first is divided by ``speed``."""
    start: float | None = None
    for msg in messages:
        if start is None:
            start = msg.timestamp
        yield outgoing(msg, start + (msg.timestamp - start) / speed)


@dataclass(frozen=True, slots=True)
class ReplayResult:
    """What a replay did."""

    sent: int
    """Frames sent, over all loops."""
    skipped: int
    """Error frames in the log (not sent)."""
    failed: int
    """Frames the bus refused (``send`` raised a CanError)."""
    loops: int
    """Passes over the file that were started."""
    elapsed_s: float
    interrupted: bool

    def summary(self) -> str:
        """``replay: 120 frames sent (2 loops) in 1.23 s`` plus what went wrong."""
        text = f"replay: {self.sent} frames sent"
        if self.loops != 1:
            text += f" ({self.loops} loops)"
        text += f" in {self.elapsed_s:.2f} s"
        if self.skipped:
            text += f", {self.skipped} error frames skipped"
        if self.failed:
            text += f", {self.failed} refused by the bus"
        if self.interrupted:
            text += " (interrupted)"
        return text


ProgressCallback = Callable[[int, int, int], None]
"""``progress(done, total, loop)``: frames of this loop handled so far, frames per loop,
loop number (1 based); called once before the first frame of a loop and after every frame."""


class Replayer:
    """Send the frames of a log onto ``bus`` with the recorded timing.

    Args:
        bus: where to send (not shut down here).
        path: ``.log``, ``.asc`` or ``.blf`` file.
        speed: time factor (2 = twice as fast); 0 sends as fast as the bus takes frames.
        loop: start over at the end until :meth:`stop`.
        skip_s: gaps longer than this (recorded time, divided by ``speed``) are shortened
            to it (``MessageSync``'s ``skip``).
        progress: see :data:`ProgressCallback`.

    Raises (constructor): LogReadError for an unsupported suffix or a missing file,
    ValueError for a negative speed.
    """

    def __init__(
        self,
        bus: can.BusABC,
        path: str | Path,
        *,
        speed: float = 1.0,
        loop: bool = False,
        skip_s: float = 60.0,
        progress: ProgressCallback | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        """Check the arguments; reads nothing yet."""
        if not speed >= 0:  # also NaN
            raise InvalidValueError(f"speed must be >= 0, not {speed}")
        self.bus = bus
        self.path = Path(path)
        self.log = LogFile(self.path)
        """The log; its ``note`` says after a pass whether the file was incomplete."""
        self.speed = speed
        self.loop = loop
        self.skip_s = skip_s
        self.progress = progress
        self._clock = clock
        self._stop = threading.Event()

    def stop(self) -> None:
        """Make :meth:`run` return after the frame being waited for (thread and signal safe)."""
        self._stop.set()

    def _timed(self) -> Iterable[can.Message]:
        if self.speed == 0:
            return (outgoing(m, m.timestamp) for m in self.log)
        return can.MessageSync(scaled(iter(self.log), self.speed), skip=self.skip_s)

    def run(self, total: int | None = None) -> ReplayResult:
        """Replay (every loop) until the end, :meth:`stop` or KeyboardInterrupt.

        ``total`` is the frame count per loop if known (else the file is counted first).

        Raises: LogReadError for a bad file; CanError other than a refused send.
        """
        if total is None:
            total = sum(1 for _ in self.log)
        start = self._clock()
        sent = skipped = failed = loops = 0
        interrupted = False
        try:
            while not self._stop.is_set():
                loops += 1
                done = 0
                if self.progress:
                    self.progress(done, total, loops)
                for msg in self._timed():
                    if self._stop.is_set():
                        break
                    if msg.is_error_frame:
                        skipped += 1
                    else:
                        try:
                            self.bus.send(msg)
                            sent += 1
                        except can.CanOperationError:
                            failed += 1
                    done += 1
                    if self.progress:
                        self.progress(done, total, loops)
                if not self.loop or total == 0:
                    break
        except KeyboardInterrupt:
            interrupted = True
        interrupted = interrupted or self._stop.is_set()
        return ReplayResult(sent, skipped, failed, loops, self._clock() - start, interrupted)


class RichProgress:
    """A rich progress bar (frames / total, elapsed, ETA) as a :data:`ProgressCallback`.

    Use as a context manager around :meth:`Replayer.run`; ``console`` defaults to stderr.
    """

    def __init__(self, console: Console | None = None) -> None:
        """Build the bar; it shows once the context is entered."""
        self.console = console or Console(file=sys.stderr)
        self.bar = Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("frames"),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
            console=self.console,
            transient=False,
        )
        self.task = self.bar.add_task("replay", total=None)
        self._loop = 0

    def __enter__(self) -> RichProgress:
        """Start showing the bar."""
        self.bar.start()
        return self

    def __exit__(self, *exc: object) -> None:
        """Draw the bar a last time and stop."""
        self.bar.stop()

    def __call__(self, done: int, total: int, loop: int) -> None:
        """Move the bar (a new loop starts it again)."""
        if loop != self._loop:
            self._loop = loop
            self.bar.reset(
                self.task, total=total, description="replay" if loop == 1 else f"loop {loop}"
            )
        self.bar.update(self.task, completed=done)

    @property
    def completed(self) -> int:
        """Frames the bar shows as done."""
        return int(self.bar.tasks[0].completed)

    @property
    def total(self) -> int | None:
        """Frames the bar counts to."""
        total = self.bar.tasks[0].total
        return None if total is None else int(total)
