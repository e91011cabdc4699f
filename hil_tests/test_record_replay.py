"""`fieldgrid record` / `replay` / `export` on the real daemon's traffic.

- A drive is recorded by a listen-only recorder while a gateway subscribes (a third party's
  log): the log rebuilds exactly the gateway's live mirror; replaying the log onto the bus
  (daemon stopped) and recording that again gives the same summaries once more; and the export
  of the log writes a PNG and a GeoJSON of the processed area.
- A drive recorded by `fieldgrid record` alone (it subscribes itself) exports the ECU's view,
  and a monitor watching the replay of that log draws the same map.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import can
import pytest
from test_gateways import drive

from conftest import Daemon, Recorder
from fieldgrid.operator.export import mirror_from_log
from fieldgrid.operator.monitor import Monitor
from fieldgrid.operator.tui import subscribed_app
from fieldgrid.protocol.mirror import TileMirror, compare_views, read_tile_dump
from fieldgrid.protocol.node import GatewayNode, NodeOptions
from fieldgrid.sim.geometry import Straight, all_on
from fieldgrid.sim.tractor import Simulator

ECU = 0x80


def fieldgrid(request: pytest.FixtureRequest, *args: str) -> list[str]:
    interface, _, channel = str(request.config.getoption("--can")).partition(":")
    return [sys.executable, "-m", "fieldgrid", *args, "-i", interface, "-c", channel.split(",")[0]]


def start_recording(request: pytest.FixtureRequest, path: Path, *flags: str
                    ) -> subprocess.Popen[str]:
    proc = subprocess.Popen(fieldgrid(request, "record", str(path), *flags),
                            stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    time.sleep(1.5)  # python-can and the socket are up
    assert proc.poll() is None, proc.communicate()
    return proc


def stop_recording(proc: subprocess.Popen[str]) -> str:
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    return out + err


def test_a_recorded_drive_rebuilds_and_replays_the_same_summaries(
        request: pytest.FixtureRequest, start_daemon: Callable[..., Daemon],
        open_peer_bus: Callable[[], can.BusABC], tmp_path: Path) -> None:
    log = tmp_path / "drive.blf"
    d = start_daemon()
    d.wait_for_line(r"address claimed 0x80", timeout=3)
    rec = start_recording(request, log, "--no-subscribe")
    mirror = TileMirror()
    node = GatewayNode(open_peer_bus(), identity=4343, mirror=mirror).start()
    sim = Simulator(open_peer_bus(), time_scale=4.0)
    try:
        assert node.wait_claimed(2.0)
        node.subscribe(ECU, max_transfer=16384)
        sim.claim_addresses()
        sim.stand(1.0)
        sim.drive([Straight(80.0, all_on(8))])
        sim.stand(3.0)
        sim.stop()
        # The daemon is stopped before the mirror is read: every tile message it sent (the
        # last blocks go out over a few periods, later on a loaded machine) then reached both
        # the gateway and the recorder.
        assert d.stop() == 0
        time.sleep(0.5)  # the gateway's receive thread reads the frames still in flight
        with node.lock:
            live = mirror.view()
            live_window = mirror.window
            assert node.counters.sequence_gaps == 0
    finally:
        node.close()
        sim.stop()
    assert "frames written" in stop_recording(rec)
    assert live.get(0), "the drive processed area"

    # The log alone rebuilds the live mirror.
    logged = mirror_from_log(log)
    assert logged.mirror is not None
    assert logged.ecu == ECU
    diff = compare_views(live, logged.mirror.view(), window=live_window)
    assert not diff, "\n".join(diff)

    # Replayed onto the bus with nobody else on it, and recorded again: the same summaries.
    again = tmp_path / "replayed.log"
    rec2 = start_recording(request, again, "--no-subscribe")
    replay = subprocess.run(fieldgrid(request, "replay", str(log), "--speed", "4"),
                            capture_output=True, text=True, timeout=120)
    assert replay.returncode == 0, replay.stderr
    assert "frames sent" in replay.stdout + replay.stderr
    time.sleep(0.5)
    stop_recording(rec2)
    replayed = mirror_from_log(again)
    assert replayed.mirror is not None
    assert replayed.summaries == logged.summaries
    diff = compare_views(live, replayed.mirror.view(), window=live_window)
    assert not diff, "\n".join(diff)

    # Export of the log: PNG and GeoJSON of the processed area (the simulator's GNSS anchored
    # the map, so the layout carries the datum).
    png, geojson = tmp_path / "area.png", tmp_path / "area.geojson"
    export = subprocess.run([sys.executable, "-m", "fieldgrid", "export", "--log", str(log),
                             "--png", str(png), "--geojson", str(geojson), "--no-progress"],
                            capture_output=True, text=True, timeout=120)
    assert export.returncode == 0, export.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    features = json.loads(geojson.read_text())["features"]
    processed = next(f for f in features if f["properties"]["class"] == "processed")
    assert processed["geometry"]["type"] == "MultiPolygon"
    assert processed["properties"]["area_m2"] == pytest.approx(80 * 12, rel=0.15)
    lon, lat = processed["geometry"]["coordinates"][0][0][0]
    assert abs(lat) <= 90
    assert abs(lon) <= 180


@pytest.mark.parametrize(("monitor_address", "identity"), [
    (0xB0, None),  # an address of its own
    (0xA0, 0),  # the recorder's address, a lower NAME: it keeps 0xA0
    (0xA0, (1 << 21) - 1),  # the recorder's address, a higher NAME: it moves
], ids=["own-address", "wins-0xA0", "loses-0xA0"])
def test_a_log_recorded_alone_exports_and_its_replay_draws_a_monitors_map(
        request: pytest.FixtureRequest, start_daemon: Callable[..., Daemon],
        open_peer_bus: Callable[[], can.BusABC], recorder: Recorder, tmp_path: Path,
        monitor_address: int, identity: int | None) -> None:
    log, dump = tmp_path / "alone.blf", tmp_path / "tiles.bin"
    d = start_daemon(extra_args=["--dump-tiles", str(dump)])
    d.wait_for_line(r"address claimed 0x80", timeout=3)
    rec = start_recording(request, log)  # no other gateway: it subscribes itself
    sim = Simulator(open_peer_bus(), time_scale=4.0)
    sim.claim_addresses()
    drive(sim, recorder)
    said = stop_recording(rec)
    sim.stop()
    assert d.stop() == 0
    assert "sent by the recorder at 0xA0" in said, said
    _, window, ecu_view = read_tile_dump(dump)
    assert ecu_view.get(0), "the drive processed area"

    logged = mirror_from_log(log)
    assert logged.mirror is not None, f"{logged.frames} frames, no summaries"
    assert (logged.ecu, logged.subscriber) == (ECU, 0xA0)
    diff = compare_views(ecu_view, logged.mirror.view(), window=window)
    assert not diff, "\n".join(diff)
    geojson = tmp_path / "alone.geojson"
    export = subprocess.run([sys.executable, "-m", "fieldgrid", "export", "--log", str(log),
                             "--geojson", str(geojson), "--no-progress"],
                            capture_output=True, text=True, timeout=120)
    assert export.returncode == 0, export.stderr
    assert json.loads(geojson.read_text())["features"]

    # A monitor (its subscribed node: nobody answers it) watches the replay: the map is the
    # recorded one, rebuilt from the transfers to the recorder. At 0xA0 the replayed
    # recorder's claim contends with the monitor's own.
    monitor = Monitor(open_peer_bus(), mode="quiet")
    options = NodeOptions(identity=identity, preferred_address=monitor_address)
    with subscribed_app(monitor, options=options) as app:
        assert app.node is not None
        assert app.node.wait_claimed(2.0)
        replay = subprocess.run(fieldgrid(request, "replay", str(log), "--speed", "4"),
                                capture_output=True, text=True, timeout=180)
        assert replay.returncode == 0, replay.stderr
        time.sleep(0.5)
        with app.node.lock:
            mirror = app.node.core.mirror
            assert mirror is not None
            watched = mirror.view()
            status_of = monitor.state.ecu_address
            assert app.node.core.passive is not None
            followed = app.node.core.passive.follower.stream
            own, gaps = app.node.core.own_stream, app.node.core.counters.sequence_gaps
            address = app.node.core.address
    if identity == 0:
        # its NAME the lower: it kept 0xA0, so the replayed transfers to 0xA0 were its own
        # (it answered them, nobody heard)
        assert (own, gaps, address) == (True, 0, 0xA0)
    else:  # another address, or it lost 0xA0 to the replayed claim and moved
        assert address != 0xA0
        assert followed == (ECU, 0xA0)
    assert status_of == ECU  # the status, as before; and now the map:
    diff = compare_views(ecu_view, watched, window=window)
    assert not diff, "\n".join(diff)
