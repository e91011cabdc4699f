"""Tile summaries end to end: the real daemon, the simulator, and the gateway node on one bus.

- the gateway's mirror equals the ECU's own tile view (``--dump-tiles``) after a drive, and
  the daemon's own traffic stays within the 5 % budget of 250 kbit/s over 60 s;
- a busy bus throttles the tile transfers, never the heartbeat;
- a soak: ten minutes of tile traffic (ETP-sized transfers) reassembled without a gap
  (``FIELDGRID_SOAK_S``, default 600 s; marked ``soak``).
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import can
import pytest

from conftest import Daemon, Recorder
from fieldgrid.protocol import j1939
from fieldgrid.protocol.messages import MessageCodec
from fieldgrid.protocol.mirror import TileMirror, compare_views, read_tile_dump
from fieldgrid.protocol.node import GatewayNode
from fieldgrid.sim.geometry import ALL_OFF, Arc, Segment, Straight, all_on
from fieldgrid.sim.tractor import Simulator

ECU = 0x80
BITRATE = 250_000
codec = MessageCodec()


def frame_bits(msg: can.Message) -> int:
    """Worst-case bits of a classic extended frame (as firmware/bus/bus_load.h)."""
    return 80 + 10 * len(msg.data)


def own_load_percent(recorder: Recorder, since: float, until: float) -> float:
    frames = [m for m in recorder.select(source=ECU, since=since) if m.timestamp < until]
    return 100.0 * sum(frame_bits(m) for m in frames) / (until - since) / BITRATE


def boustrophedon(passes: int, length_m: float = 100.0, spacing_m: float = 12.0) -> list[Segment]:
    """Passes `spacing_m` apart joined by U-turns (sections off in the turns)."""
    segments: list[Segment] = []
    for k in range(passes):
        segments.append(Straight(length_m, all_on(8)))
        if k + 1 < passes:
            segments.append(Arc(spacing_m / 2, math.pi, "right" if k % 2 == 0 else "left", ALL_OFF))
    return segments


@contextmanager
def gateway(open_peer_bus: Callable[[], can.BusABC], max_transfer: int = 16384
            ) -> Iterator[GatewayNode]:
    mirror = TileMirror()
    node = GatewayNode(open_peer_bus(), identity=4242, mirror=mirror)
    node.start()
    try:
        assert node.wait_claimed(2.0)
        assert node.wait_ecu(3.0) == ECU
        node.subscribe(ECU, max_transfer=max_transfer)
        yield node
    finally:
        node.close()


def mirror_of(node: GatewayNode) -> TileMirror:
    mirror = node.core.mirror
    assert mirror is not None
    return mirror


def assert_mirror_equals_dump(node: GatewayNode, dump: Path) -> None:
    _, window, ecu_view = read_tile_dump(dump)
    with node.lock:
        mirrored = mirror_of(node).view()
        gaps = node.counters.sequence_gaps
    diff = compare_views(ecu_view, mirrored, window=window)
    assert not diff, "\n".join(diff)
    assert gaps == 0
    assert ecu_view.get(0), "the drive processed area"


def test_mirror_equals_the_ecu_view_and_own_traffic_stays_within_budget(
        recorder: Recorder, start_daemon: Callable[..., Daemon],
        open_peer_bus: Callable[[], can.BusABC], tmp_path: Path) -> None:
    dump = tmp_path / "tiles.bin"
    d = start_daemon(extra_args=["--dump-tiles", str(dump)])
    d.wait_for_line(r"address claimed 0x80", timeout=3)
    sim = Simulator(open_peer_bus(), time_scale=1.0)
    sim.claim_addresses()
    with gateway(open_peer_bus) as node:
        t0 = time.time()
        sim.drive(boustrophedon(2, length_m=120.0))  # 2 x 30 s of passes + a 4.7 s turn
        t1 = time.time()
        sim.stand(3.0)  # the last changes go out
        percent = own_load_percent(recorder, t0, t1)
        dt = recorder.select(j1939.PGN_ETP_DT, ECU, since=t0) + \
            recorder.select(j1939.PGN_TP_DT, ECU, since=t0)
        print(f"own bus load over {t1 - t0:.0f} s: {percent:.2f} % of 250 kbit/s, "
              f"{len(dt)} transport data frames, {node.counters.summaries} summaries")
        assert t1 - t0 >= 60.0
        assert percent <= 5.0
        assert len(dt) > 100, "tiles flowed"
        assert d.stop() == 0
        assert_mirror_equals_dump(node, dump)
        processed, _ = mirror_of(node).coverage_area_m2()
        assert processed == pytest.approx(2 * 120 * 12, rel=0.1)
    sim.stop()


def health(recorder: Recorder, since: float) -> dict[str, float]:
    msgs = recorder.select(j1939.PGN_FG_CYCLE_HEALTH, ECU, since=since)
    assert msgs, "no FG_CycleHealth"
    decoded = codec.decode(msgs[-1])
    assert decoded is not None
    return {k: float(v) for k, v in decoded[1].items()}  # type: ignore[arg-type]


def test_a_busy_bus_throttles_tiles_but_never_the_heartbeat(
        recorder: Recorder, start_daemon: Callable[..., Daemon],
        open_peer_bus: Callable[[], can.BusABC]) -> None:
    d = start_daemon()
    d.wait_for_line(r"address claimed 0x80", timeout=3)
    sim = Simulator(open_peer_bus(), time_scale=4.0)
    sim.claim_addresses()
    sim.drive(boustrophedon(4, length_m=100.0))  # a processed area worth refreshing
    flood_bus = open_peer_bus()
    stop = threading.Event()
    flooding = threading.Event()

    def flood() -> None:  # ~1450 frames/s x 160 bits: ~93 % of 250 kbit/s
        msg = can.Message(arbitration_id=j1939.pack_id(6, 0xFF40, 0x33), data=bytes(8),
                          is_extended_id=True)
        next_t = time.monotonic()
        while not stop.is_set():
            if flooding.is_set():
                for _ in range(29):
                    flood_bus.send(msg)
            next_t += 0.02
            time.sleep(max(0.0, next_t - time.monotonic()))

    thread = threading.Thread(target=flood, daemon=True)
    thread.start()
    rates: dict[str, float] = {}
    try:
        with gateway(open_peer_bus) as node:
            for phase in ("quiet", "busy"):
                if phase == "busy":
                    flooding.set()
                    time.sleep(1.5)  # the load window fills
                t = time.time()
                end = t + 10.0
                while time.time() < end:  # keep the transport busy with refreshes
                    node.request_refresh()
                    time.sleep(1.0)
                dt = recorder.select(j1939.PGN_ETP_DT, ECU, since=t) + \
                    recorder.select(j1939.PGN_TP_DT, ECU, since=t)
                rates[phase] = len([m for m in dt if m.timestamp < end]) / 10.0
                heartbeats = [m for m in recorder.select(j1939.PGN_HEARTBEAT, ECU, since=t)
                              if m.timestamp < end]
                h = health(recorder, t + 1.0)
                print(f"{phase}: {rates[phase]:.1f} transport frames/s, "
                      f"{len(heartbeats)} heartbeats in 10 s, bus load {h['BusLoad']:.1f} %, "
                      f"throttled {h['Throttled']:.0f}")
                assert 95 <= len(heartbeats) <= 101
                if phase == "busy":
                    assert h["BusLoad"] > 80.0
                    assert h["Throttled"] == 1.0
    finally:
        stop.set()
        thread.join(timeout=2)
        sim.stop()
    assert rates["quiet"] > 20.0
    assert rates["busy"] < 0.5 * rates["quiet"]


@pytest.mark.soak
@pytest.mark.timeout(int(os.environ.get("FIELDGRID_SOAK_S", "600")) + 180)
def test_ten_minutes_of_tile_traffic_reassembled_without_loss(
        recorder: Recorder, start_daemon: Callable[..., Daemon],
        open_peer_bus: Callable[[], can.BusABC], tmp_path: Path) -> None:
    duration_s = float(os.environ.get("FIELDGRID_SOAK_S", "600"))
    dump = tmp_path / "tiles.bin"
    d = start_daemon(extra_args=["--dump-tiles", str(dump)])
    d.wait_for_line(r"address claimed 0x80", timeout=3)
    sim = Simulator(open_peer_bus(), time_scale=1.0)
    sim.claim_addresses()
    # Passes of 150 m at 4 m/s (37.5 s) with 4.7 s turns: at least the duration.
    passes = max(2, math.ceil((duration_s + 4.7) / 42.2))
    route = boustrophedon(passes, length_m=150.0)
    with gateway(open_peer_bus) as node:
        t0 = time.monotonic()
        sim.drive(route)
        elapsed = time.monotonic() - t0
        sim.stand(3.0)  # pose fresh, no motion: the last blocks go out
        with node.lock:
            counters = node.counters
            summaries, gaps = counters.summaries, counters.sequence_gaps
            errors = counters.summary_errors
        print(f"soak: {elapsed:.0f} s of driving, {summaries} summaries, {gaps} sequence gaps, "
              f"{errors} decode errors")
        assert elapsed >= duration_s
        assert gaps == 0
        assert errors == 0
        assert summaries >= elapsed  # about two tile messages a second while driving
        assert d.stop() == 0
        assert_mirror_equals_dump(node, dump)
    sim.stop()
