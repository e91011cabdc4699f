"""The operator terminal at 80 x 24: what it shows after known frames, keys, a real terminal."""

from __future__ import annotations

import asyncio
import math
import re
import shutil
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Awaitable, Callable, Mapping
from dataclasses import replace
from pathlib import Path

import can
import pytest
from rich.style import Style
from textual.pilot import Pilot

import fieldgrid
from fieldgrid.operator.map_view import (
    SECTION_OFF,
    SECTION_ON,
    SECTION_UNKNOWN,
    BufferedMirror,
    Viewport,
    implement_cells,
)
from fieldgrid.operator.monitor import Monitor, MonitorState
from fieldgrid.operator.tui import (
    IMPLEMENT_COLOURS,
    STALE_COLOUR,
    STATE_COLOURS,
    STATE_NONE,
    STATE_OVERLAP,
    STATE_PROCESSED,
    ConfirmScreen,
    CoverageMap,
    FaultsScreen,
    HelpScreen,
    MonitorApp,
    arrow_for,
    scale_bar,
    subscribed_app,
    title_text,
)
from fieldgrid.protocol import j1939
from fieldgrid.protocol.messages import MessageCodec
from fieldgrid.protocol.mirror import TileMirror
from fieldgrid.protocol.summaries import (
    Block,
    Dm1,
    Dtc,
    Layout,
    TileMessage,
    encode_dm1,
    encode_layout,
    encode_tiles,
    pack_states,
)

ECU = 0x80
SIZE = (80, 24)
LAYOUT = Layout(
    sequence=0,
    coverage_cells=4,
    coverage_width=400,  # 100 m at 0.25 m: summary cell (0, 0) at (-50, -50), 1 m
    coverage_height=400,
    coverage_resolution_m=0.25,
    local_resolution_m=0.1,
    window_cells=128,
    datum_latitude_deg=None,
    datum_longitude_deg=None,
    datum_height_m=None,
)


def _frames(codec: MessageCodec) -> list[can.Message]:
    def enc(name: str, signals: Mapping[str, float | int | str], source: int = ECU) -> can.Message:
        return codec.encode(name, signals, source=source)

    on = [1, 1, 0, 0, 1, 1, 1, 1]
    hints = [0, 0, 0, 0, 1, 1, 2, 0] + [3] * 8
    return [
        enc(
            "FG_ProcessedAreaStatus",
            {"ProcessedArea": 3100, "OverlapArea": 200}
            | {f"SectionOn_{i}": on[i - 1] if i <= 8 else 0 for i in range(1, 17)},
        ),
        enc(
            "FG_Diagnostics",
            {
                "RxMalformed": 1,
                "RxNotAvailable": 2,
                "RxUnknownPgn": 3,
                "DeadlineOverruns": 4,
                "SectionCount": 8,
                "PoseValid": 1,
                "MappingActive": 1,
                "StorageFault": 0,
            },
        ),
        enc(
            "FG_BusHealth",
            {
                "RxOverflow": 7,
                "TxFailed": 0,
                "RxForeignSource": 0,
                "RxBudgetHits": 0,
                "PoseFaults": 0,
                "MapOutsideOrTruncated": 0,
            },
        ),
        enc(
            "FG_CycleHealth",
            {
                "CycleMeanTime": 3.61,
                "CycleMaxTime": 7.2,
                "BusLoad": 12.3,
                "OwnBusLoad": 2.1,
                "BlocksPending": 5,
                "TpAborts": 1,
                "Throttled": 0,
            },
        ),
        enc(
            "FG_SectionHints",
            {f"SectionHint_{i}": hints[i - 1] for i in range(1, 17)} | {"LookAheadDistance": 1.2},
        ),
        enc("FG_MachinePose", {"PoseX": 2.0, "PoseY": -3.0, "PoseHeading": math.pi / 2}),
        enc(
            "MachineSelectedSpeed",
            {
                "MachineSelectedSpeed": 2.5,
                "MachineSelectedDistance": 100.0,
                "MssExitReasonCode": 0,
                "MssDirection": 1,
                "MssSpeedSource": 0,
                "MssLimitStatus": 0,
            },
            source=0x20,  # the tractor, not the ECU
        ),
        can.Message(
            arbitration_id=j1939.pack_id(6, j1939.PGN_DM1, ECU),
            data=encode_dm1(Dm1(amber_warning_lamp=1, faults=[Dtc(520192, 9, 3)])),
        ),
    ]


_BLOCK = Block(0, 6, 6, pack_states([STATE_OVERLAP] + [STATE_PROCESSED] * 63))
"""Coverage block (6, 6): x, y in [-2, 6) m processed, its SW summary cell overlap."""


def _mirror() -> TileMirror:
    mirror = TileMirror()
    mirror.apply(LAYOUT, ECU)
    mirror.apply(TileMessage(1, True, True, (0, 0, 16), [_BLOCK]), ECU)
    return mirror


def _state(codec: MessageCodec, extra: list[can.Message] | None = None) -> MonitorState:
    monitor = Monitor(can.Bus(interface="virtual", channel=f"fg-{uuid.uuid4().hex}"), codec=codec)
    monitor.bus.shutdown()
    for msg in _frames(codec) + (extra or []):
        monitor.handle(msg)
    return monitor.state


def _screen(app: MonitorApp) -> list[str]:
    return [strip.text for strip in app.screen._compositor.render_strips()]


def _map_style(app: MonitorApp, col: int, row: int) -> Style:
    region = app.query_one(CoverageMap).content_region
    return app.screen.get_style_at(region.x + col, region.y + row)


def _colour_hex(colour: object) -> str | None:
    triplet = getattr(colour, "triplet", None)
    return None if triplet is None else str(triplet.hex)


def _halves(app: MonitorApp, col: int, row: int) -> tuple[int | None, int | None]:
    """(upper, lower) coverage state drawn at map character (col, row)."""
    by_colour = {v: k for k, v in STATE_COLOURS.items()}
    style = _map_style(app, col, row)
    return by_colour.get(_colour_hex(style.color) or ""), by_colour.get(
        _colour_hex(style.bgcolor) or ""
    )


def _run(
    app: MonitorApp,
    body: Callable[[MonitorApp, Pilot[None]], Awaitable[None]],
    size: tuple[int, int],
) -> None:
    async def main() -> None:
        async with app.run_test(size=size) as pilot:
            await pilot.pause()
            await body(app, pilot)

    asyncio.run(main())


def test_screen_after_known_frames(codec: MessageCodec) -> None:
    app = MonitorApp(_state(codec), coverage=_mirror())

    async def body(app: MonitorApp, _pilot: Pilot[None]) -> None:
        screen = _screen(app)
        assert len(screen) == 24
        assert all(len(line) == 80 for line in screen)
        text = "\n".join(screen)
        assert screen[0].startswith("fieldgrid monitor │ ECU 0x80 │ ")
        for shown in (
            "processed 0.3100 ha",
            "overlap   200 m² 6.5 %",
            "speed 2.50 m/s 9.0 km/h MSS",
            "pose 2.0 -3.0 m 90.0°",
            "on    ██··████",
            "ahead ····▲▲?·",  # 7: not available, 8: work
            "look-ahead 1.2 m",
            "cycle 3.61 / 7.20 ms",
            "overruns 4  rx drops 7",
            "rx malformed 1",
            "bus 12.3 % own 2.1 %",
            "tp aborts 1",
            "tiles pending 5",
            "SPN 520192 FMI 9 x3 speed input missing",
            "amber lamp",
            "coverage 1 m/char",
            "N↑ ├────────┤ 10 m",
            "q quit",
        ):
            assert shown in text, shown
        # the map: machine (2, -3) heading east in the middle (46 x 15 characters)
        machine = app.query_one(CoverageMap).machine_cell()
        assert machine == (23, 7)
        col, row = machine
        region = app.query_one(CoverageMap).content_region
        assert (region.width, region.height) == (46, 15)
        assert screen[region.y + row][region.x + col] == "→"
        assert _colour_hex(_map_style(app, col, row).color) == "#ffffff"
        # block (6, 6) = x, y in [-2, 6): columns 19..26, text rows 3..6 (2 m each)
        assert _halves(app, col + 1, row - 1) == (STATE_PROCESSED, STATE_PROCESSED)
        assert _halves(app, 19, 6) == (STATE_PROCESSED, STATE_OVERLAP)  # SW cell, lower half
        assert _halves(app, 20, 6) == (STATE_PROCESSED, STATE_PROCESSED)
        assert _halves(app, 26, 3) == (STATE_PROCESSED, STATE_PROCESSED)
        assert _halves(app, 27, 3) == (STATE_NONE, STATE_NONE)
        assert _halves(app, 18, 6) == (STATE_NONE, STATE_NONE)
        assert _halves(app, 23, 2) == (STATE_NONE, STATE_NONE)
        assert _halves(app, 23, 8) == (STATE_NONE, STATE_NONE)
        assert screen[region.y + 6][region.x + 19] == "▀"
        coloured = [
            x for x in range(region.width) if _halves(app, x, 5) != (STATE_NONE, STATE_NONE)
        ]
        assert coloured == list(range(19, 27))

    _run(app, body, SIZE)


def test_zoom_keys(codec: MessageCodec) -> None:
    mirror = _mirror()
    calls: list[float] = []

    class Recording:
        layout = mirror.layout

        def coverage_window(
            self, x_m: float, y_m: float, cols: int, rows: int, metres_per_char: float
        ) -> list[list[int]]:
            calls.append(metres_per_char)
            return mirror.coverage_window(x_m, y_m, cols, rows, metres_per_char)

    app = MonitorApp(_state(codec), coverage=Recording())

    def coloured(app: MonitorApp) -> list[int]:
        region = app.query_one(CoverageMap).content_region
        return [x for x in range(region.width) if _halves(app, x, 5) != (STATE_NONE,) * 2]

    async def body(app: MonitorApp, pilot: Pilot[None]) -> None:
        assert isinstance(app.query_one(CoverageMap).border_title, str)
        assert calls[-1] == 1.0
        await pilot.press("minus")
        await pilot.pause()
        assert calls[-1] == 2.0
        assert app.query_one(CoverageMap).border_title == "coverage 2 m/char"
        assert "N↑ ├────────┤ 20 m" in "\n".join(_screen(app))
        assert len(coloured(app)) == 4  # 8 m at 2 m/char
        for _ in range(2):
            await pilot.press("plus")
        await pilot.pause()
        assert calls[-1] == 0.5
        assert app.query_one(CoverageMap).border_title == "coverage 0.5 m/char"
        # 8 m at 0.5 m/char = 16 characters, but the 15-row map shows 3.75 m north of
        # the machine only; the row counted is still inside the block
        assert len(coloured(app)) == 16
        for _ in range(10):  # clamps at the widest zoom
            await pilot.press("minus")
        await pilot.pause()
        assert calls[-1] == 16.0

    _run(app, body, SIZE)


def test_refresh_and_quit_keys(codec: MessageCodec) -> None:
    requested: list[int] = []

    def request() -> bool:
        requested.append(1)
        return True

    app = MonitorApp(_state(codec), request_refresh=request)

    async def body(app: MonitorApp, pilot: Pilot[None]) -> None:
        await pilot.press("r")
        await pilot.pause()
        assert requested == [1]
        assert app.refresh_requests == 1
        assert app.refresh_sent is True
        assert "full refresh requested" in [n.message for n in app._notifications]
        await pilot.press("q")
        await pilot.pause()
        assert app.return_code == 0

    _run(app, body, SIZE)
    assert not app.is_running


def test_refresh_without_subscription(codec: MessageCodec) -> None:
    app = MonitorApp(_state(codec))

    async def body(app: MonitorApp, pilot: Pilot[None]) -> None:
        assert "no tile mirror (listen only)" in "\n".join(_screen(app))
        await pilot.press("r")
        await pilot.pause()
        assert app.refresh_sent is False
        assert [n.severity for n in app._notifications] == ["warning"]

    _run(app, body, SIZE)


def _bam(payload: bytes, pgn: int, source: int) -> list[can.Message]:
    packets = (len(payload) + 6) // 7
    cm = bytes([0x20, len(payload) & 0xFF, len(payload) >> 8, packets, 0xFF]) + pgn.to_bytes(
        3, "little"
    )
    frames = [can.Message(arbitration_id=j1939.pack_id(7, j1939.PGN_TP_CM, source), data=cm)]
    padded = payload + b"\xff" * (7 * packets - len(payload))
    for n in range(packets):
        frames.append(
            can.Message(
                arbitration_id=j1939.pack_id(7, j1939.PGN_TP_DT, source),
                data=bytes([n + 1]) + padded[7 * n : 7 * n + 7],
            )
        )
    return frames


def test_multi_fault_dm1_by_bam(codec: MessageCodec) -> None:
    faults = [Dtc(520192, 9, 3), Dtc(520200, 31, 1), Dtc(520202, 12, 126), Dtc(123, 2, 5)]
    dm1 = encode_dm1(Dm1(amber_warning_lamp=1, faults=faults))
    assert len(dm1) == 18
    state = _state(codec, _bam(dm1, j1939.PGN_DM1, ECU))
    assert state.dm1 is not None
    assert [f.spn for f in state.dm1.faults] == [520192, 520200, 520202, 123]
    app = MonitorApp(state)

    async def body(app: MonitorApp, _pilot: Pilot[None]) -> None:
        text = "\n".join(_screen(app))
        assert "SPN 520192 FMI 9 x3 speed input missing" in text
        assert "SPN 520200 FMI 31 x1 pose lost, mapping stopped" in text
        assert "… 2 more" in text
        assert "map storage fault" not in text  # only three rows

    _run(app, body, SIZE)
    assert state.dm1_text() == (
        "DM1 amber lamp, 4 faults: SPN 520192 FMI 9 x3 speed input missing; "
        "SPN 520200 FMI 31 x1 pose lost, mapping stopped; "
        "SPN 520202 FMI 12 x126 map storage fault; SPN 123 FMI 2 x5 SPN 123"
    )


def test_nothing_received_yet() -> None:
    app = MonitorApp(MonitorState(), coverage=TileMirror())

    async def body(app: MonitorApp, _pilot: Pilot[None]) -> None:
        text = "\n".join(_screen(app))
        for shown in (
            "ECU not seen yet",
            "processed -",
            "speed -",
            "pose -",
            "on    ????????",
            "ahead ????????",
            "cycle -",
            "no DM1 received",
            "coverage 1 m/char · waiting for tiles",
        ):
            assert shown in text, shown
        # no pose: no marker, an empty map
        cmap = app.query_one(CoverageMap)
        assert cmap.machine_cell() is None
        assert cmap.view is not None
        col, row = cmap.view.centre_cell
        assert _halves(app, col, row) == (STATE_NONE, STATE_NONE)

    _run(app, body, SIZE)


def test_reader_thread_feeds_the_app(
    virtual_bus: Callable[..., can.BusABC], codec: MessageCodec
) -> None:
    listen, ecu = virtual_bus(), virtual_bus()
    monitor = Monitor(listen, codec=codec, mode="quiet")
    reader = threading.Thread(target=monitor.run)
    reader.start()
    app = MonitorApp(monitor.state, lock=monitor.lock, update_s=0.05)

    async def body(app: MonitorApp, pilot: Pilot[None]) -> None:
        assert "ECU not seen yet" in "\n".join(_screen(app))
        for msg in _frames(codec):
            ecu.send(msg)
        for _ in range(100):
            await pilot.pause(0.05)
            if "processed 0.3100 ha" in "\n".join(_screen(app)):
                break
        text = "\n".join(_screen(app))
        assert "processed 0.3100 ha" in text
        assert "on    ██··████" in text

    try:
        _run(app, body, SIZE)
    finally:
        monitor.stop()
        reader.join(2.0)


def test_reader_failure_closes_the_app() -> None:
    failed = [False]
    app = MonitorApp(MonitorState(), update_s=0.05, alive=lambda: not failed[0])

    async def body(app: MonitorApp, pilot: Pilot[None]) -> None:
        failed[0] = True
        for _ in range(40):
            await pilot.pause(0.05)
            if not app.is_running:
                break

    _run(app, body, SIZE)
    assert not app.is_running


def test_helpers() -> None:
    assert [arrow_for(math.radians(d)) for d in (0, 45, 90, 180, 270, 359)] == list("↑↗→↓←↑")
    assert arrow_for(None) == "●"
    assert scale_bar(1.0) == "├────────┤ 10 m"
    assert scale_bar(0.25) == "├──────┤ 2 m"
    assert scale_bar(16.0) == "├" + "─" * 10 + "┤ 200 m"  # 12.5 characters, rounded


# ---------------------------------------------------------------------- subscribed
class FakeEcu:
    """On a virtual bus: the ECU's frames every 0.1 s from 0x80, and an answer to a
    subscribe: the Layout and one Tiles message by TP RTS/CTS to the subscriber."""

    def __init__(self, bus: can.BusABC, codec: MessageCodec) -> None:
        self.bus = bus
        self.codec = codec
        self.commands: list[tuple[int, bytes]] = []
        """(source, data) of every Proprietary A command to the ECU."""
        self.transfers = 0
        self.refresh_pause_s = 0.0
        """Between the layout and the tiles of every refresh after the first (a slow one)."""
        self._seq = 0  # the summaries' sequence (one subscriber at a time here)
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> FakeEcu:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self.thread.join(5.0)

    def _command(self, msg: can.Message) -> bool:
        ident = j1939.unpack_id(msg.arbitration_id)
        if ident.pgn == j1939.PGN_PROPRIETARY_A and ident.destination == ECU:
            self.commands.append((ident.source, bytes(msg.data)))
            return True
        return False

    def _send_tp(self, dst: int, payload: bytes) -> None:
        packets = (len(payload) + 6) // 7
        pgn = j1939.PGN_PROPRIETARY_A.to_bytes(3, "little")
        rts = bytes([0x10, len(payload) & 0xFF, len(payload) >> 8, packets, 0xFF]) + pgn
        self.bus.send(
            can.Message(arbitration_id=j1939.pack_id(7, j1939.PGN_TP_CM, ECU, dst), data=rts)
        )
        padded = payload + b"\xff" * (7 * packets - len(payload))
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            msg = self.bus.recv(0.05)
            if msg is None or self._command(msg):
                continue
            ident = j1939.unpack_id(msg.arbitration_id)
            if ident.pgn != j1939.PGN_TP_CM or ident.destination != ECU:
                continue
            if msg.data[0] == 0x13:  # EoMA
                self.transfers += 1
                return
            if msg.data[0] == 0x11:  # CTS: count, next packet
                for n in range(msg.data[2], msg.data[2] + msg.data[1]):
                    self.bus.send(
                        can.Message(
                            arbitration_id=j1939.pack_id(7, j1939.PGN_TP_DT, ECU, dst),
                            data=bytes([n]) + padded[7 * (n - 1) : 7 * n],
                        )
                    )

    def _pause(self, seconds: float) -> None:
        """Send nothing but the status frames (every 0.1 s) for ``seconds``."""
        end = time.monotonic() + seconds
        while time.monotonic() < end and not self._stop.is_set():
            for frame in _frames(self.codec):
                self.bus.send(frame)
            time.sleep(0.1)

    def _run(self) -> None:
        next_status = 0.0
        while not self._stop.is_set():
            if time.monotonic() >= next_status:
                next_status = time.monotonic() + 0.1
                for frame in _frames(self.codec):
                    self.bus.send(frame)
            msg = self.bus.recv(0.02)
            if msg is None or not self._command(msg):
                continue
            source, data = self.commands[-1]
            if data[0] == 0x04:  # new field: ACK, the previous map is archive 3
                ack = bytes([0, 0x04, 3, 0, source]) + j1939.PGN_PROPRIETARY_A.to_bytes(3, "little")
                self.bus.send(
                    can.Message(
                        arbitration_id=j1939.pack_id(6, j1939.PGN_ACKNOWLEDGEMENT, ECU), data=ack
                    )
                )
            if (data[0] == 0x01 and data[1] & 1) or data[0] == 0x02:  # a refresh
                first = self.transfers == 0
                self._send_tp(source, encode_layout(replace(LAYOUT, sequence=self._seq)))
                if not first:
                    self._pause(self.refresh_pause_s)
                tiles = TileMessage((self._seq + 1) & 0xFFFF, True, True, (0, 0, 16), [_BLOCK])
                self._send_tp(source, encode_tiles(tiles))
                self._seq = (self._seq + 2) & 0xFFFF


def test_subscribed_map_refresh_and_unsubscribe(
    virtual_bus: Callable[..., can.BusABC], codec: MessageCodec
) -> None:
    monitor = Monitor(virtual_bus(), codec=codec, mode="quiet")
    with FakeEcu(virtual_bus(), codec) as ecu:
        with subscribed_app(monitor, update_s=0.05) as app:
            assert app.node is not None

            async def body(app: MonitorApp, pilot: Pilot[None]) -> None:
                for _ in range(200):  # claim (250 ms), subscribe, two transfers
                    await pilot.pause(0.05)
                    if _halves(app, 24, 6) == (STATE_PROCESSED, STATE_PROCESSED):
                        break
                assert _halves(app, 24, 6) == (STATE_PROCESSED, STATE_PROCESSED)
                assert _halves(app, 19, 6) == (STATE_PROCESSED, STATE_OVERLAP)
                assert _halves(app, 27, 3) == (STATE_NONE, STATE_NONE)
                assert "processed 0.3100 ha" in "\n".join(_screen(app))
                assert app.query_one(CoverageMap).border_title == "coverage 1 m/char"
                before = len(ecu.commands)
                # the refresh's tiles come 4 s after its layout (pressing a key in the pilot
                # takes seconds on a loaded host)
                ecu.refresh_pause_s = 4.0
                await pilot.press("r")
                for _ in range(40):
                    if app.refresh_requests:
                        break
                    await pilot.pause(0.05)
                assert app.refresh_sent is True
                for _ in range(40):
                    await pilot.pause(0.05)
                    if any(d[0] == 0x02 for _s, d in ecu.commands[before:]):
                        break
                # the refresh under way: its layout cleared the mirror, the old map stays
                seen_old = False
                for _ in range(200):
                    await pilot.pause(0.05)
                    assert _halves(app, 24, 6) == (STATE_PROCESSED, STATE_PROCESSED)
                    old = "old map, refresh 0/1" in _text(app)
                    seen_old = seen_old or old
                    if seen_old and not old:
                        break
                assert seen_old
                assert ecu.transfers == 4
                assert _halves(app, 19, 6) == (STATE_PROCESSED, STATE_OVERLAP)  # the new map

            _run(app, body, SIZE)
            node_address = app.node.address
        time.sleep(0.2)  # the unsubscribe reaches the fake ECU
    assert ecu.transfers == 4  # layout + tiles at the subscribe, again after r
    kinds = [d[0] for s, d in ecu.commands if s == node_address]
    assert kinds[0] == 0x01
    assert 0x02 in kinds
    assert kinds[-1] == 0x03
    assert monitor.state.processed_m2 == 3100.0


# ---------------------------------------------------------------------- real terminal
_FEEDER = """
import sys
import can
from fieldgrid.cli import main
from fieldgrid.protocol.messages import MessageCodec
sys.path.insert(0, {tests!r})
from test_tui import FakeEcu

channel = {channel!r}
with can.Bus(interface="virtual", channel=channel) as bus, FakeEcu(bus, MessageCodec()):
    code = main(["monitor", "-i", "virtual", "-c", channel])
sys.exit(code)
"""


def _sgr_cells(line: str) -> list[tuple[str, str | None, str | None]]:
    """(character, fg #rrggbb, bg #rrggbb) per cell of a ``capture-pane -e`` line."""
    fg: str | None = None
    bg: str | None = None
    cells: list[tuple[str, str | None, str | None]] = []
    for n, part in enumerate(re.split(r"\x1b\[([0-9;]*)m", line)):
        if n % 2 == 0:
            cells += [(ch, fg, bg) for ch in part]
            continue
        params = [int(p) if p else 0 for p in part.split(";")]
        k = 0
        while k < len(params):
            p = params[k]
            if p in (38, 48) and k + 4 < len(params) and params[k + 1] == 2:
                rgb = "#{:02x}{:02x}{:02x}".format(*params[k + 2 : k + 5])
                fg, bg = (rgb, bg) if p == 38 else (fg, rgb)
                k += 5
                continue
            if p == 0:
                fg = bg = None
            elif p == 39:
                fg = None
            elif p == 49:
                bg = None
            k += 1
    return cells


@pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is not installed")
@pytest.mark.timeout(120)
def test_in_a_real_terminal(tmp_path: Path) -> None:
    script = tmp_path / "feeder.py"
    script.write_text(
        _FEEDER.format(tests=str(Path(__file__).parent), channel=f"fg-{uuid.uuid4().hex}")
    )
    socket = str(tmp_path / "tmux.sock")
    tmux = ["tmux", "-S", socket]
    session = "fgmon"
    status_file = tmp_path / "exit-status"
    # The exit status goes to a file: tmux reports a dead pane's status only once it has reaped
    # the child, which a loaded host can delay past any reasonable wait.
    # the fieldgrid under test (a work tree's, not only an installed one)
    src = Path(fieldgrid.__file__).resolve().parents[1]
    env_cmd = (
        f"sh -c 'PYTHONPATH={src} TERM=xterm-256color COLORTERM=truecolor "
        f"{sys.executable} {script}; "
        f"echo $? > {status_file}'"
    )

    def run(*args: str) -> str:
        return subprocess.run(
            [*tmux, *args], check=True, capture_output=True, text=True, timeout=10
        ).stdout

    # keep the pane after the monitor exits (set before it starts) to read its last line
    run("-f", "/dev/null", "new-session", "-d", "-s", session, "-x", "80", "-y", "24", "sleep 60")
    try:
        run("set-option", "-w", "-t", session, "remain-on-exit", "on")
        run("respawn-pane", "-k", "-t", session, env_cmd)
        deadline = time.monotonic() + 40.0  # a loaded 2-core host starts Python slowly
        screen = ""
        processed = STATE_COLOURS[STATE_PROCESSED]
        next_r = time.monotonic() + 10.0
        while time.monotonic() < deadline:  # until the frames and the tiles are shown
            coloured = run("capture-pane", "-p", "-e", "-t", session)  # one snapshot
            screen = re.sub(r"\x1b\[[0-9;]*m", "", coloured)
            rows = coloured.splitlines()
            tiles = len(rows) > 8 and processed in {c[1] for c in _sgr_cells(rows[8])}
            if "SPN 520192" in screen and "processed 0.3100 ha" in screen and tiles:
                break
            if "ECU 0x80" in screen and time.monotonic() > next_r:
                run("send-keys", "-t", session, "r")  # a transfer lost on a loaded host
                next_r = time.monotonic() + 5.0
            time.sleep(0.2)
        lines = screen.splitlines()
        assert lines[0].startswith("fieldgrid monitor │ ECU 0x80"), screen
        assert "on    ██··████" in screen
        assert "ahead ····▲▲?" in screen
        assert "SPN 520192 FMI 9 x3 speed input missing" in screen
        assert "speed 2.50 m/s 9.0 km/h MSS" in screen
        # the "on" sections in their colour, as on the map (truecolor: COLORTERM above)
        assert "\x1b[38;2;63;169;245m██" in coloured
        # the map (subscribed: the fake ECU sent its tiles): north of the machine's arrow
        # the map (subscribed: the fake ECU sent its tiles), as in the pilot test: the arrow
        # at screen column 24, row 9; the row above holds the block's southern cells, its
        # first column with the overlap cell in the lower half
        assert lines[9][24] == "→", screen
        cells = _sgr_cells(coloured.splitlines()[8])
        processed, overlap, none = (STATE_COLOURS[k] for k in (1, 2, 0))
        assert cells[20] == ("▀", processed, overlap)
        assert cells[21:24] == cells[25:28] == [("▀", processed, processed)] * 3
        # the implement across the heading, through the machine: section 2 on, 3 off
        on, off = IMPLEMENT_COLOURS[SECTION_ON], IMPLEMENT_COLOURS[SECTION_OFF]
        assert cells[24] == ("▀", on, off)
        assert cells[19] == cells[28] == ("▀", none, none)
        run("send-keys", "-t", session, "q")
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and not status_file.exists():
            time.sleep(0.1)
        time.sleep(0.2)  # the shell writes, then closes the file
        after = run("capture-pane", "-p", "-S", "-", "-t", session)
        assert status_file.exists(), after
        assert status_file.read_text().strip() == "0", after
        assert "summary: processed 3100.0 m² (0.3100 ha), overlap 200.0 m² (6.5 %)" in after
    finally:
        subprocess.run([*tmux, "kill-server"], check=False, capture_output=True, timeout=10)


def test_the_title_says_when_the_map_is_not_anchored() -> None:
    state = MonitorState()
    state.ecu_address = 0x80
    state.map_integrity = {"MapAnchor": 1, "HeldArea": 96, "DroppedArea": 0}
    assert "MAP NOT ANCHORED: 96 m² held" in title_text(state)
    state.map_integrity = {"MapAnchor": 0, "HeldArea": 0, "DroppedArea": 0}
    assert "ANCHORED" not in title_text(state)


# ---------------------------------------------------------------------- issue 15
def _text(app: MonitorApp) -> str:
    return "\n".join(_screen(app))


def _half_colour(app: MonitorApp, col: int, half_row: int) -> str | None:
    """The colour drawn at map half cell (col, half row): fg of the upper, bg of the lower."""
    style = _map_style(app, col, half_row // 2)
    return _colour_hex(style.color if half_row % 2 == 0 else style.bgcolor)


def _style_of(app: MonitorApp, needle: str) -> Style:
    """The style at the first character of ``needle`` on screen."""
    for y, line in enumerate(_screen(app)):
        x = line.find(needle)
        if x >= 0:
            return app.screen.get_style_at(x, y)
    raise AssertionError(f"{needle!r} not on screen")


def _pose_frame(codec: MessageCodec, x: float, y: float, heading: float) -> can.Message:
    return codec.encode(
        "FG_MachinePose", {"PoseX": x, "PoseY": y, "PoseHeading": heading}, source=ECU
    )


_LOST_POSE = {"PoseX": 0x7FFFFF, "PoseY": 0x7FFFFF, "PoseHeading": 0xFFFF}


def test_help_and_quit_keys(codec: MessageCodec) -> None:
    app = MonitorApp(_state(codec), coverage=_mirror())

    async def body(app: MonitorApp, pilot: Pilot[None]) -> None:
        assert "? help" in _screen(app)[-1]
        await pilot.press("question_mark")
        await pilot.pause()
        assert isinstance(app.screen, HelpScreen)
        text = _text(app)
        for shown in ("q, Ctrl-C", "quit", "heading-up / north-up", "centre on the machine",
                      "every active DM1 fault", "pan the map"):
            assert shown in text, shown
        await pilot.press("escape")
        await pilot.pause()
        assert not isinstance(app.screen, HelpScreen)
        assert app.return_code is None
        await pilot.press("ctrl+c")  # quits (textual's default only says how to quit)
        await pilot.pause()
        assert app.return_code == 0

    _run(app, body, SIZE)
    assert not app.is_running


def test_zoom_pan_centre_and_heading_up(codec: MessageCodec) -> None:
    app = MonitorApp(_state(codec), coverage=_mirror())

    async def body(app: MonitorApp, pilot: Pilot[None]) -> None:
        cmap = app.query_one(CoverageMap)
        region = cmap.content_region
        assert cmap.machine_cell() == (23, 7)
        await pilot.press("right")  # the view moves east by a quarter (11.5 m)
        await pilot.pause()
        assert cmap.machine_cell() == (12, 7)
        assert _screen(app)[region.y + 7][region.x + 12] == "→"
        assert _halves(app, 8, 6) == (STATE_PROCESSED, STATE_OVERLAP)  # the block went too
        assert "panned, c centres" in _text(app)
        await pilot.press("up")  # and north by a quarter of the height (7.5 m)
        await pilot.pause()
        assert cmap.machine_cell() == (12, 11)
        await pilot.press("c")
        await pilot.pause()
        assert cmap.machine_cell() == (23, 7)
        assert "panned" not in _text(app)
        # heading-up: the machine heads east, so east is up, north is left
        await pilot.press("h")
        await pilot.pause()
        assert _screen(app)[region.y + 7][region.x + 23] == "↑"
        assert "coverage 1 m/char · heading-up" in _text(app)
        assert "N← ├────────┤ 10 m" in _text(app)
        # the block (x, y in [-2, 6)) is 1 .. 9 m north (left) and 4 m west (down) to 4 m
        # east (up) of the machine (2, -3)
        assert _halves(app, 17, 6) == (STATE_PROCESSED, STATE_PROCESSED)
        assert _halves(app, 17, 8) == (STATE_PROCESSED, STATE_PROCESSED)
        assert _halves(app, 25, 10) == (STATE_NONE, STATE_NONE)  # south-west of the machine
        # the implement across the screen now, section 1 (north) on the left
        on = IMPLEMENT_COLOURS[SECTION_ON]
        assert on in (_half_colour(app, 18, 14), _half_colour(app, 18, 15))
        assert _halves(app, 23, 3) == (STATE_NONE, STATE_NONE)  # nothing along the heading
        assert _halves(app, 17, 3) == (STATE_NONE, STATE_NONE)  # 7 m east
        # panning heading-up: "up" is along the heading (east), the machine falls behind
        await pilot.press("up")
        await pilot.pause()
        assert cmap.machine_cell() == (23, 11)
        await pilot.press("c", "h")
        await pilot.pause()
        assert _screen(app)[region.y + 7][region.x + 23] == "→"
        assert "N↑ ├" in _text(app)

    _run(app, body, SIZE)


def test_implement_sections_on_the_map(codec: MessageCodec) -> None:
    # off a cell edge: (2.5, -3.5) heading east; section 1 (leftmost) is the northern one
    state = _state(codec, [_pose_frame(codec, 2.5, -3.5, math.pi / 2)])
    app = MonitorApp(state, coverage=_mirror(), update_s=0.05)
    on, off = IMPLEMENT_COLOURS[SECTION_ON], IMPLEMENT_COLOURS[SECTION_OFF]

    async def body(app: MonitorApp, pilot: Pilot[None]) -> None:
        # 8 sections of 1.5 m (assumed: nothing sent DDI 67) from y = 2.5 down to -9.5, in
        # column 23 (x in [2, 3)); half row h holds y in (11 - h, 12 - h]
        assert "width 12.0 m assumed" in _text(app)
        assert [_half_colour(app, 23, h) for h in (9, 10, 11)] == [on] * 3  # sections 1, 2
        assert _half_colour(app, 23, 13) == off  # sections 3, 4
        assert [_half_colour(app, 23, h) for h in range(16, 22)] == [on] * 6  # 5 .. 8
        assert _half_colour(app, 23, 22) == STATE_COLOURS[STATE_NONE]  # beyond the implement
        assert _half_colour(app, 22, 10) == STATE_COLOURS[STATE_PROCESSED]  # not across it
        # the sections switch: the map follows
        state.sections_on = [0] * 16
        await pilot.pause(0.2)
        assert [_half_colour(app, 23, h) for h in (10, 13, 18)] == [off] * 3
        state.sections_on = []  # before any status: the state is unknown
        await pilot.pause(0.2)
        assert _half_colour(app, 23, 10) == IMPLEMENT_COLOURS[SECTION_UNKNOWN]
        # a measured working width (DDI 67) of 6 m: 8 x 0.75 m, y from -0.5 to -6.5
        state.working_width_m = 6.0
        await pilot.pause(0.2)
        assert "width 6.0 m\n" in _text(app) + "\n" or "width 6.0 m " in _text(app)
        assert _half_colour(app, 23, 10) == STATE_COLOURS[STATE_PROCESSED]
        assert _half_colour(app, 23, 17) == IMPLEMENT_COLOURS[SECTION_UNKNOWN]
        assert _half_colour(app, 23, 19) == STATE_COLOURS[STATE_NONE]

    _run(app, body, SIZE)


def test_implement_cells_turn_with_the_heading() -> None:
    view = Viewport((0.5, 0.5), 1.0, 21, 11)  # north-up, centre cell (10, 5): x, y in [0, 1)
    north = implement_cells(view, (0.5, 0.5, 0.0), [2.0, 2.0], [SECTION_ON, SECTION_OFF])
    # heading north: section 1 (on) west of the machine, section 2 (off) east, on row y 0..1
    assert sorted(c for c, h in north) == [8, 9, 10, 11, 12]
    assert {h for _c, h in north} == {11}
    assert north[(8, 11)] == SECTION_ON
    assert north[(12, 11)] == SECTION_OFF
    assert north[(10, 11)] == SECTION_ON  # shared by both: on wins
    south = implement_cells(view, (0.5, 0.5, math.pi), [2.0, 2.0], [SECTION_ON, SECTION_OFF])
    assert south[(8, 11)] == SECTION_OFF
    assert south[(12, 11)] == SECTION_ON
    assert implement_cells(view, (0.5, 0.5, None), [2.0], [SECTION_ON]) == {}


def test_the_gateways_own_problem_is_an_alert_and_a_bus_error_closes_the_app(
    virtual_bus: Callable[..., can.BusABC], codec: MessageCodec
) -> None:
    monitor = Monitor(virtual_bus(), codec=codec, mode="quiet")
    with subscribed_app(monitor, update_s=0.05) as app:
        node = app.node
        assert node is not None

        async def body(app: MonitorApp, pilot: Pilot[None]) -> None:
            await pilot.pause(0.2)
            assert "GATEWAY:" not in _text(app)
            with node.lock:
                node.core.problem = "another node claimed 0xA0 with our NAME; moved to 0xB3"
            await pilot.pause(0.2)
            screen = _screen(app)
            assert screen[1].startswith(" NO ECU SEEN YET")  # the alerts stack, one a line
            assert screen[2].startswith(
                " GATEWAY: another node claimed 0xA0 with our NAME; moved to 0xB3"
            )
            assert app.return_code is None
            node.failure = can.CanOperationError("Failed to receive: Network is down")
            for _ in range(40):  # the next redraw closes the app
                await pilot.pause(0.05)
                if app.return_code is not None:
                    break
            assert app.return_code is not None  # it exited by itself

        _run(app, body, SIZE)
        with pytest.raises(can.CanOperationError, match="Network is down"):
            node.raise_failure()


def test_silent_ecu_alert_and_stale_values(codec: MessageCodec) -> None:
    silence = [0.1]
    app = MonitorApp(_state(codec), coverage=_mirror(), update_s=0.05,
                     silence=lambda: silence[0])

    async def body(app: MonitorApp, pilot: Pilot[None]) -> None:
        assert "SILENT" not in _text(app)
        assert _colour_hex(_style_of(app, "SPN 520192").color) == "#ffb000"
        silence[0] = 12.0
        await pilot.pause(0.2)
        screen = _screen(app)
        assert screen[1].startswith(" ECU SILENT 12 s: grey values are stale")
        # the whole width, in the alert colour
        assert {_colour_hex(app.screen.get_style_at(x, 1).bgcolor) for x in (0, 40, 79)} == {
            "#c01c28"
        }
        assert "ECU 0x80 SILENT 12 s" in screen[0]
        for value in ("processed 0.3100 ha", "speed 2.50 m/s", "cycle 3.61", "SPN 520192"):
            assert _colour_hex(_style_of(app, value).color) == STALE_COLOUR, value
        col, row = app.query_one(CoverageMap).machine_cell() or (0, 0)
        assert _colour_hex(_map_style(app, col, row).color) == STALE_COLOUR
        silence[0] = 0.2  # it talks again
        await pilot.pause(0.2)
        assert "SILENT" not in _text(app)
        assert _colour_hex(_style_of(app, "SPN 520192").color) == "#ffb000"

    _run(app, body, SIZE)


def test_pose_lost_alert_keeps_the_last_position(codec: MessageCodec) -> None:
    monitor = Monitor(can.Bus(interface="virtual", channel=f"fg-{uuid.uuid4().hex}"), codec=codec)
    monitor.bus.shutdown()
    for msg in _frames(codec):
        monitor.handle(msg)
    app = MonitorApp(monitor.state, coverage=_mirror(), update_s=0.05)

    async def body(app: MonitorApp, pilot: Pilot[None]) -> None:
        assert "POSE LOST" not in _text(app)
        monitor.handle(codec.encode("FG_MachinePose", _LOST_POSE, source=ECU, scaling=False,
                                    strict=False))
        await pilot.pause(0.2)
        screen = _screen(app)
        assert screen[1].startswith(
            " POSE LOST: mapping stopped, the map shows the last known position"
        )
        assert "pose LOST, last 2.0 -3.0 m" in _text(app)
        # the map stays at (2, -3) (the alert bar took a row: 14 rows, centre row 7 still)
        cmap = app.query_one(CoverageMap)
        region = cmap.content_region
        assert cmap.machine_cell() == (23, 7)
        assert _screen(app)[region.y + 7][region.x + 23] == "→"
        assert _colour_hex(_map_style(app, 23, 7).color) == STALE_COLOUR
        assert _halves(app, 19, 6) == (STATE_PROCESSED, STATE_OVERLAP)  # not moved
        monitor.handle(_pose_frame(codec, 2.0, -3.0, math.pi / 2))
        await pilot.pause(0.2)
        assert "POSE LOST" not in _text(app)
        assert _colour_hex(_map_style(app, 23, 7).color) == "#ffffff"

    _run(app, body, SIZE)


def test_no_ecu_and_pose_invalid_alerts() -> None:
    state = MonitorState()
    app = MonitorApp(state, coverage=TileMirror(), update_s=0.05)

    async def body(app: MonitorApp, pilot: Pilot[None]) -> None:
        assert _screen(app)[1].startswith(" NO ECU SEEN YET: nothing from fieldgridd")
        state.ecu_address = ECU
        state.diagnostics = {"PoseValid": 0}
        await pilot.pause(0.2)
        assert _screen(app)[1].startswith(" POSE LOST: mapping stopped, no position known")

    _run(app, body, SIZE)


def test_every_dm1_fault_is_reachable(codec: MessageCodec) -> None:
    faults = [Dtc(520192 + k, 9, k + 1) for k in range(30)]
    state = _state(codec, _bam(encode_dm1(Dm1(amber_warning_lamp=1, faults=faults)),
                               j1939.PGN_DM1, ECU))
    assert state.dm1 is not None
    assert len(state.dm1.faults) == 30
    app = MonitorApp(state, coverage=_mirror())

    async def body(app: MonitorApp, pilot: Pilot[None]) -> None:
        text = _text(app)
        assert "SPN 520193 FMI 9 x2 heading input missing" in text
        assert "… 28 more: d lists all 30" in text
        await pilot.press("d")
        await pilot.pause()
        assert isinstance(app.screen, FaultsScreen)
        text = _text(app)
        assert "DM1: 30 active faults · amber lamp" in text
        assert "SPN 520192 FMI 9 x1 speed input missing" in text
        assert "SPN 520221 FMI 9 x30" not in text  # below: scroll
        await pilot.press("end")
        await pilot.pause()
        assert "SPN 520221 FMI 9 x30 SPN 520221" in _text(app)
        await pilot.press("escape")
        await pilot.pause()
        assert not isinstance(app.screen, FaultsScreen)
        assert "… 28 more" in _text(app)

    _run(app, body, SIZE)


def test_layout_large_normal_small(codec: MessageCodec) -> None:
    faults = [Dtc(520192 + k, 9, 1) for k in range(10)]
    extra = _bam(encode_dm1(Dm1(amber_warning_lamp=1, faults=faults)), j1939.PGN_DM1, ECU)
    app = MonitorApp(_state(codec, extra), coverage=_mirror())

    async def body(app: MonitorApp, pilot: Pilot[None]) -> None:
        text = _text(app)
        assert app.layout_name == "normal"
        assert "NAME" not in text
        assert "hidden" not in text
        assert "cycle 3.61 / 7.20 ms" in text
        assert "… 8 more: d lists all 10" in text
        await pilot.resize_terminal(120, 40)
        await pilot.pause()
        screen = _screen(app)
        assert app.layout_name == "large"
        assert len(screen) == 40
        assert all(len(line) == 120 for line in screen)
        text = "\n".join(screen)
        for shown in ("NAME -", "pose ok  mapping on", "implement 8 x 1.50 m (assumed)",
                      "cycle 3.61 / 7.20 ms", "SPN 520197 FMI 9 x1", "… 4 more: d lists all 10"):
            assert shown in text, shown
        await pilot.resize_terminal(60, 20)
        await pilot.pause()
        screen = _screen(app)
        assert app.layout_name == "small"
        assert len(screen) == 20
        assert all(len(line) == 60 for line in screen)
        text = "\n".join(screen)
        assert "hidden below 80 x 24:" in text
        assert "ECU health (enlarge)" in text
        assert "cycle 3.61" not in text
        for shown in ("processed 0.3100 ha", "on    ██··████", "… 10 more: d lists all 10"):
            assert shown in text, shown
        assert app.query_one(CoverageMap).machine_cell() is not None

    _run(app, body, SIZE)


def test_heading_shown_below_360(codec: MessageCodec) -> None:
    app = MonitorApp(_state(codec, [_pose_frame(codec, 2.0, -3.0, 6.2831)]))

    async def body(app: MonitorApp, _pilot: Pilot[None]) -> None:
        assert "pose 2.0 -3.0 m 0.0°" in _text(app)
        assert "360" not in _text(app)

    _run(app, body, SIZE)


def _refresh_layout() -> Layout:
    return replace(LAYOUT, sequence=2)


_NEW_BLOCK = Block(0, 3, 3, pack_states([STATE_PROCESSED] * 64))
"""Coverage block (3, 3): x, y in [-26, -18) m: far from the machine's view at 1 m/char."""
_NEAR_BLOCK = Block(0, 7, 6, pack_states([STATE_PROCESSED] * 64))
"""Coverage block (7, 6): x in [6, 14), y in [-2, 6)."""


def test_a_full_refresh_keeps_the_old_map_until_it_is_complete(codec: MessageCodec) -> None:
    mirror = BufferedMirror()
    mirror.apply(LAYOUT, ECU)
    mirror.apply(TileMessage(1, True, True, (0, 0, 16), [_BLOCK]), ECU)
    app = MonitorApp(_state(codec), coverage=mirror, update_s=0.05)

    async def body(app: MonitorApp, pilot: Pilot[None]) -> None:
        assert _halves(app, 20, 6) == (STATE_PROCESSED, STATE_PROCESSED)
        # the refresh begins: layout, then a first message (start) without the old block
        mirror.apply(_refresh_layout(), ECU)
        mirror.apply(TileMessage(3, True, False, (0, 0, 16), [_NEAR_BLOCK]), ECU)
        await pilot.pause(0.2)
        assert mirror.blocks(0) == {(7, 6): _NEAR_BLOCK.states}  # the live mirror is cleared
        assert _halves(app, 20, 6) == (STATE_PROCESSED, STATE_PROCESSED)  # the old map stays
        assert _halves(app, 29, 6) == (STATE_NONE, STATE_NONE)  # not the half-built one
        assert "coverage 1 m/char · old map, refresh 1/1" in _text(app)
        # the last message (end): the new map at once
        mirror.apply(TileMessage(4, False, True, (0, 0, 16), [_NEW_BLOCK]), ECU)
        await pilot.pause(0.2)
        assert _halves(app, 20, 6) == (STATE_NONE, STATE_NONE)
        assert _halves(app, 29, 6) == (STATE_PROCESSED, STATE_PROCESSED)
        assert "old map" not in _text(app)

    _run(app, body, SIZE)


def test_buffered_mirror_rules() -> None:
    mirror = BufferedMirror()
    mirror.apply(LAYOUT, ECU)  # the first refresh: nothing to keep
    assert not mirror.refreshing
    mirror.apply(TileMessage(1, True, True, (0, 0, 16), [_BLOCK]), ECU)
    full = mirror.coverage_window(2.0, 2.0, 8, 8, 1.0)
    assert any(any(row) for row in full)
    mirror.apply(_refresh_layout(), ECU)
    assert mirror.refreshing
    assert mirror.refresh_progress() == (0, 1)
    assert mirror.coverage_window(2.0, 2.0, 8, 8, 1.0) == full
    # a refresh that restarts (a failed transfer) keeps the complete map, not a partial one
    mirror.apply(TileMessage(3, True, False, (0, 0, 16), [_NEAR_BLOCK]), ECU)
    mirror.apply(replace(LAYOUT, sequence=4), ECU)
    assert mirror.coverage_window(2.0, 2.0, 8, 8, 1.0) == full
    # another grid (a different map): the old one goes at once
    mirror.apply(replace(LAYOUT, sequence=5, coverage_resolution_m=0.5), ECU)
    assert not mirror.refreshing
    assert not any(any(row) for row in mirror.coverage_window(2.0, 2.0, 8, 8, 1.0))


def test_new_field_key_asks_first(codec: MessageCodec) -> None:
    sent: list[int] = []
    refreshes: list[int] = []

    def new_field() -> tuple[bool, str]:
        sent.append(1)
        return True, "new field started on ECU 0x80: the previous map is archive 7"

    def refresh() -> bool:
        refreshes.append(1)
        return True

    app = MonitorApp(_state(codec), coverage=_mirror(), new_field=new_field,
                     request_refresh=refresh)

    async def body(app: MonitorApp, pilot: Pilot[None]) -> None:
        await pilot.press("n")
        await pilot.pause()
        assert isinstance(app.screen, ConfirmScreen)
        assert "Start a new field?" in _text(app)
        await pilot.press("escape")  # cancelled: nothing sent
        await pilot.pause()
        assert not isinstance(app.screen, ConfirmScreen)
        await app.workers.wait_for_complete()
        assert sent == []
        await pilot.press("n", "y")
        await app.workers.wait_for_complete()
        await pilot.pause()
        assert sent == [1]
        assert app.new_field_answer == (
            True, "new field started on ECU 0x80: the previous map is archive 7")
        assert "new field started on ECU 0x80: the previous map is archive 7" in [
            n.message for n in app._notifications]
        assert refreshes == [1]  # the new (empty) map asked for at once

    _run(app, body, SIZE)


def test_new_field_key_when_listening_only(codec: MessageCodec) -> None:
    app = MonitorApp(_state(codec))

    async def body(app: MonitorApp, pilot: Pilot[None]) -> None:
        await pilot.press("n")
        await pilot.pause()
        assert not isinstance(app.screen, ConfirmScreen)
        assert [(n.message, n.severity) for n in app._notifications] == [
            ("listen only: this terminal cannot start a new field", "warning")]

    _run(app, body, SIZE)


def test_new_field_key_through_the_node(
    virtual_bus: Callable[..., can.BusABC], codec: MessageCodec
) -> None:
    monitor = Monitor(virtual_bus(), codec=codec, mode="quiet")
    with FakeEcu(virtual_bus(), codec) as ecu, subscribed_app(monitor, update_s=0.05) as app:

        async def body(app: MonitorApp, pilot: Pilot[None]) -> None:
            for _ in range(200):  # claim, subscribe, the first refresh
                await pilot.pause(0.05)
                if ecu.transfers >= 2:
                    break
            await pilot.press("n", "y")
            for _ in range(200):
                await pilot.pause(0.05)
                if app.new_field_answer is not None:
                    break
            assert app.new_field_answer == (
                True, "new field started on ECU 0x80: the previous map is archive 3")
            assert app.node is not None
            address = app.node.address
            assert (address, bytes([0x04]) + b"\xff" * 7) in ecu.commands
            for _ in range(100):  # and the refresh asked for after the ACK
                await pilot.pause(0.05)
                if any(s == address and d[0] == 0x02 for s, d in ecu.commands):
                    break
            assert any(s == address and d[0] == 0x02 for s, d in ecu.commands)

        _run(app, body, SIZE)
