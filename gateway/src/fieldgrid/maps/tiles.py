"""The ECU's tile file, version 1 (docs/maps.md): encode, decode, paths, atomic writes.

A tile is ``SIDE x SIDE`` map cells of one layer; its payload array is indexed
``[cj, ci]`` (row ``cj`` northwards, column ``ci`` eastwards), so the row-major bytes are the
file's ``cj * 64 + ci`` order. Shapes: ``(64, 64)`` int16 for ``log_odds16``, ``(64, 64)``
uint8 for ``probability8``, ``(64, 64, 2)`` uint8 (m(O), m(F)) for ``mass8``.

The conversions between a probability (float, NaN = unknown) and the cell encodings live here
too, so the importer and any reader agree on the rounding.
"""

from __future__ import annotations

import math
import os
import re
import struct
import zlib
from dataclasses import dataclass, field
from enum import IntEnum
from pathlib import Path

import numpy as np
import numpy.typing as npt

from fieldgrid.errors import FieldgridError, InvalidValueError
from fieldgrid.protocol.geodesy import Geodetic

MAGIC = b"FGTL"
VERSION = 1
HEADER_BYTES = 64
SIDE = 64
CRC_BYTES = 4
LOG_ODDS_SCALE = 1024.0
"""log_odds16: int16 units of 1/1024 (the grid's own fixed point, docs/grid.md)."""
LOG_ODDS_LIMIT = 32767
"""log_odds16 clamps to +-32767: symmetric, so p and 1 - p stay exact opposites."""

# magic, version, header size, encoding, kind, side, resolution, tx, ty, lat, lon, h,
# CRC-32 of the layer name, sequence: 64 bytes, little-endian, no padding
_HEADER = struct.Struct("<4sHHBBHdiidddIQ")
assert _HEADER.size == HEADER_BYTES

LAYER_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,22}")
"""A grid layer name (1 .. 23 characters) that is also a safe folder name under tiles/."""


class TileFormatError(FieldgridError):
    """A tile file that is not a valid version-1 tile, or a tile that cannot be encoded."""


class Encoding(IntEnum):
    """The payload's cell encoding (header byte 8)."""

    LOG_ODDS16 = 1
    PROBABILITY8 = 2
    MASS8 = 3

    @property
    def label(self) -> str:
        """The name docs/maps.md and the CLI use: ``log_odds16``, ``probability8``, ``mass8``."""
        return self.name.lower()

    @property
    def payload_bytes(self) -> int:
        """Bytes of a tile's payload: 2 a cell for log_odds16 and mass8, 1 for probability8."""
        return SIDE * SIDE * (1 if self is Encoding.PROBABILITY8 else 2)

    @classmethod
    def from_label(cls, label: str) -> Encoding:
        """The encoding named ``label``.

        Raises:
            InvalidValueError: no encoding has that name.
        """
        for encoding in cls:
            if encoding.label == label:
                return encoding
        names = ", ".join(e.label for e in cls)
        raise InvalidValueError(f"encoding {label!r}: unknown; use one of {names}")


class Kind(IntEnum):
    """Who wrote the tile (header byte 9): an import (prior) or the ECU (seen)."""

    PRIOR = 1
    SEEN = 2


def layer_crc(name: str) -> int:
    """CRC-32 of a layer name's UTF-8 bytes (header offset 52)."""
    return zlib.crc32(name.encode("utf-8"))


def check_layer_name(name: str) -> str:
    """``name`` when it can be a grid layer and a folder name; else InvalidValueError."""
    if not LAYER_NAME.fullmatch(name):
        raise InvalidValueError(
            f"layer name {name!r}: use 1 .. 23 letters, digits, '_', '-' or '.' "
            "(not starting with '.' or '-'): it names a grid layer and a folder"
        )
    return name


def _payload_shape(encoding: Encoding) -> tuple[int, ...]:
    return (SIDE, SIDE, 2) if encoding is Encoding.MASS8 else (SIDE, SIDE)


def _payload_dtype(encoding: Encoding) -> np.dtype[np.generic]:
    return np.dtype("<i2") if encoding is Encoding.LOG_ODDS16 else np.dtype(np.uint8)


@dataclass(frozen=True)
class Tile:
    """One tile: the header's fields and the payload (see the module docstring for its shape).

    ``layer`` is the layer's name; a tile decoded without it knows only ``layer_crc`` (the
    file holds the CRC, the name is in its path). ``layer_crc`` is computed from ``layer``
    when not given.
    """

    layer: str | None
    kind: Kind
    encoding: Encoding
    resolution_m: float
    tx: int
    ty: int
    datum: Geodetic
    payload: npt.NDArray[np.generic] = field(repr=False)
    sequence: int = 0
    layer_crc: int = -1

    def __post_init__(self) -> None:
        """Fill in ``layer_crc``; refuse one that contradicts ``layer``."""
        if self.layer is not None:
            crc = layer_crc(self.layer)
            if self.layer_crc not in (-1, crc):
                raise TileFormatError(
                    f"tile ({self.tx}, {self.ty}): layer name CRC 0x{self.layer_crc:08X} is not "
                    f"that of layer {self.layer!r} (0x{crc:08X})"
                )
            object.__setattr__(self, "layer_crc", crc)
        elif self.layer_crc < 0:
            raise TileFormatError("a tile needs its layer's name or the CRC of it")

    def known_cells(self) -> int:
        """Cells that are not unknown (log-odds 0, q = 0, vacuous mass)."""
        nonzero = self.payload != 0
        if self.encoding is Encoding.MASS8:
            nonzero = nonzero.any(axis=2)
        return int(np.count_nonzero(nonzero))


def encode_tile(tile: Tile) -> bytes:
    """The tile's file content (header, payload, CRC-32).

    Raises:
        TileFormatError: a field outside what the format holds (a payload of the wrong shape
            or type, masses over 255, a resolution that is not positive, tx/ty beyond int32).
    """
    shape, dtype = _payload_shape(tile.encoding), _payload_dtype(tile.encoding)
    payload = np.asarray(tile.payload)
    if payload.shape != shape or payload.dtype.kind != dtype.kind:
        raise TileFormatError(
            f"tile ({tile.tx}, {tile.ty}): a {tile.encoding.label} payload is {dtype} "
            f"{shape}, not {payload.dtype} {payload.shape}"
        )
    if tile.encoding is Encoding.MASS8 and int(payload.sum(axis=2, dtype=np.int32).max()) > 255:
        raise TileFormatError(f"tile ({tile.tx}, {tile.ty}): m(O) + m(F) over 255 in a cell")
    if not (math.isfinite(tile.resolution_m) and tile.resolution_m > 0):
        raise TileFormatError(f"tile resolution {tile.resolution_m}: must be a positive number")
    try:
        header = _HEADER.pack(
            MAGIC, VERSION, HEADER_BYTES, tile.encoding, tile.kind, SIDE, tile.resolution_m,
            tile.tx, tile.ty, tile.datum.latitude_deg, tile.datum.longitude_deg,
            tile.datum.height_m, tile.layer_crc, tile.sequence,
        )
    except struct.error as exc:  # tx / ty beyond int32, a negative sequence
        raise TileFormatError(f"tile ({tile.tx}, {tile.ty}): {exc}") from exc
    body = header + payload.astype(dtype, copy=False).tobytes()
    return body + struct.pack("<I", zlib.crc32(body))


def decode_tile(data: bytes, layer: str | None = None) -> Tile:
    """The tile in ``data``; with ``layer``, its name's CRC must match too.

    The checks run in the order that names the real fault: what the file is (magic,
    version, header size), its geometry (encoding, side, then the size they imply: a
    truncated file says so rather than failing its CRC), then the CRC, then the fields the
    CRC covers (kind, resolution, masses, the layer).

    Raises:
        TileFormatError: naming the first check that failed.
    """
    if len(data) < HEADER_BYTES + CRC_BYTES:
        raise TileFormatError(
            f"{len(data)} bytes: too short for a tile (a header alone is {HEADER_BYTES} bytes)"
        )
    (magic, version, header_bytes, encoding_code, kind_code, side, resolution, tx, ty,
     lat, lon, h, name_crc, sequence) = _HEADER.unpack_from(data)
    if magic != MAGIC:
        raise TileFormatError(f"bad magic {magic!r}: not a tile file (expected {MAGIC!r})")
    if version != VERSION:
        raise TileFormatError(f"tile version {version}: this gateway reads version {VERSION}")
    if header_bytes != HEADER_BYTES:
        raise TileFormatError(f"tile header size {header_bytes}: version 1 has {HEADER_BYTES}")
    if encoding_code not in Encoding._value2member_map_:
        raise TileFormatError(f"tile encoding {encoding_code}: unknown (1, 2 or 3)")
    encoding = Encoding(encoding_code)
    if side != SIDE:
        raise TileFormatError(f"tile side {side}: version 1 tiles are {SIDE} cells a side")
    expected = HEADER_BYTES + encoding.payload_bytes + CRC_BYTES
    if len(data) != expected:
        raise TileFormatError(
            f"tile size {len(data)} bytes: a {encoding.label} tile is {expected} bytes"
        )
    (stored_crc,) = struct.unpack_from("<I", data, expected - CRC_BYTES)
    actual_crc = zlib.crc32(data[: expected - CRC_BYTES])
    if stored_crc != actual_crc:
        raise TileFormatError(
            f"tile CRC mismatch (stored 0x{stored_crc:08X}, computed 0x{actual_crc:08X}): "
            "the file is damaged"
        )
    if kind_code not in Kind._value2member_map_:
        raise TileFormatError(f"tile kind {kind_code}: unknown (1 prior, 2 seen)")
    if not (math.isfinite(resolution) and resolution > 0):
        raise TileFormatError(f"tile resolution {resolution}: not a positive number")
    payload = np.frombuffer(
        data, dtype=_payload_dtype(encoding), count=SIDE * SIDE * (2 if encoding is
        Encoding.MASS8 else 1), offset=HEADER_BYTES,
    ).reshape(_payload_shape(encoding))
    if encoding is Encoding.MASS8 and int(payload.sum(axis=2, dtype=np.int32).max()) > 255:
        raise TileFormatError("tile masses: m(O) + m(F) over 255 in a cell")
    if layer is not None and name_crc != layer_crc(layer):
        raise TileFormatError(
            f"tile layer CRC 0x{name_crc:08X}: not layer {layer!r} (0x{layer_crc(layer):08X})"
        )
    return Tile(
        layer=layer, kind=Kind(kind_code), encoding=encoding, resolution_m=resolution, tx=tx,
        ty=ty, datum=Geodetic(lat, lon, h), payload=payload, sequence=sequence,
        layer_crc=name_crc,
    )


def tile_path(root: str | Path, layer: str, kind: Kind, tx: int, ty: int) -> Path:
    """``root/tiles/<layer>/<kind>/<tx>_<ty>.tile`` (root: a state directory)."""
    return Path(root) / "tiles" / check_layer_name(layer) / kind.name.lower() / f"{tx}_{ty}.tile"


def read_tile(path: str | Path) -> Tile:
    """Decode the tile at ``path``, its layer name (checked against the CRC) from the path."""
    path = Path(path)
    try:
        return decode_tile(path.read_bytes(), layer=path.parent.parent.name)
    except TileFormatError as exc:
        raise TileFormatError(f"{path}: {exc}") from exc


def write_atomically(path: Path, data: bytes) -> None:
    """Write ``path`` as the ECU does: ``path.tmp``, fsync, rename.

    A crash leaves the old file or the new one, never a torn one (the ECU never reads a
    ``*.tmp``).

    The directory's own fsync (which makes the rename durable) is left to the caller, once a
    folder (:func:`fsync_dir`): per file it would double the cost of an import.
    """
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    try:
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view) :]
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)


def fsync_dir(path: Path) -> None:
    """Fsync a directory: the renames into it survive a power cut."""
    fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


# -- cell encodings ------------------------------------------------------------------------


def probability_to_q8(p: npt.ArrayLike) -> npt.NDArray[np.uint8]:
    """probability8: ``q = 1 + round(254 p)`` (p clipped to [0, 1]); NaN (unknown) -> 0."""
    p = np.asarray(p, dtype=np.float64)
    q = 1.0 + np.rint(np.clip(p, 0.0, 1.0) * 254.0)
    return np.where(np.isnan(p), 0, q).astype(np.uint8)


def q8_to_probability(q: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """probability8 back: ``p = (q - 1) / 254``; q = 0 (unknown) -> NaN."""
    q = np.asarray(q, dtype=np.float64)
    return np.where(q == 0, np.nan, (q - 1.0) / 254.0)


def probability_to_log_odds16(p: npt.ArrayLike) -> npt.NDArray[np.int16]:
    """log_odds16: ``round(1024 ln(p / (1 - p)))`` clamped to +-32767; NaN (unknown) -> 0.

    0 is both "unknown" and p = 0.5 in this encoding: the grid treats them alike (its prior
    is 0.5).
    """
    p = np.asarray(p, dtype=np.float64)
    with np.errstate(divide="ignore"):  # p = 0 or 1: +-inf, clamped
        logit = np.log(p) - np.log1p(-p)
    scaled = np.clip(np.rint(logit * LOG_ODDS_SCALE), -LOG_ODDS_LIMIT, LOG_ODDS_LIMIT)
    return np.where(np.isnan(p), 0, scaled).astype(np.int16)


def log_odds16_to_probability(v: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """log_odds16 back: ``1 / (1 + exp(-v / 1024))`` (0 -> 0.5, which is also unknown)."""
    v = np.asarray(v, dtype=np.float64)
    return np.asarray(1.0 / (1.0 + np.exp(-v / LOG_ODDS_SCALE)), dtype=np.float64)


def probability_to_mass8(p: npt.ArrayLike) -> npt.NDArray[np.uint8]:
    """mass8 (shape ``p.shape + (2,)``): the least committed mass of pignistic probability p.

    ``m(O) = max(0, 2p - 1)``, ``m(F) = max(0, 1 - 2p)``, the rest on m(Theta).

    So p = 0.5 is vacuous, p = 0.9 is m(O) = 0.8 (BetP(O) = m(O) + m(Theta) / 2 = 0.9), and a
    probability read back from any of the three encodings is the same. NaN -> (0, 0).
    """
    p = np.nan_to_num(np.clip(np.asarray(p, dtype=np.float64), 0.0, 1.0), nan=0.5)
    occupied = np.rint(np.maximum(0.0, 2.0 * p - 1.0) * 255.0)
    free = np.rint(np.maximum(0.0, 1.0 - 2.0 * p) * 255.0)  # one of the two is 0: sum <= 255
    return np.stack([occupied, free], axis=-1).astype(np.uint8)


def mass8_to_probability(m: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """mass8 back to the pignistic probability ``m(O) + m(Theta) / 2``; vacuous -> NaN."""
    m = np.asarray(m, dtype=np.float64) / 255.0
    occupied, free = m[..., 0], m[..., 1]
    betp = occupied + (1.0 - occupied - free) / 2.0
    return np.where((occupied == 0) & (free == 0), np.nan, betp)


def encode_probabilities(p: npt.ArrayLike, encoding: Encoding) -> npt.NDArray[np.generic]:
    """Probabilities (NaN = unknown) as the payload of ``encoding``."""
    if encoding is Encoding.LOG_ODDS16:
        return probability_to_log_odds16(p)
    if encoding is Encoding.PROBABILITY8:
        return probability_to_q8(p)
    return probability_to_mass8(p)


def decode_probabilities(payload: npt.ArrayLike, encoding: Encoding) -> npt.NDArray[np.float64]:
    """A payload back to probabilities (NaN = unknown; log_odds16's 0 is 0.5)."""
    if encoding is Encoding.LOG_ODDS16:
        return log_odds16_to_probability(payload)
    if encoding is Encoding.PROBABILITY8:
        return q8_to_probability(payload)
    return mass8_to_probability(payload)
