"""TileMirror rules (layout reset, refresh, window, gaps), display helpers and the tile dump."""

from __future__ import annotations

import math
import struct
from pathlib import Path

import can
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from fieldgrid.errors import MessageDecodeError
from fieldgrid.protocol import j1939
from fieldgrid.protocol.mirror import (
    DUMP_MAGIC,
    FOLLOW_SWITCH_S,
    PassiveMap,
    PassiveStreams,
    SummaryFollower,
    TileMirror,
    apply_window,
    compare_views,
    mask_block,
    read_tile_dump,
    write_tile_dump,
)
from fieldgrid.protocol.summaries import (
    ALL_LAYERS,
    Block,
    Layout,
    TileMessage,
    decode_layout,
    encode_layout,
    encode_subscribe,
    encode_tiles,
    pack_states,
)
from fieldgrid.protocol.transport import ReassembledMessage

ECU = 0x80
FULL = pack_states([1] * 64)
TWOS = pack_states([2] * 64)


def make_layout(seq: int = 0, *, width: int = 400, c: int = 4, res: float = 0.25,
                anchored: bool = True) -> Layout:
    return Layout(
        sequence=seq,
        coverage_cells=c,
        coverage_width=width,
        coverage_height=width,
        coverage_resolution_m=res,
        local_resolution_m=0.1,
        window_cells=400,
        datum_latitude_deg=48.0 if anchored else None,
        datum_longitude_deg=11.0 if anchored else None,
        datum_height_m=500.0 if anchored else None,
        layers=[("obstacles", 0)],
    )


def cells(**at: int) -> bytes:
    """Block with the given cells set: cells(c5_2=3) sets (5, 2) to 3."""
    out = [0] * 64
    for key, state in at.items():
        u, v = (int(x) for x in key[1:].split("_"))
        out[8 * v + u] = state
    return pack_states(out)


def tiles(seq: int, blocks: list[Block], *, start: bool = False, end: bool = False,
          window: tuple[int, int, int] = (0, 0, 64)) -> TileMessage:
    return TileMessage(seq, start, end, window, blocks)


def test_layout_resets_refresh_clears_subscribed_layers_blocks_overwrite() -> None:
    m = TileMirror(layers=0b01)  # coverage only subscribed
    m.apply(make_layout(0), ECU)
    m.apply(tiles(1, [Block(0, 1, 1, FULL), Block(1, 0, 0, TWOS)], start=True), ECU)
    assert m.blocks(0) == {(1, 1): FULL}
    assert m.blocks(1) == {(0, 0): TWOS}
    m.apply(tiles(2, [Block(0, 1, 1, TWOS), Block(0, 2, 1, FULL)]), ECU)
    assert m.blocks(0) == {(1, 1): TWOS, (2, 1): FULL}
    m.apply(tiles(3, [Block(0, 2, 1, bytes(16))]), ECU)  # an all-zero block clears it
    assert m.blocks(0) == {(1, 1): TWOS}
    m.apply(tiles(4, [Block(0, 5, 5, FULL)], start=True, end=True), ECU)
    assert m.blocks(0) == {(5, 5): FULL}
    assert m.blocks(1) == {(0, 0): TWOS}  # layer 1 not subscribed: kept
    assert (m.refreshes_started, m.refreshes_completed) == (2, 1)
    m.apply(make_layout(5), ECU)
    assert m.view() == {}
    assert m.layout is not None
    assert m.window is None
    assert m.messages == 6
    assert m.sequence_gaps == 0


def test_sequence_gaps_per_source_and_wrap() -> None:
    m = TileMirror()
    m.apply(make_layout(0xFFFE), ECU)
    m.apply(tiles(0xFFFF, []), ECU)
    m.apply(tiles(0, []), ECU)  # wraps: no gap
    assert m.sequence_gaps == 0
    m.apply(tiles(2, []), ECU)  # 1 missing
    assert m.sequence_gaps == 1
    m.apply(tiles(40, []), 0x81)  # another source starts its own sequence
    m.apply(tiles(3, []), ECU)
    assert m.sequence_gaps == 1
    assert m.last_sequence == {ECU: 3, 0x81: 40}


def test_window_rule_masks_and_clears_local_cells_for_good() -> None:
    m = TileMirror()
    m.apply(make_layout(), ECU)
    # window tiles [4, 12) x [0, 8): block (0, 0) = cells [0, 8) -> only u >= 4 inside
    m.apply(tiles(1, [Block(1, 0, 0, FULL), Block(0, 0, 0, FULL)], window=(4, 0, 8)), ECU)
    b = m.blocks(1)[(0, 0)]
    assert [m.state(1, u, 0) for u in range(8)] == [0, 0, 0, 0, 1, 1, 1, 1]
    assert b == cells(**{f"c{u}_{v}": 1 for u in range(4, 8) for v in range(8)})
    assert m.blocks(0) == {(0, 0): FULL}  # the coverage layer has no window
    # window moves away: the block is absent, and stays so when the window comes back
    m.apply(tiles(2, [], window=(100, 100, 8)), ECU)
    assert m.blocks(1) == {}
    m.apply(tiles(3, [], window=(4, 0, 8)), ECU)
    assert m.blocks(1) == {}
    assert m.state(1, 5, 0) == 0
    assert m.blocks(0) == {(0, 0): FULL}


def test_negative_local_indices() -> None:
    m = TileMirror()
    m.apply(make_layout(), ECU)
    m.apply(tiles(1, [Block(1, -1, -2, cells(c7_0=3))], window=(-64, -64, 128)), ECU)
    # summary cell (8 bx + 7, 8 by + 0) = (-1, -16)
    assert m.state(1, -1, -16) == 3
    assert m.state(1, -2, -16) == 0
    assert m.state(1, -1, -15) == 0


def test_mask_block_and_apply_window() -> None:
    assert mask_block(FULL, 0, 0, (0, 0, 8)) is FULL
    assert mask_block(FULL, 1, 0, (0, 0, 8)) == bytes(16)
    half = mask_block(FULL, 0, 0, (0, 4, 8))
    assert half == cells(**{f"c{u}_{v}": 1 for u in range(8) for v in range(4, 8)})
    view = {0: {(9, 9): FULL}, 1: {(0, 0): FULL, (5, 5): FULL}, 2: {(0, 0): bytes(16)}}
    assert apply_window(view, (0, 0, 8)) == {0: {(9, 9): FULL}, 1: {(0, 0): FULL}}


def test_coverage_area() -> None:
    m = TileMirror()
    assert m.coverage_area_m2() == (0.0, 0.0)
    m.apply(make_layout(c=4, res=0.25), ECU)  # summary cell 1 m x 1 m
    m.apply(tiles(1, [Block(0, 0, 0, FULL), Block(0, 1, 0, cells(c0_0=2, c1_0=1, c2_0=3)),
                      Block(1, 0, 0, TWOS)]), ECU)
    assert m.coverage_area_m2() == (64.0 + 2.0, 1.0)  # state 3 unused, layer 1 not coverage
    m.apply(make_layout(2, c=2, res=0.5), ECU)
    m.apply(tiles(3, [Block(0, 0, 0, TWOS)]), ECU)
    assert m.coverage_area_m2() == (64.0, 64.0)


def test_coverage_window_north_up_placement_and_zoom() -> None:
    m = TileMirror()
    m.apply(make_layout(width=400, c=4, res=0.25), ECU)  # map x, y in [-50, 50); cells 1 m
    # summary cell (50, 50) spans x, y in [0, 1); (52, 50) is x in [2, 3); (50, 52) is y [2, 3)
    m.apply(tiles(1, [Block(0, 6, 6, cells(c2_2=1, c4_2=2, c2_4=1))]), ECU)
    assert m.state(0, 50, 50) == 1
    assert m.state(0, 52, 50) == 2
    grid = m.coverage_window(0.5, 0.5, 5, 5, 1.0)
    # columns x: [-2,-1) [-1,0) [0,1) [1,2) [2,3); rows y (north first): (2,3] (1,2] (0,1] ...
    assert grid == [
        [0, 0, 1, 0, 0],
        [0, 0, 0, 0, 0],
        [0, 0, 1, 0, 2],
        [0, 0, 0, 0, 0],
        [0, 0, 0, 0, 0],
    ]
    assert m.coverage_window(0.5, 0.5, 1, 1, 10.0) == [[2]]  # zoomed out: the highest state
    assert m.coverage_window(0.5, 0.5, 4, 4, 0.5) == [  # zoomed in: a cell is 2 x 2 chars
        [0, 0, 0, 0],
        [0, 1, 1, 0],
        [0, 1, 1, 0],
        [0, 0, 0, 0],
    ]
    assert m.coverage_window(40.0, 40.0, 3, 3, 1.0) == [[0] * 3] * 3
    with pytest.raises(ValueError, match="positive"):
        m.coverage_window(0, 0, 0, 3, 1.0)
    assert TileMirror().coverage_window(0, 0, 2, 1, 1.0) == [[0, 0]]


def test_tile_dump_hand_built_bytes(tmp_path: Path) -> None:
    lay = make_layout(0)
    raw_layout = encode_layout(lay)
    states = cells(c1_1=2)
    records = bytes((0,)) + struct.pack("<hh", 3, -4) + states
    records += bytes((1,)) + struct.pack("<hh", -1, 0) + FULL
    records += bytes((1,)) + struct.pack("<hh", 7, 7) + bytes(16)  # zero: dropped
    body = (DUMP_MAGIC + struct.pack("<I", len(raw_layout)) + raw_layout
            + struct.pack("<iiH", -20, 8, 50) + struct.pack("<I", 3) + records)
    path = tmp_path / "tiles.dump"
    path.write_bytes(body)
    layout, window, view = read_tile_dump(path)
    assert layout == decode_equal(lay)
    assert window == (-20, 8, 50)
    assert view == {0: {(3, -4): states}, 1: {(-1, 0): FULL}}
    # write_tile_dump writes the same format (zero blocks are not written)
    again = tmp_path / "again.dump"
    write_tile_dump(again, layout, window, view)
    assert read_tile_dump(again) == (layout, window, view)
    head = body[: -3 * 21 - 4]
    assert again.read_bytes() == head + struct.pack("<I", 2) + records[:-21]


def decode_equal(lay: Layout) -> Layout:
    return decode_layout(encode_layout(lay))


@pytest.mark.parametrize(
    ("cut", "message"),
    [
        (lambda b: b"FGTILES 2\n" + b[10:], "not a tile dump"),
        (lambda b: b[:12], "layout length"),
        (lambda b: b[: 10 + 4 + 20], "truncated in layout"),
        (lambda b: b[:-5], "block record 0"),
        (lambda b: b + b"\x00", "1 bytes after the last block"),
    ],
)
def test_tile_dump_errors(tmp_path: Path, cut: object, message: str) -> None:
    path = tmp_path / "d"
    write_tile_dump(path, make_layout(), (0, 0, 8), {0: {(0, 0): FULL}})
    path.write_bytes(cut(path.read_bytes()))  # type: ignore[operator]
    with pytest.raises(MessageDecodeError, match=message):
        read_tile_dump(path)


def test_mirror_view_compares_with_a_dump(tmp_path: Path) -> None:
    m = TileMirror()
    m.apply(make_layout(0), ECU)
    m.apply(tiles(1, [Block(0, 2, 3, FULL), Block(1, 0, 0, TWOS)], start=True,
                  window=(0, 0, 16)), ECU)
    m.apply(tiles(2, [Block(1, 1, 1, FULL)], end=True, window=(4, 4, 16)), ECU)
    path = tmp_path / "ecu.dump"
    ecu_view = {0: {(2, 3): FULL}, 1: {(0, 0): mask_block(TWOS, 0, 0, (4, 4, 16)),
                                       (1, 1): FULL}}
    write_tile_dump(path, make_layout(0), (4, 4, 16), ecu_view)
    _layout, window, view = read_tile_dump(path)
    assert compare_views(view, m.view(), window=window) == []
    assert m.view() == view
    # a diverging mirror is reported block by block
    m.apply(tiles(3, [Block(0, 2, 3, cells(c0_0=2)), Block(0, 9, 9, FULL)], window=(4, 4, 16)),
            ECU)
    diff = compare_views(view, m.view(), window=window)
    assert len(diff) == 2
    assert diff[0].startswith("layer 0 block (2, 3): 64 cells differ")
    assert diff[1].startswith("layer 0 block (9, 9): only in actual")
    assert compare_views(view, {}, limit=1) == [
        f"layer 0 block (2, 3): only in expected ({FULL.hex()})",
        "... and 2 more differing blocks",
    ]


def _window_reference(m: TileMirror, x: float, y: float, size: tuple[int, int],
                      mpc: float) -> list[list[int]]:
    """Brute force: each character takes the highest state of the cells it overlaps."""
    assert m.layout is not None
    cols, rows = size
    s = m.layout.summary_cell_m
    ox, oy = m.layout.coverage_cell_origin(0, 0)
    x0, y1 = x - cols * mpc / 2, y + rows * mpc / 2
    out = []
    for r in range(rows):
        line = []
        for c in range(cols):
            cx0, cx1 = x0 + c * mpc, x0 + (c + 1) * mpc
            cy0, cy1 = y1 - (r + 1) * mpc, y1 - r * mpc
            best = 0
            for u in range(math.floor((cx0 - ox) / s) - 1, math.ceil((cx1 - ox) / s) + 1):
                for v in range(math.floor((cy0 - oy) / s) - 1, math.ceil((cy1 - oy) / s) + 1):
                    ux0, vy0 = ox + u * s, oy + v * s
                    overlaps = ux0 < cx1 and ux0 + s > cx0 and vy0 < cy1 and vy0 + s > cy0
                    if overlaps:
                        best = max(best, m.state(0, u, v))
            line.append(best)
        out.append(line)
    return out


@settings(max_examples=60, deadline=None)
@given(
    st.dictionaries(st.tuples(st.integers(30, 70), st.integers(30, 70)), st.integers(1, 3),
                    max_size=200),
    st.floats(-20, 20), st.floats(-20, 20), st.sampled_from([0.3, 0.5, 1.0, 2.5, 7.0, 13.0]),
)
# Found in CI: a block cut by the window's edge into one character column and one character row
# was painted whole, so a cell 7 m below the window showed in its bottom row.
@example(cells={(56, 48): 1}, x=2.0, y=9.0, mpc=1.0)
def test_coverage_window_equals_a_brute_force_reference(
    cells: dict[tuple[int, int], int], x: float, y: float, mpc: float
) -> None:
    grouped: dict[tuple[int, int], list[int]] = {}
    for (u, v), state in cells.items():
        grouped.setdefault((u >> 3, v >> 3), [0] * 64)[8 * (v & 7) + (u & 7)] = state
    m = TileMirror()
    m.apply(make_layout(width=400, c=4, res=0.25), ECU)
    m.apply(tiles(1, [Block(0, bx, by, pack_states(s)) for (bx, by), s in grouped.items()]), ECU)
    assert m.coverage_window(x, y, 9, 7, mpc) == _window_reference(m, x, y, (9, 7), mpc)


# ---------------------------------------------------------------------- passive
GW_A, GW_B = 0xA0, 0xA1


def to(gw: int, data: bytes, at: float) -> ReassembledMessage:
    return ReassembledMessage(j1939.PGN_PROPRIETARY_A, ECU, gw, data, at)


def test_follower_takes_the_first_stream_opened_by_a_layout() -> None:
    f = SummaryFollower()
    early = encode_tiles(tiles(4, [Block(0, 0, 0, FULL)]))
    assert not f.feed(to(GW_A, early, 0.0))  # before any Layout: a map without a layout
    assert f.feed(to(GW_A, encode_layout(make_layout(5)), 0.1))
    assert f.stream == (ECU, GW_A)
    assert f.feed(to(GW_A, encode_tiles(tiles(6, [Block(0, 1, 0, FULL)], start=True)), 0.2))
    # the other gateway's stream, refresh included, leaves the followed mirror alone
    assert not f.feed(to(GW_B, encode_layout(make_layout(0)), 0.3))
    assert not f.feed(to(GW_B, encode_tiles(tiles(1, [Block(0, 3, 3, TWOS)], start=True)), 0.4))
    assert f.mirror.blocks(0) == {(1, 0): FULL}
    assert f.mirror.sequence_gaps == 0
    assert (f.applied, f.switches) == (2, 1)


def test_follower_moves_to_another_stream_after_the_followed_one_went_silent() -> None:
    f = SummaryFollower()
    f.feed(to(GW_A, encode_layout(make_layout(9)), 0.0))
    f.feed(to(GW_A, encode_tiles(tiles(10, [Block(0, 1, 0, FULL)], start=True, end=True)), 1.0))
    later = 1.0 + FOLLOW_SWITCH_S + 0.1
    assert f.feed(to(GW_B, encode_layout(make_layout(0)), later))
    assert f.feed(to(GW_B, encode_tiles(tiles(1, [Block(0, 2, 2, TWOS)], start=True)), later))
    assert f.stream == (ECU, GW_B)
    assert f.mirror.blocks(0) == {(2, 2): TWOS}  # the Layout reset the mirror
    assert f.mirror.sequence_gaps == 0  # another stream numbers anew: not a gap
    assert f.switches == 2


def test_follower_takes_the_layer_mask_of_the_followed_subscription() -> None:
    f = SummaryFollower()
    subscribe = j1939.J1939Id(6, j1939.PGN_PROPRIETARY_A, GW_A, ECU)
    f.observe_command(subscribe, encode_subscribe(1, 1785, 0b01))
    f.feed(to(GW_A, encode_layout(make_layout(0)), 0.0))
    assert f.mirror.layers == 0b01
    f.feed(to(GW_A, encode_tiles(tiles(1, [Block(0, 0, 0, FULL), Block(1, 0, 0, FULL)])), 0.1))
    # a refresh start clears only the subscribed layer (coverage)
    f.feed(to(GW_A, encode_tiles(tiles(2, [], start=True)), 0.2))
    assert f.mirror.blocks(0) == {}
    assert f.mirror.blocks(1) == {(0, 0): FULL}


def rts_cts_transfer(src: int, dst: int, data: bytes) -> list[can.Message]:
    """A whole TP RTS/CTS transfer as the bus carries it: RTS, CTS, DTs, EoMA."""
    pgn = j1939.PGN_PROPRIETARY_A.to_bytes(3, "little")
    n = (len(data) + 6) // 7
    size = len(data).to_bytes(2, "little")

    def frame(pgn_of: int, s: int, d: int, body: bytes) -> can.Message:
        return can.Message(arbitration_id=j1939.pack_id(7, pgn_of, s, d), is_extended_id=True,
                           data=body)

    out = [frame(j1939.PGN_TP_CM, src, dst, bytes((0x10, *size, n, 0xFF)) + pgn),
           frame(j1939.PGN_TP_CM, dst, src, bytes((0x11, n, 1, 0xFF, 0xFF)) + pgn)]
    padded = data + b"\xff" * (7 * n - len(data))
    out += [frame(j1939.PGN_TP_DT, src, dst, bytes((k + 1,)) + padded[7 * k: 7 * k + 7])
            for k in range(n)]
    out.append(frame(j1939.PGN_TP_CM, dst, src, bytes((0x13, *size, n, 0xFF)) + pgn))
    return out


def test_passive_map_rebuilds_from_a_transfer_to_another_gateway() -> None:
    pm = PassiveMap()
    frames = rts_cts_transfer(ECU, GW_A, encode_layout(make_layout(0)))
    frames += rts_cts_transfer(ECU, GW_A, encode_tiles(tiles(1, [Block(0, 4, 5, FULL)],
                                                              start=True, end=True)))
    for k, msg in enumerate(frames):
        pm.feed(msg, 0.01 * k)
        pm.poll(0.01 * k)
    assert pm.mirror.layout == decode_equal(make_layout(0))
    assert pm.mirror.blocks(0) == {(4, 5): FULL}
    assert pm.mirror.refreshes_completed == 1
    assert pm.transport.counters.completed_tp == 2


def test_passive_streams_keep_every_stream_and_pick_the_busiest() -> None:
    ps = PassiveStreams()
    subscribe = can.Message(arbitration_id=j1939.pack_id(6, j1939.PGN_PROPRIETARY_A, GW_B, ECU),
                            is_extended_id=True, data=encode_subscribe(1, 1785, 0b01))
    frames = [subscribe]  # before its stream's first summary: the mask still applies
    frames += rts_cts_transfer(ECU, GW_A, encode_layout(make_layout(0)))
    frames += rts_cts_transfer(ECU, GW_A, encode_tiles(tiles(1, [Block(0, 4, 5, FULL)],
                                                              start=True, end=True)))
    frames += rts_cts_transfer(ECU, GW_B, encode_layout(make_layout(7)))
    frames += rts_cts_transfer(ECU, GW_B, encode_tiles(tiles(8, [Block(0, 1, 1, FULL),
                                                                 Block(0, 2, 1, TWOS)],
                                                              start=True, end=True)))
    for k, msg in enumerate(frames):
        ps.feed(msg, 0.01 * k)
        ps.poll(0.01 * k)
    assert set(ps.followers) == {(ECU, GW_A), (ECU, GW_B)}
    assert ps.followers[(ECU, GW_B)].mirror.layers == 0b01
    assert ps.followers[(ECU, GW_A)].mirror.layers == ALL_LAYERS
    busiest = ps.busiest()
    assert busiest is not None
    assert busiest.stream == (ECU, GW_B)  # two coverage blocks against one
    assert busiest.mirror.blocks(0) == {(1, 1): FULL, (2, 1): TWOS}
    assert (ps.summaries, ps.decode_errors) == (4, 0)
    assert busiest.first_at is not None
    assert busiest.last_at is not None
    assert busiest.first_at < busiest.last_at
    only_a = PassiveStreams(subscriber=GW_A)
    for k, msg in enumerate(frames):
        only_a.feed(msg, 0.01 * k)
    assert set(only_a.followers) == {(ECU, GW_A)}
