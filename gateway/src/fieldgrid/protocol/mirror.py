r"""The gateway's mirror of the ECU's tile view, and the ECU's tile-view dump file.

:class:`TileMirror` applies decoded summaries (``fieldgrid.protocol.summaries``) as
docs/summaries.md says: a Layout resets the mirror; a refresh start clears the subscribed layers;
blocks overwrite; local layers follow the latest window (every summary cell outside it is 0, a block
wholly outside is absent). Cells that leave the window are cleared for good, as the ECU's view
clears them: a block coming back into the window is sent again only if it changed.

The tile-view dump (``fieldgridd --dump-tiles FILE``) is::

    b"FGTILES 1\\n"
    uint32 LE n, n bytes: the Layout message
    int32 LE tile_i0, int32 LE tile_j0, uint16 LE window_tiles  (as in a tiles header)
    uint32 LE B, B block records of 21 bytes (as in tile messages)

:func:`read_tile_dump` reads it, :func:`write_tile_dump` writes one, :func:`compare_views`
lists the differences between two views.

A mirror can also be rebuilt passively, from the summaries the ECU sends to *another*
gateway: :class:`SummaryFollower` follows one such stream; a :class:`PassiveReceiver` (a
transport reassembler that answers nothing) feeds one (:class:`PassiveMap`: a listen-only
monitor, a replay) or one per stream heard (:class:`PassiveStreams`: a log's export).
"""

from __future__ import annotations

import math
import struct
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path

import can

from fieldgrid.errors import InvalidValueError, MessageDecodeError
from fieldgrid.protocol import j1939
from fieldgrid.protocol.summaries import (
    ALL_LAYERS,
    BLOCK_BYTES,
    BLOCK_RECORD_BYTES,
    BLOCK_SIDE,
    CMD_SUBSCRIBE,
    COVERAGE_OVERLAP,
    COVERAGE_PROCESSED,
    KIND_LAYOUT,
    LAYER_COVERAGE,
    PRIOR_REPORT_KIND,
    Layout,
    Summary,
    TileMessage,
    cell_state,
    decode_layout,
    decode_summary,
    encode_layout,
)
from fieldgrid.protocol.transport import ReassembledMessage, TransportReceiver

View = dict[int, dict[tuple[int, int], bytes]]
"""Layer id -> (bx, by) -> 16 bytes of states (non-zero blocks only)."""
Window = tuple[int, int, int]
"""Local window ``(tile_i0, tile_j0, window_tiles)`` in grid tiles."""

DUMP_MAGIC = b"FGTILES 1\n"
_ZERO_BLOCK = bytes(BLOCK_BYTES)

# Per byte of 4 summary cells: the highest state, the cells processed (1 or 2), overlap (2).
_MAX_IN_BYTE = bytes(max((b >> k) & 3 for k in (0, 2, 4, 6)) for b in range(256))
_FULL_ROW = (1 << (2 * BLOCK_SIDE)) - 1
"""Mask of every cell of a block row (2 bits a cell)."""
_PROCESSED_IN_BYTE = bytes(
    sum((b >> k) & 3 in (COVERAGE_PROCESSED, COVERAGE_OVERLAP) for k in (0, 2, 4, 6))
    for b in range(256)
)
_OVERLAP_IN_BYTE = bytes(
    sum((b >> k) & 3 == COVERAGE_OVERLAP for k in (0, 2, 4, 6)) for b in range(256)
)


def mask_block(states: bytes, bx: int, by: int, window: Window) -> bytes:
    """``states`` of local block (bx, by) with every cell outside ``window`` set to 0.

    Constant time (64 cells at most, none when the block is wholly inside or outside).
    """
    i0, j0, side = window
    u0, v0 = BLOCK_SIDE * bx, BLOCK_SIDE * by
    if i0 <= u0 and u0 + BLOCK_SIDE <= i0 + side and j0 <= v0 and v0 + BLOCK_SIDE <= j0 + side:
        return states
    if u0 + BLOCK_SIDE <= i0 or u0 >= i0 + side or v0 + BLOCK_SIDE <= j0 or v0 >= j0 + side:
        return _ZERO_BLOCK
    out = bytearray(states)
    for v in range(BLOCK_SIDE):
        inside_v = j0 <= v0 + v < j0 + side
        for u in range(BLOCK_SIDE):
            if not (inside_v and i0 <= u0 + u < i0 + side):
                k = BLOCK_SIDE * v + u
                out[k >> 2] &= ~(3 << (2 * (k & 3))) & 0xFF
    return bytes(out)


def apply_window(view: View, window: Window | None) -> View:
    """Copy of ``view`` with the window rule applied to local layers and zero blocks dropped."""
    out: View = {}
    for layer, blocks in view.items():
        kept: dict[tuple[int, int], bytes] = {}
        for (bx, by), raw in blocks.items():
            states = raw
            if layer != LAYER_COVERAGE and window is not None:
                states = mask_block(raw, bx, by, window)
            if any(states):
                kept[(bx, by)] = states
        if kept:
            out[layer] = kept
    return out


@dataclass
class TileMirror:
    """A mirror of the ECU's tile view built from its summaries (see the module doc).

    ``layers`` is the subscribed layer mask (bit k = layer id k): a refresh start clears
    those layers only. :meth:`apply` costs O(blocks in the message), plus O(stored local
    blocks) when the window moves.
    """

    layers: int = ALL_LAYERS
    layout: Layout | None = None
    window: Window | None = None
    messages: int = 0
    """Summaries applied."""
    sequence_gaps: int = 0
    """Summaries whose sequence did not follow the previous one from the same source."""
    refreshes_started: int = 0
    refreshes_completed: int = 0
    last_sequence: dict[int, int] = field(default_factory=dict)
    """Sequence of the latest summary per source address."""
    _blocks: dict[int, dict[tuple[int, int], bytes]] = field(
        default_factory=dict, init=False, repr=False
    )

    def apply(self, msg: Summary, source: int) -> None:
        """Apply one decoded summary from ECU ``source``."""
        previous = self.last_sequence.get(source)
        # The same number again is a retried transfer (docs/summaries.md), not a gap.
        if previous is not None and msg.sequence not in ((previous + 1) & 0xFFFF, previous):
            self.sequence_gaps += 1
        self.last_sequence[source] = msg.sequence
        self.messages += 1
        if isinstance(msg, Layout):
            self.layout = msg
            self.window = None
            self._blocks.clear()
            return
        self._apply_tiles(msg)

    def _apply_tiles(self, msg: TileMessage) -> None:
        if msg.refresh_start:
            self.refreshes_started += 1
            for layer in list(self._blocks):
                if layer < 16 and self.layers >> layer & 1:
                    del self._blocks[layer]
        if msg.window != self.window:
            self._follow_window(msg.window)
        for b in msg.blocks:
            states = b.states
            if b.layer != LAYER_COVERAGE:
                states = mask_block(states, b.bx, b.by, msg.window)
            layer_blocks = self._blocks.setdefault(b.layer, {})
            if any(states):
                layer_blocks[(b.bx, b.by)] = states
            else:
                layer_blocks.pop((b.bx, b.by), None)
        if msg.refresh_end:
            self.refreshes_completed += 1

    def _follow_window(self, window: Window) -> None:
        self.window = window
        for layer, blocks in self._blocks.items():
            if layer == LAYER_COVERAGE:
                continue
            for key in list(blocks):
                states = mask_block(blocks[key], key[0], key[1], window)
                if any(states):
                    blocks[key] = states
                else:
                    del blocks[key]

    # ------------------------------------------------------------------ reading
    def blocks(self, layer: int) -> dict[tuple[int, int], bytes]:
        """Non-zero blocks of ``layer`` (window rule applied), a copy."""
        return dict(self._blocks.get(layer, {}))

    def view(self) -> View:
        """Every layer's non-zero blocks; comparable to :func:`read_tile_dump`'s view."""
        return {layer: dict(b) for layer, b in sorted(self._blocks.items()) if b}

    def state(self, layer: int, u: int, v: int) -> int:
        """State of summary cell (u, v) of ``layer`` (indices may be negative for local layers)."""
        states = self._blocks.get(layer, {}).get((u >> 3, v >> 3))
        return 0 if states is None else cell_state(states, u & 7, v & 7)

    def coverage_area_m2(self) -> tuple[float, float]:
        """(processed, overlap) area of the coverage layer, m².

        States 1 or 2 count as processed, 2 as overlap, each summary cell ``(c r)²``.
        (0, 0) before a layout. O(blocks).
        """
        if self.layout is None:
            return 0.0, 0.0
        processed = overlap = 0
        for states in self._blocks.get(LAYER_COVERAGE, {}).values():
            for byte in states:
                processed += _PROCESSED_IN_BYTE[byte]
                overlap += _OVERLAP_IN_BYTE[byte]
        area = self.layout.summary_cell_m**2
        return processed * area, overlap * area

    def coverage_window(
        self, x_m: float, y_m: float, cols: int, rows: int, metres_per_char: float
    ) -> list[list[int]]:
        """Coverage states around map-frame point (x_m, y_m), for a character display.

        Returns ``rows`` lists of ``cols`` states; row 0 is the northern edge, column 0 the
        western one; the point is at the centre. Character (col, row) covers
        ``[x0 + col m, x0 + (col + 1) m) x (y1 - (row + 1) m, y1 - row m]`` with
        ``x0 = x_m - cols m / 2``, ``y1 = y_m + rows m / 2``; it shows the highest state of the
        summary cells it overlaps (so coverage stays visible zoomed out). All 0 before a
        layout. Cost O(blocks overlapping the window x 64).

        Raises:
            ValueError: a non-positive size or scale.
        """
        if cols <= 0 or rows <= 0 or not metres_per_char > 0:
            raise InvalidValueError("cols, rows and metres_per_char must be positive")
        grid = [[0] * cols for _ in range(rows)]
        layout = self.layout
        coverage = self._blocks.get(LAYER_COVERAGE)
        if layout is None or not coverage:
            return grid
        m = metres_per_char
        s = layout.summary_cell_m
        x0 = x_m - cols * m / 2
        y1 = y_m + rows * m / 2
        ox, oy = layout.coverage_cell_origin(0, 0)
        # summary cells overlapping the window, then their blocks
        u_lo = math.floor((x0 - ox) / s)
        u_hi = math.ceil((x0 + cols * m - ox) / s) - 1
        v_lo = math.floor((y1 - rows * m - oy) / s)
        v_hi = math.ceil((y1 - oy) / s) - 1
        eps = 1e-9 * max(m, s)
        # character columns of each cell column of a block column: c -> mask of those cells
        # in a 16-bit block row; character rows of each cell row of a block row: r -> rows
        col_masks: dict[int, dict[int, int]] = {}
        for bx in range(u_lo >> 3, (u_hi >> 3) + 1):
            masks: dict[int, int] = {}
            for u in range(BLOCK_SIDE):
                cx0 = ox + (BLOCK_SIDE * bx + u) * s
                c_lo = max(0, math.floor((cx0 - x0) / m))
                c_hi = min(cols - 1, math.floor((cx0 + s - x0 - eps) / m))
                for c in range(c_lo, c_hi + 1):
                    masks[c] = masks.get(c, 0) | (3 << (2 * u))
            col_masks[bx] = masks
        for by in range(v_lo >> 3, (v_hi >> 3) + 1):
            row_groups: dict[int, list[int]] = {}
            for v in range(BLOCK_SIDE):
                cy0 = oy + (BLOCK_SIDE * by + v) * s
                r_lo = max(0, math.floor((y1 - (cy0 + s) + eps) / m))
                r_hi = min(rows - 1, math.floor((y1 - cy0 - eps) / m))
                for r in range(r_lo, r_hi + 1):
                    row_groups.setdefault(r, []).append(v)
            for bx, masks in col_masks.items():
                states = coverage.get((bx, by))
                if states is not None:
                    _paint_block(grid, states, row_groups, masks)
        return grid


def _paint_block(
    grid: list[list[int]],
    states: bytes,
    row_groups: dict[int, list[int]],
    col_masks: dict[int, int],
) -> None:
    """Raise each character of ``grid`` a block covers to the highest state it holds there."""
    if len(col_masks) == 1 and len(row_groups) == 1:
        ((c, mask),) = col_masks.items()
        ((r, vs),) = row_groups.items()
        if mask == _FULL_ROW and len(vs) == BLOCK_SIDE:  # zoomed out: the block is in one char
            grid[r][c] = max(grid[r][c], *(_MAX_IN_BYTE[b] for b in states))
            return
        # else a block cut by the window's edge: only its cells inside count (below)
    # cell row v of the block is 16 bits: bytes 2 v, 2 v + 1, cell u at bit 2 u
    row_bits = [states[2 * v] | (states[2 * v + 1] << 8) for v in range(BLOCK_SIDE)]
    for r, vs in row_groups.items():
        line = grid[r]
        for c, mask in col_masks.items():
            best = line[c]
            for v in vs:
                bits = row_bits[v] & mask
                best = max(best, _MAX_IN_BYTE[bits & 0xFF], _MAX_IN_BYTE[bits >> 8])
            line[c] = best


# ---------------------------------------------------------------------- passive
FOLLOW_SWITCH_S = 12.0
"""A followed stream silent this long gives way to another one at its next Layout (the ECU
drops a subscription 10 s after its last renewal)."""
_TRANSPORT_PGNS = (j1939.PGN_TP_CM, j1939.PGN_TP_DT, j1939.PGN_ETP_CM, j1939.PGN_ETP_DT)


Stream = tuple[int, int]
"""(ECU address, subscriber address) of a stream of summaries."""


class SummaryFollower:
    """Rebuild a mirror from the summaries an ECU sends to a gateway we are not.

    Feed it every reassembled message (:meth:`feed`) and the Proprietary A single frames
    (:meth:`observe_command`: a subscribe sets the layer mask of its stream, which a refresh
    start clears).

    Unpinned (``stream`` None), it follows one ECU -> subscriber stream: the first whose
    Layout it sees (a Layout opens every full refresh, so the mirror is whole from there on);
    another stream's Layout takes over only when the followed one has been silent for
    :data:`FOLLOW_SWITCH_S`. Pinned to ``stream``, it takes that stream only, from its first
    message. Summaries of other streams are not applied. A message we missed (a lost frame:
    the transfer cannot be reassembled) shows as a sequence gap of the mirror and is mended
    at the stream's next refresh only: we cannot ask for one.

    Cost: :meth:`feed` O(1) for a message not applied, as :meth:`TileMirror.apply` otherwise.
    """

    def __init__(self, mirror: TileMirror | None = None, *, stream: Stream | None = None) -> None:
        """Follow into ``mirror`` (default: a new one), pinned to ``stream`` if given."""
        self.mirror = mirror if mirror is not None else TileMirror()
        self.stream: Stream | None = stream
        """Followed, None before the first Layout (unpinned)."""
        self.pinned = stream is not None
        self.applied = 0
        """Summaries applied to the mirror (monotonic)."""
        self.switches = 0
        """Streams taken up (the first one included)."""
        self.decode_errors = 0
        """Messages of the followed stream that did not decode."""
        self.first_at: float | None = None
        """Timestamp of the first summary applied (None: none yet)."""
        self.last_at: float | None = None
        """Timestamp of the latest summary applied."""
        self._masks: dict[Stream, int] = {}

    def observe_command(self, ident: j1939.J1939Id, data: bytes) -> None:
        """Note the layer mask of a subscribe command (any other frame is ignored)."""
        if ident.pgn != j1939.PGN_PROPRIETARY_A or len(data) != 8 or data[0] != CMD_SUBSCRIBE:
            return
        stream = (ident.destination, ident.source)
        self._masks[stream] = data[4] | (data[5] << 8)
        if stream == self.stream:
            self.mirror.layers = self._masks[stream]

    def feed(self, m: ReassembledMessage) -> bool:
        """Apply ``m`` if it belongs to the followed stream (or opens one); True if applied."""
        if m.pgn != j1939.PGN_PROPRIETARY_A or m.destination == j1939.GLOBAL_ADDRESS:
            return False
        if m.data[:1] == bytes((PRIOR_REPORT_KIND,)):
            return False  # the ECU's prior list report on the same PGN: not a summary
        stream = (m.source, m.destination)
        if stream != self.stream:
            if self.pinned or m.data[:1] != bytes((KIND_LAYOUT,)):
                return False
            if self.last_at is not None and m.timestamp - self.last_at < FOLLOW_SWITCH_S:
                return False
        try:
            summary = decode_summary(m.data)
        except MessageDecodeError:
            if stream == self.stream:
                self.decode_errors += 1
            return False
        if stream != self.stream or self.applied == 0:
            self.stream = stream
            self.switches += 1
            self.mirror.layers = self._masks.get(stream, ALL_LAYERS)
            self.mirror.last_sequence.pop(m.source, None)  # another stream, another numbering
        self.mirror.apply(summary, m.source)
        self.first_at = m.timestamp if self.first_at is None else self.first_at
        self.last_at = m.timestamp
        self.applied += 1
        return True


class PassiveReceiver(ABC):
    """A transport receiver that answers nothing, in front of summary followers.

    Frames in (:meth:`feed`); completed transfers go to :meth:`on_message`, every other
    extended single frame to :meth:`on_command`. For what only listens: a listen-only
    monitor, a replayed or recorded log (the summaries there were sent to the gateway that
    subscribed then).

    Cost: :meth:`feed` O(1) per frame plus the hooks; :meth:`poll` linear in the open
    transfers.
    """

    def __init__(self) -> None:
        """No transfer open."""
        self.transport = TransportReceiver(None)

    def feed(self, msg: can.Message, now: float) -> None:
        """Feed one frame heard on the bus (``now``: seconds, the transfers' clock)."""
        if not msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
            return
        ident = j1939.unpack_id(msg.arbitration_id & 0x1FFFFFFF)
        if ident.pgn in _TRANSPORT_PGNS:
            self.transport.feed(msg, now)
            for m in self.transport.messages():
                self.on_message(m)
        else:
            self.on_command(ident, bytes(msg.data))

    def poll(self, now: float) -> None:
        """Drop transfers that timed out."""
        self.transport.poll(now)

    @abstractmethod
    def on_message(self, m: ReassembledMessage) -> None:
        """A transfer completed."""

    @abstractmethod
    def on_command(self, ident: j1939.J1939Id, data: bytes) -> None:
        """A single frame that is not transport."""


class PassiveMap(PassiveReceiver):
    """One mirror rebuilt from any transfer heard: an unpinned :class:`SummaryFollower`.

    The monitor's map while it has no subscription of its own (listen-only, a replay).
    """

    def __init__(self, mirror: TileMirror | None = None) -> None:
        """Rebuild into ``mirror`` (default: a new one)."""
        super().__init__()
        self.follower = SummaryFollower(mirror)

    @property
    def mirror(self) -> TileMirror:
        """The mirror being rebuilt."""
        return self.follower.mirror

    def on_message(self, m: ReassembledMessage) -> None:
        """Follow it."""
        self.follower.feed(m)

    def on_command(self, ident: j1939.J1939Id, data: bytes) -> None:
        """A subscribe sets its stream's layer mask."""
        self.follower.observe_command(ident, data)


class PassiveStreams(PassiveReceiver):
    """Every stream of summaries heard, each into its own mirror: a pinned follower apiece.

    For a log's export, which picks one at the end (:meth:`busiest`). ``ecu`` /
    ``subscriber``: take only the streams from / to that address.

    Cost: as :class:`PassiveMap`, one mirror per stream.
    """

    def __init__(self, *, ecu: int | None = None, subscriber: int | None = None) -> None:
        """No stream heard yet."""
        super().__init__()
        self.ecu = ecu
        self.subscriber = subscriber
        self.followers: dict[Stream, SummaryFollower] = {}
        self._subscribes: dict[Stream, tuple[j1939.J1939Id, bytes]] = {}
        """The latest subscribe of each stream, for a follower still to come."""

    def on_message(self, m: ReassembledMessage) -> None:
        """Apply it to its stream's follower (made at the stream's first message)."""
        if m.pgn != j1939.PGN_PROPRIETARY_A or m.destination == j1939.GLOBAL_ADDRESS:
            return
        if (self.ecu is not None and m.source != self.ecu) or (
            self.subscriber is not None and m.destination != self.subscriber
        ):
            return
        stream = (m.source, m.destination)
        follower = self.followers.get(stream)
        if follower is None:
            follower = self.followers[stream] = SummaryFollower(stream=stream)
            if stream in self._subscribes:  # subscribed before its first summary
                follower.observe_command(*self._subscribes[stream])
        follower.feed(m)

    def on_command(self, ident: j1939.J1939Id, data: bytes) -> None:
        """Hand a subscribe to its stream's follower, or keep it until the stream begins."""
        if ident.pgn != j1939.PGN_PROPRIETARY_A or len(data) != 8 or data[0] != CMD_SUBSCRIBE:
            return
        stream = (ident.destination, ident.source)
        self._subscribes[stream] = (ident, data)
        if stream in self.followers:
            self.followers[stream].observe_command(ident, data)

    @property
    def summaries(self) -> int:
        """Summaries applied, every stream."""
        return sum(f.applied for f in self.followers.values())

    @property
    def decode_errors(self) -> int:
        """Messages that did not decode, every stream."""
        return sum(f.decode_errors for f in self.followers.values())

    def busiest(self) -> SummaryFollower | None:
        """The stream with a layout and the most coverage blocks, then the most summaries."""
        candidates = [f for f in self.followers.values() if f.mirror.layout is not None]
        if not candidates:
            return None
        return max(candidates, key=lambda f: (len(f.mirror.blocks(LAYER_COVERAGE)), f.applied))


# ---------------------------------------------------------------------- dump file
_WINDOW = struct.Struct("<iiH")
_RECORD = struct.Struct("<Bhh")


def read_tile_dump(path: str | Path) -> tuple[Layout, Window, View]:
    """Read an ECU tile-view dump: (layout, window, view of non-zero blocks).

    The view is as written (the ECU applies the window rule itself); zero blocks are dropped.

    Raises:
        MessageDecodeError: not a dump, truncated, trailing bytes, a bad layout.
        OSError: the file cannot be read.
    """
    data = Path(path).read_bytes()
    if not data.startswith(DUMP_MAGIC):
        raise MessageDecodeError(f"{path}: not a tile dump (no {DUMP_MAGIC!r} line)")
    at = len(DUMP_MAGIC)

    def take(n: int, what: str) -> bytes:
        nonlocal at
        if at + n > len(data):
            raise MessageDecodeError(f"{path}: truncated in {what} (needs {n} bytes at {at})")
        chunk = data[at : at + n]
        at += n
        return chunk

    (layout_len,) = struct.unpack("<I", take(4, "layout length"))
    layout = decode_layout(take(layout_len, "layout"))
    window: Window = _WINDOW.unpack(take(_WINDOW.size, "window"))
    (count,) = struct.unpack("<I", take(4, "block count"))
    view: View = {}
    for n in range(count):
        rec = take(BLOCK_RECORD_BYTES, f"block record {n}")
        layer, bx, by = _RECORD.unpack_from(rec)
        states = rec[5:]
        if any(states):
            view.setdefault(layer, {})[(bx, by)] = states
    if at != len(data):
        raise MessageDecodeError(f"{path}: {len(data) - at} bytes after the last block")
    return layout, window, view


def write_tile_dump(path: str | Path, layout: Layout, window: Window, view: View) -> None:
    """Write a dump in the ECU's format (for tests and tools). Raises ``OSError``."""
    records = bytearray()
    count = 0
    for layer in sorted(view):
        for (bx, by), states in sorted(view[layer].items()):
            records += _RECORD.pack(layer, bx, by) + states
            count += 1
    raw = encode_layout(layout)
    Path(path).write_bytes(
        DUMP_MAGIC
        + struct.pack("<I", len(raw))
        + raw
        + _WINDOW.pack(*window)
        + struct.pack("<I", count)
        + bytes(records)
    )


def compare_views(
    expected: View, actual: View, *, window: Window | None = None, limit: int = 20
) -> list[str]:
    """Differences between two views, one line each (empty: equal).

    Both are normalised first: zero blocks dropped and, when ``window`` is given, the window
    rule applied to local layers. At most ``limit`` block lines, then a count of the rest.
    """
    a = apply_window(expected, window)
    b = apply_window(actual, window)
    lines: list[str] = []
    more = 0
    for layer in sorted(set(a) | set(b)):
        ea, eb = a.get(layer, {}), b.get(layer, {})
        for key in sorted(set(ea) | set(eb)):
            sa, sb = ea.get(key), eb.get(key)
            if sa == sb:
                continue
            if len(lines) >= limit:
                more += 1
                continue
            if sa is None:
                only = sb.hex() if sb else ""
                lines.append(f"layer {layer} block {key}: only in actual ({only})")
            elif sb is None:
                lines.append(f"layer {layer} block {key}: only in expected ({sa.hex()})")
            else:
                cells = sum(
                    cell_state(sa, k & 7, k >> 3) != cell_state(sb, k & 7, k >> 3)
                    for k in range(BLOCK_SIDE * BLOCK_SIDE)
                )
                lines.append(
                    f"layer {layer} block {key}: {cells} cells differ "
                    f"(expected {sa.hex()}, actual {sb.hex()})"
                )
    if more:
        lines.append(f"... and {more} more differing blocks")
    return lines
