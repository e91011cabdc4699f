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

from fieldgrid.operator.monitor import Monitor, MonitorState
from fieldgrid.operator.tui import (
    STATE_COLOURS,
    STATE_NONE,
    STATE_OVERLAP,
    STATE_PROCESSED,
    CoverageMap,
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
            "pose 2.0 -3.0 m 90°",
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
        col, row = app.query_one(CoverageMap).marker_cell()
        assert (col, row) == (23, 7)
        region = app.query_one(CoverageMap).content_region
        assert (region.width, region.height) == (46, 15)
        assert screen[region.y + row][region.x + col] == "→"
        assert _colour_hex(_map_style(app, col, row).color) == "#ffffff"
        # block (6, 6) = x, y in [-2, 6): columns 19..26, text rows 3..6 (2 m each)
        assert _halves(app, col, row - 1) == (STATE_PROCESSED, STATE_PROCESSED)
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
        col, row = app.query_one(CoverageMap).marker_cell()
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
            if (data[0] == 0x01 and data[1] & 1) or data[0] == 0x02:  # a refresh
                self._send_tp(source, encode_layout(replace(LAYOUT, sequence=self._seq)))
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
                    if _halves(app, 23, 6) == (STATE_PROCESSED, STATE_PROCESSED):
                        break
                assert _halves(app, 23, 6) == (STATE_PROCESSED, STATE_PROCESSED)
                assert _halves(app, 19, 6) == (STATE_PROCESSED, STATE_OVERLAP)
                assert _halves(app, 27, 3) == (STATE_NONE, STATE_NONE)
                assert "processed 0.3100 ha" in "\n".join(_screen(app))
                assert app.query_one(CoverageMap).border_title == "coverage 1 m/char"
                before = len(ecu.commands)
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
    env_cmd = (
        f"sh -c 'TERM=xterm-256color COLORTERM=truecolor {sys.executable} {script}; "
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
        # the "on" sections in their colour (truecolor: COLORTERM above)
        assert "\x1b[38;2;46;157;74m██" in coloured
        # the map (subscribed: the fake ECU sent its tiles): north of the machine's arrow
        # the map (subscribed: the fake ECU sent its tiles), as in the pilot test: the arrow
        # at screen column 24, row 9; the row above holds the block's southern cells, its
        # first column with the overlap cell in the lower half
        assert lines[9][24] == "→", screen
        cells = _sgr_cells(coloured.splitlines()[8])
        processed, overlap, none = (STATE_COLOURS[k] for k in (1, 2, 0))
        assert cells[20] == ("▀", processed, overlap)
        assert cells[21:28] == [("▀", processed, processed)] * 7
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
