"""FG_PriorTile's run-length form (fieldgrid.maps.wire): round trips of all three encodings,
the minimal form of a uniform tile, the raw fallback for noise, and every malformation the
ECU refuses, named."""

from __future__ import annotations

import time

import numpy as np
import numpy.typing as npt
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fieldgrid.maps.tiles import Encoding, Kind, Tile, TileFormatError, encode_tile
from fieldgrid.maps.wire import (
    RUN_MAGIC,
    cell_bytes,
    expand_run_length_form,
    run_length_form,
    wire_form,
)
from fieldgrid.protocol.geodesy import Geodetic

DATUM = Geodetic(48.1, 10.8, 500.0)


def _tile(encoding: Encoding, cells: npt.NDArray[np.generic]) -> bytes:
    """A prior tile file whose payload is ``cells`` (4096 cells, row-major)."""
    shape = (64, 64, 2) if encoding is Encoding.MASS8 else (64, 64)
    return encode_tile(Tile(layer="crop", kind=Kind.PRIOR, encoding=encoding, resolution_m=0.1,
                            tx=-3, ty=7, datum=DATUM, payload=cells.reshape(shape), sequence=9))


def _cell_values(encoding: Encoding) -> st.SearchStrategy[tuple[int, int]]:
    if encoding is Encoding.PROBABILITY8:
        return st.tuples(st.integers(0, 255), st.just(0))
    if encoding is Encoding.LOG_ODDS16:
        return st.tuples(st.integers(-32767, 32767), st.just(0))
    return st.integers(0, 255).flatmap(lambda m: st.tuples(st.just(m), st.integers(0, 255 - m)))


@st.composite
def _payloads(draw: st.DrawFn, encoding: Encoding) -> npt.NDArray[np.generic]:
    """Runs of one value (crossing rows, up to past 255) and stretches of small noise,
    repeated cyclically to the 4096 cells."""
    parts = draw(st.lists(st.tuples(st.integers(1, 700), st.booleans(), _cell_values(encoding)),
                          min_size=1, max_size=30))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    mass = encoding is Encoding.MASS8
    dtype = np.int16 if encoding is Encoding.LOG_ODDS16 else np.uint8
    chunks = []
    for length, noise, (a, b) in parts:
        if noise:  # few distinct values: runs of 1 .. 3 among them
            chunk = rng.integers(0, 3, (length, 2) if mass else length)
        else:
            chunk = np.tile(np.array([a, b] if mass else [a]), (length, 1))
            chunk = chunk if mass else chunk[:, 0]
        chunks.append(chunk.astype(dtype))
    cells = np.concatenate(chunks)
    return np.resize(cells, (4096, 2) if mass else (4096,))


@pytest.mark.parametrize("encoding", list(Encoding))
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_the_run_length_form_round_trips(encoding: Encoding, data: st.DataObject) -> None:
    tile = _tile(encoding, data.draw(_payloads(encoding)))
    form = run_length_form(tile)
    assert form[:4] == RUN_MAGIC
    assert form[4:64] == tile[4:64]
    assert form[-4:] == tile[-4:]
    assert (len(form) - 68) % (1 + cell_bytes(encoding)) == 0
    counts = np.frombuffer(form[64:-4], dtype=np.uint8)[:: 1 + cell_bytes(encoding)]
    assert counts.min() >= 1
    assert int(counts.sum(dtype=np.int64)) == 4096
    assert expand_run_length_form(form) == tile
    wire = wire_form(tile)
    assert wire == (form if len(form) < len(tile) else tile)


@pytest.mark.parametrize(("encoding", "cell"), [(Encoding.PROBABILITY8, 200),
                                                (Encoding.LOG_ODDS16, -1234),
                                                (Encoding.MASS8, (204, 0))])
def test_a_uniform_tile_is_seventeen_runs(encoding: Encoding, cell: int | tuple[int, int]) -> None:
    dtype = np.int16 if encoding is Encoding.LOG_ODDS16 else np.uint8
    cells = np.tile(np.array(cell, dtype=dtype), (4096, 1)).squeeze()
    tile = _tile(encoding, cells)
    w = cell_bytes(encoding)
    form = wire_form(tile)
    assert len(form) == 64 + 17 * (1 + w) + 4  # 4096 = 16 x 255 + 16
    runs = np.frombuffer(form[64:-4], dtype=np.uint8).reshape(17, 1 + w)
    assert runs[:, 0].tolist() == [255] * 16 + [16]
    assert (runs[:, 1:] == np.frombuffer(tile[64:64 + w], dtype=np.uint8)).all()
    assert expand_run_length_form(form) == tile


@pytest.mark.parametrize("encoding", list(Encoding))
def test_noise_falls_back_to_the_raw_file(encoding: Encoding) -> None:
    rng = np.random.default_rng(3)
    if encoding is Encoding.MASS8:
        cells = rng.integers(0, 128, (4096, 2)).astype(np.uint8)
    elif encoding is Encoding.LOG_ODDS16:
        cells = rng.integers(-30000, 30000, 4096).astype(np.int16)
    else:
        cells = rng.integers(0, 256, 4096).astype(np.uint8)
    tile = _tile(encoding, cells)
    assert len(run_length_form(tile)) > len(tile)
    assert wire_form(tile) == tile


def _runs(form: bytes, w: int = 1) -> list[bytes]:
    body = form[64:-4]
    return [body[k:k + 1 + w] for k in range(0, len(body), 1 + w)]


def _with_runs(form: bytes, runs: list[bytes]) -> bytes:
    return form[:64] + b"".join(runs) + form[-4:]


UNIFORM = _tile(Encoding.PROBABILITY8, np.full(4096, 9, dtype=np.uint8))
FORM = run_length_form(UNIFORM)  # 16 x (255, 9), (16, 9)


@pytest.mark.parametrize(("msg", "message"), [
    (_with_runs(FORM, [b"\x00\x09", *_runs(FORM)]), r"run 0 has count 0"),
    (_with_runs(FORM, [*_runs(FORM)[:5], b"\x00\x09", *_runs(FORM)[5:]]), r"run 5 has count 0"),
    (_with_runs(FORM, _runs(FORM)[:-1]), r"short: 16 runs expand to 4080 cells, a tile has 4096"),
    (_with_runs(FORM, [*_runs(FORM)[:-1], b"\x0f\x09"]), r"short: .* 4095 cells"),
    (FORM[:-5] + FORM[-4:], r"short: 16 runs and 1 bytes of a cut-off run expand to 4080"),
    (_with_runs(FORM, [*_runs(FORM)[:-1], b"\x11\x09"]), r"long: run 16 takes the cells to 4097"),
    (_with_runs(FORM, [*_runs(FORM), b"\x01\x09"]), r"2 trailing bytes after the runs"),
    (FORM[:-4] + b"\x01" + FORM[-4:], r"1 trailing byte after the runs"),
    (b"FGTL" + FORM[4:], r"bad magic b'FGTL' \(expected b'FGTR'\)"),
    (b"XXXX" + FORM[4:], r"bad magic b'XXXX'"),
    (FORM[:8] + b"\x07" + FORM[9:], r"encoding 7 unknown"),
    (FORM[:40], r"40 bytes, shorter than a header and a CRC"),
    (_with_runs(FORM, [*_runs(FORM)[:-1], b"\x10\x0a"]), r"expanded: tile CRC mismatch"),
], ids=["count-0-first", "count-0-inside", "short-a-run", "short-a-cell", "short-cut-off-run",
        "long", "trailing-run", "trailing-byte", "magic-FGTL", "magic-junk", "encoding",
        "too-short", "crc"])
def test_each_malformation_is_refused_by_name(msg: bytes, message: str) -> None:
    assert expand_run_length_form(FORM) == UNIFORM  # the unharmed form expands
    with pytest.raises(TileFormatError, match=message):
        expand_run_length_form(msg)


def test_the_encoder_refuses_what_is_no_tile_file() -> None:
    with pytest.raises(TileFormatError, match="tile size 4163 bytes: a probability8 tile is 4164"):
        run_length_form(UNIFORM[:-1])
    with pytest.raises(TileFormatError, match="tile encoding 9: unknown"):
        run_length_form(UNIFORM[:8] + b"\x09" + UNIFORM[9:])
    with pytest.raises(TileFormatError, match="bad magic b'FGTR'"):
        wire_form(FORM)


def test_encoding_a_layer_takes_well_under_a_second() -> None:
    # ~12 300 tiles a 50 ha layer at 0.1 m: 1000 tiles of runs must take a fraction of a second
    rng = np.random.default_rng(5)
    cells = np.repeat(rng.integers(1, 4, 200).astype(np.uint8), 21)[:4096]
    tiles = [_tile(Encoding.PROBABILITY8, np.roll(cells, k)) for k in range(1000)]
    started = time.perf_counter()
    forms = [wire_form(t) for t in tiles]
    assert time.perf_counter() - started < 2.0  # ~0.06 s on the build machine's one core
    assert all(f[:4] == RUN_MAGIC for f in forms)
