"""`fieldgrid config` (a subprocess) against the real daemon's SDO server on the sensor bus: a
read, a write accepted while stationary, persisted and read back after a restart, a write out
of range refused in words with the file unchanged, and a dump that `fieldgridd --check-config`
accepts."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

from conftest import Daemon, split_channel

CONFIG = "[canopen]\nenabled = true\n"  # node id 16, the command's default too


def fieldgrid_config(request: pytest.FixtureRequest, *args: str) -> subprocess.CompletedProcess[str]:
    sensor = request.config.getoption("--sensor-can")
    if sensor is None:
        if not str(request.config.getoption("--can")).startswith("udp_multicast"):
            pytest.skip("no sensor bus: pass --sensor-can")
        sensor = "udp_multicast:239.74.163.3"
    bus = split_channel(sensor)
    argv = [sys.executable, "-m", "fieldgrid", "config", *args,
            "-i", bus["interface"], "-c", bus["channel"]]
    return subprocess.run(argv, capture_output=True, text=True, timeout=60, check=False)


def test_config_get_set_dump_against_the_daemon(request: pytest.FixtureRequest,
                                                start_daemon: Callable[..., Daemon],
                                                daemon_binary: Path, tmp_path: Path) -> None:
    d = start_daemon(CONFIG)
    d.wait_for_line(r"canopen node 16 on the sensor bus")
    argv = [str(a) for a in d.proc.args]  # type: ignore[union-attr]
    config = Path(argv[argv.index("--config") + 1])

    got = fieldgrid_config(request, "get", "pose.max_speed_mps", "storage.directory")
    assert got.returncode == 0, got.stderr
    assert got.stdout.splitlines()[0] == "pose.max_speed_mps = 20.0 m/s"

    # No speed reaches the ECU: it counts as stationary, the write is accepted and persisted.
    written = fieldgrid_config(request, "set", "pose.max_speed_mps=12.5")
    assert written.returncode == 0, written.stderr
    assert written.stdout.splitlines() == [
        "pose.max_speed_mps = 12.5 m/s: accepted",
        "restart needed: the ECU runs the old values until fieldgridd restarts "
        "(systemctl restart fieldgridd when parked)"]
    d.wait_for_line(r"canopen: pose\.max_speed_mps = 12\.5 written to .* SDO client of node 16")
    persisted = config.read_bytes()
    assert b"[pose]\nmax_speed_mps = 12.5\n" in persisted

    refused = fieldgrid_config(request, "set", "pose.max_speed_mps=50")
    assert refused.returncode == 1
    assert refused.stdout.splitlines() == [
        "pose.max_speed_mps = 50.0 m/s: refused: 0x06090031 value too high "
        "(allowed 0.5 .. 40 m/s)"]
    assert config.read_bytes() == persisted

    dump = tmp_path / "dump.toml"
    dumped = fieldgrid_config(request, "dump", "-o", str(dump))
    assert dumped.returncode == 0, dumped.stderr
    assert "max_speed_mps = 12.5\n" in dump.read_text()
    check = subprocess.run([str(daemon_binary), "--check-config", str(dump)],
                           capture_output=True, text=True, timeout=30, check=False)
    assert check.returncode == 0, check.stdout + check.stderr
    same = fieldgrid_config(request, "diff", str(dump))
    assert (same.returncode, same.stdout) == (0, ""), same.stderr

    assert d.stop() == 0
    again = Daemon(argv)
    try:
        again.wait_for_line(r"canopen node 16 on the sensor bus")
        got = fieldgrid_config(request, "get", "pose.max_speed_mps")
        assert got.stdout == "pose.max_speed_mps = 12.5 m/s\n", got.stderr
    finally:
        assert again.stop() == 0


def test_config_names_node_and_bus_when_no_ecu_answers(request: pytest.FixtureRequest) -> None:
    got = fieldgrid_config(request, "get", "pose.max_speed_mps", "--node-id", "99",
                           "--timeout", "0.3")
    assert got.returncode == 1
    assert got.stderr.startswith("fieldgrid config: error: no answer from CANopen node 99 on "
                                 "bus udp_multicast"), got.stderr
    assert "Traceback" not in got.stderr


def test_a_dump_takes_the_arrays_of_tables_from_its_base(request: pytest.FixtureRequest,
                                                         start_daemon: Callable[..., Daemon],
                                                         daemon_binary: Path,
                                                         tmp_path: Path) -> None:
    d = start_daemon(CONFIG + '[[grid.layers]]\nname = "processed"\n\n[[grid.layers]]\n'
                     'name = "obstacles"\n\n[lidar]\nenabled = true\nmounting = "planar"\n'
                     'occupancy_layer = "obstacles"\n')
    d.wait_for_line(r"canopen node 16 on the sensor bus")
    argv = [str(a) for a in d.proc.args]  # type: ignore[union-attr]
    config = argv[argv.index("--config") + 1]

    def check(path: Path) -> subprocess.CompletedProcess[str]:
        return subprocess.run([str(daemon_binary), "--check-config", str(path)],
                              capture_output=True, text=True, timeout=30, check=False)

    alone, based = tmp_path / "alone.toml", tmp_path / "based.toml"
    assert fieldgrid_config(request, "dump", "-o", str(alone)).returncode == 0
    assert fieldgrid_config(request, "dump", "-o", str(based), "--base", config).returncode == 0
    # Without the layers the ECU's dictionary cannot give, the layer it names is unknown.
    refused = check(alone)
    assert refused.returncode != 0
    assert 'lidar.occupancy_layer = "obstacles": not a layer of grid.layers' in refused.stderr
    assert check(based).returncode == 0, check(based).stderr
    assert '[[grid.layers]]\nname = "obstacles"\n' in based.read_text()


def test_load_writes_what_differs_and_stops_at_the_ecus_refusal(
        request: pytest.FixtureRequest, start_daemon: Callable[..., Daemon],
        tmp_path: Path) -> None:
    d = start_daemon(CONFIG)
    d.wait_for_line(r"canopen node 16 on the sensor bus")
    argv = [str(a) for a in d.proc.args]  # type: ignore[union-attr]
    config = Path(argv[argv.index("--config") + 1])
    wanted = tmp_path / "wanted.toml"
    # lidar.model is a choice: only the ECU checks it (0x06090030), after max_speed_mps went in
    wanted.write_text('[pose]\nmax_speed_mps = 15.0\nspeed_timeout_ms = 500\n'
                      '[lidar]\nmodel = "bogus"\n[cycle]\nperiod_ms = 40\n')
    loaded = fieldgrid_config(request, "load", str(wanted))
    assert loaded.returncode == 1
    assert loaded.stdout.splitlines()[:2] == [
        "[1/3] pose.max_speed_mps = 15.0 m/s: accepted",
        '[2/3] lidar.model = "bogus": refused: 0x06090030 invalid value (a choice the key does '
        "not allow, a check across keys, a malformed value or a wrong unlock key; the ECU's log "
        "says which)"]
    assert loaded.stderr.startswith("fieldgrid config: error: load stopped at lidar.model, "
                                    "refused: 0x06090030"), loaded.stderr
    assert "1 key written before it stays written (pose.max_speed_mps), 1 not written" \
        in loaded.stderr
    text = config.read_text()
    assert "max_speed_mps = 15.0" in text
    assert "model" not in text
    assert "period_ms" not in text
