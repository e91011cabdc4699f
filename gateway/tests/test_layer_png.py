"""fieldgrid.operator.layer_png: a local layer of the mirror drawn north up, tile by tile."""

from __future__ import annotations

from pathlib import Path

import pytest
from PIL import Image

from fieldgrid.operator.layer_png import (
    LAYER_COLOURS,
    LayerExportError,
    layer_id,
    render_layer_png,
)
from fieldgrid.operator.palette import rgba
from fieldgrid.protocol.mirror import TileMirror
from fieldgrid.protocol.summaries import Block, Layout, TileMessage, pack_states


def mirror_with_conflict() -> TileMirror:
    layout = Layout(0, 4, 400, 400, 0.25, 0.1, 512, None, None, None,
                    [("processed", 0), ("crop_ev", 1), ("conflict", 0)])  # fmt: skip
    states = [0] * 64
    states[8 * 2 + 3] = 2  # summary cell (3, 2) of block (-1, 0): tile (-5, 2), occupied
    states[8 * 7 + 7] = 1  # tile (-1, 7) free
    mirror = TileMirror()
    mirror.apply(layout, 0x80)
    blocks = [Block(3, -1, 0, pack_states(states)), Block(1, 0, 0, pack_states([2] * 64))]
    mirror.apply(TileMessage(1, True, True, (-8, -8, 16), blocks), 0x80)
    return mirror


def test_a_local_layer_is_drawn_north_up(tmp_path: Path) -> None:
    mirror = mirror_with_conflict()
    assert layer_id(mirror, "conflict") == 3
    drawn = render_layer_png(mirror, "conflict", tmp_path / "c.png", px_per_tile=2)
    assert (drawn.width, drawn.height, drawn.window) == (32, 32, (-8, -8, 16))
    assert drawn.tile_m == pytest.approx(0.8)
    assert drawn.counts == {0: 254, 1: 1, 2: 1, 3: 0}  # layer 1's blocks are not drawn
    with Image.open(tmp_path / "c.png") as png:
        # tile (u, v) -> pixel column 2 (u - i0), row 2 (side - 1 - (v - j0)): north up
        assert png.getpixel((2 * 3 + 1, 2 * (15 - 10) + 1)) == rgba(LAYER_COLOURS[2])
        assert png.getpixel((2 * 7 + 1, 2 * (15 - 15) + 1)) == rgba(LAYER_COLOURS[1])
        assert png.getpixel((0, 0)) == rgba(LAYER_COLOURS[0])


def test_unknown_layer_or_no_layout_is_refused(tmp_path: Path) -> None:
    with pytest.raises(LayerExportError, match="no Layout"):
        render_layer_png(TileMirror(), "conflict", tmp_path / "x.png")
    with pytest.raises(LayerExportError, match=r"no local layer 'human'.*conflict"):
        render_layer_png(mirror_with_conflict(), "human", tmp_path / "x.png")
    with pytest.raises(ValueError, match="px_per_tile"):
        render_layer_png(mirror_with_conflict(), "conflict", tmp_path / "x.png", px_per_tile=0)


def test_export_layer_needs_a_png(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from fieldgrid import cli

    out = tmp_path / "x.geojson"
    assert cli.main(["export", "--log", str(tmp_path / "a.log"), "--layer", "conflict",
                     "--geojson", str(out)]) == 1  # fmt: skip
    assert "--layer draws a PNG" in capsys.readouterr().err
