"""Transmit side of J1939-21 RTS/CTS and ISO 11783-3 ETP, with an injected clock.

The peer of the firmware's receive sessions (``firmware/j1939/transport.h``): one transfer at a
time to one destination. :class:`TransportSender` is pure: every call takes ``now`` in
seconds and returns the frames to send.

* :meth:`TransportSender.start` announces the message: TP RTS for 9..1785 bytes, ETP RTS above.
* A CTS from the receiver asks for a window: TP sends its DTs (sequence = packet number); ETP
  sends a DPO (offset = the window's first packet - 1) and the DTs numbered from 1 after it.
  CTS(0) holds the transfer (T4 until the next CTS): a receiver that repeats CTS(0) every
  0.5 s (the ECU pacing deliveries to its share of the bus) holds it as long as it likes.
* The EoMA ends it :attr:`~TransferState.DONE`; an Abort from the receiver ends it
  :attr:`~TransferState.ABORTED` with its reason; no CTS within T3 after the RTS or a window
  (T4 after a hold) ends it aborted with reason 3, and an Abort(3) is sent.

Cost: :meth:`TransportSender.feed` O(window) per CTS, O(1) otherwise.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import can

from fieldgrid.errors import InvalidValueError
from fieldgrid.protocol import j1939
from fieldgrid.protocol.transport import (
    ABORT_TIMEOUT,
    CM_ABORT,
    CM_PRIORITY,
    ETP_CTS,
    ETP_DPO,
    ETP_EOMA,
    ETP_MAX_PAYLOAD,
    ETP_RTS,
    T3_S,
    T4_S,
    TP_CTS,
    TP_EOMA,
    TP_MAX_PAYLOAD,
    TP_MIN_PAYLOAD,
    TP_RTS,
    packets_for,
)

DT_PRIORITY = 7


class TransferState(enum.Enum):
    """Where a transfer stands."""

    IDLE = "idle"
    SENDING = "sending"
    DONE = "done"
    ABORTED = "aborted"


@dataclass(slots=True)
class _Transfer:
    pgn: int
    destination: int
    data: bytes
    etp: bool
    packets: int
    deadline: float
    frames_sent: int = 0


def _pgn_bytes(pgn: int) -> bytes:
    return pgn.to_bytes(3, "little")


class TransportSender:
    """One outgoing TP / ETP transfer at a time from ``address`` (see the module doc)."""

    def __init__(self, address: int | None = None) -> None:
        """No transfer yet; ``address`` may be set later (the claimed one)."""
        self.address = address
        self.state = TransferState.IDLE
        self.abort_reason: int | None = None
        """The reason of the abort that ended the last transfer (received or, 3, ours)."""
        self._t: _Transfer | None = None
        self.frames_sent = 0
        """Every frame sent by this sender (CM and DT), over all transfers."""
        self.frames_received = 0
        """Every control frame of our transfers the receiver sent (CTS, holds, EoMA, Abort)."""

    @property
    def busy(self) -> bool:
        """A transfer is under way."""
        return self.state is TransferState.SENDING

    def _cm(self, etp: bool, destination: int, payload: bytes) -> can.Message:
        assert self.address is not None
        pgn = j1939.PGN_ETP_CM if etp else j1939.PGN_TP_CM
        return can.Message(arbitration_id=j1939.pack_id(CM_PRIORITY, pgn, self.address,
                                                        destination),
                           is_extended_id=True, data=payload)

    def _count(self, frames: list[can.Message]) -> list[can.Message]:
        self.frames_sent += len(frames)
        if self._t is not None:
            self._t.frames_sent += len(frames)
        return frames

    def start(self, pgn: int, destination: int, data: bytes, now: float) -> list[can.Message]:
        """Announce ``data`` (9 .. ETP's limit bytes) to ``destination``; returns the RTS.

        Raises:
            InvalidValueError: a transfer is under way, no address, a bad size or destination.
        """
        if self.busy:
            raise InvalidValueError("a transfer is under way")
        if self.address is None:
            raise InvalidValueError("no source address to send from")
        if not 0 <= destination <= 253:
            raise InvalidValueError(f"destination 0x{destination:02X}: not a node address")
        size = len(data)
        if not TP_MIN_PAYLOAD <= size <= ETP_MAX_PAYLOAD:
            raise InvalidValueError(f"{size} bytes: TP / ETP carry {TP_MIN_PAYLOAD} .. "
                                    f"{ETP_MAX_PAYLOAD}")
        etp = size > TP_MAX_PAYLOAD
        packets = packets_for(size)
        self._t = _Transfer(pgn, destination, bytes(data), etp, packets, now + T3_S)
        self.state = TransferState.SENDING
        self.abort_reason = None
        if etp:
            rts = bytes((ETP_RTS,)) + size.to_bytes(4, "little") + _pgn_bytes(pgn)
        else:
            rts = (bytes((TP_RTS,)) + size.to_bytes(2, "little") + bytes((packets, 0xFF))
                   + _pgn_bytes(pgn))
        return self._count([self._cm(etp, destination, rts)])

    def _dt(self, etp: bool, seq: int, packet: int) -> can.Message:
        t = self._t
        assert t is not None
        assert self.address is not None
        chunk = t.data[(packet - 1) * 7:packet * 7]
        pgn = j1939.PGN_ETP_DT if etp else j1939.PGN_TP_DT
        return can.Message(
            arbitration_id=j1939.pack_id(DT_PRIORITY, pgn, self.address, t.destination),
            is_extended_id=True, data=bytes((seq,)) + chunk + b"\xff" * (7 - len(chunk)))

    def owns(self, msg: can.Message) -> bool:
        """Whether ``msg`` is a control frame of the transfer under way (CTS, EoMA, Abort)."""
        t = self._t
        if not self.busy or t is None or not msg.is_extended_id or len(msg.data) < 8:
            return False
        ident = j1939.unpack_id(msg.arbitration_id & 0x1FFFFFFF)
        if ident.pgn != (j1939.PGN_ETP_CM if t.etp else j1939.PGN_TP_CM):
            return False
        if ident.source != t.destination or ident.destination != self.address:
            return False
        data = bytes(msg.data)
        controls = (ETP_CTS, ETP_EOMA, CM_ABORT) if t.etp else (TP_CTS, TP_EOMA, CM_ABORT)
        return data[0] in controls and int.from_bytes(data[5:8], "little") == t.pgn

    def feed(self, msg: can.Message, now: float) -> list[can.Message]:
        """A control frame of the transfer (:meth:`owns`); returns the frames to send."""
        if not self.owns(msg):
            return []
        t = self._t
        assert t is not None
        self.frames_received += 1
        data = bytes(msg.data)
        control = data[0]
        if control == CM_ABORT:
            self.state = TransferState.ABORTED
            self.abort_reason = data[1]
            return []
        if control in (ETP_EOMA, TP_EOMA):
            self.state = TransferState.DONE
            return []
        count = data[1]
        if count == 0:
            t.deadline = now + T4_S  # held
            return []
        first = int.from_bytes(data[2:5], "little") if t.etp else data[2]
        if first < 1 or first > t.packets:
            return []  # outside the message: ignored (the receiver times out or aborts)
        last = min(t.packets, first + count - 1)
        out: list[can.Message] = []
        if t.etp:
            dpo = (bytes((ETP_DPO, last - first + 1)) + (first - 1).to_bytes(3, "little")
                   + _pgn_bytes(t.pgn))
            out.append(self._cm(True, t.destination, dpo))
            out.extend(self._dt(True, p - first + 1, p) for p in range(first, last + 1))
        else:
            out.extend(self._dt(False, p, p) for p in range(first, last + 1))
        t.deadline = now + T3_S
        return self._count(out)

    def poll(self, now: float) -> list[can.Message]:
        """Expire T3 / T4: the transfer ends aborted (reason 3) and the Abort is returned."""
        t = self._t
        if not self.busy or t is None or now <= t.deadline:
            return []
        self.state = TransferState.ABORTED
        self.abort_reason = ABORT_TIMEOUT
        abort = bytes((CM_ABORT, ABORT_TIMEOUT, 0xFF, 0xFF, 0xFF)) + _pgn_bytes(t.pgn)
        return self._count([self._cm(t.etp, t.destination, abort)])

    def cancel(self) -> None:
        """Forget the transfer under way (nothing is sent: the receiver times out)."""
        if self.busy:
            self.state = TransferState.ABORTED
            self.abort_reason = None
