"""The CLI entry point and the demo's building blocks."""

from __future__ import annotations

import argparse
import signal
import socket
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from fieldgrid import __version__
from fieldgrid.cli import SUBCOMMANDS, build_parser, main
from fieldgrid.errors import DemoError
from fieldgrid.operator import demo
from fieldgrid.operator.monitor import MonitorState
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
                           "fieldgrid.commands.recording", "fieldgrid.commands.field")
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
