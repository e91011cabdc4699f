"""The CLI entry point and the demo's building blocks."""

from __future__ import annotations

import argparse
import json
import signal
import socket
import subprocess
import sys
import uuid
from pathlib import Path
from typing import Any

import can
import cantools
import pytest

from fieldgrid import __version__
from fieldgrid.cli import SUBCOMMANDS, build_parser, main
from fieldgrid.errors import DemoError
from fieldgrid.operator import demo
from fieldgrid.operator.monitor import MonitorState
from fieldgrid.protocol import j1939
from fieldgrid.protocol.dbc import dbc_path
from fieldgrid.protocol.node import DEFAULT_ADDRESS
from fieldgrid.sim.truth import Truth


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"fieldgrid {__version__}"


def test_subcommands_registered() -> None:
    parser = build_parser()
    assert SUBCOMMANDS == ("fieldgrid.commands.sim", "fieldgrid.commands.monitor",
                           "fieldgrid.commands.demo", "fieldgrid.commands.export",
                           "fieldgrid.commands.recording", "fieldgrid.commands.decode",
                           "fieldgrid.commands.field", "fieldgrid.commands.gnss_bridge",
                           "fieldgrid.commands.config", "fieldgrid.commands.prior",
                           "fieldgrid.commands.vt")
    for command in ("sim", "monitor", "demo"):
        args = parser.parse_args([command])
        assert callable(args.func)
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert {"export", "record", "replay", "field"} <= set(commands.choices)
    new = parser.parse_args(["field", "new", "-i", "virtual", "-c", "x", "--ecu", "0x81"])
    assert (new.action, new.ecu, new.timeout, new.interface) == ("new", 0x81, 5.0, "virtual")
    assert callable(new.func)
    sim = parser.parse_args(["sim", "-i", "virtual", "-c", "x", "--time-scale", "4"])
    assert (sim.interface, sim.channel, sim.time_scale, sim.scenario) == (
        "virtual",
        "x",
        4.0,
        "field",
    )


def test_sim_command(capsys: pytest.CaptureFixture[str]) -> None:
    channel = f"fg-{uuid.uuid4().hex}"
    code = main(
        [
            "sim",
            "-i",
            "virtual",
            "-c",
            channel,
            "--scenario",
            "straight",
            "--length",
            "4",
            "--time-scale",
            "10",
            "--lead-in",
            "0.1",
            "--lead-out",
            "0.1",
        ]
    )
    out = capsys.readouterr()
    assert code == 0
    assert "sim: phase 1/1: pass 4 m north, all on" in out.err
    assert out.out.strip() == "truth: processed 48.0 m² (0.0048 ha), overlap 0.0 m² (0.0 %)"


def test_sim_refuses_udp_multicast_outside_a_namespace(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(socket, "if_nameindex", lambda: [(1, "lo"), (2, "eth0")])
    assert main(["sim", "-i", "udp_multicast"]) == 1
    assert "refusing to open udp_multicast" in capsys.readouterr().err


def test_monitor_command(capsys: pytest.CaptureFixture[str]) -> None:
    channel = f"fg-{uuid.uuid4().hex}"
    # nothing on the bus: no ECU seen, exit 1 (issue 15)
    assert main(["monitor", "-i", "virtual", "-c", channel, "--duration", "0.2", "--json"]) == 1
    out = capsys.readouterr()
    assert out.out == ""
    err = out.err.strip().splitlines()
    assert err[0] == "summary: processed 0.0 m² (0.0000 ha), overlap 0.0 m² (0.0 %)"
    assert err[1].startswith("fieldgrid monitor: no ECU seen on ")


def test_demo_without_daemon(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--daemon", str(tmp_path / "fieldgridd")]) == 1
    err = capsys.readouterr().err
    assert "not found" in err
    assert "cmake --preset host && cmake --build build/host" in err


def test_demo_default_paths() -> None:
    root = demo.repo_root()
    assert (root / "dbc" / "fieldgrid.dbc").is_file()
    assert demo.DEFAULT_DAEMON == "build/host/firmware/app/fieldgridd"


def test_start_daemon_checks(tmp_path: Path) -> None:
    binary = tmp_path / "fieldgridd"
    binary.write_text("#!/bin/sh\n")
    with pytest.raises(DemoError, match="not executable"):
        demo.start_daemon(binary, tmp_path / "x.toml", tmp_path)
    binary.chmod(0o755)
    with pytest.raises(DemoError, match="config"):
        demo.start_daemon(binary, tmp_path / "x.toml", tmp_path)


def test_demo_refuses_a_speed_the_daemon_rejects(tmp_path: Path) -> None:
    config = tmp_path / "fieldgridd.toml"
    config.write_text("[pose]\nmax_speed_mps = 20.0\n")
    demo.check_speed(config, 4.0, 5.0)  # 20 m/s: at the limit
    with pytest.raises(DemoError, match=r"reads as 32 m/s .* use --time-scale 5 or less"):
        demo.check_speed(config, 4.0, 8.0)
    config.write_text("[pose]\nmax_speed_mps = 40.0\n")
    demo.check_speed(config, 4.0, 8.0)
    config.write_text("[bus]\n")  # not set: the daemon's default, 20 m/s
    with pytest.raises(DemoError, match="20 m/s"):
        demo.check_speed(config, 4.0, 6.0)
    config.write_text("[pose\n")
    with pytest.raises(DemoError, match=r"fieldgridd\.toml"):
        demo.check_speed(config, 4.0, 1.0)
    shipped = demo.repo_root() / demo.DEFAULT_CONFIG
    demo.check_speed(shipped, 4.0, 4.0)  # the demo's default
    with pytest.raises(DemoError):
        demo.check_speed(shipped, 4.0, 8.0)


def test_stop_daemon_sends_sigterm() -> None:
    process = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    assert demo.stop_daemon(process, timeout_s=5.0) == -signal.SIGTERM


def test_report() -> None:
    state = MonitorState(ecu_address=0x80, processed_m2=3069.0, overlap_m2=204.0)
    text, err = demo.report(state, Truth(3100.0, 200.0))
    assert err == pytest.approx(-1.0)
    assert "demo: measured: processed 3069.0 m² (0.3069 ha), overlap 204.0 m² (6.6 %)" in text
    assert "demo: truth:    processed 3100.0 m² (0.3100 ha), overlap 200.0 m² (6.5 %)" in text
    assert "demo: difference: processed -1.00 %, overlap +2.00 %" in text
    text, err = demo.report(MonitorState(), Truth(3100.0, 200.0))
    assert err is None
    assert "no FG_ProcessedAreaStatus" in text


def test_reexec_refuses_a_loop(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(demo.REEXEC_ENV, "1")
    with pytest.raises(DemoError, match="still interfaces"):
        demo.reexec_in_private_netns(["demo"])


def test_parser_types() -> None:
    args = build_parser().parse_args(["demo", "--max-error", "2"])
    assert isinstance(args, argparse.Namespace)
    assert args.max_error == 2.0
    assert args.time_scale is None  # the demo defaults to 4


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def test_top_level_help_names_every_subcommand_with_a_line(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    parser = build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    described = {c.dest: c.help for c in action._choices_actions}
    assert set(described) == set(action.choices)  # every subcommand has a help line
    for name, text in described.items():
        assert text
        assert f"    {name}  " in out
        assert text.split()[0] in out


def test_every_option_of_every_subcommand_has_help() -> None:
    missing = []
    seen = []
    pending = list(_subparsers(build_parser()).items())
    while pending:  # subcommands of subcommands too (fieldgrid field new)
        name, sub = pending.pop()
        seen.append(name)
        sub.format_help()  # adds the deferred arguments
        for action in sub._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            if isinstance(action, argparse._SubParsersAction):
                pending += [(f"{name} {n}", p) for n, p in action.choices.items()]
            if not action.help or action.help == argparse.SUPPRESS:
                missing.append(f"{name} {'/'.join(action.option_strings) or action.dest}")
    assert "field new" in seen
    assert missing == []


def test_demo_finds_an_installed_daemon_on_path(tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    tree = tmp_path / "tree"  # a source tree without a build
    tree.mkdir()
    monkeypatch.setattr(demo, "repo_root", lambda: tree)
    monkeypatch.setenv("PATH", str(tmp_path / "bin"))
    with pytest.raises(DemoError, match="no fieldgridd on PATH"):
        demo.find_daemon(None)
    installed = tmp_path / "bin" / "fieldgridd"
    installed.parent.mkdir()
    installed.write_text("#!/bin/sh\n")
    installed.chmod(0o755)
    assert demo.find_daemon(None) == installed
    built = tree / demo.DEFAULT_DAEMON  # a build in the tree comes first
    built.parent.mkdir(parents=True)
    built.write_text("#!/bin/sh\n")
    assert demo.find_daemon(None) == built
    assert demo.find_daemon(str(installed)) == installed
    with pytest.raises(DemoError, match="--daemon"):
        demo.find_daemon(str(tmp_path / "nothing"))
    # the config: the tree's, else the installed package's
    monkeypatch.setattr(demo, "INSTALLED_CONFIG", tmp_path / "etc.toml")
    assert demo.find_config(None) == tree / demo.DEFAULT_CONFIG  # neither: the tree's is named
    (tmp_path / "etc.toml").write_text("")
    assert demo.find_config(None) == tmp_path / "etc.toml"
    (tree / demo.DEFAULT_CONFIG).parent.mkdir(parents=True)
    (tree / demo.DEFAULT_CONFIG).write_text("")
    assert demo.find_config(None) == tree / demo.DEFAULT_CONFIG
    assert demo.find_config("x.toml") == Path("x.toml")


def _frame(t: float, pgn: int, source: int, data: bytes, destination: int = 0xFF) -> can.Message:
    return can.Message(timestamp=t, arbitration_id=j1939.pack_id(6, pgn, source, destination),
                       is_extended_id=True, data=data, channel="can0")


def test_decode_matches_by_pgn_whatever_the_address(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "moved.log"
    status = (1234).to_bytes(3, "little") + b"\xff\xff\xff" + bytes([0b101, 0])
    with can.Logger(str(log)) as logger:
        for msg in (
            _frame(1.0, j1939.PGN_FG_PROCESSED_AREA_STATUS, 0x81, status),  # the ECU moved
            _frame(2.0, j1939.PGN_REQUEST, 0xA0, b"\x00\xee\x00", destination=0x81),
            _frame(3.0, 0xFEEE, 0x00, bytes(8)),  # engine temperature: not in the DBC
        ):
            logger(msg)
    assert main(["decode", str(log), "--message", "FG_ProcessedAreaStatus"]) == 0
    out, err = capsys.readouterr()
    line = out.splitlines()[0]
    assert line.startswith("1.000000 0x81 FG_ProcessedAreaStatus ProcessedArea=1234 "
                           "OverlapArea=NotAvailable SectionOn_1=On SectionOn_2=Off "
                           "SectionOn_3=On SectionOn_4=Off")
    assert len(out.splitlines()) == 1
    assert err == "decode: 3 frames, 1 decoded, 1 not single DBC frames, 0 undecodable\n"
    assert main(["decode", str(log), "--json", "--source", "0xA0", "--raw"]) == 0
    (record,) = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert record == {"t": 2.0, "source": 0xA0, "name": "Request",
                      "signals": {"RequestedPGN": j1939.PGN_ADDRESS_CLAIMED}}
    assert main(["decode", str(log), "--message", "Nope"]) == 1
    assert "--message Nope: no such message" in capsys.readouterr().err


def test_the_documented_mask_finds_frames_of_a_moved_ecu() -> None:
    # docs/messages.md: other tools match by PGN with frame id mask 0x03FFFF00 (PDU2) or
    # 0x03FF0000 (PDU1: the destination is in PS, too)
    db: Any = cantools.database.load_file(str(dbc_path()), frame_id_mask=0x03FFFF00)
    assert db.get_message_by_frame_id(0x1CFF1081).name == "FG_ProcessedAreaStatus"
    pdu1: Any = cantools.database.load_file(str(dbc_path()), frame_id_mask=0x03FF0000)
    assert pdu1.get_message_by_frame_id(0x18EA8126).name == "Request"
    # the Request's id in the DBC is as the gateway sends it: from its preferred address
    request = db.get_message_by_name("Request")
    assert request.frame_id & 0x1FFFFFFF == j1939.pack_id(6, j1939.PGN_REQUEST,
                                                          DEFAULT_ADDRESS, 0xFF)
    assert request.senders == ["Gateway"]
