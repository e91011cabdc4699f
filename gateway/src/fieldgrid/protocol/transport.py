"""Receive side of J1939-21 TP (BAM, RTS/CTS) and ISO 11783-3 ETP, with an injected clock.

The peer of the firmware's ``TransportProtocol`` (``firmware/j1939/transport.h``,
``docs/transport.md``): same control bytes, timeouts and abort reasons. A
:class:`TransportReceiver` is pure: every call takes ``now`` in seconds, nothing is sent here,
the frames to send (CTS, EoMA, Abort) are returned.

* ``address`` set: reassembles BAM and the RTS/CTS and ETP transfers *to* that address and
  answers them (CTS windows of ``window`` packets, EoMA, aborts); one session per peer and
  protocol.
* ``address`` None (passive, a bus sniffer): reassembles every session it sees, BAM and
  RTS/CTS / ETP between other nodes, by following the RTS, the receiver's CTS, the sender's
  DPO and the DT sequence; answers nothing. ``observe_others=True`` adds this to a receiver
  that has an address.

Abort reasons sent (as the firmware): 1 the peer already has a session with us, 2 larger
than ``max_size``, 3 timeout (T1 between DTs / after a DPO, T2 after a CTS), 6 DT before its
ETP DPO, 7 a DT ahead of the expected one (lost packet), 8 a DT already received, 9 TP RTS
over 1785 bytes or an ETP DPO not expected now, 10/11/12 ETP DPO with a wrong PGN / more
packets than the CTS allowed / a wrong offset, 250 an RTS whose size and packet count
disagree or under 9 bytes. A broadcast is never aborted: a BAM DT out of order drops the
session, a repeated one is discarded, a BAM without DT for T1 is dropped.

Cost: :meth:`TransportReceiver.feed` is O(1) per frame (dict lookups, a 7-byte copy);
:meth:`TransportReceiver.poll` is linear in the open sessions.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import can

from fieldgrid.errors import InvalidValueError
from fieldgrid.protocol import j1939

TP_MIN_PAYLOAD = 9
"""Shorter payloads fit a single frame."""
TP_MAX_PAYLOAD = 1785
"""255 packets x 7 bytes."""
ETP_DEFAULT_MAX_PAYLOAD = 16384
"""What the firmware sends at most (16 KiB)."""
ETP_MAX_PAYLOAD = 0xFFFFFF * 7
"""ETP's own limit (24-bit packet numbers)."""
CM_PRIORITY = 7
"""Priority of our TP/ETP control frames (as the firmware)."""

# Timeouts, seconds (J1939-21)
TR_S = 0.200
TH_S = 0.500
T1_S = 0.750
T2_S = 1.250
T3_S = 1.250
T4_S = 1.050

# Control bytes
TP_RTS = 0x10
TP_CTS = 0x11
TP_EOMA = 0x13
TP_BAM = 0x20
ETP_RTS = 0x14
ETP_CTS = 0x15
ETP_DPO = 0x16
ETP_EOMA = 0x17
CM_ABORT = 0xFF

# Connection abort reasons (the numbers the firmware uses)
ABORT_ALREADY_IN_SESSION = 1
ABORT_RESOURCES = 2
ABORT_TIMEOUT = 3
ABORT_CTS_WHILE_SENDING = 4
ABORT_RETRANSMIT_LIMIT = 5
ABORT_UNEXPECTED_DT = 6
ABORT_BAD_SEQUENCE = 7
ABORT_DUPLICATE_SEQUENCE = 8
ABORT_TP_TOO_LARGE = 9
ABORT_ETP_UNEXPECTED_DPO = 9
ABORT_ETP_DPO_PGN_MISMATCH = 10
ABORT_ETP_DPO_PACKETS_OVER_CTS = 11
ABORT_ETP_BAD_DPO_OFFSET = 12
ABORT_ETP_CTS_BEYOND_MESSAGE = 15
ABORT_OTHER = 250

_CM_PGNS = (j1939.PGN_TP_CM, j1939.PGN_ETP_CM)
_DT_PGNS = (j1939.PGN_TP_DT, j1939.PGN_ETP_DT)


def packets_for(size: int) -> int:
    """Number of 7-byte packets that carry ``size`` bytes."""
    return (size + 6) // 7


class TransferKind(enum.Enum):
    """The three transport protocols."""

    BAM = "bam"
    TP = "tp"
    ETP = "etp"


@dataclass(frozen=True, slots=True)
class ReassembledMessage:
    """One message carried by TP or ETP. ``destination`` is 0xFF for a BAM.

    ``timestamp`` is the ``now`` of the frame that completed it.
    """

    pgn: int
    source: int
    destination: int
    data: bytes
    timestamp: float


@dataclass(slots=True)
class TransportCounters:
    """Monotonic counters of a :class:`TransportReceiver`.

    ``aborts_sent`` / ``aborts_received`` map an abort reason to its count.
    """

    frames: int = 0
    """TP/ETP frames fed (any direction)."""
    completed_bam: int = 0
    completed_tp: int = 0
    completed_etp: int = 0
    refused_too_large: int = 0
    """RTS / BAM larger than we take (aborted with 9 or 2; a BAM is dropped)."""
    refused_busy: int = 0
    """RTS from a peer that already has a session of that protocol with us (aborted, 1)."""
    refused_malformed: int = 0
    """RTS / BAM with a bad size or packet count (aborted with 250; a BAM is dropped)."""
    timeouts_t1: int = 0
    """RTS/CTS or ETP: no DT for T1 after a DT or DPO (aborted when ours)."""
    timeouts_t2: int = 0
    """No DT / DPO for T2 after a CTS (aborted when ours)."""
    timeouts_bam: int = 0
    """BAM without a DT for T1 (dropped)."""
    bad_sequence: int = 0
    """DT ahead of the expected one (aborted with 7 when ours, dropped when observed)."""
    duplicate_sequence: int = 0
    """DT already received (aborted with 8 when ours, discarded when observed)."""
    bam_bad_sequence: int = 0
    bam_duplicate: int = 0
    bam_restarted: int = 0
    """BAM from a source whose previous BAM was still running."""
    unexpected_dt: int = 0
    """ETP DT before its DPO (aborted with 6 when ours)."""
    bad_dpo: int = 0
    """ETP DPO with a wrong PGN, offset or count, or none expected (aborted when ours)."""
    orphan_dt: int = 0
    """DT or DPO without a session (ignored)."""
    unexpected_cm: int = 0
    """CTS / EoMA to us (we never transmit) or for no observed session (ignored)."""
    aborted_by_peer: int = 0
    """Sessions ended by an abort from one of their two ends."""
    observed_incomplete: int = 0
    """Observed sessions acknowledged (EoMA) with packets we did not see (dropped)."""
    malformed: int = 0
    """TP/ETP frames shorter than 8 bytes, of an unknown control byte or misaddressed."""
    aborts_sent: dict[int, int] = field(default_factory=dict)
    aborts_received: dict[int, int] = field(default_factory=dict)

    @property
    def completed(self) -> int:
        """Messages reassembled, every protocol."""
        return self.completed_bam + self.completed_tp + self.completed_etp

    @property
    def timeouts(self) -> int:
        """Sessions that timed out (T1, T2, BAM)."""
        return self.timeouts_t1 + self.timeouts_t2 + self.timeouts_bam

    @property
    def sequence_errors(self) -> int:
        """DTs out of order or repeated, every protocol."""
        return (
            self.bad_sequence + self.duplicate_sequence + self.bam_bad_sequence + self.bam_duplicate
        )


_SessionKey = tuple[TransferKind, int, int]  # (kind, source = sender, destination = receiver)


@dataclass(slots=True)
class _Session:
    kind: TransferKind
    source: int
    destination: int
    pgn: int
    size: int
    total_packets: int
    data: bytearray
    answering: bool  # we are the receiver and answer; False: BAM or observed
    deadline: float
    max_per_cts: int = 0xFF
    next_packet: int = 1  # absolute, 1-based
    window_end: int = 0  # last packet of the current CTS window (0: none yet)
    dpo_offset: int = 0
    dpo_seen: bool = False
    awaiting_first: bool = True  # CTS sent, no DT/DPO yet: T2 rather than T1


def _u24(data: bytes | bytearray, at: int) -> int:
    return data[at] | (data[at + 1] << 8) | (data[at + 2] << 16)


def _pgn_bytes(pgn: int) -> bytes:
    return bytes((pgn & 0xFF, (pgn >> 8) & 0xFF, (pgn >> 16) & 0xFF))


class TransportReceiver:
    """Reassembles TP/ETP transfers and answers those addressed to it (see the module doc).

    Args:
        address: our source address, or None for a passive receiver that answers nothing.
        window: packets asked for in each CTS (1..255).
        max_size: largest message accepted (TP RTS over 1785 bytes is refused with 9 anyway;
            an RTS over ``max_size`` with 2).
        observe_others: also follow transfers between other nodes (always on when passive).

    Raises:
        ValueError: ``window`` or ``max_size`` out of range, or a bad address.
    """

    def __init__(
        self,
        address: int | None,
        *,
        window: int = 16,
        max_size: int = ETP_DEFAULT_MAX_PAYLOAD,
        observe_others: bool = False,
    ) -> None:
        """Set up an idle receiver."""
        if not 1 <= window <= 255:
            raise InvalidValueError(f"window={window} packets must be 1..255")
        if not TP_MIN_PAYLOAD <= max_size <= ETP_MAX_PAYLOAD:
            raise InvalidValueError(
                f"max_size={max_size} must be {TP_MIN_PAYLOAD}..{ETP_MAX_PAYLOAD}"
            )
        self._sessions: dict[_SessionKey, _Session] = {}
        self._done: list[ReassembledMessage] = []
        self._address: int | None = None
        self.address = address
        self.window = window
        self.max_size = max_size
        self.observe_others = observe_others
        self.counters = TransportCounters()

    # ------------------------------------------------------------------ properties
    @property
    def address(self) -> int | None:
        """Our address (None: passive). Setting it drops the sessions we were answering."""
        return self._address

    @address.setter
    def address(self, value: int | None) -> None:
        if value is not None and not 0 <= value <= j1939.NULL_ADDRESS - 1:
            raise InvalidValueError(f"address={value} must be 0..253 or None")
        if value != self._address:
            # The peers of those sessions address the old address: they time out by themselves.
            for key in [k for k, s in self._sessions.items() if s.answering]:
                del self._sessions[key]
        self._address = value

    @property
    def active_sessions(self) -> int:
        """Sessions being received (BAM, ours and observed)."""
        return len(self._sessions)

    # ------------------------------------------------------------------ public API
    def messages(self) -> list[ReassembledMessage]:
        """Drain and return the messages completed so far, in completion order."""
        done, self._done = self._done, []
        return done

    def feed(self, msg: can.Message, now: float) -> list[can.Message]:
        """Feed one received frame; returns the frames to send (CTS, EoMA, Abort).

        Frames that are not TP/ETP (single frames, 11-bit, remote, error) return ``[]``.
        """
        if not msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
            return []
        ident = j1939.unpack_id(msg.arbitration_id & 0x1FFFFFFF)
        cm = ident.pgn in _CM_PGNS
        if not cm and ident.pgn not in _DT_PGNS:
            return []
        self.counters.frames += 1
        data = bytes(msg.data)
        if len(data) < 8:
            self.counters.malformed += 1
            return []
        if self._address is not None and ident.source == self._address:
            return []  # our own frame (an echoing bus)
        etp = ident.pgn in (j1939.PGN_ETP_CM, j1939.PGN_ETP_DT)
        out: list[can.Message] = []
        dest = ident.destination
        if dest == j1939.GLOBAL_ADDRESS:
            self._on_global(ident, data, cm, etp, now)
        elif self._address is not None and dest == self._address:
            if cm:
                self._on_our_cm(ident, data, etp, now, out)
            else:
                self._on_our_dt(ident, data, etp, now, out)
        elif self._address is None or self.observe_others:
            if cm:
                self._on_observed_cm(ident, data, etp, now)
            else:
                self._on_observed_dt(ident, data, etp, now)
        return out

    def poll(self, now: float) -> list[can.Message]:
        """Expire timeouts (strictly more than the timeout past its start); returns aborts."""
        out: list[can.Message] = []
        for key in [k for k, s in self._sessions.items() if now > s.deadline]:
            s = self._sessions.pop(key)
            if s.kind is TransferKind.BAM:
                self.counters.timeouts_bam += 1
                continue
            if s.awaiting_first:
                self.counters.timeouts_t2 += 1
            else:
                self.counters.timeouts_t1 += 1
            if s.answering:
                out.append(self._abort(s.kind is TransferKind.ETP, s.source, s.pgn, ABORT_TIMEOUT))
        return out

    # ------------------------------------------------------------------ frames we send
    def _frame(self, etp: bool, peer: int, payload: bytes) -> can.Message:
        assert self._address is not None  # only answering sessions send
        pgn = j1939.PGN_ETP_CM if etp else j1939.PGN_TP_CM
        return can.Message(
            arbitration_id=j1939.pack_id(CM_PRIORITY, pgn, self._address, peer),
            is_extended_id=True,
            data=payload,
        )

    def _abort(self, etp: bool, peer: int, pgn: int, reason: int) -> can.Message:
        sent = self.counters.aborts_sent
        sent[reason] = sent.get(reason, 0) + 1
        return self._frame(etp, peer, bytes((CM_ABORT, reason, 0xFF, 0xFF, 0xFF)) + _pgn_bytes(pgn))

    def _cts(self, s: _Session, now: float) -> can.Message:
        etp = s.kind is TransferKind.ETP
        count = min(s.total_packets - s.next_packet + 1, self.window, s.max_per_cts)
        if etp:
            head = bytes((ETP_CTS, count)) + s.next_packet.to_bytes(3, "little")
        else:
            head = bytes((TP_CTS, count, s.next_packet, 0xFF, 0xFF))
        s.window_end = s.next_packet + count - 1
        s.awaiting_first = True
        s.dpo_seen = False
        s.deadline = now + T2_S
        return self._frame(etp, s.source, head + _pgn_bytes(s.pgn))

    def _eoma(self, s: _Session) -> can.Message:
        if s.kind is TransferKind.ETP:
            head = bytes((ETP_EOMA,)) + s.size.to_bytes(4, "little")
        else:
            head = bytes((TP_EOMA, s.size & 0xFF, s.size >> 8, s.total_packets, 0xFF))
        return self._frame(s.kind is TransferKind.ETP, s.source, head + _pgn_bytes(s.pgn))

    # ------------------------------------------------------------------ helpers
    def _complete(self, key: _SessionKey, s: _Session, now: float) -> None:
        del self._sessions[key]
        if s.kind is TransferKind.BAM:
            self.counters.completed_bam += 1
        elif s.kind is TransferKind.TP:
            self.counters.completed_tp += 1
        else:
            self.counters.completed_etp += 1
        self._done.append(ReassembledMessage(s.pgn, s.source, s.destination, bytes(s.data), now))

    def _count_abort_received(self, reason: int) -> None:
        got = self.counters.aborts_received
        got[reason] = got.get(reason, 0) + 1

    @staticmethod
    def _store(s: _Session, data: bytes) -> None:
        offset = (s.next_packet - 1) * 7
        n = min(7, s.size - offset)
        s.data[offset : offset + n] = data[1 : 1 + n]
        s.next_packet += 1
        s.awaiting_first = False

    @staticmethod
    def _announced(data: bytes, etp: bool) -> tuple[int, int]:
        """(size, packets) announced by an RTS / BAM."""
        if etp:
            size = int.from_bytes(data[1:5], "little")
            return size, packets_for(size)
        return data[1] | (data[2] << 8), data[3]

    # ------------------------------------------------------------------ BAM
    def _on_global(
        self, ident: j1939.J1939Id, data: bytes, cm: bool, etp: bool, now: float
    ) -> None:
        if etp:
            self.counters.malformed += 1  # ETP is peer to peer only
        elif cm:
            self._on_global_cm(ident, data, now)
        else:
            self._on_bam_dt(ident, data, now)

    def _on_global_cm(self, ident: j1939.J1939Id, data: bytes, now: float) -> None:
        if data[0] != TP_BAM:
            self.counters.malformed += 1  # every other control frame is peer to peer
            return
        size, packets = self._announced(data, etp=False)
        if size > min(TP_MAX_PAYLOAD, self.max_size):
            self.counters.refused_too_large += 1
            return
        if size < TP_MIN_PAYLOAD or packets != packets_for(size):
            self.counters.refused_malformed += 1
            return
        key = (TransferKind.BAM, ident.source, j1939.GLOBAL_ADDRESS)
        if key in self._sessions:
            self.counters.bam_restarted += 1
        self._sessions[key] = _Session(
            TransferKind.BAM,
            ident.source,
            j1939.GLOBAL_ADDRESS,
            _u24(data, 5),
            size,
            packets,
            bytearray(size),
            answering=False,
            deadline=now + T1_S,
            awaiting_first=False,  # a BAM times out by T1 only
        )

    def _on_bam_dt(self, ident: j1939.J1939Id, data: bytes, now: float) -> None:
        key = (TransferKind.BAM, ident.source, j1939.GLOBAL_ADDRESS)
        s = self._sessions.get(key)
        if s is None:
            self.counters.orphan_dt += 1
            return
        seq = data[0]
        if seq != s.next_packet:
            if 1 <= seq < s.next_packet:
                self.counters.bam_duplicate += 1  # discarded, the session goes on
            else:
                self.counters.bam_bad_sequence += 1
                del self._sessions[key]
            return
        self._store(s, data)
        if s.next_packet > s.total_packets:
            self._complete(key, s, now)
        else:
            s.deadline = now + T1_S

    # ------------------------------------------------------------------ transfers to us
    def _on_our_cm(
        self, ident: j1939.J1939Id, data: bytes, etp: bool, now: float, out: list[can.Message]
    ) -> None:
        control = data[0]
        if control == CM_ABORT:
            self._count_abort_received(data[1])
            kind = TransferKind.ETP if etp else TransferKind.TP
            key = (kind, ident.source, ident.destination)
            s = self._sessions.get(key)
            if s is not None and s.pgn == _u24(data, 5):
                del self._sessions[key]
                self.counters.aborted_by_peer += 1
        elif control == (ETP_RTS if etp else TP_RTS):
            self._on_rts(ident, data, etp, now, out)
        elif etp and control == ETP_DPO:
            self._on_dpo(ident, data, now, out)
        elif control in ((ETP_CTS, ETP_EOMA) if etp else (TP_CTS, TP_EOMA)):
            self.counters.unexpected_cm += 1  # we never transmit
        else:
            self.counters.malformed += 1

    def _on_rts(
        self, ident: j1939.J1939Id, data: bytes, etp: bool, now: float, out: list[can.Message]
    ) -> None:
        pgn = _u24(data, 5)
        size, packets = self._announced(data, etp)
        if not etp and size > TP_MAX_PAYLOAD:
            self.counters.refused_too_large += 1
            out.append(self._abort(etp, ident.source, pgn, ABORT_TP_TOO_LARGE))
            return
        if size > self.max_size:
            self.counters.refused_too_large += 1
            out.append(self._abort(etp, ident.source, pgn, ABORT_RESOURCES))
            return
        if size < TP_MIN_PAYLOAD or packets != packets_for(size):
            self.counters.refused_malformed += 1
            out.append(self._abort(etp, ident.source, pgn, ABORT_OTHER))
            return
        kind = TransferKind.ETP if etp else TransferKind.TP
        key = (kind, ident.source, ident.destination)
        if key in self._sessions:
            # As the firmware: the running session goes on (or times out), the new one is refused.
            self.counters.refused_busy += 1
            out.append(self._abort(etp, ident.source, pgn, ABORT_ALREADY_IN_SESSION))
            return
        s = _Session(
            kind,
            ident.source,
            ident.destination,
            pgn,
            size,
            packets,
            bytearray(size),
            answering=True,
            deadline=now + T2_S,
            max_per_cts=0xFF if etp or data[4] == 0 else data[4],
        )
        self._sessions[key] = s
        out.append(self._cts(s, now))

    def _on_dpo(
        self, ident: j1939.J1939Id, data: bytes, now: float, out: list[can.Message]
    ) -> None:
        key = (TransferKind.ETP, ident.source, ident.destination)
        s = self._sessions.get(key)
        if s is None:
            self.counters.orphan_dt += 1
            return
        reason = 0
        count = data[1]
        offset = _u24(data, 2)
        if s.dpo_seen or s.next_packet > s.window_end:
            reason = ABORT_ETP_UNEXPECTED_DPO
        elif _u24(data, 5) != s.pgn:
            reason = ABORT_ETP_DPO_PGN_MISMATCH
        elif offset != s.next_packet - 1:
            reason = ABORT_ETP_BAD_DPO_OFFSET
        elif count == 0 or count > s.window_end - s.next_packet + 1:
            reason = ABORT_ETP_DPO_PACKETS_OVER_CTS
        if reason:
            self.counters.bad_dpo += 1
            del self._sessions[key]
            out.append(self._abort(True, s.source, s.pgn, reason))
            return
        s.dpo_offset = offset
        s.dpo_seen = True
        s.window_end = offset + count
        s.awaiting_first = False
        s.deadline = now + T1_S

    def _on_our_dt(
        self, ident: j1939.J1939Id, data: bytes, etp: bool, now: float, out: list[can.Message]
    ) -> None:
        kind = TransferKind.ETP if etp else TransferKind.TP
        key = (kind, ident.source, ident.destination)
        s = self._sessions.get(key)
        if s is None:
            self.counters.orphan_dt += 1
            return
        if etp and not s.dpo_seen:
            self.counters.unexpected_dt += 1
            del self._sessions[key]
            out.append(self._abort(etp, s.source, s.pgn, ABORT_UNEXPECTED_DT))
            return
        seq = data[0]
        expected = s.next_packet - s.dpo_offset  # dpo_offset is 0 for TP
        if seq != expected or s.next_packet > s.window_end:
            if 1 <= seq < expected:
                self.counters.duplicate_sequence += 1
                reason = ABORT_DUPLICATE_SEQUENCE
            else:
                self.counters.bad_sequence += 1
                reason = ABORT_BAD_SEQUENCE
            del self._sessions[key]
            out.append(self._abort(etp, s.source, s.pgn, reason))
            return
        self._store(s, data)
        if s.next_packet > s.total_packets:
            self._complete(key, s, now)
            out.append(self._eoma(s))
        elif s.next_packet > s.window_end:
            out.append(self._cts(s, now))
        else:
            s.deadline = now + T1_S

    # ------------------------------------------------------------------ observed transfers
    def _on_observed_cm(self, ident: j1939.J1939Id, data: bytes, etp: bool, now: float) -> None:
        control = data[0]
        kind = TransferKind.ETP if etp else TransferKind.TP
        # Sender -> receiver: RTS, DPO; receiver -> sender: CTS, EoMA; abort: either way.
        forward = (kind, ident.source, ident.destination)
        backward = (kind, ident.destination, ident.source)
        if control == CM_ABORT:
            self._count_abort_received(data[1])
            pgn = _u24(data, 5)
            for key in (forward, backward):
                s = self._sessions.get(key)
                if s is not None and s.pgn == pgn:
                    del self._sessions[key]
                    self.counters.aborted_by_peer += 1
        elif control == (ETP_RTS if etp else TP_RTS):
            self._observe_rts(forward, data, etp, now)
        elif control == (ETP_CTS if etp else TP_CTS):
            self._observe_cts(backward, data, etp, now)
        elif etp and control == ETP_DPO:
            self._observe_dpo(forward, data, now)
        elif control == (ETP_EOMA if etp else TP_EOMA):
            # Completed sessions are gone already; one still here missed packets.
            if self._sessions.pop(backward, None) is not None:
                self.counters.observed_incomplete += 1
        else:
            self.counters.malformed += 1

    def _observe_rts(self, key: _SessionKey, data: bytes, etp: bool, now: float) -> None:
        size, packets = self._announced(data, etp)
        if size > (self.max_size if etp else min(TP_MAX_PAYLOAD, self.max_size)):
            self.counters.refused_too_large += 1
            return
        if size < TP_MIN_PAYLOAD or packets != packets_for(size):
            self.counters.refused_malformed += 1  # its receiver aborts it
            return
        kind, source, destination = key
        self._sessions[key] = _Session(
            kind,
            source,
            destination,
            _u24(data, 5),
            size,
            packets,
            bytearray(size),
            answering=False,
            deadline=now + T3_S,  # the sender waits T3 for the first CTS
        )

    def _observe_cts(self, key: _SessionKey, data: bytes, etp: bool, now: float) -> None:
        s = self._sessions.get(key)
        if s is None or s.pgn != _u24(data, 5):
            self.counters.unexpected_cm += 1
            return
        count = data[1]
        if count == 0:  # hold: the receiver repeats CTS(0) every Th, the sender waits T4
            s.deadline = now + T4_S
            return
        nxt = _u24(data, 2) if etp else data[2]
        if nxt < 1 or nxt + count - 1 > s.total_packets:
            self.counters.unexpected_cm += 1  # its sender aborts it
            return
        # A CTS may ask again for packets already seen (a retransmission): follow it.
        s.next_packet = nxt
        s.window_end = nxt + count - 1
        s.dpo_seen = False
        s.dpo_offset = 0
        s.awaiting_first = True
        s.deadline = now + T2_S

    def _observe_dpo(self, key: _SessionKey, data: bytes, now: float) -> None:
        s = self._sessions.get(key)
        if s is None:
            self.counters.orphan_dt += 1
            return
        offset = _u24(data, 2)
        count = data[1]
        if (
            _u24(data, 5) != s.pgn
            or offset != s.next_packet - 1
            or count == 0
            or offset + count > s.total_packets
        ):
            self.counters.bad_dpo += 1  # its receiver aborts it; we cannot follow
            del self._sessions[key]
            return
        s.dpo_offset = offset
        s.dpo_seen = True
        s.window_end = offset + count
        s.awaiting_first = False
        s.deadline = now + T1_S

    def _on_observed_dt(self, ident: j1939.J1939Id, data: bytes, etp: bool, now: float) -> None:
        kind = TransferKind.ETP if etp else TransferKind.TP
        key = (kind, ident.source, ident.destination)
        s = self._sessions.get(key)
        if s is None:
            self.counters.orphan_dt += 1
            return
        if (etp and not s.dpo_seen) or s.window_end == 0:
            self.counters.unexpected_dt += 1  # its receiver aborts it
            del self._sessions[key]
            return
        seq = data[0]
        expected = s.next_packet - s.dpo_offset
        if seq != expected or s.next_packet > s.window_end:
            if 1 <= seq < expected:
                self.counters.duplicate_sequence += 1  # a repeat: harmless, discarded
            else:
                self.counters.bad_sequence += 1  # we lost a packet: cannot reassemble
                del self._sessions[key]
            return
        self._store(s, data)
        if s.next_packet > s.total_packets:
            self._complete(key, s, now)
        else:
            s.deadline = now + T1_S
