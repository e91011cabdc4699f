"""TransportReceiver: TP (BAM, RTS/CTS) against can-j1939, ETP against a firmware-like sender,
every error path with a fake clock, and passive reassembly of other nodes' transfers."""

from __future__ import annotations

import threading
import time
import uuid
from collections.abc import Callable, Iterator

import can
import j1939 as cj  # can-j1939, an independent stack
import pytest

from fieldgrid.protocol import j1939
from fieldgrid.protocol.transport import (
    ABORT_ALREADY_IN_SESSION,
    ABORT_BAD_SEQUENCE,
    ABORT_DUPLICATE_SEQUENCE,
    ABORT_ETP_BAD_DPO_OFFSET,
    ABORT_ETP_DPO_PACKETS_OVER_CTS,
    ABORT_ETP_DPO_PGN_MISMATCH,
    ABORT_ETP_UNEXPECTED_DPO,
    ABORT_OTHER,
    ABORT_RESOURCES,
    ABORT_TIMEOUT,
    ABORT_TP_TOO_LARGE,
    ABORT_UNEXPECTED_DT,
    T1_S,
    T2_S,
    ReassembledMessage,
    TransportReceiver,
    packets_for,
)

OUR = 0x26
PEER = 0x80
OTHER = 0x90
PGN = j1939.PGN_PROPRIETARY_A


def payload(n: int, seed: int = 0) -> bytes:
    return bytes((i * 7 + seed * 13 + (i >> 8)) & 0xFF for i in range(n))


def _pgn3(pgn: int) -> bytes:
    return pgn.to_bytes(3, "little")


def cm(src: int, dst: int, body: bytes, *, etp: bool = False) -> can.Message:
    pgn = j1939.PGN_ETP_CM if etp else j1939.PGN_TP_CM
    return can.Message(
        arbitration_id=j1939.pack_id(7, pgn, src, dst), is_extended_id=True, data=body
    )


def dt(src: int, dst: int, seq: int, chunk: bytes, *, etp: bool = False) -> can.Message:
    pgn = j1939.PGN_ETP_DT if etp else j1939.PGN_TP_DT
    body = bytes((seq,)) + chunk + b"\xff" * (7 - len(chunk))
    return can.Message(
        arbitration_id=j1939.pack_id(7, pgn, src, dst), is_extended_id=True, data=body
    )


def tp_rts(size: int, *, src: int = PEER, dst: int = OUR, pgn: int = PGN,
           packets: int | None = None, max_per_cts: int = 0xFF) -> can.Message:
    n = packets_for(size) if packets is None else packets
    body = bytes((0x10, size & 0xFF, size >> 8 & 0xFF, n, max_per_cts)) + _pgn3(pgn)
    return cm(src, dst, body)


def etp_rts(size: int, *, src: int = PEER, dst: int = OUR, pgn: int = PGN) -> can.Message:
    return cm(src, dst, bytes((0x14,)) + size.to_bytes(4, "little") + _pgn3(pgn), etp=True)


def dpo(count: int, offset: int, *, src: int = PEER, dst: int = OUR, pgn: int = PGN) -> can.Message:
    return cm(src, dst, bytes((0x16, count)) + offset.to_bytes(3, "little") + _pgn3(pgn), etp=True)


def bam(size: int, *, src: int = PEER, pgn: int = j1939.PGN_DM1) -> can.Message:
    body = bytes((0x20, size & 0xFF, size >> 8, packets_for(size), 0xFF)) + _pgn3(pgn)
    return cm(src, j1939.GLOBAL_ADDRESS, body)


def abort_frame(reason: int, *, src: int = PEER, dst: int = OUR, etp: bool = False,
                pgn: int = PGN) -> can.Message:
    return cm(src, dst, bytes((0xFF, reason, 0xFF, 0xFF, 0xFF)) + _pgn3(pgn), etp=etp)


def chunk(data: bytes, packet: int) -> bytes:
    return data[(packet - 1) * 7 : packet * 7]


def expect_abort(frames: list[can.Message], reason: int, *, etp: bool = False,
                 peer: int = PEER, src: int = OUR, pgn: int = PGN) -> None:
    assert len(frames) == 1
    cm_pgn = j1939.PGN_ETP_CM if etp else j1939.PGN_TP_CM
    assert frames[0].arbitration_id == j1939.pack_id(7, cm_pgn, src, peer)
    assert bytes(frames[0].data) == bytes((0xFF, reason, 0xFF, 0xFF, 0xFF)) + _pgn3(pgn)


class FirmwareLikeSender:
    """A transmitter built by hand after firmware/j1939/transport.cc: RTS (TP or ETP), then for
    every CTS (ETP: a DPO and) the DTs of the window, done at EoMA. Sequence numbers of ETP DTs
    are relative to the DPO offset."""

    def __init__(self, data: bytes, *, etp: bool, src: int = PEER, dst: int = OUR,
                 pgn: int = PGN) -> None:
        self.data, self.etp, self.src, self.dst, self.pgn = data, etp, src, dst, pgn
        self.total = packets_for(len(data))
        self.done = False
        self.aborted: int | None = None
        self.ctses: list[tuple[int, int]] = []  # (count, next) as received

    def start(self) -> list[can.Message]:
        if self.etp:
            return [etp_rts(len(self.data), src=self.src, dst=self.dst, pgn=self.pgn)]
        return [tp_rts(len(self.data), src=self.src, dst=self.dst, pgn=self.pgn)]

    def on_frame(self, msg: can.Message) -> list[can.Message]:
        ident = j1939.unpack_id(msg.arbitration_id)
        if ident.destination != self.src or ident.pgn not in (j1939.PGN_TP_CM, j1939.PGN_ETP_CM):
            return []
        assert ident.priority == 7  # CM frames at priority 7, like the firmware
        d = bytes(msg.data)
        assert int.from_bytes(d[5:8], "little") == self.pgn
        if d[0] in (0x11, 0x15):
            count = d[1]
            nxt = int.from_bytes(d[2:5], "little") if self.etp else d[2]
            self.ctses.append((count, nxt))
            out = []
            if self.etp:
                out.append(dpo(count, nxt - 1, src=self.src, dst=self.dst, pgn=self.pgn))
            for p in range(nxt, nxt + count):
                seq = p - (nxt - 1) if self.etp else p
                out.append(dt(self.src, self.dst, seq, chunk(self.data, p), etp=self.etp))
            return out
        if d[0] in (0x13, 0x17):
            if self.etp:
                assert d[:5] == bytes((0x17,)) + len(self.data).to_bytes(4, "little")
            else:
                assert d[:5] == bytes((0x13, len(self.data) & 0xFF, len(self.data) >> 8,
                                       self.total, 0xFF))
            self.done = True
            return []
        if d[0] == 0xFF:
            self.aborted = d[1]
        return []


def run_transfer(rx: TransportReceiver, sender: FirmwareLikeSender, now: float = 100.0,
                 step: float = 0.001) -> float:
    """Exchange frames until nothing is left; returns the clock at the end."""
    pending = sender.start()
    while pending:
        msg = pending.pop(0)
        now += step
        for reply in rx.feed(msg, now):
            pending.extend(sender.on_frame(reply))
        assert rx.poll(now) == []
    return now


# ---------------------------------------------------------------------- ETP, firmware-like sender
@pytest.mark.parametrize("size", [9, 1785, 1786, 5000, 16383, 16384])
def test_etp_transfer_reassembled_byte_exact(size: int) -> None:
    rx = TransportReceiver(OUR)
    data = payload(size, seed=size)
    sender = FirmwareLikeSender(data, etp=True)
    run_transfer(rx, sender)
    assert sender.done
    assert sender.aborted is None
    msgs = rx.messages()
    assert len(msgs) == 1
    m = msgs[0]
    assert (m.pgn, m.source, m.destination) == (PGN, PEER, OUR)
    assert m.data == data
    total = packets_for(size)
    # CTS windows of 16 packets, each asking for the next one (24-bit packet number)
    expected = [(min(16, total - n + 1), n) for n in range(1, total + 1, 16)]
    assert sender.ctses == expected
    assert rx.counters.completed_etp == 1
    assert rx.counters.aborts_sent == {}
    assert rx.messages() == []  # drained
    assert rx.active_sessions == 0


def test_etp_window_parameter_and_packet_numbers_beyond_255() -> None:
    rx = TransportReceiver(OUR, window=255)
    data = payload(16384)
    sender = FirmwareLikeSender(data, etp=True)
    run_transfer(rx, sender)
    assert [c for c, _n in sender.ctses] == [255] * 9 + [2341 - 9 * 255]
    assert [n for _c, n in sender.ctses][1:3] == [256, 511]
    assert rx.messages()[0].data == data


def test_tp_transfer_hand_built_with_rts_packet_limit() -> None:
    rx = TransportReceiver(OUR)
    data = payload(100)
    sender = FirmwareLikeSender(data, etp=False)
    pending = [tp_rts(100, max_per_cts=4)]
    now = 5.0
    while pending:
        now += 0.001
        for reply in rx.feed(pending.pop(0), now):
            pending.extend(sender.on_frame(reply))
    assert sender.ctses == [(4, 1), (4, 5), (4, 9), (3, 13)]
    assert sender.done
    assert rx.messages()[0].data == data
    assert rx.counters.completed_tp == 1


def test_tp_rts_packet_limit_zero_means_none() -> None:
    rx = TransportReceiver(OUR, window=8)
    out = rx.feed(tp_rts(100, max_per_cts=0), 0.0)
    assert bytes(out[0].data) == bytes((0x11, 8, 1, 0xFF, 0xFF)) + _pgn3(PGN)
    assert out[0].arbitration_id == j1939.pack_id(7, j1939.PGN_TP_CM, OUR, PEER)


# ---------------------------------------------------------------------- error paths (fake clock)
def test_t2_timeout_after_cts_aborts_with_3() -> None:
    rx = TransportReceiver(OUR)
    assert len(rx.feed(etp_rts(2000), 10.0)) == 1  # CTS
    assert rx.poll(10.0 + T2_S) == []  # exactly T2: not yet
    expect_abort(rx.poll(10.0 + T2_S + 1e-6), ABORT_TIMEOUT, etp=True)
    assert rx.counters.timeouts_t2 == 1
    assert rx.counters.timeouts_t1 == 0
    assert rx.counters.aborts_sent == {ABORT_TIMEOUT: 1}
    assert rx.active_sessions == 0
    assert rx.poll(20.0) == []  # aborted once


def test_t2_timeout_after_dpo_is_t1() -> None:
    rx = TransportReceiver(OUR)
    rx.feed(etp_rts(2000), 0.0)
    assert rx.feed(dpo(16, 0), 0.5) == []
    assert rx.poll(0.5 + T1_S) == []
    expect_abort(rx.poll(0.5 + T1_S + 1e-6), ABORT_TIMEOUT, etp=True)
    assert rx.counters.timeouts_t1 == 1
    assert rx.counters.timeouts_t2 == 0


def test_t1_timeout_between_packets() -> None:
    rx = TransportReceiver(OUR)
    data = payload(100)
    rx.feed(tp_rts(100), 0.0)
    assert rx.feed(dt(PEER, OUR, 1, chunk(data, 1)), 0.1) == []
    assert rx.poll(0.1 + T1_S) == []
    expect_abort(rx.poll(0.1 + T1_S + 1e-6), ABORT_TIMEOUT)
    assert rx.counters.timeouts_t1 == 1
    # a late DT finds no session
    assert rx.feed(dt(PEER, OUR, 2, chunk(data, 2)), 2.0) == []
    assert rx.counters.orphan_dt == 1


def test_out_of_order_packet_aborts_with_7() -> None:
    rx = TransportReceiver(OUR)
    data = payload(100)
    rx.feed(tp_rts(100), 0.0)
    rx.feed(dt(PEER, OUR, 1, chunk(data, 1)), 0.01)
    expect_abort(rx.feed(dt(PEER, OUR, 3, chunk(data, 3)), 0.02), ABORT_BAD_SEQUENCE)
    assert rx.counters.bad_sequence == 1
    assert rx.messages() == []


def test_duplicate_packet_aborts_with_8() -> None:
    rx = TransportReceiver(OUR)
    data = payload(3000)
    rx.feed(etp_rts(3000), 0.0)
    rx.feed(dpo(16, 0), 0.01)
    rx.feed(dt(PEER, OUR, 1, chunk(data, 1), etp=True), 0.02)
    rx.feed(dt(PEER, OUR, 2, chunk(data, 2), etp=True), 0.03)
    out = rx.feed(dt(PEER, OUR, 2, chunk(data, 2), etp=True), 0.04)
    expect_abort(out, ABORT_DUPLICATE_SEQUENCE, etp=True)
    assert rx.counters.duplicate_sequence == 1


def test_too_large_and_malformed_rts() -> None:
    rx = TransportReceiver(OUR)
    expect_abort(rx.feed(tp_rts(1786, packets=0), 0.0), ABORT_TP_TOO_LARGE)
    expect_abort(rx.feed(etp_rts(16385), 0.0), ABORT_RESOURCES, etp=True)
    expect_abort(rx.feed(tp_rts(8, packets=2), 0.0), ABORT_OTHER)
    expect_abort(rx.feed(tp_rts(100, packets=14), 0.0), ABORT_OTHER)  # 100 B is 15 packets
    expect_abort(rx.feed(etp_rts(5), 0.0), ABORT_OTHER, etp=True)
    assert rx.counters.refused_too_large == 2
    assert rx.counters.refused_malformed == 3
    assert rx.counters.aborts_sent == {
        ABORT_TP_TOO_LARGE: 1, ABORT_RESOURCES: 1, ABORT_OTHER: 3
    }
    small = TransportReceiver(OUR, max_size=1000)
    expect_abort(small.feed(tp_rts(1001), 0.0), ABORT_RESOURCES)
    expect_abort(small.feed(etp_rts(1001), 0.0), ABORT_RESOURCES, etp=True)
    assert rx.active_sessions == 0
    assert small.active_sessions == 0


def test_second_rts_of_a_peer_is_refused_and_the_first_goes_on() -> None:
    rx = TransportReceiver(OUR)
    data = payload(30)
    cts = rx.feed(tp_rts(30), 0.0)
    assert bytes(cts[0].data)[:3] == bytes((0x11, 5, 1))
    expect_abort(rx.feed(tp_rts(50), 0.01), ABORT_ALREADY_IN_SESSION)
    assert rx.counters.refused_busy == 1
    # an ETP session of the same peer is a different session
    assert bytes(rx.feed(etp_rts(2000), 0.01)[0].data)[0] == 0x15
    out: list[can.Message] = []
    for p in range(1, 6):
        out = rx.feed(dt(PEER, OUR, p, chunk(data, p)), 0.02 + p / 1000)
    assert bytes(out[0].data) == bytes((0x13, 30, 0, 5, 0xFF)) + _pgn3(PGN)
    assert [m.data for m in rx.messages()] == [data]


def test_peer_abort_ends_the_session() -> None:
    rx = TransportReceiver(OUR)
    rx.feed(etp_rts(4000), 0.0)
    assert rx.feed(abort_frame(ABORT_OTHER, pgn=0x1234 & 0xFF00, etp=True), 0.1) == []
    assert rx.active_sessions == 1  # an abort for another PGN does not match
    assert rx.feed(abort_frame(ABORT_RESOURCES, etp=True), 0.2) == []
    assert rx.active_sessions == 0
    assert rx.counters.aborted_by_peer == 1
    assert rx.counters.aborts_received == {ABORT_OTHER: 1, ABORT_RESOURCES: 1}
    assert rx.poll(10.0) == []  # nothing left to time out


def test_etp_dt_before_dpo_aborts_with_6() -> None:
    rx = TransportReceiver(OUR)
    rx.feed(etp_rts(2000), 0.0)
    out = rx.feed(dt(PEER, OUR, 1, b"\x00" * 7, etp=True), 0.01)
    expect_abort(out, ABORT_UNEXPECTED_DT, etp=True)
    assert rx.counters.unexpected_dt == 1


@pytest.mark.parametrize(
    ("frame", "reason"),
    [
        (dpo(16, 1), ABORT_ETP_BAD_DPO_OFFSET),
        (dpo(17, 0), ABORT_ETP_DPO_PACKETS_OVER_CTS),
        (dpo(0, 0), ABORT_ETP_DPO_PACKETS_OVER_CTS),
        (dpo(16, 0, pgn=0xEE00), ABORT_ETP_DPO_PGN_MISMATCH),
    ],
)
def test_bad_dpo_aborts(frame: can.Message, reason: int) -> None:
    rx = TransportReceiver(OUR)
    rx.feed(etp_rts(2000), 0.0)
    expect_abort(rx.feed(frame, 0.01), reason, etp=True)
    assert rx.counters.bad_dpo == 1
    assert rx.active_sessions == 0


def test_second_dpo_in_a_window_aborts_with_9() -> None:
    rx = TransportReceiver(OUR)
    rx.feed(etp_rts(2000), 0.0)
    assert rx.feed(dpo(16, 0), 0.01) == []
    expect_abort(rx.feed(dpo(16, 0), 0.02), ABORT_ETP_UNEXPECTED_DPO, etp=True)


def test_bam_reassembled_duplicate_discarded_gap_dropped_timeout_silent() -> None:
    rx = TransportReceiver(OUR)
    data = payload(20)
    assert rx.feed(bam(20), 0.0) == []
    assert rx.feed(dt(PEER, 0xFF, 1, chunk(data, 1)), 0.05) == []
    assert rx.feed(dt(PEER, 0xFF, 1, chunk(data, 1)), 0.06) == []  # repeat: discarded
    rx.feed(dt(PEER, 0xFF, 2, chunk(data, 2)), 0.1)
    rx.feed(dt(PEER, 0xFF, 3, chunk(data, 3)), 0.15)
    msgs = rx.messages()
    assert msgs == [ReassembledMessage(j1939.PGN_DM1, PEER, 0xFF, data, 0.15)]
    assert rx.counters.bam_duplicate == 1
    assert rx.counters.completed_bam == 1
    # a gap drops the broadcast (never aborted on the bus)
    rx.feed(bam(20, src=OTHER), 1.0)
    assert rx.feed(dt(OTHER, 0xFF, 2, chunk(data, 2)), 1.05) == []
    assert rx.counters.bam_bad_sequence == 1
    assert rx.active_sessions == 0
    # a stale one is dropped silently after T1
    rx.feed(bam(20), 2.0)
    rx.feed(dt(PEER, 0xFF, 1, chunk(data, 1)), 2.05)
    assert rx.poll(2.05 + T1_S) == []
    assert rx.active_sessions == 1
    assert rx.poll(2.05 + T1_S + 1e-6) == []
    assert rx.active_sessions == 0
    assert rx.counters.timeouts_bam == 1
    assert rx.counters.aborts_sent == {}


def test_bam_restart_and_refusals() -> None:
    rx = TransportReceiver(OUR)
    data = payload(9)
    rx.feed(bam(30), 0.0)
    rx.feed(bam(9), 0.1)  # the same source restarts
    assert rx.counters.bam_restarted == 1
    rx.feed(dt(PEER, 0xFF, 1, chunk(data, 1)), 0.15)
    rx.feed(dt(PEER, 0xFF, 2, chunk(data, 2)), 0.2)
    assert [m.data for m in rx.messages()] == [data]
    rx.feed(cm(PEER, 0xFF, bytes((0x20, 0xFA, 0x06, 255, 0xFF)) + _pgn3(0xFECA)), 0.3)  # 1786 B
    rx.feed(cm(PEER, 0xFF, bytes((0x20, 20, 0, 2, 0xFF)) + _pgn3(0xFECA)), 0.3)  # 20 B = 3 pk
    assert rx.counters.refused_too_large == 1
    assert rx.counters.refused_malformed == 1
    rx.feed(cm(PEER, 0xFF, bytes((0x10, 20, 0, 3, 0xFF)) + _pgn3(PGN)), 0.3)  # RTS to global
    rx.feed(cm(PEER, 0xFF, bytes((0x14, 20, 0, 0, 0)) + _pgn3(PGN), etp=True), 0.3)
    assert rx.counters.malformed == 2
    assert rx.active_sessions == 0


def test_non_transport_short_echo_and_foreign_frames() -> None:
    rx = TransportReceiver(OUR)
    single = can.Message(arbitration_id=j1939.pack_id(6, 0xFF10, PEER), is_extended_id=True,
                         data=b"\x01" * 8)
    assert rx.feed(single, 0.0) == []
    assert rx.feed(can.Message(arbitration_id=0x123, is_extended_id=False, data=b"\x10"), 0.0) == []
    assert rx.counters.frames == 0
    short = can.Message(arbitration_id=j1939.pack_id(7, j1939.PGN_TP_CM, PEER, OUR),
                        is_extended_id=True, data=b"\x10\x09\x00")
    assert rx.feed(short, 0.0) == []
    assert rx.counters.malformed == 1
    assert rx.feed(tp_rts(100, src=OUR, dst=PEER), 0.0) == []  # our own echo
    assert rx.feed(tp_rts(100, src=PEER, dst=OTHER), 0.0) == []  # not ours, not observing
    assert rx.active_sessions == 0
    assert rx.counters.frames == 3


def test_cts_or_eoma_to_us_is_ignored() -> None:
    rx = TransportReceiver(OUR)
    assert rx.feed(cm(PEER, OUR, bytes((0x11, 1, 1, 0xFF, 0xFF)) + _pgn3(PGN)), 0.0) == []
    assert rx.feed(cm(PEER, OUR, bytes((0x13, 9, 0, 2, 0xFF)) + _pgn3(PGN)), 0.0) == []
    assert rx.feed(cm(PEER, OUR, bytes((0x42,)) + b"\xff" * 7), 0.0) == []
    assert rx.counters.unexpected_cm == 2
    assert rx.counters.malformed == 1


def test_address_change_drops_our_sessions_and_follows_the_new_address() -> None:
    rx = TransportReceiver(OUR)
    rx.feed(tp_rts(100), 0.0)
    rx.feed(bam(20), 0.0)
    rx.address = 0x81
    assert rx.active_sessions == 1  # the BAM stays
    assert rx.poll(5.0) == []  # no abort from the new address for the old session
    data = payload(9)
    out = rx.feed(tp_rts(9, dst=0x81), 6.0)
    assert out[0].arbitration_id == j1939.pack_id(7, j1939.PGN_TP_CM, 0x81, PEER)
    rx.feed(dt(PEER, 0x81, 1, chunk(data, 1)), 6.01)
    rx.feed(dt(PEER, 0x81, 2, chunk(data, 2)), 6.02)
    assert rx.messages()[0].destination == 0x81
    with pytest.raises(ValueError, match="address"):
        rx.address = 0xFE


def test_constructor_checks() -> None:
    with pytest.raises(ValueError, match="window"):
        TransportReceiver(OUR, window=0)
    with pytest.raises(ValueError, match="max_size"):
        TransportReceiver(OUR, max_size=8)


# ---------------------------------------------------------------------- passive receiver
def test_passive_reassembles_an_etp_transfer_between_others_and_answers_nothing() -> None:
    active = TransportReceiver(OTHER)
    sniffer = TransportReceiver(None)
    data = payload(6000, seed=3)
    sender = FirmwareLikeSender(data, etp=True, dst=OTHER)
    pending = sender.start()
    now = 0.0
    while pending:
        msg = pending.pop(0)
        now += 0.001
        assert sniffer.feed(msg, now) == []
        replies = active.feed(msg, now)
        for r in replies:
            assert sniffer.feed(r, now) == []
            pending.extend(sender.on_frame(r))
    assert sender.done
    assert [m.data for m in sniffer.messages()] == [data]
    assert [m.data for m in active.messages()] == [data]
    assert sniffer.counters.completed_etp == 1
    assert sniffer.counters.aborts_sent == {}


def test_passive_follows_a_retransmission_request() -> None:
    sniffer = TransportReceiver(None)
    data = payload(30)
    feed = sniffer.feed
    feed(tp_rts(30, dst=OTHER), 0.0)
    feed(cm(OTHER, PEER, bytes((0x11, 3, 1, 0xFF, 0xFF)) + _pgn3(PGN)), 0.01)
    for p in (1, 2, 3):
        feed(dt(PEER, OTHER, p, chunk(data, p)), 0.02)
    feed(cm(OTHER, PEER, bytes((0x11, 2, 2, 0xFF, 0xFF)) + _pgn3(PGN)), 0.03)  # again from 2
    for p in (2, 3):
        feed(dt(PEER, OTHER, p, chunk(data, p)), 0.04)
    feed(cm(OTHER, PEER, bytes((0x11, 2, 4, 0xFF, 0xFF)) + _pgn3(PGN)), 0.05)
    for p in (4, 5):
        feed(dt(PEER, OTHER, p, chunk(data, p)), 0.06)
    assert [m.data for m in sniffer.messages()] == [data]


def test_passive_drops_on_a_lost_packet_an_abort_or_a_timeout() -> None:
    sniffer = TransportReceiver(None)
    data = payload(30)
    sniffer.feed(tp_rts(30, dst=OTHER), 0.0)
    sniffer.feed(cm(OTHER, PEER, bytes((0x11, 5, 1, 0xFF, 0xFF)) + _pgn3(PGN)), 0.01)
    sniffer.feed(dt(PEER, OTHER, 1, chunk(data, 1)), 0.02)
    sniffer.feed(dt(PEER, OTHER, 1, chunk(data, 1)), 0.02)  # a repeat: discarded
    sniffer.feed(dt(PEER, OTHER, 3, chunk(data, 3)), 0.03)  # we lost packet 2
    assert sniffer.active_sessions == 0
    assert sniffer.counters.bad_sequence == 1
    assert sniffer.counters.duplicate_sequence == 1
    # the receiver's abort ends an observed session
    sniffer.feed(etp_rts(3000, dst=OTHER), 1.0)
    sniffer.feed(abort_frame(ABORT_RESOURCES, src=OTHER, dst=PEER, etp=True), 1.01)
    assert sniffer.active_sessions == 0
    assert sniffer.counters.aborted_by_peer == 1
    # no CTS within T3 of the RTS: dropped, nothing sent
    sniffer.feed(tp_rts(30, dst=OTHER), 2.0)
    assert sniffer.poll(2.0 + 1.25 + 1e-6) == []
    assert sniffer.active_sessions == 0
    assert sniffer.counters.timeouts_t2 == 1
    # an EoMA for packets we missed
    sniffer.feed(tp_rts(9, dst=OTHER), 3.0)
    sniffer.feed(cm(OTHER, PEER, bytes((0x11, 2, 1, 0xFF, 0xFF)) + _pgn3(PGN)), 3.01)
    sniffer.feed(cm(OTHER, PEER, bytes((0x13, 9, 0, 2, 0xFF)) + _pgn3(PGN)), 3.02)
    assert sniffer.counters.observed_incomplete == 1
    assert sniffer.messages() == []


def test_observe_others_with_an_address() -> None:
    rx = TransportReceiver(OUR, observe_others=True)
    data = payload(9)
    rx.feed(tp_rts(9, dst=OTHER), 0.0)
    rx.feed(cm(OTHER, PEER, bytes((0x11, 2, 1, 0xFF, 0xFF)) + _pgn3(PGN)), 0.01)
    assert rx.feed(dt(PEER, OTHER, 1, chunk(data, 1)), 0.02) == []
    assert rx.feed(dt(PEER, OTHER, 2, chunk(data, 2)), 0.03) == []
    assert rx.messages() == [ReassembledMessage(PGN, PEER, OTHER, data, 0.03)]


# ---------------------------------------------------------------------- against can-j1939
@pytest.fixture
def channel() -> str:
    return f"fg-tp-{uuid.uuid4().hex}"


def _cj_ecu(channel: str, address: int, *, max_cmdt_packets: int = 1
            ) -> tuple[cj.ElectronicControlUnit, cj.ControllerApplication]:
    ecu = cj.ElectronicControlUnit(max_cmdt_packets=max_cmdt_packets)
    ecu.connect(interface="virtual", channel=channel)
    name = cj.Name(arbitrary_address_capable=0, industry_group=2, function=130,
                   identity_number=address, manufacturer_code=0x7FE)
    ca = cj.ControllerApplication(name, address, bypass_address_claim=True)
    ecu.add_ca(controller_application=ca)
    ca.start()
    return ecu, ca


class ReceiverThread:
    """Runs a TransportReceiver on a virtual bus in a thread (real clock)."""

    def __init__(self, bus: can.BusABC, rx: TransportReceiver) -> None:
        self.bus, self.rx = bus, rx
        self.messages: list[ReassembledMessage] = []
        self.sent: list[can.Message] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self.bus.recv(0.005)
            now = time.monotonic()
            out = self.rx.feed(msg, now) if msg is not None else []
            out += self.rx.poll(now)
            for frame in out:
                self.sent.append(frame)
                self.bus.send(frame)
            self.messages.extend(self.rx.messages())

    def wait(self, count: int, timeout: float) -> list[ReassembledMessage]:
        deadline = time.monotonic() + timeout
        while len(self.messages) < count and time.monotonic() < deadline:
            time.sleep(0.01)
        return self.messages

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()


@pytest.fixture
def cj_ecus() -> Iterator[Callable[..., tuple[cj.ElectronicControlUnit, cj.ControllerApplication]]]:
    made: list[cj.ElectronicControlUnit] = []

    def make(channel: str, address: int, **kw: int
             ) -> tuple[cj.ElectronicControlUnit, cj.ControllerApplication]:
        ecu, ca = _cj_ecu(channel, address, **kw)
        made.append(ecu)
        return ecu, ca

    yield make
    for ecu in made:
        ecu.disconnect()
        ecu.stop()


@pytest.mark.parametrize("max_cmdt_packets", [1, 16])
def test_can_j1939_rts_cts_and_bam_to_our_address(
    channel: str,
    cj_ecus: Callable[..., tuple[cj.ElectronicControlUnit, cj.ControllerApplication]],
    max_cmdt_packets: int,
) -> None:
    _ecu, ca = cj_ecus(channel, PEER, max_cmdt_packets=max_cmdt_packets)
    bus = can.Bus(interface="virtual", channel=channel)
    runner = ReceiverThread(bus, TransportReceiver(OUR))
    try:
        sent: list[tuple[int, int, bytes]] = []
        for size in (9, 100, 1785):
            data = payload(size, seed=size)
            assert ca.send_pgn(0, 0xEF, OUR, 6, list(data))
            sent.append((PGN, OUR, data))
            runner.wait(len(sent), 10.0)  # one RTS/CTS session per pair at a time
        for size in (9, 100):
            data = payload(size, seed=size + 1)
            assert ca.send_pgn(0, 0xFE, 0xCA, 6, list(data))  # PDU2: BAM
            sent.append((j1939.PGN_DM1, 0xFF, data))
            runner.wait(len(sent), 10.0)
        got = runner.wait(len(sent), 10.0)
    finally:
        runner.stop()
        bus.shutdown()
    assert [(m.pgn, m.destination, m.data) for m in got] == sent
    assert all(m.source == PEER for m in got)
    assert runner.rx.counters.aborts_sent == {}
    assert runner.rx.counters.completed_tp == 3
    assert runner.rx.counters.completed_bam == 2
    # our CTS honour the RTS's packet limit (can-j1939 announces its max_cmdt_packets)
    ctses = [bytes(f.data) for f in runner.sent if f.data[0] == 0x11]
    assert max(c[1] for c in ctses) == min(max_cmdt_packets, 16)
    eomas = [bytes(f.data) for f in runner.sent if f.data[0] == 0x13]
    assert eomas[-1][:5] == bytes((0x13, 1785 & 0xFF, 1785 >> 8, 255, 0xFF))


def test_passive_reassembles_a_can_j1939_transfer_between_two_can_j1939_nodes(
    channel: str,
    cj_ecus: Callable[..., tuple[cj.ElectronicControlUnit, cj.ControllerApplication]],
) -> None:
    _a_ecu, a = cj_ecus(channel, PEER, max_cmdt_packets=4)
    b_ecu, _b = cj_ecus(channel, OTHER, max_cmdt_packets=4)
    received: list[tuple[int, int, bytes]] = []
    b_ecu.subscribe(lambda _prio, pgn, sa, _ts, data: received.append((pgn, sa, bytes(data))),
                    device_address=OTHER)
    bus = can.Bus(interface="virtual", channel=channel)
    runner = ReceiverThread(bus, TransportReceiver(None))
    try:
        data = payload(1785, seed=9)
        assert a.send_pgn(0, 0xEF, OTHER, 6, list(data))
        got = runner.wait(1, 10.0)
        deadline = time.monotonic() + 5.0
        while not received and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        runner.stop()
        bus.shutdown()
    assert received == [(PGN, PEER, data)]  # the real receiver got it
    assert len(got) == 1
    assert (got[0].pgn, got[0].source, got[0].destination, got[0].data) == (PGN, PEER, OTHER, data)
    assert runner.sent == []  # a sniffer answers nothing
    assert runner.rx.counters.sequence_errors == 0
