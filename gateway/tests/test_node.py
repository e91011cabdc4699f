"""GatewayCore (pure, fake clock), two nodes contending on a virtual bus, a can-j1939 ECU
stand-in that serves summaries to the node, and address contention against can-j1939."""

from __future__ import annotations

import random
import shutil
import subprocess
import sys
import textwrap
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

import can
import j1939 as cj  # can-j1939, an independent stack
import pytest

import fieldgrid
from fieldgrid.protocol import j1939
from fieldgrid.protocol.messages import DecodedFrame
from fieldgrid.protocol.mirror import TileMirror
from fieldgrid.protocol.node import (
    GATEWAY_FUNCTION,
    ClaimState,
    GatewayCore,
    GatewayNode,
    NodeOptions,
    default_name,
    host_identity,
)
from fieldgrid.protocol.summaries import (
    Block,
    Command,
    Layout,
    TileMessage,
    decode_command,
    encode_layout,
    encode_refresh,
    encode_subscribe,
    encode_tiles,
    pack_states,
)
from fieldgrid.protocol.transport import ReassembledMessage

ECU = 0x80
GW = 0x26  # outside 128..247: a lost contention moves us to the first free arbitrary address
NAME = default_name(identity=5)


def claim(source: int, name: j1939.Name) -> can.Message:
    return can.Message(
        arbitration_id=j1939.pack_id(6, j1939.PGN_ADDRESS_CLAIMED, source),
        is_extended_id=True,
        data=name.to_bytes(),
    )


def request(source: int, destination: int, pgn: int) -> can.Message:
    return can.Message(
        arbitration_id=j1939.pack_id(6, j1939.PGN_REQUEST, source, destination),
        is_extended_id=True,
        data=pgn.to_bytes(3, "little"),
    )


def fg_frame(source: int = ECU, pgn: int = j1939.PGN_FG_CYCLE_HEALTH) -> can.Message:
    return can.Message(
        arbitration_id=j1939.pack_id(6, pgn, source), is_extended_id=True, data=bytes(8)
    )


def ids(frames: list[can.Message]) -> list[j1939.J1939Id]:
    return [j1939.unpack_id(f.arbitration_id) for f in frames]


def claimed_core(now: float = 0.0, **kw: object) -> GatewayCore:
    kw.setdefault("preferred_address", GW)
    core = GatewayCore(NAME, **kw)  # type: ignore[arg-type]
    core.start(now)
    core.tick(now + 0.25)
    assert core.claimed
    return core


# ---------------------------------------------------------------------- address claim
def test_start_claims_and_the_address_is_ours_after_250_ms() -> None:
    core = GatewayCore(NAME, preferred_address=GW)
    assert core.address is None
    assert not core.claimed
    out = core.start(10.0)
    assert ids(out) == [j1939.J1939Id(6, j1939.PGN_ADDRESS_CLAIMED, GW)]
    assert bytes(out[0].data) == NAME.to_bytes()
    assert core.state is ClaimState.CLAIMING
    assert core.address == GW
    assert core.tick(10.2499) == []
    assert not core.claimed
    out = core.tick(10.25)
    assert core.claimed
    # on joining, a global request for address claims (finds every node's NAME)
    assert ids(out) == [j1939.J1939Id(6, j1939.PGN_REQUEST, GW, 0xFF)]
    assert bytes(out[0].data) == b"\x00\xee\x00"
    assert core.tick(11.0) == []


def test_default_name() -> None:
    name = default_name(identity=77)
    assert (name.industry_group, name.function, name.arbitrary_address_capable) == (
        2, GATEWAY_FUNCTION, 1
    )
    assert name.identity_number == 77


def test_lower_name_pushes_us_to_a_free_arbitrary_address() -> None:
    core = claimed_core()
    core.feed(claim(128, default_name(identity=1)), 1.0)  # 128 held by a lower NAME
    core.feed(claim(129, default_name(identity=9)), 1.0)  # 129 held by a higher one
    out = core.feed(claim(GW, default_name(identity=4)), 1.1)
    assert ids(out) == [j1939.J1939Id(6, j1939.PGN_ADDRESS_CLAIMED, 129)]
    assert core.state is ClaimState.CLAIMING
    assert core.address == 129
    assert core.transport.address == 129
    assert core.counters.contentions_lost == 1
    core.tick(1.1 + 0.25)
    assert core.claimed
    assert core.address == 129


def test_higher_name_is_answered_with_our_claim() -> None:
    core = claimed_core()
    out = core.feed(claim(GW, default_name(identity=6)), 1.0)
    assert ids(out) == [j1939.J1939Id(6, j1939.PGN_ADDRESS_CLAIMED, GW)]
    assert bytes(out[0].data) == NAME.to_bytes()
    assert core.claimed
    assert core.counters.contentions_won == 1
    # also while still claiming
    core2 = GatewayCore(NAME, preferred_address=GW)
    core2.start(0.0)
    assert len(core2.feed(claim(GW, default_name(identity=6)), 0.1)) == 1
    assert core2.state is ClaimState.CLAIMING


def test_not_arbitrary_capable_cannot_claim_after_a_random_delay() -> None:
    name = j1939.Name(identity_number=5, manufacturer_code=0x7FE, function=28, industry_group=2)
    core = GatewayCore(name, preferred_address=GW)
    core.start(0.0)
    core.tick(0.25)
    lower = j1939.Name(identity_number=4, manufacturer_code=0x7FE, function=28, industry_group=2)
    assert core.feed(claim(GW, lower), 1.0) == []
    assert core.state is ClaimState.CANNOT_CLAIM
    assert core.address is None
    sent: list[tuple[float, can.Message]] = []
    t = 1.0
    while t < 1.2:
        sent += [(t, f) for f in core.tick(t)]
        t += 0.0005
    assert len(sent) == 1
    at, frame = sent[0]
    assert 1.0 <= at <= 1.0 + 0.154
    assert ids([frame]) == [j1939.J1939Id(6, j1939.PGN_ADDRESS_CLAIMED, j1939.NULL_ADDRESS)]
    assert bytes(frame.data) == name.to_bytes()
    # a request for address claim is answered with cannot-claim again, after a delay
    assert core.feed(request(0x10, 0xFF, j1939.PGN_ADDRESS_CLAIMED), 2.0) == []
    later = [f for k in range(400) for f in core.tick(2.0 + k * 0.0005)]
    assert ids(later) == [j1939.J1939Id(6, j1939.PGN_ADDRESS_CLAIMED, j1939.NULL_ADDRESS)]


def test_no_free_arbitrary_address_is_cannot_claim() -> None:
    core = claimed_core()
    for a in range(128, 248):  # every one held by a lower NAME (AAC 0)
        core.feed(claim(a, j1939.Name(identity_number=a, industry_group=2)), 1.0)
    assert core.feed(claim(GW, default_name(identity=0)), 1.0) == []
    assert core.state is ClaimState.CANNOT_CLAIM


def test_own_name_from_another_address_is_a_twin_and_moves_are_followed() -> None:
    core = claimed_core()
    assert core.feed(claim(0x30, NAME), 1.0) == []
    assert core.counters.duplicate_name == 1
    assert core.claimed
    other = default_name(identity=1)
    core.feed(claim(0x31, other), 1.0)
    core.feed(claim(0x32, other), 1.0)  # it moved
    assert core.names.as_dict() == {0x30: NAME, 0x32: other}
    core.feed(claim(0x33, NAME), 1.0)  # the twin moved too: 0x30 is free again
    assert core.names.as_dict() == {0x32: other, 0x33: NAME}
    core.feed(claim(j1939.NULL_ADDRESS, other), 1.0)  # it cannot claim: 0x32 is free
    assert core.names.as_dict() == {0x33: NAME}


def test_host_identity_is_stable_per_host_and_purpose(monkeypatch: pytest.MonkeyPatch) -> None:
    a = host_identity("monitor", host="0123abc")
    assert a == host_identity("monitor", host="0123abc")  # deterministic
    assert 0 <= a < 1 << 21
    others = {host_identity("export", host="0123abc"), host_identity("monitor", host="0124abc")}
    assert a not in others
    monkeypatch.setattr("fieldgrid.protocol.node.machine_id", lambda: "0123abc")
    assert NodeOptions().name("monitor").identity_number == a
    assert NodeOptions(identity=7).name("monitor").identity_number == 7
    assert not NodeOptions(arbitrary_address_capable=False).name("x").arbitrary_address_capable
    with pytest.raises(ValueError, match="identity"):
        NodeOptions(identity=1 << 21)
    with pytest.raises(ValueError, match="address"):
        NodeOptions(preferred_address=254)


def test_a_twin_claiming_our_address_makes_us_move_to_a_random_free_one() -> None:
    core = claimed_core(rng=random.Random(3))
    core.feed(claim(130, default_name(identity=1)), 0.5)  # held: never drawn
    out = core.feed(claim(GW, NAME), 1.0)  # our NAME, not our echo: another node
    moved = ids(out)
    assert len(moved) == 1
    assert moved[0].pgn == j1939.PGN_ADDRESS_CLAIMED
    assert 128 <= moved[0].source <= 247
    assert moved[0].source != 130
    assert bytes(out[0].data) == NAME.to_bytes()
    assert core.address == moved[0].source
    assert core.state is ClaimState.CLAIMING
    assert (core.counters.duplicate_name, core.counters.twin_contentions) == (1, 1)
    assert core.problem is not None
    assert f"0x{GW:02X}" in core.problem
    assert "--identity" in core.problem
    core.tick(1.3)
    assert core.claimed
    # the twin's claims where it went are noted, not contended
    assert core.feed(claim(0x31, NAME), 2.0) == []
    assert core.claimed
    # two twins draw from their own random sources: they part
    draws = set()
    for seed in range(6):
        twin = claimed_core(rng=random.Random(seed))
        twin.feed(claim(GW, NAME), 1.0)
        draws.add(twin.address)
    assert len(draws) > 1


def test_a_twin_against_a_fixed_address_node_is_cannot_claim() -> None:
    name = default_name(identity=5, arbitrary_address_capable=False)
    core = GatewayCore(name, preferred_address=GW)
    core.start(0.0)
    core.tick(0.25)
    assert core.feed(claim(GW, name), 1.0) == []
    assert core.state is ClaimState.CANNOT_CLAIM
    assert core.problem is not None
    assert core.problem.startswith("cannot claim: another node claimed 0x26 with our NAME")
    later = [f for k in range(400) for f in core.tick(1.0 + k * 0.0005)]
    assert ids(later) == [j1939.J1939Id(6, j1939.PGN_ADDRESS_CLAIMED, j1939.NULL_ADDRESS)]


def test_frames_marked_as_our_own_are_ignored() -> None:
    core = claimed_core()
    echo = claim(GW, NAME)
    echo.is_rx = False  # a bus opened with receive_own_messages hands our claim back so
    assert core.feed(echo, 1.0) == []
    assert core.claimed
    assert core.counters.duplicate_name == 0
    assert core.counters.frames_in == 0


def test_the_mirror_is_rebuilt_passively_until_our_own_summaries_come() -> None:
    from test_mirror import make_layout, rts_cts_transfer

    mirror = TileMirror()
    core = claimed_core(mirror=mirror)
    other = 0xA7
    full = pack_states([1] * 64)
    frames = rts_cts_transfer(ECU, other, encode_layout(make_layout(40)))
    frames += rts_cts_transfer(
        ECU, other, encode_tiles(TileMessage(41, True, True, (0, 0, 64), [Block(0, 2, 3, full)]))
    )
    t = 1.0
    for msg in frames:
        assert core.feed(msg, t) == []  # observed: nothing answered
        t += 0.01
    assert mirror.layout is not None
    assert mirror.blocks(0) == {(2, 3): full}
    assert core.deliveries() == []  # another gateway's messages are not delivered
    assert core.transport.counters.completed == 0  # nor counted as ours
    # our own subscription delivers: from then on only it feeds the mirror
    core.feed(fg_frame(), t)
    core.subscribe(now=t, layers=0b11)
    # the other gateway renews its own subscription (coverage only) before ours begins
    renew = can.Message(arbitration_id=j1939.pack_id(6, j1939.PGN_PROPRIETARY_A, other, ECU),
                        is_extended_id=True, data=encode_subscribe(1, 1785, 0b01))
    core.feed(renew, t)
    answers = [f for msg in rts_cts_transfer(ECU, GW, encode_layout(make_layout(0)))
               for f in core.feed(msg, t)]
    assert [bytes(f.data)[0] for f in answers] == [0x11, 0x13]  # ours: CTS, EoMA
    assert core.own_stream
    assert mirror.blocks(0) == {}  # our Layout reset it
    assert mirror.layers == 0b11  # our mask, not the other gateway's
    for msg in frames:
        core.feed(msg, t)
    assert mirror.blocks(0) == {}
    assert mirror.sequence_gaps == 0


def test_requests() -> None:
    core = claimed_core()
    for dst in (0xFF, GW):
        out = core.feed(request(0x10, dst, j1939.PGN_ADDRESS_CLAIMED), 1.0)
        assert ids(out) == [j1939.J1939Id(6, j1939.PGN_ADDRESS_CLAIMED, GW)]
    assert core.feed(request(0x10, 0x11, j1939.PGN_ADDRESS_CLAIMED), 1.0) == []
    assert core.feed(request(0x10, 0xFF, 0xFECA), 1.0) == []  # global: nothing
    out = core.feed(request(0x10, GW, 0xFECA), 1.0)  # to us: NACK
    assert ids(out) == [j1939.J1939Id(6, j1939.PGN_ACKNOWLEDGEMENT, GW, 0xFF)]
    assert bytes(out[0].data) == bytes((1, 0xFF, 0xFF, 0xFF, 0x10, 0xCA, 0xFE, 0x00))
    assert core.counters.claims_answered == 2
    assert core.counters.requests_nacked == 1


# ---------------------------------------------------------------------- ECU and subscription
def test_ecu_discovered_by_its_fg_messages_and_followed_by_name() -> None:
    core = claimed_core()
    ecu_name = j1939.Name(identity_number=1, manufacturer_code=0x7FE, function=130,
                          industry_group=2, arbitrary_address_capable=1)
    core.feed(claim(ECU, ecu_name), 1.0)
    assert core.ecu_address is None
    core.feed(fg_frame(ECU, j1939.PGN_FG_MACHINE_POSE), 1.1)
    assert core.ecu_address == ECU
    assert core.ecu_name == ecu_name
    core.feed(claim(ECU, default_name(identity=0)), 2.0)  # someone else takes 0x80
    assert core.ecu_address == ECU
    core.feed(claim(0x81, ecu_name), 2.0)  # ... and the ECU moved to 0x81
    assert core.ecu_address == 0x81
    core.feed(claim(j1939.NULL_ADDRESS, ecu_name), 3.0)
    assert core.ecu_address is None


def test_ecu_name_given_identifies_the_ecu_by_its_claim() -> None:
    ecu_name = default_name(identity=99)
    core = GatewayCore(NAME, preferred_address=GW, ecu_name=ecu_name)
    core.start(0.0)
    core.feed(claim(0x90, ecu_name), 0.1)
    assert core.ecu_address == 0x90


def test_subscribe_waits_for_claim_and_ecu_then_renews_every_3_s() -> None:
    core = GatewayCore(NAME, preferred_address=GW)
    core.start(0.0)
    assert core.subscribe(max_transfer=5000, layers=0x0003, now=0.0) == []
    assert core.tick(0.1) == []
    core.tick(0.25)  # claimed, the ECU not known yet
    assert core.tick(0.3) == []
    core.feed(fg_frame(), 0.4)
    out = core.tick(0.5)
    assert ids(out) == [j1939.J1939Id(6, j1939.PGN_PROPRIETARY_A, GW, ECU)]
    assert bytes(out[0].data) == encode_subscribe(1, 5000, 0x0003)
    assert core.tick(3.4999) == []
    out = core.tick(3.5)
    assert bytes(out[0].data) == encode_subscribe(0, 5000, 0x0003)
    assert decode_command(bytes(out[0].data)) == Command(1, 0, 5000, 3)
    assert core.tick(6.5) != []
    assert core.counters.subscribes_sent == 3


def test_subscribe_to_a_fixed_address_and_unsubscribe() -> None:
    core = claimed_core()
    out = core.subscribe(0x90, now=1.0)
    assert ids(out) == [j1939.J1939Id(6, j1939.PGN_PROPRIETARY_A, GW, 0x90)]
    out = core.unsubscribe()
    assert bytes(out[0].data) == b"\x03" + b"\xff" * 7
    assert core.tick(10.0) == []
    assert core.unsubscribe() == []
    with pytest.raises(ValueError, match="max_transfer"):
        core.subscribe(max_transfer=8, now=0.0)


def test_moving_address_subscribes_again_from_the_new_address() -> None:
    core = claimed_core()
    core.subscribe(ECU, now=1.0)
    core.feed(claim(GW, default_name(identity=1)), 1.5)  # we lose 0x26 -> 128
    assert core.tick(1.6) == []  # not claimed yet
    out = core.tick(1.75)
    assert ids(out) == [j1939.J1939Id(6, j1939.PGN_PROPRIETARY_A, 128, ECU)]
    assert bytes(out[0].data)[1] == 1  # with a refresh


def test_nack_of_the_subscribe_is_counted() -> None:
    core = claimed_core()
    core.subscribe(ECU, now=1.0)
    nack = can.Message(
        arbitration_id=j1939.pack_id(6, j1939.PGN_ACKNOWLEDGEMENT, ECU, 0xFF),
        is_extended_id=True,
        data=bytes((1, 0xFF, 0xFF, 0xFF, GW, 0x00, 0xEF, 0x00)),
    )
    core.feed(nack, 1.1)
    assert core.counters.subscribe_refused == 1
    assert core.subscription is not None
    assert core.subscription.refused


def _tp_to_core(core: GatewayCore, data: bytes, now: float, src: int = ECU) -> list[can.Message]:
    """Deliver ``data`` as an RTS/CTS transfer from ``src`` (CTS windows answered in line)."""
    def cm_frame(body: bytes) -> can.Message:
        return can.Message(arbitration_id=j1939.pack_id(7, j1939.PGN_TP_CM, src, GW),
                           is_extended_id=True, data=body)

    size, packets = len(data), (len(data) + 6) // 7
    out = core.feed(cm_frame(bytes((0x10, size & 0xFF, size >> 8, packets, 0xFF, 0, 0xEF, 0))),
                    now)
    others: list[can.Message] = []
    for p in range(1, packets + 1):
        chunk = data[(p - 1) * 7 : p * 7]
        dt = can.Message(arbitration_id=j1939.pack_id(7, j1939.PGN_TP_DT, src, GW),
                         is_extended_id=True,
                         data=bytes((p,)) + chunk + b"\xff" * (7 - len(chunk)))
        out = core.feed(dt, now)
        others += [f for f in out if j1939.unpack_id(f.arbitration_id).pgn != j1939.PGN_TP_CM]
    return others


def make_layout(seq: int) -> Layout:
    return Layout(seq, 4, 400, 400, 0.25, 0.125, 400, 48.0, 11.0, 500.0, [("obstacles", 0)])


def test_summaries_go_to_the_mirror_and_a_sequence_gap_asks_for_a_refresh() -> None:
    mirror = TileMirror()
    core = claimed_core(mirror=mirror)
    core.subscribe(ECU, now=1.0)
    full = pack_states([1] * 64)
    assert _tp_to_core(core, encode_layout(make_layout(0)), 1.1) == []
    tiles = TileMessage(1, True, True, (0, 0, 50), [Block(0, 3, 4, full)])
    assert _tp_to_core(core, encode_tiles(tiles), 1.2) == []
    assert mirror.layout == make_layout(0)
    assert mirror.blocks(0) == {(3, 4): full}
    assert core.counters.summaries == 2
    deliveries = core.deliveries()
    assert [d.data for d in deliveries if isinstance(d, ReassembledMessage)] == [
        encode_layout(make_layout(0)), encode_tiles(tiles)
    ]
    # sequence 2 lost: a refresh command
    out = _tp_to_core(core, encode_tiles(TileMessage(3, False, False, (0, 0, 50), [])), 1.3)
    assert ids(out) == [j1939.J1939Id(6, j1939.PGN_PROPRIETARY_A, GW, ECU)]
    assert bytes(out[0].data) == encode_refresh()
    assert core.counters.sequence_gaps == 1
    assert mirror.sequence_gaps == 1
    # another gap before the refresh started: not asked again within 2 s
    assert _tp_to_core(core, encode_tiles(TileMessage(9, False, False, (0, 0, 50), [])), 1.4) == []
    assert core.counters.sequence_gaps == 2
    assert core.counters.refreshes_sent == 1
    # the refresh starts; a later gap asks again at once
    _tp_to_core(core, encode_tiles(TileMessage(10, True, False, (0, 0, 50), [])), 1.5)
    out = _tp_to_core(core, encode_tiles(TileMessage(12, False, False, (0, 0, 50), [])), 1.6)
    assert [bytes(f.data) for f in out] == [encode_refresh()]
    # an undecodable summary asks too (after the retry time)
    out = _tp_to_core(core, bytes((0x20, 13, 0, 0, 5, 0)) + bytes(10), 3.7)
    assert [bytes(f.data) for f in out] == [encode_refresh()]
    assert core.counters.summary_errors == 1


def test_summaries_from_another_source_are_delivered_not_mirrored() -> None:
    mirror = TileMirror()
    core = claimed_core(mirror=mirror)
    core.subscribe(ECU, now=1.0)
    _tp_to_core(core, encode_layout(make_layout(0)), 1.1, src=0x91)
    assert mirror.messages == 0
    assert core.counters.summaries == 0
    assert len(core.deliveries()) == 1


def test_single_frames_are_decoded_and_delivered_dm1_as_a_message() -> None:
    core = claimed_core()
    core.feed(claim(ECU, default_name(identity=2)), 1.0)
    dm1 = can.Message(arbitration_id=j1939.pack_id(6, j1939.PGN_DM1, ECU), is_extended_id=True,
                      data=bytes((0x04, 0xFF, 0, 0xF0, 0xE9, 1, 0xFF, 0xFF)))
    core.feed(dm1, 1.1)
    echo = claim(GW, NAME)
    echo.is_rx = False  # our own transmission, handed back by the bus: not delivered
    core.feed(echo, 1.2)
    got = core.deliveries()
    assert isinstance(got[0], DecodedFrame)
    assert got[0].name == "AddressClaimed"
    assert got[1] == ReassembledMessage(j1939.PGN_DM1, ECU, 0xFF, bytes(dm1.data), 1.1)
    assert len(got) == 2


# ---------------------------------------------------------------------- nodes on a virtual bus
@pytest.fixture
def channel() -> str:
    return f"fg-node-{uuid.uuid4().hex}"


@pytest.fixture
def nodes() -> Iterator[Callable[..., GatewayNode]]:
    made: list[GatewayNode] = []

    def make(bus: can.BusABC, **kw: object) -> GatewayNode:
        kw.setdefault("preferred_address", GW)
        node = GatewayNode(bus, **kw)  # type: ignore[arg-type]
        made.append(node)
        return node

    yield make
    for node in made:
        node.close()


def test_two_nodes_contend_and_the_higher_name_moves(
    channel: str, nodes: Callable[..., GatewayNode]
) -> None:
    low = nodes(can.Bus(interface="virtual", channel=channel), identity=1)
    high = nodes(can.Bus(interface="virtual", channel=channel), identity=2)
    frames: list[can.Message] = []
    high.add_frame_listener(frames.append)
    low.start()
    assert low.wait_claimed(2.0)
    assert low.address == GW
    high.start()
    assert high.wait_claimed(2.0)
    assert high.address == 128
    assert low.address == GW
    assert low.counters.contentions_won == 1
    assert high.counters.contentions_lost == 1
    assert any(j1939.unpack_id(f.arbitration_id).source == GW for f in frames)


def test_two_nodes_with_one_name_part_on_a_virtual_bus(
    channel: str, nodes: Callable[..., GatewayNode]
) -> None:
    a = nodes(can.Bus(interface="virtual", channel=channel), identity=8)
    b = nodes(can.Bus(interface="virtual", channel=channel), identity=8)
    a.start()
    assert a.wait_claimed(2.0)
    b.start()  # claims a's address with a's NAME: a moves (b, already claiming, stays)
    assert b.wait_claimed(2.0)
    time.sleep(0.4)
    assert a.claimed
    assert b.claimed
    assert a.address != b.address
    assert a.counters.twin_contentions + b.counters.twin_contentions >= 1


TWINS_ON_UDP = textwrap.dedent(
    """
    import time
    from fieldgrid.protocol.bus import open_bus
    from fieldgrid.protocol.node import GatewayNode
    for stagger in (0.0, 0.6):
        a = GatewayNode(open_bus({"interface": "udp_multicast"}), identity=9, preferred_address=160)
        b = GatewayNode(open_bus({"interface": "udp_multicast"}), identity=9, preferred_address=160)
        a.start(); time.sleep(stagger); b.start()
        time.sleep(1.5)
        print(a.claimed, b.claimed, a.address != b.address,
              a.counters.twin_contentions + b.counters.twin_contentions,
              a.bus.echoes_dropped > 0)
        a.close(); b.close()
    """
)


@pytest.mark.skipif(shutil.which("unshare") is None, reason="needs util-linux unshare")
def test_twins_part_on_udp_multicast_where_every_bus_hears_itself() -> None:
    """Own echoes are dropped by the echo filter, a twin's identical claim is not."""
    script = (
        "ip link set lo up && ip link set lo multicast on && "
        'ip route add 224.0.0.0/4 dev lo && exec "$@"'
    )
    src = str(Path(fieldgrid.__file__).resolve().parents[1])
    result = subprocess.run(
        ["unshare", "-rn", "sh", "-c", script, "sh", sys.executable, "-c", TWINS_ON_UDP],
        capture_output=True, text=True, timeout=60, check=False,
        env={"PYTHONPATH": src, "PATH": "/usr/sbin:/usr/bin:/sbin:/bin"},
    )
    assert result.returncode == 0, result.stderr
    lines = result.stdout.split("\n")
    for line in lines[:2]:
        claimed_a, claimed_b, apart, twins, echoes = line.split()
        assert (claimed_a, claimed_b, apart, echoes) == ("True", "True", "True", "True"), line
        assert int(twins) >= 1, line


class FakeEcu:
    """A summary source built on can-j1939: a CA at 0x80 that records the commands it gets
    and sends summaries to the gateway by can-j1939's TP."""

    def __init__(self, channel: str) -> None:
        self.ecu = cj.ElectronicControlUnit(max_cmdt_packets=16)
        self.ecu.connect(interface="virtual", channel=channel)
        name = cj.Name(value=j1939.Name(identity_number=80, manufacturer_code=0x7FE,
                                        function=130, industry_group=2).pack())
        self.ca = cj.ControllerApplication(name, ECU, bypass_address_claim=True)
        self.ecu.add_ca(controller_application=self.ca)
        self.ca.start()
        self.commands: list[tuple[int, Command]] = []
        self.cond = threading.Condition()
        self.ecu.subscribe(self._on_message, device_address=ECU)

    def _on_message(self, _prio: int, pgn: int, sa: int, _ts: float, data: bytes) -> None:
        if pgn == j1939.PGN_PROPRIETARY_A and len(data) == 8:
            with self.cond:
                self.commands.append((sa, decode_command(bytes(data))))
                self.cond.notify_all()

    def wait_commands(self, n: int, timeout: float = 5.0) -> list[tuple[int, Command]]:
        with self.cond:
            self.cond.wait_for(lambda: len(self.commands) >= n, timeout)
            return list(self.commands)

    def send(self, to: int, data: bytes) -> None:
        deadline = time.monotonic() + 5.0
        while not self.ca.send_pgn(0, 0xEF, to, 6, list(data)):  # one session per pair
            assert time.monotonic() < deadline
            time.sleep(0.005)

    def announce(self) -> None:
        self.ca.send_pgn(0, 0xFF, 0x14, 6, [0xFF] * 8)  # an FG_CycleHealth frame

    def close(self) -> None:
        self.ecu.disconnect()
        self.ecu.stop()


@pytest.fixture
def fake_ecu(channel: str) -> Iterator[FakeEcu]:
    ecu = FakeEcu(channel)
    yield ecu
    ecu.close()


def test_node_subscribes_and_mirrors_what_a_can_j1939_ecu_sends(
    channel: str, nodes: Callable[..., GatewayNode], fake_ecu: FakeEcu
) -> None:
    mirror = TileMirror()
    node = nodes(can.Bus(interface="virtual", channel=channel), identity=3, mirror=mirror)
    got: list[object] = []
    node.add_listener(got.append)
    node.start()
    assert node.wait_claimed(2.0)
    node.subscribe(max_transfer=1785, layers=0x0001)
    fake_ecu.announce()
    assert node.wait_ecu(2.0) == ECU
    commands = fake_ecu.wait_commands(1)
    assert commands[0] == (GW, Command(1, 1, 1785, 0x0001))
    full = pack_states([1] * 64)
    over = pack_states([2] * 64)
    fake_ecu.send(GW, encode_layout(make_layout(0)))
    blocks = [Block(0, bx, 0, full) for bx in range(80)] + [Block(0, 0, 1, over)]  # 1717 B
    fake_ecu.send(GW, encode_tiles(TileMessage(1, True, True, (0, 0, 50), blocks)))
    assert node.wait_for(lambda c: mirror.refreshes_completed == 1, 5.0)
    with node.lock:
        assert mirror.coverage_area_m2() == (81 * 64.0, 64.0)
        assert len(mirror.blocks(0)) == 81
    # a lost sequence number: the node asks for a refresh
    fake_ecu.send(GW, encode_tiles(TileMessage(5, False, False, (0, 0, 50), [])))
    commands = fake_ecu.wait_commands(2)
    assert commands[1] == (GW, Command(2))
    assert node.counters.sequence_gaps == 1
    messages = [d for d in got if isinstance(d, ReassembledMessage)]
    assert len(messages) == 3
    assert messages[0].data == encode_layout(make_layout(0))
    assert node.queue.qsize() == len(got)
    assert node.transport_counters.completed_tp == 3


# ---------------------------------------------------------------------- against can-j1939
def _cj_claimer(channel: str, name: j1939.Name, address: int
                ) -> tuple[cj.ElectronicControlUnit, cj.ControllerApplication]:
    ecu = cj.ElectronicControlUnit()
    ecu.connect(interface="virtual", channel=channel)
    ca = cj.ControllerApplication(cj.Name(value=name.pack()), address)
    ecu.add_ca(controller_application=ca)
    ca.start()
    return ecu, ca


def test_can_j1939_with_a_lower_name_pushes_us_away(
    channel: str, nodes: Callable[..., GatewayNode]
) -> None:
    node = nodes(can.Bus(interface="virtual", channel=channel), identity=5).start()
    assert node.wait_claimed(2.0)
    assert node.address == GW
    lower = j1939.Name(identity_number=1, manufacturer_code=0x7FE, function=28,
                       industry_group=2, arbitrary_address_capable=0)  # AAC 0: lower
    ecu, ca = _cj_claimer(channel, lower, GW)
    try:
        assert node.wait_for(lambda c: c.address == 128 and c.claimed, 3.0)
        time.sleep(0.3)
        assert ca.state == cj.ControllerApplication.State.NORMAL
        assert ca.device_address == GW
        assert node.address == 128
        assert node.core.names.get(GW) == lower
    finally:
        ecu.disconnect()
        ecu.stop()


def test_can_j1939_with_a_higher_name_yields(
    channel: str, nodes: Callable[..., GatewayNode]
) -> None:
    node = nodes(can.Bus(interface="virtual", channel=channel), identity=5).start()
    assert node.wait_claimed(2.0)
    higher = j1939.Name(identity_number=1, manufacturer_code=0x7FE, function=200,
                        industry_group=2, arbitrary_address_capable=1)
    ecu, ca = _cj_claimer(channel, higher, GW)
    try:
        deadline = time.monotonic() + 3.0
        while ca.device_address != GW + 1 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert ca.device_address == GW + 1  # can-j1939 tries the next address
        assert node.address == GW
        assert node.claimed
        assert node.counters.contentions_won == 1
        assert node.core.names.get(GW + 1) == higher
    finally:
        ecu.disconnect()
        ecu.stop()


def test_default_address_is_arbitrary_and_not_a_reserved_isobus_one() -> None:
    from fieldgrid.protocol.node import DEFAULT_ADDRESS

    assert 128 <= DEFAULT_ADDRESS <= 247
    assert DEFAULT_ADDRESS not in (0x26, 0x27, 0xF7)  # virtual terminals, task controller
