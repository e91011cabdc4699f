"""FG_PriorTile's two forms on the bus: the tile file as it is, or its run-length form.

A class raster's tile is mostly long runs of one value; its **run-length form** (magic
``FGTR``) carries the same file in a fraction of the bytes, and the ECU expands it back to the
file image and checks that exactly as a raw tile (docs/maps.md, Delivery over the bus):

* bytes 0..63: the file's 64-byte header, bytes 0..3 ``FGTR`` instead of ``FGTL``;
* runs: a count byte (1 .. 255) and one cell of ``w`` bytes in file order (w = 1 for
  probability8, 2 for log_odds16 and mass8), expanding in order to exactly 64 x 64 cells of the
  payload (row-major; a run may cross rows);
* the last 4 bytes: the file's own CRC-32 (over the header with ``FGTL`` and the raw payload).

:func:`wire_form` picks the shorter of the two. Encoding is vectorised (numpy): one tile in
tens of microseconds, a 50 ha layer (~12 300 tiles) in about a second.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from fieldgrid.maps.tiles import (
    CRC_BYTES,
    HEADER_BYTES,
    MAGIC,
    SIDE,
    Encoding,
    TileFormatError,
    decode_tile,
)

RUN_MAGIC = b"FGTR"
"""The run-length form's magic (the file's is :data:`~fieldgrid.maps.tiles.MAGIC`)."""
MAX_RUN = 255
CELLS = SIDE * SIDE
_ENCODING_BYTE = 8  # header offset of the encoding code
_CELL: dict[int, np.dtype[np.unsignedinteger[Any]]] = {1: np.dtype(np.uint8), 2: np.dtype("<u2")}


def cell_bytes(encoding: Encoding) -> int:
    """Bytes a cell: 1 for probability8, 2 for log_odds16 and mass8."""
    return 1 if encoding is Encoding.PROBABILITY8 else 2


def run_length_form(tile_bytes: bytes) -> bytes:
    """The run-length form of the tile file ``tile_bytes`` (greedy: runs of up to 255 cells).

    Only what the form needs is checked here (magic, encoding, size): the file's CRC travels
    with it and the receiver checks the expanded image (``prior send`` has decoded the files
    before; a full :func:`decode_tile` would double the cost of a 2-byte tile).

    Raises:
        TileFormatError: no tile file's magic, an unknown encoding, or the wrong size for it.
    """
    if tile_bytes[:4] != MAGIC:
        raise TileFormatError(f"bad magic {tile_bytes[:4]!r}: not a tile file (expected "
                              f"{MAGIC!r})")
    code = tile_bytes[_ENCODING_BYTE] if len(tile_bytes) > _ENCODING_BYTE else 0
    if code not in Encoding._value2member_map_:
        raise TileFormatError(f"tile encoding {code}: unknown (1, 2 or 3)")
    encoding = Encoding(code)
    expected = HEADER_BYTES + encoding.payload_bytes + CRC_BYTES
    if len(tile_bytes) != expected:
        raise TileFormatError(f"tile size {len(tile_bytes)} bytes: a {encoding.label} tile is "
                              f"{expected} bytes")
    cell = _CELL[cell_bytes(encoding)]
    # a cell's bytes as one number (its bytes in file order: "<u2" writes them back the same)
    cells = np.frombuffer(tile_bytes, dtype=cell, count=CELLS, offset=HEADER_BYTES)
    changes = np.flatnonzero(cells[1:] != cells[:-1]) + 1
    starts = np.concatenate(([0], changes))
    lengths = np.diff(np.append(starts, CELLS))
    pieces = (lengths + MAX_RUN - 1) // MAX_RUN  # a run over 255 cells: several runs
    runs = np.empty(int(pieces.sum()), dtype=np.dtype([("count", np.uint8), ("cell", cell)]))
    runs["count"] = MAX_RUN
    runs["count"][np.cumsum(pieces) - 1] = lengths - MAX_RUN * (pieces - 1)
    runs["cell"] = np.repeat(cells[starts], pieces)
    return RUN_MAGIC + tile_bytes[4:HEADER_BYTES] + runs.tobytes() + tile_bytes[-CRC_BYTES:]


def expand_run_length_form(msg: bytes) -> bytes:
    """The tile file a run-length form carries, checked as the ECU checks it.

    Raises:
        TileFormatError: naming the fault: no ``FGTR`` magic, an unknown encoding, a count of
            0, runs that expand to fewer or more than 4096 cells, bytes after the runs that
            fill the tile, or a file image that is no valid tile (CRC, header fields).
    """
    if len(msg) < HEADER_BYTES + CRC_BYTES:
        raise TileFormatError(f"run-length tile: {len(msg)} bytes, shorter than a header and "
                              "a CRC")
    if msg[:4] != RUN_MAGIC:
        raise TileFormatError(f"run-length tile: bad magic {msg[:4]!r} (expected "
                              f"{RUN_MAGIC!r})")
    code = msg[_ENCODING_BYTE]
    if code not in Encoding._value2member_map_:
        raise TileFormatError(f"run-length tile: encoding {code} unknown (1, 2 or 3): the "
                              "cell size is not known")
    w = cell_bytes(Encoding(code))
    body = np.frombuffer(msg, dtype=np.uint8, count=len(msg) - HEADER_BYTES - CRC_BYTES,
                         offset=HEADER_BYTES)
    whole = body.size // (1 + w)
    runs = body[: whole * (1 + w)].reshape(whole, 1 + w)
    counts = runs[:, 0].astype(np.int64)
    filled = np.cumsum(counts)
    # the runs up to the one that reaches 4096 cells (all of them if none does)
    used = int(np.searchsorted(filled, CELLS)) + 1 if whole else 0
    used = min(used, whole)
    zeros = np.flatnonzero(counts[:used] == 0)
    if zeros.size:
        raise TileFormatError(f"run-length tile: run {int(zeros[0])} has count 0 (1 .. 255)")
    total = int(filled[used - 1]) if used else 0
    if total < CELLS:
        tail = body.size - whole * (1 + w)
        part = f" and {tail} bytes of a cut-off run" if tail else ""
        raise TileFormatError(f"run-length tile: short: {whole} runs{part} expand to {total} "
                              f"cells, a tile has {CELLS}")
    if total > CELLS:
        raise TileFormatError(f"run-length tile: long: run {used - 1} takes the cells to "
                              f"{total}, past the tile's {CELLS}")
    extra = body.size - used * (1 + w)
    if extra:
        raise TileFormatError(f"run-length tile: {extra} trailing byte{'s' * (extra != 1)} "
                              f"after the runs that fill the {CELLS} cells")
    payload = np.repeat(runs[:used, 1:], counts[:used], axis=0)
    image = MAGIC + msg[4:HEADER_BYTES] + payload.tobytes() + msg[-CRC_BYTES:]
    try:
        decode_tile(image)
    except TileFormatError as exc:
        raise TileFormatError(f"run-length tile, expanded: {exc}") from None
    return image


def wire_form(tile_bytes: bytes) -> bytes:
    """What FG_PriorTile carries for the file ``tile_bytes``: the shorter of the two forms.

    The run-length form when it is shorter than the file, else the file itself.

    Raises:
        TileFormatError: ``tile_bytes`` is not a valid tile file.
    """
    runs = run_length_form(tile_bytes)
    return runs if len(runs) < len(tile_bytes) else tile_bytes
