"""Several gateways on one bus with the real daemon: two monitors and an export at once.

- A subscribed monitor (the operator terminal's node), a listen-only monitor (its map rebuilt
  passively from the first one's transfers) and a live export run at the same time: the two
  subscribed nodes carry different NAMEs by default (identity from the host and the command),
  contend for 0xA0 and part; every mirror equals the ECU's own view (``--dump-tiles``) and the
  ECU aborts no transfer for a CTS that was not its peer's (reason 4).
- Two monitors on one host, same NAME (twins): they part on their own and both mirror the ECU.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import can

from conftest import Daemon, Recorder
from fieldgrid.operator.export import live_mirror
from fieldgrid.operator.monitor import Monitor
from fieldgrid.operator.tui import subscribed_app
from fieldgrid.protocol import j1939
from fieldgrid.protocol.messages import MessageCodec
from fieldgrid.protocol.mirror import PassiveMap, View, Window, compare_views, read_tile_dump
from fieldgrid.protocol.node import GATEWAY_FUNCTION, GatewayNode, NodeOptions
from fieldgrid.protocol.summaries import LAYER_COVERAGE
from fieldgrid.protocol.transport import CM_ABORT
from fieldgrid.sim.geometry import ALL_OFF, Arc, Straight, all_on
from fieldgrid.sim.tractor import Simulator

ECU = 0x80
CTS_WHILE_SENDING = 4
codec = MessageCodec()


def drive(sim: Simulator, recorder: Recorder, timeout_s: float = 90.0) -> None:
    """Two passes, then stand until the ECU has sent every change.

    That is: its FG_CycleHealth says no block is pending and no transfer data left it for
    1.5 s (a 16 KiB transfer takes seconds within its 5 % bus budget).
    """
    sim.stand(1.0)
    sim.drive([Straight(60.0, all_on(8)), Arc(6.0, math.pi, "right", ALL_OFF),
               Straight(60.0, all_on(8))])
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        sim.stand(0.5 * sim.time_scale)  # 0.5 s
        now = time.time()
        health = recorder.select(j1939.PGN_FG_CYCLE_HEALTH, ECU, since=now - 1.5)
        decoded = codec.decode(health[-1]) if health else None
        sending = [m for pgn in (j1939.PGN_TP_DT, j1939.PGN_ETP_DT)
                   for m in recorder.select(pgn, ECU, since=now - 1.5)]
        if decoded is not None and decoded[1]["BlocksPending"] == 0 and not sending:
            return
    raise AssertionError(f"the ECU still sends tiles after {timeout_s} s")


def aborts_by_reason(recorder: Recorder) -> dict[int, int]:
    """TP / ETP aborts the ECU sent, by reason."""
    counts: dict[int, int] = {}
    for pgn in (j1939.PGN_TP_CM, j1939.PGN_ETP_CM):
        for m in recorder.select(pgn, ECU):
            if m.data[0] == CM_ABORT:
                counts[m.data[1]] = counts.get(m.data[1], 0) + 1
    return counts


@contextmanager
def subscribed_monitor(bus: can.BusABC, options: NodeOptions | None = None
                       ) -> Iterator[GatewayNode]:
    """The operator terminal's node and mirror, as `fieldgrid monitor` runs them."""
    monitor = Monitor(bus, mode="quiet")
    with subscribed_app(monitor, options=options) as app:
        assert app.node is not None
        yield app.node


@contextmanager
def listening_monitor(bus: can.BusABC) -> Iterator[Monitor]:
    """`fieldgrid monitor --listen-only`'s reader: no node, a passive map."""
    monitor = Monitor(bus, mode="quiet")
    monitor.passive = PassiveMap()
    reader = threading.Thread(target=monitor.run, daemon=True)
    reader.start()
    try:
        yield monitor
    finally:
        monitor.stop()
        reader.join(2.0)


def assert_same_view(ecu: tuple[Window, View], mirrored: View, who: str,
                     layers: set[int] | None = None) -> None:
    window, view = ecu
    if layers is not None:
        view = {k: v for k, v in view.items() if k in layers}
    diff = compare_views(view, mirrored, window=window)
    assert not diff, f"{who}:\n" + "\n".join(diff)


def node_view(node: GatewayNode) -> tuple[View, int]:
    with node.lock:
        mirror = node.core.mirror
        assert mirror is not None
        return mirror.view(), node.counters.sequence_gaps


def test_two_monitors_and_an_export_at_once_each_mirror_the_ecu(
        recorder: Recorder, start_daemon: Callable[..., Daemon],
        open_peer_bus: Callable[[], can.BusABC], tmp_path: Path) -> None:
    dump = tmp_path / "tiles.bin"
    d = start_daemon(extra_args=["--dump-tiles", str(dump)])
    d.wait_for_line(r"address claimed 0x80", timeout=3)
    sim = Simulator(open_peer_bus(), time_scale=4.0)
    sim.claim_addresses()
    with subscribed_monitor(open_peer_bus()) as terminal, \
            listening_monitor(open_peer_bus()) as listener:
        assert terminal.wait_claimed(2.0)
        drive(sim, recorder)
        # the export joins the running bus, subscribes (the ECU's second slot), refreshes
        exported, info = live_mirror(open_peer_bus(), timeout_s=20.0)
        assert info.ecu == ECU
        sim.stand(1.0)
        assert d.stop() == 0
        terminal_view, terminal_gaps = node_view(terminal)
        with listener.lock:
            assert listener.passive is not None
            listened = listener.passive.mirror.view()
            followed = listener.passive.follower.stream
        with terminal.lock:
            terminal_at = terminal.core.address
            terminal_name = terminal.core.name
            terminal_claimed = terminal.core.claimed
    sim.stop()
    _, window, ecu_view = read_tile_dump(dump)
    assert ecu_view.get(LAYER_COVERAGE), "the drive processed area"
    assert_same_view((window, ecu_view), terminal_view, "subscribed monitor")
    assert terminal_gaps == 0
    assert followed == (ECU, terminal_at)  # the listener mirrored the terminal's transfers
    assert_same_view((window, ecu_view), listened, "listen-only monitor")
    assert_same_view((window, ecu_view), exported.view(), "export", {LAYER_COVERAGE})
    assert terminal_claimed
    # two NAMEs (host and command), two addresses: the ECU served two peers, not one
    claims = {(m.arbitration_id & 0xFF, bytes(m.data))
              for m in recorder.select(j1939.PGN_ADDRESS_CLAIMED)
              if j1939.Name.from_bytes(m.data).function == GATEWAY_FUNCTION}
    names = {data for _, data in claims}
    assert terminal_name.to_bytes() in names
    assert len(names) == 2, claims
    aborts = aborts_by_reason(recorder)
    print(f"ECU aborts by reason: {aborts}; claims: "
          + ", ".join(f"0x{a:02X} {j1939.Name.from_bytes(n)}" for a, n in sorted(claims)))
    assert aborts.get(CTS_WHILE_SENDING, 0) == 0


def test_two_monitors_with_one_name_part_and_both_mirror_the_ecu(
        recorder: Recorder, start_daemon: Callable[..., Daemon],
        open_peer_bus: Callable[[], can.BusABC], tmp_path: Path) -> None:
    dump = tmp_path / "tiles.bin"
    d = start_daemon(extra_args=["--dump-tiles", str(dump)])
    d.wait_for_line(r"address claimed 0x80", timeout=3)
    sim = Simulator(open_peer_bus(), time_scale=4.0)
    sim.claim_addresses()
    with subscribed_monitor(open_peer_bus()) as first:
        assert first.wait_claimed(2.0)
        with subscribed_monitor(open_peer_bus()) as second:  # same host, same command
            assert second.wait_claimed(2.0)
            drive(sim, recorder)
            sim.stand(12.0)  # 3 s: the last changed tiles reach both (the bus budget paces them)
            assert d.stop() == 0
            views = [node_view(first), node_view(second)]
            with first.lock, second.lock:
                addresses = {first.core.address, second.core.address}
                twins = first.counters.twin_contentions + second.counters.twin_contentions
                problems = [first.core.problem, second.core.problem]
                same_name = first.core.name == second.core.name
                claimed = first.core.claimed and second.core.claimed
    sim.stop()
    assert same_name
    assert claimed
    assert len(addresses) == 2, addresses
    assert twins >= 1
    assert any(p is not None and "--identity" in p for p in problems), problems
    _, window, ecu_view = read_tile_dump(dump)
    assert ecu_view.get(LAYER_COVERAGE), "the drive processed area"
    for k, (view, gaps) in enumerate(views):
        assert_same_view((window, ecu_view), view, f"monitor {k + 1}")
        assert gaps == 0
    aborts = aborts_by_reason(recorder)
    print(f"twins at {sorted(a for a in addresses if a is not None)}; ECU aborts: {aborts}")
    assert aborts.get(CTS_WHILE_SENDING, 0) == 0


def test_a_twin_that_may_not_move_cannot_claim_and_says_why(
        open_peer_bus: Callable[[], can.BusABC]) -> None:
    options = NodeOptions(identity=77, preferred_address=0xA5, arbitrary_address_capable=False)
    first = GatewayNode(open_peer_bus(), options=options).start()
    try:
        assert first.wait_claimed(2.0)
        second = GatewayNode(open_peer_bus(), options=options).start()
        try:
            second.wait_claimed(2.0)
            with first.lock, second.lock:
                states = {first.core.state.value, second.core.state.value}
                problems = [first.core.problem or "", second.core.problem or ""]
        finally:
            second.close()
    finally:
        first.close()
    assert "cannot claim" in states
    assert any(p.startswith("cannot claim: another node claimed 0xA5 with our NAME")
               for p in problems), problems
