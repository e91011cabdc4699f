"""The operator terminal of ``fieldgrid monitor``: a textual app for 80 x 24 and up (SSH).

It shows a :class:`fieldgrid.operator.monitor.MonitorState` (kept up to date by a receive
thread, see :func:`run_tui`) and a coverage map drawn from anything with the
:class:`CoverageSource` method (``fieldgrid.protocol.mirror.TileMirror``, mirrored by a subscribing
:class:`~fieldgrid.protocol.node.GatewayNode`):

- the map: processed area (green) and overlap (red) around the machine, north up, the
  machine as an arrow pointing along its heading in the middle, the scale in the frame;
  each character is two map cells stacked (upper / lower half block), so cells are square;
- the section bar: per section on / off and the ECU's look-ahead hint;
- area, overlap, speed, ECU health, bus load and the active DM1 faults in plain words.

Keys: ``q`` quit, ``+`` / ``-`` zoom, ``r`` request a full refresh of the tile mirror.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager, nullcontext
from typing import Any, ClassVar, Protocol

import can
from rich.segment import Segment
from rich.style import Style
from rich.text import Text
from textual.app import App, ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal, Vertical
from textual.strip import Strip
from textual.widget import Widget
from textual.widgets import Footer, Static

from fieldgrid.operator.monitor import (
    HINT_NOT_AVAILABLE,
    HINT_NOT_INSTALLED,
    HINT_PROCESSED_AHEAD,
    HINT_WORK,
    Monitor,
    MonitorState,
    fault_text,
)
from fieldgrid.protocol.mirror import PassiveMap, TileMirror
from fieldgrid.protocol.node import ClaimState, GatewayNode, NodeOptions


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


STATE_NONE, STATE_PROCESSED, STATE_OVERLAP = 0, 1, 2
STATE_COLOURS = {
    STATE_NONE: "#262626",
    STATE_PROCESSED: "#2e9d4a",
    STATE_OVERLAP: "#d03a2a",
}
"""Map colours per coverage state (truecolor; terminals with fewer colours approximate)."""
MARKER_COLOUR = "#ffffff"
ARROWS = "↑↗→↘↓↙←↖"
"""Machine marker by heading, clockwise from north in steps of 45°."""
NO_HEADING_MARKER = "●"
ZOOM_LEVELS_M = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0)
"""Metres per map cell (one character wide, half a character tall)."""
DEFAULT_ZOOM_M = 1.0
SCALE_LENGTHS_M = (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000)
ON_SYMBOL, OFF_SYMBOL, UNKNOWN_SYMBOL = "█", "·", "?"
HINT_TUI_SYMBOLS = {
    HINT_WORK: "·",
    HINT_PROCESSED_AHEAD: "▲",
    HINT_NOT_AVAILABLE: "?",
    HINT_NOT_INSTALLED: " ",
}
"""Section hints: ▲ = the ground ahead of the section is already processed."""
ON_STYLE, OFF_STYLE, AHEAD_STYLE = "bold #2e9d4a", "#808080", "bold #e0c020"
FAULT_ROWS = 3
SILENT_AFTER_S = 2.5
"""The ECU sends FG_ frames every 1 s at the slowest (200 ms pose and hints)."""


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


class CoverageMap(Widget):
    """The coverage map around the machine (north up, machine in the middle).

    ``metres_per_char`` is the width of one character = the side of one map cell; a
    character shows two cells (upper half block: the northern one).
    """

    DEFAULT_CSS = """
    CoverageMap { border: round $secondary; }
    """

    def __init__(self, source: CoverageSource | None = None, *, id: str | None = None) -> None:  # noqa: A002
        """Show ``source`` (None: an empty map and a note that no tiles are mirrored)."""
        super().__init__(id=id)
        self.source = source
        self.zoom_index = ZOOM_LEVELS_M.index(DEFAULT_ZOOM_M)
        self.centre_m: tuple[float, float] = (0.0, 0.0)
        self.heading_rad: float | None = None
        self.has_pose = False
        self.status: str | None = None
        self.cells: list[list[int]] = []
        """The states drawn last, row 0 north: 2 x height rows of width cells."""

    @property
    def metres_per_char(self) -> float:
        """Current zoom: metres per character (width) = per map cell."""
        return ZOOM_LEVELS_M[self.zoom_index]

    def zoom(self, step: int) -> None:
        """``step`` > 0 zooms in (fewer metres per character)."""
        self.zoom_index = min(max(self.zoom_index - step, 0), len(ZOOM_LEVELS_M) - 1)
        self._titles()

    def _titles(self) -> None:
        title = f"coverage {self.metres_per_char:g} m/char"
        self.border_title = f"{title} · {self.status}" if self.status else title
        self.border_subtitle = f"N↑ {scale_bar(self.metres_per_char)}"

    def set_status(self, status: str | None) -> None:
        """Say why the map is empty (``waiting for tiles``) in its title; None: nothing."""
        if status != self.status:
            self.status = status
            self._titles()

    def on_mount(self) -> None:
        """Put the scale into the frame."""
        self._titles()

    def on_resize(self) -> None:
        """Fetch a window of the new size."""
        self.update_view(self.centre_m if self.has_pose else None, self.heading_rad)

    def _grid_origin(self) -> tuple[float, float]:
        # the south-west corner of coverage summary cell (0, 0) when the source has a
        # layout (TileMirror), else the map origin
        layout = getattr(self.source, "layout", None)
        origin = getattr(layout, "coverage_cell_origin", None)
        if origin is None:
            return 0.0, 0.0
        x, y = origin(0, 0)
        return float(x), float(y)

    def marker_cell(self) -> tuple[int, int]:
        """(column, text row) of the machine marker inside the map."""
        return self.size.width // 2, self.size.height // 2

    def update_view(self, centre_m: tuple[float, float] | None, heading_rad: float | None) -> None:
        """Centre on ``centre_m`` (map frame; None: no pose, centre on the origin) and redraw."""
        self.has_pose = centre_m is not None
        self.centre_m = centre_m if centre_m is not None else (0.0, 0.0)
        self.heading_rad = heading_rad
        width, height = self.size.width, self.size.height
        if self.source is None or width <= 0 or height <= 0:
            self.cells = []
        else:
            mpc = self.metres_per_char
            col, row = self.marker_cell()
            ox, oy = self._grid_origin()
            # Characters sit on the map's own grid (columns every mpc, text rows every
            # 2 mpc from the coverage origin) so that summary cells are not smeared over
            # two characters; the marker's character is the one holding the machine.
            x0 = ox + mpc * (math.floor((self.centre_m[0] - ox) / mpc) - col)
            y1 = oy + 2 * mpc * (math.floor((self.centre_m[1] - oy) / (2 * mpc)) + 1 + row)
            self.cells = self.source.coverage_window(
                x0 + width * mpc / 2, y1 - height * mpc, width, 2 * height, mpc
            )
        self.refresh()

    def render_line(self, y: int) -> Strip:
        """One text row: two map rows as upper / lower half blocks, plus the marker."""
        width = self.size.width
        if not self.cells or 2 * y + 1 >= len(self.cells):
            text = " no tile mirror (listen only)" if y == 0 and self.source is None else ""
            return Strip([Segment(text.ljust(width)[:width], Style(color="#808080"))])
        top, bottom = self.cells[2 * y], self.cells[2 * y + 1]
        col, row = self.marker_cell()
        segments: list[Segment] = []
        for x in range(width):
            upper = STATE_COLOURS.get(top[x] if x < len(top) else 0, STATE_COLOURS[0])
            lower = STATE_COLOURS.get(bottom[x] if x < len(bottom) else 0, STATE_COLOURS[0])
            if self.has_pose and (x, y) == (col, row):
                under = max(top[x] if x < len(top) else 0, bottom[x] if x < len(bottom) else 0)
                style = Style(color=MARKER_COLOUR, bgcolor=STATE_COLOURS.get(under), bold=True)
                segments.append(Segment(arrow_for(self.heading_rad), style))
            else:
                segments.append(Segment("▀", Style(color=upper, bgcolor=lower)))
        return Strip(Segment.simplify(segments), width)


def section_text(state: MonitorState) -> Text:
    """Two rows: ``on    ██··████`` and ``ahead ··▲▲····``, section 1 leftmost."""
    count = state.section_count
    text = Text("on    ")
    if state.sections_on:
        for on in state.sections_on[:count]:
            text.append(ON_SYMBOL if on else OFF_SYMBOL, ON_STYLE if on else OFF_STYLE)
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
    """``speed 2.50 m/s 9.0 km/h MSS`` and ``pose 2.0 -3.0 m 90°``."""
    speed = state.speed
    if speed is None:
        text = "speed -"
    else:
        value, label = speed
        text = f"speed {value:.2f} m/s {value * 3.6:.1f} km/h {label}"
    if state.pose is None:
        return text + "\npose -"
    x, y, heading = state.pose
    hdg = "-" if heading is None else f"{math.degrees(heading):.0f}°"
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


def fault_text_block(state: MonitorState, rows: int = FAULT_ROWS) -> Text:
    """The DM1 panel: one fault a row (``SPN 520192 FMI 9 x3 speed input missing``)."""
    dm1 = state.dm1
    if dm1 is None:
        return Text("no DM1 received", OFF_STYLE)
    if not dm1.faults:
        return Text("no active faults", ON_STYLE)
    lines = [f"SPN {f.spn} FMI {f.fmi} x{f.occurrence} {fault_text(f.spn)}" for f in dm1.faults]
    if len(lines) > rows:
        lines = [*lines[: rows - 1], f"… {len(lines) - rows + 1} more"]
    return Text("\n".join(lines), "bold #ffb000")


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
            :data:`SILENT_AFTER_S` the title says so.
    """

    CSS = """
    #title { height: 1; background: $primary-background; color: $text; }
    #main { height: 1fr; }
    #map { width: 1fr; }
    #side { width: 32; padding: 0 0 0 1; }
    #side Static { margin: 0 0 1 0; }
    #health { margin: 0; }
    #faults { height: 5; border: round $warning; }
    """

    ENABLE_COMMAND_PALETTE = False
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("q", "quit", "quit"),
        Binding("plus,equals_sign", "zoom(1)", "zoom in", key_display="+"),
        Binding("minus", "zoom(-1)", "zoom out", key_display="-"),
        Binding("r", "full_refresh", "full refresh"),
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
        self.refresh_requests = 0
        self.refresh_sent: bool | None = None
        """Whether the latest ``r`` sent a refresh command (None: no ``r`` yet)."""
        self._title = Static("fieldgrid monitor", id="title")
        self._map = CoverageMap(coverage, id="map")
        self._panels = {name: Static(id=name) for name in ("area", "speed", "sections", "health")}
        self._faults = Static(id="faults")
        self._faults.border_title = "DM1"
        self.node: GatewayNode | None = None
        """The node that subscribes for the map (set by :func:`subscribed_app`)."""

    def compose(self) -> ComposeResult:
        """Title, map | side panel, faults, key footer."""
        yield self._title
        with Horizontal(id="main"):
            yield self._map
            with Vertical(id="side"):
                yield from self._panels.values()
        yield self._faults
        yield Footer()

    def on_mount(self) -> None:
        """Draw now and every ``update_s``."""
        self.update_view()
        self.set_interval(self.update_s, self.update_view)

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
            self._title.update(title_text(state, silent))
            self._panels["area"].update(area_text(state))
            self._panels["speed"].update(speed_text(state))
            self._panels["sections"].update(section_text(state))
            self._panels["health"].update(health_text(state))
            self._faults.update(fault_text_block(state))
            dm1 = state.dm1
            self._faults.border_subtitle = "amber lamp" if dm1 is not None and dm1.amber_on else ""
            self._map.set_status(self.tiles_status())
            pose = state.pose
            self._map.update_view(
                None if pose is None else (pose[0], pose[1]), None if pose is None else pose[2]
            )

    def tiles_status(self) -> str | None:
        """Why the map has no tiles yet (None: it has them, or there is no map)."""
        node = self.node
        if node is not None:
            core = node.core
            if core.state is ClaimState.CANNOT_CLAIM:
                return "no address: no tiles"
            if not core.claimed:
                return "claiming an address"
            if core.subscription is not None and core.subscription.refused:
                return "refused by the ECU"
        if self.coverage is not None and getattr(self.coverage, "layout", True) is None:
            return "waiting for tiles"
        return None

    def action_zoom(self, step: int) -> None:
        """Zoom the map in (+1) or out (-1)."""
        self._map.zoom(step)
        self.update_view()

    def action_full_refresh(self) -> None:
        """Ask the ECU for a full refresh of the mirrored tiles."""
        self.refresh_requests += 1
        self.refresh_sent = self.request_refresh is not None and self.request_refresh()
        if self.refresh_sent:
            self.notify("full refresh requested", timeout=5)
        else:
            self.notify("no subscription: cannot request a refresh", severity="warning")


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
    :class:`~fieldgrid.protocol.mirror.TileMirror` (the map; ``r`` asks for a full refresh) and
    hands every frame to :meth:`Monitor.handle`; unsubscribes at the end (``options``: its
    NAME and address). Otherwise :meth:`Monitor.run` reads the bus and nothing is sent; the
    map is rebuilt passively from the transfers to other gateways (:attr:`Monitor.passive`).

    Raises: what the reader's bus raised (``can.CanError``, OSError), after the app closed.
    """
    if subscribe:
        _run_subscribed(monitor, update_s, options)
        return
    failure: list[BaseException] = []
    monitor.passive = PassiveMap()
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
    summaries to a :class:`~fieldgrid.protocol.mirror.TileMirror` and hands every frame to
    :meth:`Monitor.handle`; ``r`` asks for a full refresh. Leaving the block unsubscribes and
    stops the node (the bus stays open: its opener shuts it down).
    """
    mirror = TileMirror()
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

    node.add_frame_listener(on_frame)
    app = MonitorApp(
        monitor.state,
        coverage=mirror,
        request_refresh=request_refresh,
        lock=node.lock,
        update_s=update_s,
        silence=monitor.silence_s,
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
