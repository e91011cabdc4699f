"""A local grid layer of a :class:`~fieldgrid.protocol.mirror.TileMirror` as a PNG.

The coverage export (:mod:`fieldgrid.operator.export`) draws the processed-area map in the
map frame; the local layers (``grid.layers``: crop, human, the contradicting IPM's conflict,
...) are summarised in the odom frame as one 2-bit state per 8 x 8-cell grid tile
(docs/summaries.md). This draws one of them over the latest window, north up, ``px_per_tile``
pixels per tile, in :data:`LAYER_COLOURS`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from PIL import Image, ImageDraw

from fieldgrid.errors import FieldgridError, InvalidValueError
from fieldgrid.operator.palette import rgba
from fieldgrid.protocol.mirror import TileMirror
from fieldgrid.protocol.summaries import BLOCK_SIDE, cell_state

LAYER_COLOURS = {0: "#262626", 1: "#d9d9d9", 2: "#d03a2a", 3: "#b040c0"}
"""Local tile state (0 unknown, 1 free, 2 occupied, 3 conflict) -> ``#rrggbb``."""


class LayerExportError(FieldgridError):
    """The mirror has no layout or no window yet, or no local layer of that name."""


@dataclass(frozen=True, slots=True)
class LayerImage:
    """What :func:`render_layer_png` drew: size, the window and the tiles per state."""

    width: int
    height: int
    tile_m: float
    """Side of one tile (summary cell), m."""
    window: tuple[int, int, int]
    """``tile_i0, tile_j0, window_tiles``: tile (tile_i0, tile_j0) is the lower-left corner."""
    counts: dict[int, int]
    """Tiles drawn per state."""


def layer_id(mirror: TileMirror, name: str) -> int:
    """Tile-message layer id of local layer ``name`` (1 + its index in the Layout).

    Raises:
        LayerExportError: no layout yet, or no local layer of that name.
    """
    if mirror.layout is None:
        raise LayerExportError("no Layout received yet")
    names = [n for n, _ in mirror.layout.layers]
    if name not in names:
        raise LayerExportError(f"no local layer {name!r} (the ECU has {', '.join(names)})")
    return 1 + names.index(name)


def render_layer_png(
    mirror: TileMirror, name: str, path: str | Path, px_per_tile: int = 4
) -> LayerImage:
    """Draw local layer ``name`` over the mirror's window into the PNG ``path``.

    Cost: O(window tiles). Raises LayerExportError (see :func:`layer_id`; also when no tile
    message gave the window yet), ValueError for ``px_per_tile`` < 1, OSError when the file
    cannot be written.
    """
    if px_per_tile < 1:
        raise InvalidValueError(f"px_per_tile must be >= 1, got {px_per_tile}")
    layer = layer_id(mirror, name)
    if mirror.window is None:
        raise LayerExportError("no tile message received yet: the window is unknown")
    assert mirror.layout is not None  # layer_id checked it
    i0, j0, side = mirror.window
    size = side * px_per_tile
    image = Image.new("RGBA", (size, size), rgba(LAYER_COLOURS[0]))
    draw = ImageDraw.Draw(image)
    counts = dict.fromkeys(LAYER_COLOURS, 0)
    counts[0] = side * side
    for (bx, by), states in mirror.blocks(layer).items():
        for v in range(BLOCK_SIDE):
            for u in range(BLOCK_SIDE):
                s = cell_state(states, u, v)
                tu, tv = BLOCK_SIDE * bx + u - i0, BLOCK_SIDE * by + v - j0
                if s == 0 or not (0 <= tu < side and 0 <= tv < side):
                    continue
                counts[0] -= 1
                counts[s] += 1
                top = (side - 1 - tv) * px_per_tile  # north up
                draw.rectangle(
                    (tu * px_per_tile, top, (tu + 1) * px_per_tile - 1, top + px_per_tile - 1),
                    fill=rgba(LAYER_COLOURS[s]),
                )
    image.save(path, format="PNG")
    tile_m = BLOCK_SIDE * mirror.layout.local_resolution_m
    return LayerImage(size, size, tile_m, (i0, j0, side), counts)
