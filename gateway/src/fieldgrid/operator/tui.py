"""The operator terminal of ``fieldgrid monitor``: a textual app for 60 x 20 and up (SSH).

It shows a :class:`fieldgrid.operator.monitor.MonitorState` (kept up to date by a receive
thread, see :func:`run_tui`) and a coverage map drawn from anything with the
:class:`~fieldgrid.operator.map_view.CoverageSource` method (a
:class:`~fieldgrid.operator.map_view.BufferedMirror` mirrored by a subscribing
:class:`~fieldgrid.protocol.node.GatewayNode`, which keeps the last complete map on screen
during a full refresh):

- an alert bar across the whole width when the ECU is silent, cannot claim, has not been
  seen, or lost its pose; while the ECU is silent every value is greyed (stale), and a lost
  pose keeps the map at the last known position with a grey marker;
- the map: processed area (green) and overlap (red), the machine as an arrow along its
  heading and the implement's sections across it (blue on, light grey off); north-up or
  heading-up, zoomed and panned; each character is two map cells stacked (upper / lower
  half block), so cells are square;
- the section bar: per section on / off and the ECU's look-ahead hint;
- area, overlap, speed, ECU health, bus load and the active DM1 faults in plain words (all
  of them on ``d``); at 120 x 40 and more a details panel, below 80 x 24 the health panel
  gives way to a note saying so.

Keys: :data:`KEYS`.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager, nullcontext
from typing import Any, ClassVar

import can
from rich.segment import Segment
from rich.style import Style
from rich.text import Text
from textual import events
from textual.app import App, ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical, VerticalScroll
from textual.screen import ModalScreen
from textual.strip import Strip
from textual.widget import Widget
from textual.widgets import Footer, Static

from fieldgrid.operator.map_view import (
    SECTION_OFF,
    SECTION_ON,
    SECTION_UNKNOWN,
    BufferedMirror,
    CoverageSource,
    Viewport,
    implement_cells,
)
from fieldgrid.operator.monitor import (
    HINT_NOT_AVAILABLE,
    HINT_NOT_INSTALLED,
    HINT_PROCESSED_AHEAD,
    HINT_WORK,
    Monitor,
    MonitorState,
    fault_text,
    heading_degrees,
)
from fieldgrid.operator.palette import COVERAGE_COLOURS
from fieldgrid.protocol.field_command import NoAnswerError, start_new_field
from fieldgrid.protocol.mirror import PassiveMap
from fieldgrid.protocol.node import ClaimState, GatewayNode, NodeOptions

STATE_NONE, STATE_PROCESSED, STATE_OVERLAP = 0, 1, 2
STATE_COLOURS = COVERAGE_COLOURS
"""Map colours per coverage state, the PNG export's too (truecolor; terminals with fewer
colours approximate)."""
IMPLEMENT_COLOURS = {
    SECTION_ON: "#3fa9f5",
    SECTION_OFF: "#c8c8c8",
    SECTION_UNKNOWN: "#6c6c6c",
}
"""Map colours of the implement's sections: on, off, state not received yet."""
MARKER_COLOUR = "#ffffff"
STALE_COLOUR = "#6c6c6c"
"""Values the ECU has not refreshed (silent), and the marker of a lost pose."""
ARROWS = "↑↗→↘↓↙←↖"
"""Machine marker by heading, clockwise from north in steps of 45°."""
NO_HEADING_MARKER = "●"
ZOOM_LEVELS_M = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0)
"""Metres per map cell (one character wide, half a character tall)."""
DEFAULT_ZOOM_M = 1.0
SCALE_LENGTHS_M = (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000)
PAN_FRACTION = 0.25
"""An arrow key moves the view by this share of its width (or height)."""
DEFAULT_SECTION_WIDTH_M = 1.5
"""fieldgridd's default section width: the map assumes it until an implement sends DDI 67."""
ON_SYMBOL, OFF_SYMBOL, UNKNOWN_SYMBOL = "█", "·", "?"
HINT_TUI_SYMBOLS = {
    HINT_WORK: "·",
    HINT_PROCESSED_AHEAD: "▲",
    HINT_NOT_AVAILABLE: "?",
    HINT_NOT_INSTALLED: " ",
}
"""Section hints: ▲ = the ground ahead of the section is already processed."""
ON_STYLE, OFF_STYLE, AHEAD_STYLE = "bold #2e9d4a", "#808080", "bold #e0c020"
SECTION_ON_STYLE = f"bold {IMPLEMENT_COLOURS[SECTION_ON]}"
FAULT_STYLE = "bold #ffb000"
NEW_FIELD_TIMEOUT_S = 5.0
"""How long ``n`` waits for the ECU's acknowledgement (as ``fieldgrid field new``)."""
SILENT_AFTER_S = 2.5
"""The ECU sends FG_ frames every 1 s at the slowest (200 ms pose and hints)."""
SMALL, NORMAL, LARGE = "small", "normal", "large"
LARGE_SIZE = (120, 40)
NORMAL_SIZE = (80, 24)
FAULT_ROWS = {SMALL: 1, NORMAL: 3, LARGE: 7}
"""DM1 rows in the panel per layout (``d`` lists every fault)."""
HIDDEN_NOTE = "hidden below 80 x 24:\nECU health (enlarge)"
KEYS = (
    ("q, Ctrl-C", "quit"),
    ("?", "this help"),
    ("+ / -", "zoom in / out (0.25 .. 16 m per character)"),
    ("arrows", "pan the map (the view stops following the machine)"),
    ("c", "centre on the machine (and follow it again)"),
    ("h", "heading-up / north-up"),
    ("d", "every active DM1 fault"),
    ("r", "full refresh of the map (the old map stays until the new one is complete)"),
    ("n", "start a new field: the ECU archives its map and starts an empty one (asks first)"),
    ("Esc", "close help / fault list"),
)
"""Every key of the terminal, as ``?`` shows it."""


def arrow_for(heading_rad: float | None) -> str:
    """The marker for ``heading_rad`` (clockwise from north); a dot when unknown."""
    if heading_rad is None or not math.isfinite(heading_rad):
        return NO_HEADING_MARKER
    return ARROWS[round(heading_rad / (math.pi / 4)) % 8]


def scale_bar(metres_per_char: float, max_chars: int = 16) -> str:
    """``├────┤ 5 m``: the longest round length that fits in ``max_chars`` characters."""
    best = None
    for length in SCALE_LENGTHS_M:
        chars = round(length / metres_per_char)
        if 3 <= chars <= max_chars:
            best = (length, chars)
    if best is None:
        return f"{metres_per_char:g} m/char"
    length, chars = best
    return "├" + "─" * (chars - 2) + f"┤ {length} m"


def section_geometry(state: MonitorState) -> tuple[list[float], bool]:
    """Section widths (section 1 first) and whether they were measured.

    The ECU publishes the section count and states, not the widths: the implement's working
    width (DDI 67) shared equally when a node sends it, else :data:`DEFAULT_SECTION_WIDTH_M`.
    """
    count = state.section_count
    if state.working_width_m is not None:
        return [state.working_width_m / count] * count, True
    return [DEFAULT_SECTION_WIDTH_M] * count, False


def section_states(state: MonitorState) -> list[int]:
    """Per section :data:`SECTION_ON` / :data:`SECTION_OFF`, or unknown before a status."""
    if not state.sections_on:
        return [SECTION_UNKNOWN] * state.section_count
    return [SECTION_ON if on else SECTION_OFF for on in state.sections_on[: state.section_count]]


class CoverageMap(Widget):
    """The coverage map (machine in the middle unless panned), north-up or heading-up.

    ``metres_per_char`` is the width of one character = the side of one map cell; a
    character shows two cells (upper half block: the one further up the screen).
    """

    DEFAULT_CSS = """
    CoverageMap { border: round $secondary; }
    """

    def __init__(self, source: CoverageSource | None = None, *, id: str | None = None) -> None:  # noqa: A002
        """Show ``source`` (None: an empty map and a note that no tiles are mirrored)."""
        super().__init__(id=id)
        self.source = source
        self.zoom_index = ZOOM_LEVELS_M.index(DEFAULT_ZOOM_M)
        self.heading_up = False
        self.follow = True
        """The view centres on the machine (False once panned, until ``c``)."""
        self.centre_m: tuple[float, float] = (0.0, 0.0)
        self.pose: tuple[float, float, float | None] | None = None
        """The machine drawn: the latest pose, or the last known one (``stale``)."""
        self.stale = False
        self.status: str | None = None
        self.view: Viewport | None = None
        self.cells: list[list[int]] = []
        """The states drawn last, half row 0 at the top: 2 x height rows of width cells."""
        self.implement: dict[tuple[int, int], int] = {}
        """Half cells of the implement's sections drawn last: (column, half row) -> state."""
        self._sections: tuple[list[float], list[int]] = ([], [])

    @property
    def metres_per_char(self) -> float:
        """Current zoom: metres per character (width) = per map cell."""
        return ZOOM_LEVELS_M[self.zoom_index]

    @property
    def rotation(self) -> float | None:
        """The heading up on screen (None: north-up, also heading-up without a heading)."""
        if not self.heading_up or self.pose is None:
            return None
        return self.pose[2]

    def zoom(self, step: int) -> None:
        """``step`` > 0 zooms in (fewer metres per character)."""
        self.zoom_index = min(max(self.zoom_index - step, 0), len(ZOOM_LEVELS_M) - 1)
        self._titles()

    def pan(self, right: int, up: int) -> None:
        """Move the view by ``right`` / ``up`` steps of :data:`PAN_FRACTION` of its size."""
        m = self.metres_per_char
        dx = right * PAN_FRACTION * self.size.width * m
        dy = up * PAN_FRACTION * 2 * self.size.height * m
        h = self.rotation or 0.0
        x, y = self.centre_m
        # screen right / up as map directions (heading-up turns them by the heading)
        self.centre_m = (
            x + dx * math.cos(h) + dy * math.sin(h),
            y - dx * math.sin(h) + dy * math.cos(h),
        )
        self.follow = False
        self._titles()

    def centre_on_machine(self) -> None:
        """Follow the machine again."""
        self.follow = True
        self._titles()

    def toggle_heading_up(self) -> None:
        """Heading-up <-> north-up."""
        self.heading_up = not self.heading_up
        self._titles()

    def _titles(self) -> None:
        parts = [f"coverage {self.metres_per_char:g} m/char"]
        if self.heading_up:
            parts.append("heading-up")
        if not self.follow:
            parts.append("panned, c centres")
        if self.status:
            parts.append(self.status)
        self.border_title = " · ".join(parts)
        rotation = self.rotation
        north = "N↑" if rotation is None else f"N{arrow_for(-rotation)}"
        self.border_subtitle = f"{north} {scale_bar(self.metres_per_char)}"

    def set_status(self, status: str | None) -> None:
        """Say why the map is empty or old (``waiting for tiles``) in its title; None: nothing."""
        if status != self.status:
            self.status = status
            self._titles()

    def on_mount(self) -> None:
        """Put the scale into the frame."""
        self._titles()

    def on_resize(self) -> None:
        """Fetch a window of the new size."""
        self.update_view(self.pose, stale=self.stale, sections=self._sections)

    def _grid_origin(self) -> tuple[float, float]:
        # the south-west corner of coverage summary cell (0, 0) when the source has a
        # layout (TileMirror), else the map origin
        layout = getattr(self.source, "layout", None)
        origin = getattr(layout, "coverage_cell_origin", None)
        if origin is None:
            return 0.0, 0.0
        x, y = origin(0, 0)
        return float(x), float(y)

    def machine_cell(self) -> tuple[int, int] | None:
        """(column, text row) of the machine marker; None without a pose or out of view."""
        if self.view is None or self.pose is None:
            return None
        cell = self.view.half_cell_of(self.pose[0], self.pose[1])
        return None if cell is None else (cell[0], cell[1] // 2)

    def update_view(
        self,
        pose: tuple[float, float, float | None] | None,
        *,
        stale: bool = False,
        sections: tuple[list[float], list[int]] = ([], []),
    ) -> None:
        """Draw ``pose`` (None: none known, the view on the origin) and redraw.

        ``stale``: the pose is the last known one (lost since), drawn grey. ``sections``:
        widths and states of the implement's sections, drawn across the heading.
        """
        self.pose, self.stale, self._sections = pose, stale, sections
        if self.follow:
            self.centre_m = (0.0, 0.0) if pose is None else (pose[0], pose[1])
        width, height = self.size.width, self.size.height
        self.cells, self.implement, self.view = [], {}, None
        if width > 0 and height > 0:
            self.view = Viewport(
                self.centre_m,
                self.metres_per_char,
                width,
                height,
                self.rotation,
                self._grid_origin(),
            )
            if self.source is not None:
                self.cells = self.view.coverage(self.source)
            if pose is not None and sections[0]:
                self.implement = implement_cells(self.view, pose, *sections)
        self._titles()
        self.refresh()

    def _half_colour(self, x: int, h: int) -> str:
        section = self.implement.get((x, h))
        if section is not None:
            return IMPLEMENT_COLOURS[section]
        row = self.cells[h]
        return STATE_COLOURS.get(row[x] if x < len(row) else 0, STATE_COLOURS[0])

    def render_line(self, y: int) -> Strip:
        """One text row: two map rows as upper / lower half blocks, plus the marker."""
        width = self.size.width
        if not self.cells or 2 * y + 1 >= len(self.cells):
            text = " no tile mirror (listen only)" if y == 0 and self.source is None else ""
            return Strip([Segment(text.ljust(width)[:width], Style(color="#808080"))])
        machine = self.machine_cell()
        segments: list[Segment] = []
        for x in range(width):
            upper, lower = self._half_colour(x, 2 * y), self._half_colour(x, 2 * y + 1)
            if (x, y) == machine:
                under = self._marker_background(x, y)
                heading = self.pose[2] if self.pose is not None else None
                marker = "↑" if self.rotation is not None else arrow_for(heading)
                colour = STALE_COLOUR if self.stale else MARKER_COLOUR
                segments.append(Segment(marker, Style(color=colour, bgcolor=under, bold=True)))
            else:
                segments.append(Segment("▀", Style(color=upper, bgcolor=lower)))
        return Strip(Segment.simplify(segments), width)

    def _marker_background(self, x: int, y: int) -> str:
        for h in (2 * y, 2 * y + 1):
            if (x, h) in self.implement:
                return IMPLEMENT_COLOURS[self.implement[(x, h)]]
        top, bottom = self.cells[2 * y], self.cells[2 * y + 1]
        state = max(top[x] if x < len(top) else 0, bottom[x] if x < len(bottom) else 0)
        return STATE_COLOURS.get(state, STATE_COLOURS[0])


def section_text(state: MonitorState) -> Text:
    """``on    ██··████``, ``ahead ··▲▲····``, the look-ahead and the implement's width."""
    count = state.section_count
    text = Text("on    ")
    if state.sections_on:
        for on in state.sections_on[:count]:
            text.append(ON_SYMBOL if on else OFF_SYMBOL, SECTION_ON_STYLE if on else OFF_STYLE)
    else:
        text.append(UNKNOWN_SYMBOL * count, OFF_STYLE)
    text.append("\nahead ")
    if state.section_hints:
        for hint in state.section_hints[:count]:
            style = AHEAD_STYLE if hint == HINT_PROCESSED_AHEAD else OFF_STYLE
            text.append(HINT_TUI_SYMBOLS.get(hint, UNKNOWN_SYMBOL), style)
    else:
        text.append(UNKNOWN_SYMBOL * count, OFF_STYLE)
    ahead = "-" if state.look_ahead_m is None else f"{state.look_ahead_m:.1f} m"
    text.append(f"\nlook-ahead {ahead}")
    widths, measured = section_geometry(state)
    text.append(f"\nwidth {sum(widths):.1f} m" + ("" if measured else " assumed"))
    return text


def area_text(state: MonitorState) -> str:
    """``processed 0.3100 ha`` and ``overlap 200 m² 6.5 %``."""
    if state.processed_m2 is None:
        return "processed -\noverlap   -"
    pct = state.overlap_percent
    return (
        f"processed {state.processed_m2 / 10_000.0:.4f} ha\n"
        f"overlap   {state.overlap_m2 or 0.0:.0f} m² " + ("-" if pct is None else f"{pct:.1f} %")
    )


def speed_text(state: MonitorState) -> str:
    """``speed 2.50 m/s 9.0 km/h MSS`` and ``pose 2.0 -3.0 m 90.0°`` (or ``pose lost``)."""
    speed = state.speed
    if speed is None:
        text = "speed -"
    else:
        value, label = speed
        text = f"speed {value:.2f} m/s {value * 3.6:.1f} km/h {label}"
    pose = state.pose
    if pose is None and state.last_pose is not None:
        x, y, _heading = state.last_pose
        return text + f"\npose LOST, last {x:.1f} {y:.1f} m"
    if pose is None:
        return text + "\npose -"
    x, y, heading = pose
    hdg = "-" if heading is None else heading_degrees(heading)
    return text + f"\npose {x:.1f} {y:.1f} m {hdg}"


def health_text(state: MonitorState) -> str:
    """Cycle times, overruns, receive drops, bus load, TP aborts, tile blocks pending.

    ``throttled``: the ECU holds its summaries back to stay within its bus-load budget.
    """
    h, diag, bus = state.cycle_health, state.diagnostics, state.bus_health
    if h:
        cycle = f"cycle {float(h['CycleMeanTime']):.2f} / {float(h['CycleMaxTime']):.2f} ms"
        load = f"bus {float(h['BusLoad']):.1f} % own {float(h['OwnBusLoad']):.1f} %"
        tp = f"tp aborts {h['TpAborts']}\ntiles pending {h['BlocksPending']}" + (
            " throttled" if h.get("Throttled") else ""
        )
    else:
        cycle, load, tp = "cycle -", "bus -", "tp aborts -\ntiles pending -"
    overruns = diag.get("DeadlineOverruns", "-")
    drops = bus.get("RxOverflow", "-")
    malformed = diag.get("RxMalformed", "-")
    return f"{cycle}\noverruns {overruns}  rx drops {drops}\nrx malformed {malformed}\n{load}\n{tp}"


def details_text(state: MonitorState) -> str:
    """The large layout's extra panel: NAME, heartbeat, map anchor, inputs, map work, layers."""
    name = state.ecu_name
    lines = [f"NAME {name}" if name is not None else "NAME -"]
    if state.heartbeat_sequence is not None:
        period = (
            "-" if state.heartbeat_period_s is None else f"{state.heartbeat_period_s * 1000:.0f} ms"
        )
        lines.append(
            f"heartbeat {period} seq {state.heartbeat_sequence} gaps {state.heartbeat_gaps}"
        )
    else:
        lines.append("heartbeat -")
    diag = state.diagnostics
    if diag:
        lines.append(
            f"pose {'ok' if diag.get('PoseValid') else 'INVALID'}"
            f"  mapping {'on' if diag.get('MappingActive') else 'off'}"
            + ("  STORAGE FAULT" if diag.get("StorageFault") else "")
        )
    lines.append(state.anchor_text())
    widths, measured = section_geometry(state)
    lines.append(
        f"implement {len(widths)} x {widths[0]:.2f} m" + (" (DDI 67)" if measured else " (assumed)")
    )
    trust = state.input_trust
    if trust:
        lines.append(
            f"refused: implausible {trust.get('RxImplausible')} unclaimed "
            f"{trust.get('RxUnclaimed')} our-addr {trust.get('AddressViolations')}"
        )
    schedule = state.map_schedule
    if schedule:
        lines.append(
            f"map deferred {schedule['DeferredCycles']} late {schedule['LateSteps']}"
            f" dropped {schedule['DroppedMeasurements']}"
        )
    for index, stats in sorted(state.layer_stats.items()):
        refused = state.layer_refused.get(index, 0)
        lines.append(
            f"layer {index}: occ {stats['OccupiedCells']} free {stats['FreeCells']}"
            + (f" REFUSED {refused}" if refused else "")
        )
    return "\n".join(lines)


def title_text(state: MonitorState, silence_s: float | None = None) -> str:
    """``fieldgrid monitor │ ECU 0x80 │ heartbeat 100 ms │ 1234 frames`` (or why no ECU).

    ``silence_s``: seconds since the ECU's latest frame; over :data:`SILENT_AFTER_S` the ECU
    part reads ``ECU 0x80 SILENT 12 s``.
    """
    if state.ecu_address is not None:
        ecu = f"ECU 0x{state.ecu_address:02X}"
        if silence_s is not None and silence_s > SILENT_AFTER_S:
            ecu += f" SILENT {silence_s:.0f} s"
    elif state.cannot_claim is not None:
        ecu = "ECU cannot claim an address"
    else:
        ecu = "ECU not seen yet"
    parts = ["fieldgrid monitor", ecu]
    if state.heartbeat_period_s is not None:
        hb = f"heartbeat {state.heartbeat_period_s * 1000:.0f} ms"
        if state.heartbeat_gaps:
            hb += f" ({state.heartbeat_gaps} gaps)"
        parts.append(hb)
    if state.map_not_anchored:  # the coverage on screen is not the whole story
        parts.append(state.anchor_text())
    parts.append(f"{state.frames_decoded} frames")
    if state.frames_malformed:
        parts.append(f"{state.frames_malformed} malformed")
    return " │ ".join(parts)


def alerts(state: MonitorState, silence_s: float | None) -> list[tuple[str, bool]]:
    """The alert bar's lines, most serious first: (text, True for an error, False a warning)."""
    out: list[tuple[str, bool]] = []
    if state.ecu_address is None and state.cannot_claim is not None:
        out.append(("ECU CANNOT CLAIM AN ADDRESS: it sends nothing, values are stale", True))
    elif state.ecu_address is None:
        out.append(("NO ECU SEEN YET: nothing from fieldgridd on this bus", False))
    elif silence_s is not None and silence_s > SILENT_AFTER_S:
        out.append((f"ECU SILENT {silence_s:.0f} s: grey values are stale", True))
    if state.pose_lost:
        where = (
            "the map shows the last known position"
            if state.last_pose is not None
            else "no position known"
        )
        out.append((f"POSE LOST: mapping stopped, {where}", True))
    return out


def fault_lines(state: MonitorState) -> list[str]:
    """One line per active DM1 fault (``SPN 520192 FMI 9 x3 speed input missing``)."""
    dm1 = state.dm1
    if dm1 is None:
        return []
    return [f"SPN {f.spn} FMI {f.fmi} x{f.occurrence} {fault_text(f.spn)}" for f in dm1.faults]


def fault_text_block(state: MonitorState, rows: int = FAULT_ROWS[NORMAL]) -> Text:
    """The DM1 panel: one fault a row; what does not fit is counted (``d`` lists all)."""
    dm1 = state.dm1
    if dm1 is None:
        return Text("no DM1 received", OFF_STYLE)
    if not dm1.faults:
        return Text("no active faults", ON_STYLE)
    lines = fault_lines(state)
    if len(lines) > rows:
        more = len(lines) - rows + 1
        lines = [*lines[: rows - 1], f"… {more} more: d lists all {len(lines)}"]
    return Text("\n".join(lines), FAULT_STYLE)


def layout_for(width: int, height: int) -> str:
    """:data:`LARGE` from 120 x 40, :data:`SMALL` below 80 x 24, else :data:`NORMAL`."""
    if width >= LARGE_SIZE[0] and height >= LARGE_SIZE[1]:
        return LARGE
    if width < NORMAL_SIZE[0] or height < NORMAL_SIZE[1]:
        return SMALL
    return NORMAL


class HelpScreen(ModalScreen[None]):
    """``?``: the key table."""

    DEFAULT_CSS = """
    HelpScreen { align: center middle; }
    #help { width: auto; max-width: 90%; height: auto; border: round $primary;
            background: $surface; padding: 0 1; }
    """
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("escape,question_mark,q", "dismiss", "close"),
    ]

    def compose(self) -> ComposeResult:
        """The key table."""
        width = max(len(key) for key, _ in KEYS)
        table = "\n".join(f"{key.ljust(width)}  {what}" for key, what in KEYS)
        help_text = Static(table, id="help")
        help_text.border_title = "keys"
        yield help_text


class FaultsScreen(ModalScreen[None]):
    """``d``: every active DM1 fault, scrollable, kept up to date."""

    DEFAULT_CSS = """
    FaultsScreen { align: center middle; }
    #fault-list { width: 90%; height: 80%; border: round $warning; background: $surface; }
    """
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("escape,d,q", "dismiss", "close"),
    ]

    def __init__(self, lines: Callable[[], tuple[str, list[str]]]) -> None:
        """``lines()``: the title and the fault lines (called under the app's lock)."""
        super().__init__()
        self._lines = lines
        self._list = Static(id="faults-all")

    def compose(self) -> ComposeResult:
        """A scrolling list."""
        scroll = VerticalScroll(self._list, id="fault-list")
        scroll.border_subtitle = "↑↓ PgUp PgDn scroll · Esc closes"
        yield scroll

    def on_mount(self) -> None:
        """Fill now and every half second."""
        self._update()
        self.set_interval(0.5, self._update)

    def _update(self) -> None:
        title, lines = self._lines()
        self.query_one("#fault-list").border_title = title
        self._list.update(Text("\n".join(lines) or "no active faults", FAULT_STYLE))


NEW_FIELD_QUESTION = (
    "Start a new field?\n\nThe ECU archives its processed-area map (it stays on the ECU's "
    "storage) and starts an empty one.\n\ny: start  n / Esc: cancel"
)


class ConfirmScreen(ModalScreen[bool]):
    """A yes / no question: ``y`` answers True, ``n`` or Esc False."""

    DEFAULT_CSS = """
    ConfirmScreen { align: center middle; }
    #question { width: 60; max-width: 90%; height: auto; border: round $error;
                background: $surface; padding: 0 1; }
    """
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("y", "answer(True)", "yes"),
        Binding("n,escape", "answer(False)", "no"),
    ]

    def __init__(self, question: str) -> None:
        """Ask ``question``."""
        super().__init__()
        self._question = question

    def compose(self) -> ComposeResult:
        """The question."""
        yield Static(self._question, id="question")

    def action_answer(self, yes: bool) -> None:
        """Close with the answer."""
        self.dismiss(yes)


class MonitorApp(App[None]):
    """The operator terminal.

    Args:
        state: what to show; read every ``update_s`` under ``lock``.
        coverage: the map's source (None: no tile mirror, the map stays empty).
        request_refresh: called by ``r``; returns False when no refresh can be requested.
        lock: held while reading ``state`` and ``coverage`` (the writer's lock).
        update_s: redraw period.
        alive: checked at every redraw; the app exits once it returns False (the reader
            thread died).
        silence: seconds since the ECU's latest frame (None: none yet); over
            :data:`SILENT_AFTER_S` the alert bar says so and the values are greyed.
        new_field: called by ``n`` (after a confirmation, in a worker thread): sends the new
            field command and returns (accepted, the line to show). None: ``n`` only says
            that this terminal cannot command (listen only).
    """

    CSS = """
    #title { height: 1; background: $primary-background; color: $text; }
    #alert { height: auto; width: 100%; display: none; }
    #alert.shown { display: block; }
    #main { height: 1fr; }
    #map { width: 1fr; }
    #side { width: 32; padding: 0 0 0 1; }
    #side Static { margin: 0 0 1 0; }
    #health { margin: 0; }
    #details, #hidden { display: none; }
    #faults { height: 5; border: round $warning; }
    .large #side { width: 48; }
    .large #details { display: block; }
    .large #faults { height: 9; }
    .small #side { width: 24; }
    .small #side Static { margin: 0; }
    .small #health { display: none; }
    .small #hidden { display: block; color: #808080; }
    .small #faults { height: 3; }
    """

    ENABLE_COMMAND_PALETTE = False
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("q", "quit", "quit"),
        Binding("ctrl+c", "quit", "quit", show=False, priority=True),
        Binding("question_mark", "help", "help", key_display="?"),
        Binding("plus,equals_sign", "zoom(1)", "zoom in", key_display="+"),
        Binding("minus", "zoom(-1)", "zoom out", key_display="-"),
        Binding("left", "pan(-1, 0)", "pan", show=False),
        Binding("right", "pan(1, 0)", "pan", show=False),
        Binding("up", "pan(0, 1)", "pan", show=False),
        Binding("down", "pan(0, -1)", "pan", show=False),
        Binding("c", "centre", "centre"),
        Binding("h", "heading_up", "heading-up"),
        Binding("d", "faults", "faults"),
        Binding("r", "full_refresh", "full refresh"),
        Binding("n", "new_field", "new field", show=False),
    ]

    def __init__(
        self,
        state: MonitorState,
        *,
        coverage: CoverageSource | None = None,
        request_refresh: Callable[[], bool] | None = None,
        lock: AbstractContextManager[Any] | None = None,
        update_s: float = 0.25,
        alive: Callable[[], bool] | None = None,
        silence: Callable[[], float | None] | None = None,
        new_field: Callable[[], tuple[bool, str]] | None = None,
    ) -> None:
        """Build the app; nothing is read before it runs."""
        super().__init__()
        self.state = state
        self.coverage = coverage
        self.request_refresh = request_refresh
        self._lock: AbstractContextManager[Any] = lock if lock is not None else nullcontext()
        self.update_s = update_s
        self.alive = alive
        self.silence = silence
        self.new_field = new_field
        self.new_field_answer: tuple[bool, str] | None = None
        """The latest answer to ``n`` (None: no command sent yet)."""
        self.refresh_requests = 0
        self.refresh_sent: bool | None = None
        """Whether the latest ``r`` sent a refresh command (None: no ``r`` yet)."""
        self.layout_name = NORMAL
        """:data:`SMALL`, :data:`NORMAL` or :data:`LARGE`, from the terminal's size."""
        self._title = Static("fieldgrid monitor", id="title")
        self._alert = Static(id="alert")
        self._map = CoverageMap(coverage, id="map")
        self._panels = {
            name: Static(id=name) for name in ("area", "speed", "sections", "health", "details")
        }
        self._hidden = Static(HIDDEN_NOTE, id="hidden")
        self._faults = Static(id="faults")
        self._faults.border_title = "DM1"
        self.node: GatewayNode | None = None
        """The node that subscribes for the map (set by :func:`subscribed_app`)."""

    def compose(self) -> ComposeResult:
        """Title, alert bar, map | side panel, faults, key footer."""
        yield self._title
        yield self._alert
        with Horizontal(id="main"):
            yield self._map
            with Vertical(id="side"):
                yield from self._panels.values()
                yield self._hidden
        yield self._faults
        yield Footer()

    def on_mount(self) -> None:
        """Draw now and every ``update_s``."""
        self._apply_layout(self.size.width, self.size.height)
        self.update_view()
        self.set_interval(self.update_s, self.update_view)

    def on_resize(self, event: events.Resize) -> None:
        """Pick the layout for the new size."""
        self._apply_layout(event.size.width, event.size.height)
        self.update_view()

    def _apply_layout(self, width: int, height: int) -> None:
        self.layout_name = layout_for(width, height)
        for name in (SMALL, NORMAL, LARGE):
            self.set_class(name == self.layout_name, name)

    def update_view(self) -> None:
        """Copy the state into the widgets (and recompute the map window).

        The widgets are held, not queried: the timer may fire once more while the app
        closes and its screen is already empty.
        """
        if self.alive is not None and not self.alive():
            self.exit()
            return
        with self._lock:
            state = self.state
            silent = self.silence() if self.silence is not None else None
            stale = silent is not None and silent > SILENT_AFTER_S
            self._title.update(title_text(state, silent))
            lines = alerts(state, silent)
            problem = self.node.core.problem if self.node is not None else None
            if problem:  # our own node's: e.g. another gateway with our NAME made it move
                lines.append((f"GATEWAY: {problem}", False))
            self._show_alerts(lines)
            texts: dict[str, str | Text] = {
                "area": area_text(state),
                "speed": speed_text(state),
                "sections": section_text(state),
                "health": health_text(state),
                "details": details_text(state),
            }
            for name, text in texts.items():
                self._panels[name].update(_greyed(text) if stale else text)
            faults = fault_text_block(state, FAULT_ROWS[self.layout_name])
            self._faults.update(_greyed(faults) if stale else faults)
            dm1 = state.dm1
            self._faults.border_subtitle = "amber lamp" if dm1 is not None and dm1.amber_on else ""
            self._map.set_status(self.tiles_status())
            pose = state.pose if state.pose is not None else state.last_pose
            widths, _measured = section_geometry(state)
            self._map.update_view(
                pose,
                stale=stale or state.pose is None,
                sections=(widths, section_states(state)),
            )

    def _show_alerts(self, lines: list[tuple[str, bool]]) -> None:
        self._alert.set_class(bool(lines), "shown")
        text = Text()
        for n, (line, error) in enumerate(lines):
            style = "bold #ffffff on #c01c28" if error else "bold #000000 on #e5a50a"
            # the whole width coloured: pad each line (the widget clips what is too long)
            text.append(f" {line}".ljust(max(self.size.width, len(line) + 1)), style)
            if n < len(lines) - 1:
                text.append("\n")
        self._alert.update(text)

    def tiles_status(self) -> str | None:
        """Why the map has no tiles yet, or shows the previous map (None: neither)."""
        node = self.node
        if node is not None:
            core = node.core
            if core.state is ClaimState.CANNOT_CLAIM:
                return f"no address: no tiles ({core.problem})" if core.problem else (
                    "no address: no tiles"
                )
            if not core.claimed:
                return "claiming an address"
            if core.subscription is not None and core.subscription.refused:
                return "refused by the ECU"
        if isinstance(self.coverage, BufferedMirror):
            progress = self.coverage.refresh_progress()
            if progress is not None:
                # the blocks received of about as many as the map shown has
                return f"old map, refresh {progress[0]}/{progress[1]}"
        if self.coverage is not None and getattr(self.coverage, "layout", True) is None:
            return "waiting for tiles"
        return None

    def action_zoom(self, step: int) -> None:
        """Zoom the map in (+1) or out (-1)."""
        self._map.zoom(step)
        self.update_view()

    def action_pan(self, right: int, up: int) -> None:
        """Pan the map a quarter of its size (the view stops following the machine)."""
        self._map.pan(right, up)
        self.update_view()

    def action_centre(self) -> None:
        """Centre on the machine and follow it."""
        self._map.centre_on_machine()
        self.update_view()

    def action_heading_up(self) -> None:
        """Toggle heading-up / north-up."""
        self._map.toggle_heading_up()
        self.update_view()

    def action_help(self) -> None:
        """Show the key table."""
        self.push_screen(HelpScreen())

    def action_faults(self) -> None:
        """Show every active DM1 fault."""
        self.push_screen(FaultsScreen(self._fault_list))

    def _fault_list(self) -> tuple[str, list[str]]:
        with self._lock:
            lines = fault_lines(self.state)
            dm1 = self.state.dm1
        if dm1 is None:
            return "DM1: none received", []
        lamp = " · amber lamp" if dm1.amber_on else ""
        return f"DM1: {len(lines)} active fault{'s' if len(lines) != 1 else ''}{lamp}", lines

    def action_new_field(self) -> None:
        """Ask, then send the new field command (the ECU archives its map)."""
        if self.new_field is None:
            self.notify("listen only: this terminal cannot start a new field", severity="warning")
            return
        self.push_screen(ConfirmScreen(NEW_FIELD_QUESTION), self._confirmed_new_field)

    def _confirmed_new_field(self, yes: bool | None) -> None:
        if yes:
            self.notify("new field: command sent, waiting for the ECU", timeout=5)
            self.run_worker(self._send_new_field, thread=True, exclusive=True, group="field")

    def _send_new_field(self) -> None:
        # a worker thread: the command waits for the ECU's acknowledgement (seconds)
        assert self.new_field is not None
        answer = self.new_field()
        self.call_from_thread(self._new_field_answered, answer)

    def _new_field_answered(self, answer: tuple[bool, str]) -> None:
        self.new_field_answer = answer
        accepted, line = answer
        self.notify(line, severity="information" if accepted else "error", timeout=10)
        if accepted and self.request_refresh is not None:
            self.request_refresh()  # the empty map at once (the old one stays until then)

    def action_full_refresh(self) -> None:
        """Ask the ECU for a full refresh of the mirrored tiles."""
        self.refresh_requests += 1
        self.refresh_sent = self.request_refresh is not None and self.request_refresh()
        if self.refresh_sent:
            self.notify("full refresh requested", timeout=5)
        else:
            self.notify("no subscription: cannot request a refresh", severity="warning")


def _greyed(text: str | Text) -> Text:
    """``text`` in :data:`STALE_COLOUR` (its own colours dropped): a value not refreshed."""
    plain = text.plain if isinstance(text, Text) else text
    return Text(plain, STALE_COLOUR)


def run_tui(
    monitor: Monitor,
    *,
    subscribe: bool = True,
    update_s: float = 0.25,
    options: NodeOptions | None = None,
) -> None:
    """Show ``monitor``'s state until ``q``; it is fed in a receive thread.

    ``subscribe``: a :class:`~fieldgrid.protocol.node.GatewayNode` on the monitor's bus claims
    an address, subscribes to the ECU's tile summaries into a
    :class:`~fieldgrid.operator.map_view.BufferedMirror` (the map; ``r`` asks for a full
    refresh) and hands every frame to :meth:`Monitor.handle`; unsubscribes at the end
    (``options``: its NAME and address). Otherwise :meth:`Monitor.run` reads the bus and
    nothing is sent; the map is rebuilt passively from the transfers to other gateways
    (:attr:`Monitor.passive`).

    Raises: what the reader's bus raised (``can.CanError``, OSError), after the app closed.
    """
    if subscribe:
        _run_subscribed(monitor, update_s, options)
        return
    failure: list[BaseException] = []
    monitor.passive = PassiveMap(BufferedMirror())
    app = MonitorApp(
        monitor.state,
        coverage=monitor.passive.mirror,
        lock=monitor.lock,
        update_s=update_s,
        alive=lambda: not failure,
        silence=monitor.silence_s,
    )

    def read() -> None:
        try:
            monitor.run()
        except Exception as exc:  # the bus failed: the app closes itself, re-raised below
            failure.append(exc)

    reader = threading.Thread(target=read, name="monitor-reader", daemon=True)
    reader.start()
    try:
        app.run()
    finally:
        monitor.stop()
        reader.join(2.0)
    if failure:
        raise failure[0]


@contextmanager
def subscribed_app(
    monitor: Monitor, *, update_s: float = 0.25, options: NodeOptions | None = None
) -> Iterator[MonitorApp]:
    """A :class:`MonitorApp` whose map mirrors the ECU's tiles, while inside the block.

    A :class:`~fieldgrid.protocol.node.GatewayNode` on ``monitor.bus`` (the app's
    :attr:`MonitorApp.node`) claims an address, subscribes (renewing every 3 s), applies the
    summaries to a :class:`~fieldgrid.operator.map_view.BufferedMirror` and hands every frame
    to :meth:`Monitor.handle`; ``r`` asks for a full refresh. Leaving the block unsubscribes
    and stops the node (the bus stays open: its opener shuts it down).
    """
    mirror = BufferedMirror()
    node = GatewayNode(
        monitor.bus, codec=monitor.codec, mirror=mirror, options=options, purpose="monitor"
    )
    # one lock for the state and the mirror: the node's, held while the app reads them
    monitor.lock = node.lock

    def on_frame(msg: can.Message) -> None:
        with node.lock:
            monitor.handle(msg)
            monitor.poll()

    def request_refresh() -> bool:
        with node.lock:
            sub = node.core.subscription
            ready = node.core.claimed and sub is not None and sub.target is not None
        if ready:
            node.request_refresh()
        return ready

    def new_field() -> tuple[bool, str]:
        try:
            answer = start_new_field(node, ecu=None, timeout=NEW_FIELD_TIMEOUT_S)
        except (NoAnswerError, can.CanError, OSError) as exc:  # a bus error closes the app too
            return False, f"new field: {exc}"
        return answer.accepted, answer.text()

    node.add_frame_listener(on_frame)
    app = MonitorApp(
        monitor.state,
        coverage=mirror,
        request_refresh=request_refresh,
        lock=node.lock,
        update_s=update_s,
        alive=lambda: node.failure is None,  # a bus error closes the app, re-raised below
        silence=monitor.silence_s,
        new_field=new_field,
    )
    app.node = node
    node.start()
    try:
        node.subscribe()
        yield app
    finally:
        node.unsubscribe()
        node.stop()


def _run_subscribed(monitor: Monitor, update_s: float, options: NodeOptions | None) -> None:
    with subscribed_app(monitor, update_s=update_s, options=options) as app:
        app.run()
        if app.node is not None:
            app.node.raise_failure()  # the bus error that closed the app, for the CLI's line
