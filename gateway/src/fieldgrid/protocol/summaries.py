"""Codec of the ECU's tile summaries, the subscription commands and DM1 (docs/summaries.md).

ECU -> gateway (Proprietary A, PGN 0xEF00, by TP / ETP): :class:`Layout` (kind 0x10) and
:class:`TileMessage` (kind 0x20), decoded by :func:`decode_summary` and encoded by
:func:`encode_summary` (tests and the firmware agreement test). Gateway -> ECU (single frame,
8 bytes): :func:`encode_subscribe`, :func:`encode_refresh`, :func:`encode_unsubscribe`,
decoded by :func:`decode_command`. DM1 (PGN 0xFECA, J1939-73): :func:`decode_dm1`,
:func:`encode_dm1`.

All integers are little-endian. A block is 8 x 8 summary cells of 2 bits, 16 bytes: cell
(u, v) of a block is in byte ``(8 v + u) // 4`` at bit ``2 ((8 v + u) % 4)``.

Decoders raise :class:`~fieldgrid.errors.MessageDecodeError` naming what is wrong; encoders
raise ``ValueError`` for a field out of range. Every function is linear in its input.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

from fieldgrid.errors import InvalidValueError, MessageDecodeError
from fieldgrid.protocol.geodesy import Geodetic

KIND_LAYOUT = 0x10
KIND_TILES = 0x20
PRIOR_ACK_CODE = 0x30
"""Byte 0 of FG_PriorAck, the ECU's single-frame answer to a prior tile on 0xEF00
(:mod:`fieldgrid.protocol.priors`): no summary kind and no command."""
PRIOR_REPORT_KIND = 0x31
"""Byte 0 of the ECU's prior list report (TP / ETP on 0xEF00): not a summary."""
LAYOUT_VERSION = 1
LAYOUT_HEADER_BYTES = 40
TILES_HEADER_BYTES = 16
BLOCK_BYTES = 16
BLOCK_RECORD_BYTES = 21
BLOCK_SIDE = 8
"""Summary cells per block side."""
MAX_LOCAL_LAYERS = 8
LAYER_COVERAGE = 0
"""Layer id of the global coverage map; local layer n is layer id 1 + n."""
LAYER_KIND_LOG_ODDS = 0
LAYER_KIND_EVIDENCE = 1

FLAG_REFRESH_START = 0x01
FLAG_REFRESH_END = 0x02

# Coverage summary cell states
COVERAGE_NOT_PROCESSED = 0
COVERAGE_PROCESSED = 1
COVERAGE_OVERLAP = 2
# Local layer summary cell states (SemanticGrid::tile_state)
LOCAL_UNKNOWN = 0
LOCAL_FREE = 1
LOCAL_OCCUPIED = 2
LOCAL_CONFLICT = 3

# Gateway -> ECU commands
CMD_SUBSCRIBE = 0x01
CMD_REFRESH = 0x02
CMD_UNSUBSCRIBE = 0x03
CMD_NEW_FIELD = 0x04  # acknowledged like the others: byte 1 of the ACK names the command
SUBSCRIBE_FLAG_REFRESH = 0x01
"""Subscribe flag bit 0: send a full refresh now."""
ALL_LAYERS = 0xFFFF
TP_ONLY_TRANSFER = 0
"""``max_transfer`` 0 means 1785 bytes (TP only)."""
MIN_TRANSFER = 9
MAX_TRANSFER = 16384
DEFAULT_TRANSFER = 1785

_LAYOUT_HEAD = struct.Struct("<BHBBBHHffHddf")
_TILES_HEAD = struct.Struct("<BHBHiiH")
_RECORD_HEAD = struct.Struct("<Bhh")
assert _LAYOUT_HEAD.size == LAYOUT_HEADER_BYTES
assert _TILES_HEAD.size == TILES_HEADER_BYTES


# ---------------------------------------------------------------------- block states
def cell_state(states: bytes | bytearray, u: int, v: int) -> int:
    """State (0..3) of summary cell (u, v), 0 <= u, v < 8, of a 16-byte block."""
    k = BLOCK_SIDE * v + u
    return (states[k >> 2] >> (2 * (k & 3))) & 3


def pack_states(cells: Sequence[int]) -> bytes:
    """16-byte block from 64 states, cell (u, v) at index ``8 v + u``.

    Raises:
        ValueError: not 64 states, or a state outside 0..3.
    """
    if len(cells) != BLOCK_SIDE * BLOCK_SIDE:
        raise InvalidValueError(f"a block has 64 summary cells, got {len(cells)}")
    out = bytearray(BLOCK_BYTES)
    for k, state in enumerate(cells):
        if not 0 <= state <= 3:
            raise InvalidValueError(f"summary cell state {state} at index {k} is not 0..3")
        out[k >> 2] |= state << (2 * (k & 3))
    return bytes(out)


def unpack_states(states: bytes | bytearray) -> list[int]:
    """The 64 states of a 16-byte block, cell (u, v) at index ``8 v + u``."""
    return [(states[k >> 2] >> (2 * (k & 3))) & 3 for k in range(BLOCK_SIDE * BLOCK_SIDE)]


# ---------------------------------------------------------------------- messages
@dataclass(frozen=True)
class Layout:
    """The Layout message (kind 0x10): geometry of the coverage map and the local layers.

    ``datum_*`` are None when the map is not anchored (NaN on the wire: map frame = odom).
    ``layers`` are the local layers, ``(name, kind)`` with kind 0 log-odds, 1 evidence;
    local layer n is layer id ``1 + n`` in tile messages.
    """

    sequence: int
    coverage_cells: int
    """``c``: a coverage summary cell is c x c coverage map cells."""
    coverage_width: int
    """Coverage map width, cells."""
    coverage_height: int
    coverage_resolution_m: float
    local_resolution_m: float
    window_cells: int
    """Local window side, cells."""
    datum_latitude_deg: float | None
    datum_longitude_deg: float | None
    datum_height_m: float | None
    layers: list[tuple[str, int]] = field(default_factory=list)
    version: int = LAYOUT_VERSION

    @property
    def anchored(self) -> bool:
        """True when the map frame is ENU at a WGS84 datum."""
        return self.datum_latitude_deg is not None and self.datum_longitude_deg is not None

    @property
    def datum(self) -> Geodetic | None:
        """The datum (height 0 when not sent), or None when not anchored."""
        if self.datum_latitude_deg is None or self.datum_longitude_deg is None:
            return None
        height = self.datum_height_m or 0.0
        return Geodetic(self.datum_latitude_deg, self.datum_longitude_deg, height)

    @property
    def summary_cell_m(self) -> float:
        """Side of a coverage summary cell, m."""
        return self.coverage_cells * self.coverage_resolution_m

    @property
    def summary_width(self) -> int:
        """Coverage summary cells across the map (the last may be partial)."""
        return -(-self.coverage_width // self.coverage_cells)

    @property
    def summary_height(self) -> int:
        """Coverage summary cells along the map (the last may be partial)."""
        return -(-self.coverage_height // self.coverage_cells)

    def coverage_cell_origin(self, u: int, v: int) -> tuple[float, float]:
        """Map-frame (x, y) of the south-west corner of coverage summary cell (u, v).

        Coverage map cell (i, j) spans ``x in [(i - width/2) r, (i - width/2 + 1) r)``.
        """
        r = self.coverage_resolution_m
        c = self.coverage_cells
        return ((c * u - self.coverage_width / 2) * r, (c * v - self.coverage_height / 2) * r)

    def coverage_cell_at(self, x_m: float, y_m: float) -> tuple[int, int]:
        """Coverage summary cell (u, v) holding map-frame point (x, y) (may be off the map)."""
        s = self.summary_cell_m
        x0, y0 = self.coverage_cell_origin(0, 0)
        return math.floor((x_m - x0) / s), math.floor((y_m - y0) / s)


@dataclass(frozen=True, slots=True)
class Block:
    """One block record: layer id, block indices and the 16 bytes of 8 x 8 states."""

    layer: int
    bx: int
    by: int
    states: bytes

    def __post_init__(self) -> None:
        """Check the field ranges. Raises ``ValueError``."""
        if len(self.states) != BLOCK_BYTES:
            raise InvalidValueError(
                f"a block has {BLOCK_BYTES} bytes of states, got {len(self.states)}"
            )
        if not 0 <= self.layer <= 0xFF:
            raise InvalidValueError(f"layer id {self.layer} is not a byte")
        for name, value in (("bx", self.bx), ("by", self.by)):
            if not -0x8000 <= value <= 0x7FFF:
                raise InvalidValueError(f"{name}={value} does not fit int16")

    def state(self, u: int, v: int) -> int:
        """State of cell (u, v) of this block, 0 <= u, v < 8."""
        return cell_state(self.states, u, v)

    @property
    def is_zero(self) -> bool:
        """True when every state is 0."""
        return not any(self.states)


@dataclass(frozen=True)
class TileMessage:
    """A Tiles message (kind 0x20).

    ``window`` is the local window ``(tile_i0, tile_j0, window_tiles)`` in grid tiles
    (= local-layer summary cells).
    """

    sequence: int
    refresh_start: bool
    refresh_end: bool
    window: tuple[int, int, int]
    blocks: list[Block] = field(default_factory=list)


Summary = Layout | TileMessage


def _f32(value: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", value))[0])


def _nan_to_none(value: float) -> float | None:
    return None if math.isnan(value) else value


def encode_layout(layout: Layout) -> bytes:
    """Wire bytes of a Layout message.

    Raises:
        ValueError: a field out of range (more than 8 layers, a name over 255 bytes or not
            ASCII, a value that does not fit its integer width).
    """
    if len(layout.layers) > MAX_LOCAL_LAYERS:
        raise InvalidValueError(f"{len(layout.layers)} local layers, at most {MAX_LOCAL_LAYERS}")
    nan = float("nan")
    try:
        head = _LAYOUT_HEAD.pack(
            KIND_LAYOUT,
            layout.sequence,
            layout.version,
            len(layout.layers),
            layout.coverage_cells,
            layout.coverage_width,
            layout.coverage_height,
            layout.coverage_resolution_m,
            layout.local_resolution_m,
            layout.window_cells,
            nan if layout.datum_latitude_deg is None else layout.datum_latitude_deg,
            nan if layout.datum_longitude_deg is None else layout.datum_longitude_deg,
            nan if layout.datum_height_m is None else layout.datum_height_m,
        )
    except struct.error as exc:
        raise InvalidValueError(f"layout field out of range: {exc}") from exc
    out = bytearray(head)
    for name, kind in layout.layers:
        raw = name.encode("ascii")  # raises UnicodeEncodeError, a ValueError
        if len(raw) > 0xFF or not 0 <= kind <= 0xFF:
            raise InvalidValueError(
                f"layer {name!r}: name over 255 bytes or kind {kind} not a byte"
            )
        out += bytes((kind, len(raw))) + raw
    return bytes(out)


def encode_tiles(msg: TileMessage) -> bytes:
    """Wire bytes of a Tiles message.

    Raises:
        ValueError: a header field does not fit its integer width, more than 65535 blocks.
    """
    flags = (FLAG_REFRESH_START if msg.refresh_start else 0) | (
        FLAG_REFRESH_END if msg.refresh_end else 0
    )
    i0, j0, side = msg.window
    try:
        head = _TILES_HEAD.pack(KIND_TILES, msg.sequence, flags, len(msg.blocks), i0, j0, side)
        out = bytearray(head)
        for b in msg.blocks:
            out += _RECORD_HEAD.pack(b.layer, b.bx, b.by) + b.states
    except struct.error as exc:
        raise InvalidValueError(f"tiles field out of range: {exc}") from exc
    return bytes(out)


def encode_summary(msg: Summary) -> bytes:
    """Wire bytes of a Layout or Tiles message. Raises ``ValueError`` like the encoders."""
    return encode_layout(msg) if isinstance(msg, Layout) else encode_tiles(msg)


def decode_layout(data: bytes | bytearray) -> Layout:
    """Decode a Layout message. Raises :class:`MessageDecodeError` on bad input."""
    data = bytes(data)
    if len(data) < LAYOUT_HEADER_BYTES:
        raise MessageDecodeError(
            f"layout: {len(data)} bytes, the header alone is {LAYOUT_HEADER_BYTES}"
        )
    (kind, seq, version, count, c, width, height, cov_res, loc_res, window, lat, lon, h) = (
        _LAYOUT_HEAD.unpack_from(data)
    )
    if kind != KIND_LAYOUT:
        raise MessageDecodeError(f"layout: kind 0x{kind:02X}, expected 0x{KIND_LAYOUT:02X}")
    if version != LAYOUT_VERSION:
        raise MessageDecodeError(f"layout: version {version}, only {LAYOUT_VERSION} is known")
    if count > MAX_LOCAL_LAYERS:
        raise MessageDecodeError(f"layout: {count} local layers, at most {MAX_LOCAL_LAYERS}")
    if c < 1:
        raise MessageDecodeError("layout: coverage_cells is 0")
    for what, res in (("coverage", cov_res), ("local", loc_res)):
        if not (math.isfinite(res) and res > 0):
            raise MessageDecodeError(f"layout: {what} resolution {res} m is not positive")
    layers = _decode_layers(data, count)
    lat_v, lon_v = _nan_to_none(lat), _nan_to_none(lon)
    anchored = lat_v is not None and lon_v is not None
    return Layout(
        sequence=seq,
        coverage_cells=c,
        coverage_width=width,
        coverage_height=height,
        coverage_resolution_m=cov_res,
        local_resolution_m=loc_res,
        window_cells=window,
        datum_latitude_deg=lat_v if anchored else None,
        datum_longitude_deg=lon_v if anchored else None,
        datum_height_m=_nan_to_none(h) if anchored else None,
        layers=layers,
        version=version,
    )


def _decode_layers(data: bytes, count: int) -> list[tuple[str, int]]:
    layers: list[tuple[str, int]] = []
    at = LAYOUT_HEADER_BYTES
    for n in range(count):
        if at + 2 > len(data):
            raise MessageDecodeError(f"layout: truncated in local layer {n} (at byte {at})")
        layer_kind, name_len = data[at], data[at + 1]
        at += 2
        if at + name_len > len(data):
            raise MessageDecodeError(
                f"layout: name of local layer {n} needs {name_len} bytes, {len(data) - at} left"
            )
        raw = data[at : at + name_len]
        at += name_len
        if layer_kind not in (LAYER_KIND_LOG_ODDS, LAYER_KIND_EVIDENCE):
            raise MessageDecodeError(f"layout: local layer {n} has unknown kind {layer_kind}")
        try:
            name = raw.decode("ascii")
        except UnicodeDecodeError as exc:
            raise MessageDecodeError(f"layout: name of local layer {n} is not ASCII") from exc
        layers.append((name, layer_kind))
    if at != len(data):
        raise MessageDecodeError(f"layout: {len(data) - at} bytes after the last layer")
    return layers


def decode_tiles(data: bytes | bytearray) -> TileMessage:
    """Decode a Tiles message. Raises :class:`MessageDecodeError` on bad input.

    Flag bits 2..7 are reserved and ignored.
    """
    data = bytes(data)
    if len(data) < TILES_HEADER_BYTES:
        raise MessageDecodeError(
            f"tiles: {len(data)} bytes, the header alone is {TILES_HEADER_BYTES}"
        )
    kind, seq, flags, count, i0, j0, side = _TILES_HEAD.unpack_from(data)
    if kind != KIND_TILES:
        raise MessageDecodeError(f"tiles: kind 0x{kind:02X}, expected 0x{KIND_TILES:02X}")
    expected = TILES_HEADER_BYTES + BLOCK_RECORD_BYTES * count
    if len(data) != expected:
        raise MessageDecodeError(
            f"tiles: {count} blocks need {expected} bytes, the message has {len(data)}"
        )
    blocks = []
    for at in range(TILES_HEADER_BYTES, expected, BLOCK_RECORD_BYTES):
        layer, bx, by = _RECORD_HEAD.unpack_from(data, at)
        blocks.append(Block(layer, bx, by, data[at + 5 : at + BLOCK_RECORD_BYTES]))
    return TileMessage(
        sequence=seq,
        refresh_start=bool(flags & FLAG_REFRESH_START),
        refresh_end=bool(flags & FLAG_REFRESH_END),
        window=(i0, j0, side),
        blocks=blocks,
    )


def decode_summary(data: bytes | bytearray) -> Summary:
    """Decode an ECU -> subscriber message by its kind byte.

    Raises:
        MessageDecodeError: empty, an unknown kind, or a malformed message.
    """
    if not data:
        raise MessageDecodeError("summary: empty message")
    if data[0] == KIND_LAYOUT:
        return decode_layout(data)
    if data[0] == KIND_TILES:
        return decode_tiles(data)
    raise MessageDecodeError(
        f"summary: unknown kind 0x{data[0]:02X} (0x{KIND_LAYOUT:02X} layout, "
        f"0x{KIND_TILES:02X} tiles)"
    )


def peek_sequence(data: bytes | bytearray) -> int | None:
    """Sequence (bytes 1-2) of a summary message of a known kind, without decoding it."""
    if len(data) < 3 or data[0] not in (KIND_LAYOUT, KIND_TILES):
        return None
    return data[1] | (data[2] << 8)


# ---------------------------------------------------------------------- commands
@dataclass(frozen=True, slots=True)
class Command:
    """A gateway -> ECU command. ``flags``, ``max_transfer``, ``layers`` only for subscribe."""

    command: int
    flags: int = 0
    max_transfer: int = 0
    layers: int = 0


def encode_subscribe(
    flags: int = SUBSCRIBE_FLAG_REFRESH,
    max_transfer: int = MAX_TRANSFER,
    layers: int = ALL_LAYERS,
) -> bytes:
    """8-byte subscribe / renew command.

    Args:
        flags: bit 0 = send a full refresh now.
        max_transfer: largest transfer we accept, 9..16384 bytes (0 = 1785, TP only).
        layers: bit 0 coverage, bit 1 + n local layer n (0xFFFF all).

    Raises:
        ValueError: a field out of range.
    """
    if not 0 <= flags <= 0xFF:
        raise InvalidValueError(f"flags={flags} is not a byte")
    if max_transfer != TP_ONLY_TRANSFER and not MIN_TRANSFER <= max_transfer <= MAX_TRANSFER:
        raise InvalidValueError(
            f"max_transfer={max_transfer} must be 0 or {MIN_TRANSFER}..{MAX_TRANSFER}"
        )
    if not 0 <= layers <= 0xFFFF:
        raise InvalidValueError(f"layers=0x{layers:X} is not 16 bits")
    return struct.pack("<BBHHBB", CMD_SUBSCRIBE, flags, max_transfer, layers, 0xFF, 0xFF)


def encode_refresh() -> bytes:
    """8-byte full-refresh command."""
    return bytes((CMD_REFRESH,)) + b"\xff" * 7


def encode_unsubscribe() -> bytes:
    """8-byte unsubscribe command."""
    return bytes((CMD_UNSUBSCRIBE,)) + b"\xff" * 7


def decode_command(data: bytes | bytearray) -> Command:
    """Decode a gateway -> ECU command. Raises :class:`MessageDecodeError` on bad input."""
    if len(data) != 8:
        raise MessageDecodeError(f"command: {len(data)} bytes, a command is 8")
    if data[0] == CMD_SUBSCRIBE:
        _cmd, flags, max_transfer, layers, _r1, _r2 = struct.unpack("<BBHHBB", bytes(data))
        return Command(CMD_SUBSCRIBE, flags, max_transfer, layers)
    if data[0] in (CMD_REFRESH, CMD_UNSUBSCRIBE):
        return Command(data[0])
    raise MessageDecodeError(f"command: unknown command byte 0x{data[0]:02X}")


# ---------------------------------------------------------------------- DM1
SPN_MAX = (1 << 19) - 1
FMI_MAX = 31
OCCURRENCE_MAX = 126
"""J1939-73: 127 means "not available"; counts saturate at 126."""


@dataclass(frozen=True, slots=True)
class Dtc:
    """One diagnostic trouble code: SPN (19 bits), FMI (5 bits), occurrence count (7 bits)."""

    spn: int
    fmi: int
    occurrence: int = 1
    conversion_method: int = 0

    def __post_init__(self) -> None:
        """Check the field ranges. Raises ``ValueError``."""
        if not 0 <= self.spn <= SPN_MAX:
            raise InvalidValueError(f"SPN {self.spn} does not fit 19 bits")
        if not 0 <= self.fmi <= FMI_MAX:
            raise InvalidValueError(f"FMI {self.fmi} does not fit 5 bits")
        if not 0 <= self.occurrence <= 127:
            raise InvalidValueError(f"occurrence count {self.occurrence} does not fit 7 bits")
        if self.conversion_method not in (0, 1):
            raise InvalidValueError(f"conversion method {self.conversion_method} is not a bit")


@dataclass(frozen=True)
class Dm1:
    """DM1 active diagnostic trouble codes (J1939-73).

    Lamps (and their flash codes) are 2-bit values: 0 off, 1 on, 3 not available
    (flash: 0 slow, 1 fast, 3 off / not available).
    """

    malfunction_lamp: int = 0
    red_stop_lamp: int = 0
    amber_warning_lamp: int = 0
    protect_lamp: int = 0
    malfunction_flash: int = 3
    red_stop_flash: int = 3
    amber_warning_flash: int = 3
    protect_flash: int = 3
    faults: list[Dtc] = field(default_factory=list)

    @property
    def amber_on(self) -> bool:
        """True when the amber warning lamp is on."""
        return self.amber_warning_lamp == 1


def _lamp_byte(mil: int, red: int, amber: int, protect: int) -> int:
    for value in (mil, red, amber, protect):
        if not 0 <= value <= 3:
            raise InvalidValueError(f"lamp value {value} does not fit 2 bits")
    return (mil << 6) | (red << 4) | (amber << 2) | protect


def _lamps(byte: int) -> tuple[int, int, int, int]:
    return (byte >> 6) & 3, (byte >> 4) & 3, (byte >> 2) & 3, byte & 3


def decode_dm1(data: bytes | bytearray) -> Dm1:
    """Decode a DM1 payload (8-byte single frame or 2 + 4 n bytes by BAM).

    A DTC of all zeros ("no active fault") or all 0xFF (padding) is not a fault; trailing
    bytes short of a whole DTC are padding.

    Raises:
        MessageDecodeError: shorter than 6 bytes (lamps, flash and one DTC).
    """
    data = bytes(data)
    if len(data) < 6:
        raise MessageDecodeError(f"DM1: {len(data)} bytes, at least 6 (lamps, flash, one DTC)")
    faults = []
    for at in range(2, len(data) - 3, 4):
        raw = data[at : at + 4]
        if raw in (b"\x00\x00\x00\x00", b"\xff\xff\xff\xff"):
            continue
        spn = raw[0] | (raw[1] << 8) | ((raw[2] >> 5) << 16)
        faults.append(Dtc(spn, raw[2] & 0x1F, raw[3] & 0x7F, raw[3] >> 7))
    mil, red, amber, protect = _lamps(data[0])
    f_mil, f_red, f_amber, f_protect = _lamps(data[1])
    return Dm1(mil, red, amber, protect, f_mil, f_red, f_amber, f_protect, faults)


def encode_dm1(dm1: Dm1) -> bytes:
    """DM1 payload as the firmware sends it: 8 bytes for zero or one fault, else 2 + 4 n.

    Raises:
        ValueError: a lamp value out of range.
    """
    lamps = _lamp_byte(
        dm1.malfunction_lamp, dm1.red_stop_lamp, dm1.amber_warning_lamp, dm1.protect_lamp
    )
    flash = _lamp_byte(
        dm1.malfunction_flash, dm1.red_stop_flash, dm1.amber_warning_flash, dm1.protect_flash
    )
    out = bytearray((lamps, flash))
    out += _dtc_bytes(dm1.faults) if dm1.faults else b"\x00\x00\x00\x00"
    if len(out) < 8:
        out += b"\xff" * (8 - len(out))
    return bytes(out)


def _dtc_bytes(faults: Iterable[Dtc]) -> bytes:
    out = bytearray()
    for f in faults:
        out += bytes(
            (
                f.spn & 0xFF,
                (f.spn >> 8) & 0xFF,
                ((f.spn >> 16) << 5) | f.fmi,
                (f.conversion_method << 7) | f.occurrence,
            )
        )
    return bytes(out)
