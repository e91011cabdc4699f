"""fieldgridd in the tractor's task controller, against AgIsoStack++'s TC server (the
isobus_tc_peer): the device description the ECU builds from its implement parses there (device,
boom, one element a section, the DDIs of area documentation), the TC activates it and sets
measurement triggers, and the total area the TC logs while the machine drives equals the ECU's
own figure within 1 % (docs/isobus-tc.md)."""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator
from pathlib import Path

import can
import pytest
from isobus_peer.peer import Peer
from test_foundation import claimed

from conftest import Daemon
from fieldgrid.sim.geometry import ALL_OFF, Straight, all_on
from fieldgrid.sim.tractor import Simulator

TC_ADDRESS = 0xF7
AREA, TIME, WIDTH, WORK_STATE, CONTROL_STATE, CONDENSED = 116, 119, 67, 141, 160, 161


@pytest.fixture
def tc_on_the_bus(request: pytest.FixtureRequest, isobus_peer_dir: Path
                  ) -> Iterator[Callable[..., Peer]]:
    """isobus_tc_peer on the daemon's own bus (--can), stopped by its PID at teardown."""
    started: list[Peer] = []

    def start(*args: object) -> Peer:
        peer = Peer([isobus_peer_dir / "isobus_tc_peer", "--can",
                     str(request.config.getoption("--can")), *map(str, args)])
        started.append(peer)
        peer.wait_for("address_claimed", lambda e: e["address"] == TC_ADDRESS)
        return peer

    yield start
    for peer in reversed(started):
        peer.stop()


def test_the_tc_takes_the_device_description_and_logs_the_ecus_area(
        start_daemon: Callable[..., Daemon], open_peer_bus: Callable[[], can.BusABC],
        tc_on_the_bus: Callable[..., Peer]) -> None:
    tc = tc_on_the_bus("--time-trigger", f"{AREA}:1000", "--on-change", f"{WORK_STATE}",
                       "--distance-trigger", f"{TIME}:5000")
    d = start_daemon("[tc]\nenabled = true\n")
    claimed(d)
    ddop = tc.wait_for("ddop", timeout=20)
    assert ddop["ok"], ddop
    assert ddop["device"] == "fieldgrid"
    elements = ddop["elements"]
    assert [e["type"] for e in elements] == [1, 2] + [4] * 8  # device, boom, the 8 sections
    dpd = {p["ddi"]: p for p in ddop["dpd"]}
    assert set(dpd) == {AREA, TIME, WIDTH, WORK_STATE, CONTROL_STATE, CONDENSED}
    widths = [p["value"] for p in ddop["properties"] if p["ddi"] == WIDTH]
    assert widths == [1500] * 8  # the section widths of the reference implement, mm
    offsets_y = [p["value"] for p in ddop["properties"] if p["ddi"] == 135][1:]  # sections
    assert offsets_y == [-5250, -3750, -2250, -750, 750, 2250, 3750, 5250]  # left to right
    tc.wait_for("ddop_activated", timeout=10)
    triggers = [tc.wait_for("trigger_sent", lambda e, k=k: e["ddi"] == k) for k in
                (AREA, WORK_STATE, TIME)]
    assert all(t["ok"] for t in triggers), triggers

    sim = Simulator(open_peer_bus(), time_scale=1.0, speed_mps=4.0)
    sim.claim_addresses()
    sim.stand(1.0)
    sim.drive([Straight(40.0, all_on(8)), Straight(2.0, ALL_OFF)])
    sim.stand(2.5)  # the last time trigger after the drive
    areas = [e for e in tc.events if e.get("event") == "value" and e["ddi"] == AREA]
    gaps = [b["t"] - a["t"] for a, b in itertools.pairwise(areas)]
    assert len(areas) >= 8, areas
    assert all(0.8 <= g <= 1.3 for g in gaps[1:]), gaps  # the 1 s time trigger
    work = [e["value"] for e in tc.events if e.get("event") == "value"
            and e["ddi"] == WORK_STATE]
    assert 1 in work, work  # on while driving
    assert work[-1] == 0, work  # off after it (on change)
    assert d.stop() == 0
    m = d.wait_for_line(r"stopped: processed ([\d.]+) m2")
    ecu_m2 = float(m[1])
    assert ecu_m2 > 0.8 * 40.0 * 12.0
    assert areas[-1]["value"] == pytest.approx(ecu_m2, rel=0.01)
    print(f"\nTC: {len(areas)} total-area values, the last {areas[-1]['value']} m2; the ECU "
          f"{ecu_m2:.1f} m2")
    d.wait_for_line(r"tc: connected, TC 0xF7")
