"""Routine faults end in one line, never a traceback: the bad-input matrix of the real CLI.

Every case runs ``fieldgrid.cli.main([...])`` as the command line would and asserts the exit
code, that stderr is exactly one ``fieldgrid COMMAND: error: ...`` line naming the file or
interface and saying what to do, and that nothing was created that should not be.
"""

from __future__ import annotations

import os
import uuid
from pathlib import Path
from typing import Any

import can
import can.interfaces.virtual
import pytest

from fieldgrid import cli
from fieldgrid.errors import InvalidValueError, UnknownMessageError, error_line
from test_export import field_cells_big, write_log


def _files(tmp: Path) -> dict[str, Path]:
    """The bad inputs, made in ``tmp``."""
    random_blf = tmp / "random.blf"
    random_blf.write_bytes(bytes(range(256)) * 12)
    empty_blf = tmp / "empty.blf"
    empty_blf.write_bytes(b"")
    garbage_log = tmp / "garbage.log"
    garbage_log.write_text("(1.000000) can0 18FF1480#0000000000000000\nhello world\n")
    binary_log = tmp / "binary.log"
    binary_log.write_bytes(b"\xfa\xfb\x00\x01" * 64)
    bad_hex_log = tmp / "badhex.log"
    bad_hex_log.write_text("(1.0) can0 18FF1480#00\n(2.0) can0 18FF1480#0G\n")
    garbage_asc = tmp / "garbage.asc"
    garbage_asc.write_text(
        "date Thu Dec 24 05:00:00.000 am 2026\nbase hex  timestamps absolute\n"
        "   0.001 1  18FF1480x       Rx   d 8 zz 00 00 00 00 00 00 00\n"
    )
    return {p.name: p for p in (random_blf, empty_blf, garbage_log, binary_log, bad_hex_log,
                                garbage_asc)}


MATRIX: list[tuple[str, list[str], str]] = [
    # (case, argv with {tmp} and {chan}, what stderr must say after "error: ")
    ("missing blf", ["export", "--log", "{tmp}/missing.blf", "--png", "{tmp}/o.png"],
     "{tmp}/missing.blf: no such file; check the path"),
    ("random blf", ["export", "--log", "{tmp}/random.blf", "--png", "{tmp}/o.png"],
     "{tmp}/random.blf: not a BLF log (3072 bytes, does not start with a BLF file header); "
     "pass a Vector .blf log, or name the file after its real format"),
    ("empty blf", ["export", "--log", "{tmp}/empty.blf", "--png", "{tmp}/o.png"],
     "{tmp}/empty.blf: empty (0 bytes), not a BLF log: was the recording stopped before it "
     "wrote its header?"),
    ("garbage log", ["export", "--log", "{tmp}/garbage.log", "--geojson", "{tmp}/o.geojson"],
     "{tmp}/garbage.log line 2: not a candump -L line ('hello world': not enough values to "
     "unpack (expected 3, got 2)); a line looks like '(TIME) IFACE ID#DATA'"),
    ("bad hex log", ["export", "--log", "{tmp}/badhex.log", "--png", "{tmp}/o.png"],
     "{tmp}/badhex.log line 2: not a candump -L line ('(2.0) can0 18FF1480#0G': invalid "
     "literal for int() with base 16: '0G'); a line looks like '(TIME) IFACE ID#DATA'"),
    ("binary log", ["export", "--log", "{tmp}/binary.log", "--png", "{tmp}/o.png"],
     "{tmp}/binary.log line 1: not text: this is no candump -L log (a binary file? a .blf "
     "renamed?)"),
    # python-can's ASC reader skips what it cannot parse: no frames, said so
    ("garbage asc", ["export", "--log", "{tmp}/garbage.asc", "--png", "{tmp}/o.png"],
     "{tmp}/garbage.asc: no tile summaries with a Layout among 0 frames (0 summaries)"),
    ("folder as log", ["export", "--log", "{tmp}", "--png", "{tmp}/o.png"],
     "{tmp}: unsupported log format '(none)'; use one of .log, .asc, .blf"),
    ("unknown suffix", ["export", "--log", "{tmp}/bus.txt", "--png", "{tmp}/o.png"],
     "{tmp}/bus.txt: unsupported log format '.txt'; use one of .log, .asc, .blf"),
    ("replay missing", ["replay", "{tmp}/missing.blf", "-i", "virtual", "-c", "{chan}"],
     "{tmp}/missing.blf: no such file; check the path"),
    ("replay random", ["replay", "{tmp}/random.blf", "-i", "virtual", "-c", "{chan}"],
     "{tmp}/random.blf: not a BLF log"),
    ("replay garbage", ["replay", "{tmp}/garbage.log", "-i", "virtual", "-c", "{chan}"],
     "{tmp}/garbage.log line 2: not a candump -L line"),
    ("png in a missing folder", ["export", "--log", "{tmp}/good.log", "--png", "{tmp}/no/o.png"],
     "{tmp}/no/o.png: folder {tmp}/no does not exist; create it first or write elsewhere"),
    ("geojson in a missing folder",
     ["export", "--log", "{tmp}/good.log", "--geojson", "{tmp}/no/o.geojson"],
     "{tmp}/no/o.geojson: folder {tmp}/no does not exist; create it first or write elsewhere"),
    ("shp in a missing folder", ["export", "--log", "{tmp}/good.log", "--shp", "{tmp}/no/o.shp"],
     "{tmp}/no/o.shp: folder {tmp}/no does not exist"),
    ("record into a missing folder",
     ["record", "{tmp}/no/bus.blf", "-i", "virtual", "-c", "{chan}", "--duration", "0.1"],
     "{tmp}/no/bus.blf: folder {tmp}/no does not exist; create it first or write elsewhere"),
    ("record onto a folder", ["record", "{tmp}/d.log", "-i", "virtual", "-c", "{chan}"],
     "{tmp}/d.log: is a folder; name a file to write"),
    ("export onto a folder", ["export", "--log", "{tmp}/good.log", "--png", "{tmp}/d.png"],
     "{tmp}/d.png: is a folder; name a file to write"),
]


@pytest.fixture(scope="module")
def good_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("good") / "good.log"
    write_log(path, field_cells_big())
    return path


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = cli.main(argv)
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.parametrize(("argv", "says"), [m[1:] for m in MATRIX], ids=[m[0] for m in MATRIX])
def test_bad_input_is_one_line(argv: list[str], says: str, tmp_path: Path, good_log: Path,
                               capsys: pytest.CaptureFixture[str]) -> None:
    _files(tmp_path)
    (tmp_path / "good.log").write_bytes(good_log.read_bytes())
    (tmp_path / "d.log").mkdir()
    (tmp_path / "d.png").mkdir()
    fill = {"tmp": str(tmp_path), "chan": f"fg-bad-{uuid.uuid4().hex}"}
    command = argv[0]
    code, _out, err = _run([a.format(**fill) for a in argv], capsys)
    assert code == 1, err
    assert "Traceback" not in err
    assert err.endswith("\n")
    assert err.count("\n") == 1, err
    assert err.startswith(f"fieldgrid {command}: error: {says.format(**fill)}"), err
    assert not (tmp_path / "no").exists()  # a missing folder is reported, never created
    assert not (tmp_path / "o.png").exists()


def _network_down(*_args: Any, **_kwargs: Any) -> Any:
    raise can.CanOperationError("Failed to receive: Network is down", error_code=100)


@pytest.mark.parametrize("argv", [
    ["record", "{tmp}/bus.log", "--duration", "5"],
    ["monitor", "--duration", "5"],
    ["export", "--png", "{tmp}/o.png", "--timeout", "5"],
    ["field", "new", "--timeout", "5"],
], ids=["record", "monitor", "export-live", "field-new"])
def test_bus_down_is_one_line(argv: list[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                              capsys: pytest.CaptureFixture[str]) -> None:
    # what SocketCAN's recv raises once the interface went down (ENETDOWN)
    monkeypatch.setattr(can.interfaces.virtual.VirtualBus, "_recv_internal", _network_down)
    chan = f"fg-down-{uuid.uuid4().hex}"
    command = [a.format(tmp=tmp_path) for a in argv] + ["-i", "virtual", "-c", chan]
    code, _out, err = _run(command, capsys)
    assert code == 1, err
    assert err.count("\n") == 1, err
    assert err.startswith(
        f"fieldgrid {argv[0]}: error: bus virtual {chan}: Failed to receive: Network is down "
        "[Error Code 100]; check that the interface is up and connected"), err


@pytest.fixture(scope="module")
def cut_blf(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int, int]:
    """A BLF cut at two thirds, the frame count and size its header promises."""
    tmp = tmp_path_factory.mktemp("cut")
    full = tmp / "full.blf"
    write_log(full, field_cells_big())  # the refresh is in the first container
    padded = tmp / "padded.blf"
    frames = 0
    with can.LogReader(str(full)) as reader, can.Logger(str(padded)) as logger:
        last = 0.0
        for msg in reader:
            logger(msg)
            last = msg.timestamp
            frames += 1
        for k in range(30000):  # heartbeats after it: more containers, one to cut
            logger(can.Message(timestamp=last + 0.1 * k, arbitration_id=0x0CF0E480,
                               data=bytes([k % 251])))
    cut = tmp / "cut.blf"
    cut.write_bytes(padded.read_bytes()[: os.path.getsize(padded) * 2 // 3])
    return cut, frames + 30000, os.path.getsize(padded)


def test_a_truncated_blf_exports_what_it_holds(cut_blf: tuple[Path, int, int], tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    cut, promised, size = cut_blf
    png = tmp_path / "cut.png"
    code, out, err = _run(["export", "--log", str(cut), "--png", str(png)], capsys)
    assert code == 0, err
    assert png.exists()
    assert out.startswith("export: processed ")
    assert err.count("\n") == 1
    assert err.startswith(f"export: warning: {cut}: incomplete BLF (cut off: its header "
                          f"promises {promised} frames in {size} bytes, the file has "
                          f"{os.path.getsize(cut)} bytes); used the "), err


def test_a_truncated_blf_replays_what_it_holds(cut_blf: tuple[Path, int, int],
                                               capsys: pytest.CaptureFixture[str]) -> None:
    cut, promised, _size = cut_blf
    chan = f"fg-cut-{uuid.uuid4().hex}"
    code, _out, err = _run(["replay", str(cut), "--speed", "0", "-i", "virtual", "-c", chan],
                           capsys)
    assert code == 0, err
    warning, summary = err.splitlines()
    held = int(warning.rsplit("used the ", 1)[1].split()[0])
    assert 0 < held < promised
    assert warning.startswith(f"replay: warning: {cut}: incomplete BLF")
    assert summary.startswith(f"replay: {held} frames sent")


def test_only_errors_a_user_can_fix_are_one_line() -> None:
    """A value out of range is the user's (one line); a bare ValueError or KeyError is a bug."""
    assert error_line(InvalidValueError("--speed -1 must be >= 0")) == "--speed -1 must be >= 0"
    assert error_line(UnknownMessageError("no message 'Nope' in the DBC")) \
        == "no message 'Nope' in the DBC"
    assert error_line(ValueError("invalid literal for int()")) is None
    assert error_line(KeyError("signals")) is None
    assert isinstance(InvalidValueError("x"), ValueError)  # callers catching ValueError still do


def test_a_bug_keeps_its_traceback(monkeypatch: pytest.MonkeyPatch) -> None:
    from fieldgrid.commands import decode

    def broken(_args: object) -> int:
        raise ValueError("a bug, not the user's")

    monkeypatch.setattr(decode, "run", broken)
    with pytest.raises(ValueError, match="a bug"):
        cli.main(["decode", "x.log"])
