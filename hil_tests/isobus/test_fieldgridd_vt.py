"""fieldgridd on the tractor's terminal, against AgIsoStack++'s VT server (the isobus_vt_peer):
the pool `fieldgrid vt pool` makes for the implement is uploaded and parses there without an
error; driving, the numbers the VT holds equal the ECU's own figures, the sections and the
coverage picture change within the VT budget; the "New field" soft key pressed on the VT starts
a new field; a second start loads the stored version instead of uploading; a lost VT is found
again. `fieldgrid vt show` renders what the VT holds (docs/isobus-vt.md)."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import can
import pytest
from isobus_peer.peer import Peer
from test_foundation import claimed, latest_status

from conftest import Daemon, Recorder
from fieldgrid.isobus.vt_pool import PoolFile
from fieldgrid.sim.geometry import Straight, all_on
from fieldgrid.sim.tractor import Simulator

SPEED_MPS = 2.0
VT_BUDGET_COMMANDS_S = 0.05 * 250_000 / 320  # vt.bus_budget_percent 5 %: 39 changes a second


@pytest.fixture
def vt_on_the_bus(request: pytest.FixtureRequest, isobus_peer_dir: Path
                  ) -> Iterator[Callable[..., Peer]]:
    """isobus_vt_peer on the daemon's own bus (--can), stopped by its PID at teardown."""
    started: list[Peer] = []

    def start(*args: object) -> Peer:
        peer = Peer([isobus_peer_dir / "isobus_vt_peer", "--can",
                     str(request.config.getoption("--can")), *map(str, args)])
        started.append(peer)
        peer.wait_for("address_claimed")
        return peer

    yield start
    for peer in reversed(started):
        peer.stop()


def make_pool(path: Path, config: Path) -> PoolFile:
    subprocess.run([sys.executable, "-m", "fieldgrid", "vt", "pool", "--config", str(config),
                    "-o", str(path)], check=True, capture_output=True, text=True, timeout=60)
    return PoolFile.parse(path.read_bytes())


def config_text(pool: Path) -> str:
    return f"""
[vt]
enabled = true
object_pool = "{pool}"
"""


def vt_line(d: Daemon) -> re.Match[str]:
    return d.wait_for_line(
        r"vt: (\w[\w ]*), VT 0x([0-9A-F]{2}) version (\d+); connects (\d+) \(uploads (\d+), "
        r"loaded (\d+), stored (\d+)\), losses (\d+), step timeouts (\d+), commands (\d+), "
        r"responses (\d+), errors (\d+), timeouts (\d+)")


def test_the_pool_uploads_and_the_vt_shows_the_ecus_figures(
        start_daemon: Callable[..., Daemon], open_peer_bus: Callable[[], can.BusABC],
        vt_on_the_bus: Callable[..., Peer], recorder: Recorder, tmp_path: Path) -> None:
    cfg = tmp_path / "ecu.toml"
    cfg.write_text("")
    pool_path = tmp_path / "implement.fgvp"
    pool = make_pool(pool_path, cfg)
    dump = tmp_path / "on_the_vt.iop"
    vt = vt_on_the_bus("--storage", tmp_path / "vt-storage", "--dump-pool", dump)
    d = start_daemon(config_text(pool_path))
    claimed(d)
    parsed = vt.wait_for("pool_parsed", timeout=20)
    assert parsed["ok"], parsed
    assert not parsed["loaded"]
    assert parsed["bytes"] == len(pool.pool)
    assert parsed["working_set"] == 0
    assert parsed["active_mask"] == 1000
    ids = set(parsed["object_ids"])
    assert {1000, 1001, 1002, 2000, 3000, 5000, 5003, 5100, 4100, 4107, 10000, 10255} <= ids
    assert dump.read_bytes() == pool.pool  # byte for byte what the ECU's file holds
    stored = vt.wait_for("version_stored", timeout=10)
    assert stored["ok"], stored
    assert stored["label"] == pool.label, stored
    # No tractor yet, so no pose: the ECU shows its "pose lost" alarm and names it.
    assert vt.wait_for("change_active_mask", timeout=10)["mask"] == 1001
    vt.wait_for("change_string_value", lambda e: e["object"] == 5100 and "Pose" in e["value"])

    sim = Simulator(open_peer_bus(), time_scale=1.0, speed_mps=SPEED_MPS)
    sim.claim_addresses()
    sim.stand(1.0)
    t_drive = vt.events[-1]["t"]
    sim.drive([Straight(20.0, all_on(8))])
    sim.stand(1.5)
    vt.send({"dump_values": True})
    values = {int(k): v for k, v in vt.wait_for("values", since=t_drive)["values"].items()}
    # What the VT shows is the ECU's own figure: its FG_ProcessedAreaStatus, standing.
    status = latest_status(recorder, since=time.time() - 1.0)
    assert values[5000] == round(status["ProcessedArea"]), (values[5000], status)
    assert values[5001] == round(status["OverlapArea"])
    assert values[5003] == 0  # standing
    assert values[5005] == 8  # sections working
    # The sections were all on and the machine drove 20 m: every section rectangle went green.
    section_fills = {}
    for e in vt.events:
        if e.get("event") == "change_attribute" and 4100 <= e["object"] < 4116:
            section_fills[e["object"]] = e["value"]
    assert section_fills == {4100 + k: 7002 for k in range(8)}, section_fills
    masks = [e["mask"] for e in vt.events if e.get("event") == "change_active_mask"]
    assert masks[-1] == 1000, masks  # the pose came with the tractor: the main mask again
    picture = [e for e in vt.events if e.get("event") == "change_attribute"
               and e["object"] >= 10000 and e["t"] >= t_drive]
    assert any(e["value"] == 7004 for e in picture), "processed cells behind the machine"
    # The rate: never more than the budget allows over any second (plus the bucket's second).
    times = sorted(e["t"] for e in vt.events if e.get("event", "").startswith("change_"))
    worst = max(sum(1 for u in times if t <= u < t + 1.0) for t in times)
    print(f"\nVT: {len(times)} changes, at most {worst} in a second, budget "
          f"{VT_BUDGET_COMMANDS_S:.0f}/s")
    assert worst <= 2 * VT_BUDGET_COMMANDS_S + 2

    # The soft key: a new field while standing; the VT shows its answer and the area restarts.
    before = values[5000]
    vt.send({"press_soft_key": 3000})
    vt.wait_for("soft_key_sent", lambda e: e["ok"])
    vt.wait_for("key_activation_response", lambda e: e["object"] == 3000)  # the ECU's echo
    shown = vt.wait_for("change_string_value", lambda e: e["value"].startswith("New field 1"),
                        timeout=10)
    reset = vt.wait_for("change_numeric_value", lambda e: e["object"] == 5000 and e["value"] == 0,
                        since=shown["t"] - 1.0, timeout=5)
    assert reset
    assert d.stop() == 0
    m = d.wait_for_line(r"stopped: processed ([\d.]+) m2")
    assert float(m[1]) == 0.0  # the new field
    line = vt_line(d)
    assert line[1] == "connected"
    assert int(line[5]) == 1  # uploaded once
    assert int(line[7]) == 1  # and stored
    assert int(line[12]) == 0  # no errors
    assert int(line[13]) == 0  # no timeouts
    print(f"VT: processed {before} m2 shown before the new field; {line[10]} commands")
    assert before >= 0.9 * 20.0 * 12.0  # 20 m x 12 m, the first metres inside the window

    # What the VT held, drawn: the pool as the VT got it and the values it showed.
    (tmp_path / "values.json").write_text(json.dumps({str(k): v for k, v in values.items()}))
    png = tmp_path / "vt.png"
    subprocess.run([sys.executable, "-m", "fieldgrid", "vt", "show", str(dump), "--values",
                    str(tmp_path / "values.json"), "--png", str(png)],
                   check=True, capture_output=True, text=True, timeout=60)
    assert png.stat().st_size > 1000


def test_a_second_start_loads_the_stored_version_and_a_lost_vt_is_found_again(
        start_daemon: Callable[..., Daemon], vt_on_the_bus: Callable[..., Peer],
        tmp_path: Path) -> None:
    cfg = tmp_path / "ecu.toml"
    cfg.write_text("")
    pool_path = tmp_path / "implement.fgvp"
    pool = make_pool(pool_path, cfg)
    storage = tmp_path / "vt-storage"
    vt = vt_on_the_bus("--storage", storage)
    first = start_daemon(config_text(pool_path))
    stored = vt.wait_for("version_stored", lambda e: e["ok"], timeout=20)
    # Connected, the ECU shows what differs from the pool: no pose yet, the alarm mask.
    vt.wait_for("change_active_mask", lambda e: e["mask"] == 1001, since=stored["t"])
    assert first.stop() == 0
    second = start_daemon(config_text(pool_path))
    t0 = vt.events[-1]["t"]
    loaded = vt.wait_for("pool_parsed", lambda e: e["loaded"], since=t0, timeout=20)
    assert loaded["ok"]
    vt.wait_for("change_active_mask", lambda e: e["mask"] == 1001, since=loaded["t"])
    assert not [e for e in vt.events if e.get("event") == "pool_transfer" and e["t"] >= t0]
    # The VT goes (powered off) and comes back with its storage: the ECU finds it again.
    vt.stop()
    again = vt_on_the_bus("--storage", storage)
    reloaded = again.wait_for("pool_parsed", lambda e: e["loaded"], timeout=25)
    assert reloaded["ok"]
    again.wait_for("change_active_mask", lambda e: e["mask"] == 1001, since=reloaded["t"])
    assert second.stop() == 0
    line = vt_line(second)
    assert line[1] == "connected"
    assert int(line[4]) == 2  # two connects
    assert int(line[6]) == 2  # both from the stored version
    assert int(line[5]) == 0  # no upload
    assert int(line[8]) == 1  # one loss
    assert pool.label


def test_a_pool_for_another_implement_or_a_damaged_one_stops_the_daemon_before_the_bus(
        daemon_binary: Path, tmp_path: Path) -> None:
    cfg = tmp_path / "two_sections.toml"
    cfg.write_text("[implement]\nsection_widths_m = [3.0, 3.0]\n")
    two = tmp_path / "two.fgvp"
    make_pool(two, cfg)
    damaged = tmp_path / "damaged.fgvp"
    data = bytearray(two.read_bytes())
    data[100] ^= 0x01
    damaged.write_bytes(bytes(data))
    cases = {two: "made for 2 sections, the implement has 8 (implement.section_widths_m)",
             damaged: "the pool's CRC-32 does not match (damaged)",
             tmp_path / "missing.fgvp": "cannot open (No such file or directory)"}
    for pool, message in cases.items():
        ecu = tmp_path / f"ecu-{pool.stem}.toml"
        ecu.write_text(config_text(pool))  # the default implement: 8 sections
        for argv in ([str(daemon_binary), "--check-config", str(ecu)],
                     [str(daemon_binary), "--config", str(ecu), "--isobus",
                      "udp_multicast:239.74.163.2"]):
            run = subprocess.run(argv, capture_output=True, text=True, timeout=20, check=False)
            assert run.returncode == 2, (argv, run.stderr)
            assert f'vt.object_pool = "{pool}": {message}' in run.stderr, run.stderr
            assert "started" not in run.stderr  # no bus was opened
