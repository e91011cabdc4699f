"""The operator map's geometry, the implement on it, and a mirror that keeps the map on screen.

Which map point each character shows (north-up or heading-up), which characters the
implement's sections cover, and a tile mirror that keeps the last complete map on screen
during a full refresh.

A character is ``metres_per_char`` wide and shows two square map cells stacked (upper and
lower half block), so the view is ``cols`` x ``2 rows`` *half cells*. The view centre (the
machine, or the point panned to) is in character ``(cols // 2, rows // 2)``.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass, field
from typing import Protocol

from fieldgrid.protocol.mirror import TileMirror
from fieldgrid.protocol.summaries import LAYER_COVERAGE, Layout, Summary, TileMessage


class CoverageSource(Protocol):
    """What the map reads: ``fieldgrid.protocol.mirror.TileMirror`` has it."""

    def coverage_window(
        self, x_m: float, y_m: float, cols: int, rows: int, metres_per_char: float
    ) -> list[list[int]]:
        """``rows`` lists of ``cols`` states (0 none, 1 processed, 2 overlap).

        Row 0 is the northern edge, column 0 the western one, (x_m, y_m) the centre; each
        entry covers a square of ``metres_per_char``.
        """
        ...  # pragma: no cover


@dataclass(frozen=True)
class Viewport:
    """Where the map's half cells lie in the map frame (x east, y north, metres).

    ``rotation``: None for north-up; else heading-up, the heading (rad clockwise from north)
    that points up on screen, the view turning about ``centre``. North-up, the half cells sit
    on the coverage grid (``grid_origin`` and every ``metres_per_char`` from it) so a summary
    cell is not smeared over two characters.
    """

    centre: tuple[float, float]
    metres_per_char: float
    cols: int
    rows: int
    rotation: float | None = None
    grid_origin: tuple[float, float] = (0.0, 0.0)

    @property
    def centre_cell(self) -> tuple[int, int]:
        """(column, text row) of the character that holds :attr:`centre`."""
        return self.cols // 2, self.rows // 2

    def _north_up_corner(self) -> tuple[float, float]:
        # western edge of column 0, northern edge of half row 0
        m = self.metres_per_char
        col, row = self.centre_cell
        ox, oy = self.grid_origin
        x0 = ox + m * (math.floor((self.centre[0] - ox) / m) - col)
        y1 = oy + 2 * m * (math.floor((self.centre[1] - oy) / (2 * m)) + 1 + row)
        return x0, y1

    def _axes(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """(screen right, screen up) as map-frame unit vectors (heading-up)."""
        h = self.rotation or 0.0
        return (math.cos(h), -math.sin(h)), (math.sin(h), math.cos(h))

    def half_cell_of(self, x: float, y: float) -> tuple[int, int] | None:
        """(column, half row) showing map point (x, y); None outside the view."""
        m = self.metres_per_char
        if self.rotation is None:
            x0, y1 = self._north_up_corner()
            c, h = math.floor((x - x0) / m), math.floor((y1 - y) / m)
        else:
            (rx, ry), (fx, fy) = self._axes()
            dx, dy = x - self.centre[0], y - self.centre[1]
            col, row = self.centre_cell
            c = math.floor((dx * rx + dy * ry) / m + col + 0.5)
            h = math.floor(2 * row + 1 - (dx * fx + dy * fy) / m)
        if 0 <= c < self.cols and 0 <= h < 2 * self.rows:
            return c, h
        return None

    def coverage(self, source: CoverageSource) -> list[list[int]]:
        """``2 rows`` lists of ``cols`` coverage states, half row 0 at the top.

        North-up: one window of the source. Heading-up: a north-up window large enough for
        the turned view, sampled at each half cell's centre (cost O(cols x rows) more).
        """
        m, cols, rows = self.metres_per_char, self.cols, self.rows
        if self.rotation is None:
            x0, y1 = self._north_up_corner()
            return source.coverage_window(x0 + cols * m / 2, y1 - rows * m, cols, 2 * rows, m)
        cx, cy = self.centre
        side = 2 * math.ceil(math.hypot(cols / 2 + 1, rows + 1)) + 2
        grid = source.coverage_window(cx, cy, side, side, m)
        x0, y1 = cx - side * m / 2, cy + side * m / 2
        (rx, ry), (fx, fy) = self._axes()
        col, row = self.centre_cell
        out: list[list[int]] = []
        for h in range(2 * rows):
            up = (2 * row + 1 - (h + 0.5)) * m
            line: list[int] = []
            for c in range(cols):
                right = (c - col) * m
                x = cx + right * rx + up * fx
                y = cy + right * ry + up * fy
                i, j = math.floor((y1 - y) / m), math.floor((x - x0) / m)
                line.append(grid[i][j] if 0 <= i < side and 0 <= j < side else 0)
            out.append(line)
        return out


SECTION_ON, SECTION_OFF, SECTION_UNKNOWN = 1, 0, -1


def implement_cells(
    view: Viewport,
    pose: tuple[float, float, float | None],
    section_widths_m: list[float],
    section_states: list[int],
) -> dict[tuple[int, int], int]:
    """The half cells the implement's sections cover: (column, half row) -> section state.

    The sections lie side by side across the heading through the pose's reference point,
    section 1 leftmost; ``section_states`` holds :data:`SECTION_ON` / :data:`SECTION_OFF` /
    :data:`SECTION_UNKNOWN` per section. Each section is sampled every half cell so none is
    skipped; a half cell shared by two sections shows the later (the right-hand) one, except
    that an "on" section wins over one that is off. Empty without a heading.
    """
    x, y, heading = pose
    if heading is None:
        return {}
    left = (-math.cos(heading), math.sin(heading))
    total = sum(section_widths_m)
    edge = total / 2  # lateral position (left positive) of section 1's left edge
    step = view.metres_per_char / 2
    cells: dict[tuple[int, int], int] = {}
    for width, state in zip(section_widths_m, section_states, strict=True):
        samples = max(1, math.ceil(width / step))
        for k in range(samples + 1):
            lateral = edge - width * k / samples
            # rounded: cos(pi / 2) is 6e-17, not 0, and would scatter a line along a cell edge
            px, py = round(x + lateral * left[0], 9), round(y + lateral * left[1], 9)
            cell = view.half_cell_of(px, py)
            if cell is not None and cells.get(cell) != SECTION_ON:
                cells[cell] = state
        edge -= width
    return cells


def _same_frame(a: Layout, b: Layout) -> bool:
    """Two layouts describe the same map frame and grid (only their sequence differs)."""
    return dataclasses.replace(a, sequence=0) == dataclasses.replace(b, sequence=0)


@dataclass
class BufferedMirror(TileMirror):
    """A :class:`TileMirror` whose map stays on screen while a full refresh rebuilds it.

    A full refresh (the ECU's layout, then tiles flagged start ... end) clears a mirror at its
    start, and on a large field at a small bus budget takes minutes. At the refresh's layout
    the mirror keeps a copy of itself (:attr:`shown`); :meth:`coverage_window` reads that copy
    until the tiles flagged refresh end arrive, then the rebuilt mirror. A layout with another
    grid (a different map) drops the copy at once. Everything else (the applied view,
    counters) is the live mirror's.
    """

    shown: TileMirror | None = field(default=None, init=False, repr=False)
    """The map on screen while a refresh runs (None: the live mirror is shown)."""
    refresh_blocks: int = field(default=0, init=False)
    """Coverage blocks received since the refresh began."""

    def apply(self, msg: Summary, source: int) -> None:
        """Apply as :meth:`TileMirror.apply`, keeping the complete map while refreshing."""
        starts = isinstance(msg, Layout) or (isinstance(msg, TileMessage) and msg.refresh_start)
        if starts and self.shown is None and self.blocks(LAYER_COVERAGE):
            self.shown = copy.deepcopy(self)  # once per refresh: O(blocks)
            self.refresh_blocks = 0
        shown = self.shown
        layout = None if shown is None else shown.layout
        if isinstance(msg, Layout) and layout is not None and not _same_frame(layout, msg):
            self.shown = None  # another map: nothing of the old one to keep
        super().apply(msg, source)
        if isinstance(msg, TileMessage):
            if self.shown is not None:
                self.refresh_blocks += sum(b.layer == LAYER_COVERAGE for b in msg.blocks)
            if msg.refresh_end:
                self.shown = None

    @property
    def refreshing(self) -> bool:
        """A refresh is under way and the previous map is shown."""
        return self.shown is not None

    def refresh_progress(self) -> tuple[int, int] | None:
        """(coverage blocks received, blocks of the map shown) while refreshing, else None."""
        if self.shown is None:
            return None
        return self.refresh_blocks, len(self.shown.blocks(LAYER_COVERAGE))

    def coverage_window(
        self, x_m: float, y_m: float, cols: int, rows: int, metres_per_char: float
    ) -> list[list[int]]:
        """As :meth:`TileMirror.coverage_window`, of :attr:`shown` while a refresh runs."""
        if self.shown is not None:
            return self.shown.coverage_window(x_m, y_m, cols, rows, metres_per_char)
        return super().coverage_window(x_m, y_m, cols, rows, metres_per_char)
