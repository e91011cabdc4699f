"""The gateway as a J1939 node: address claim, TP/ETP reception, subscription to the ECU.

:class:`GatewayCore` is the pure, clock-injected node (every call takes ``now`` in seconds
and returns the frames to send); :class:`GatewayNode` runs a core on a bus in one receive
thread.

* NAME: function 28 (off-vehicle gateway), manufacturer 0x7FE, identity number from
  :class:`NodeOptions` or, by default, :func:`host_identity` (a hash of the machine id and
  the command's purpose), so two gateways on two hosts, or a monitor and an export on one,
  carry different NAMEs.
* J1939-81 / ISO 11783-5 address claim: AddressClaimed at :meth:`GatewayCore.start`, the
  address is ours 250 ms later; a contender with a lower NAME wins, we move to a free address
  of 128..247 when arbitrary-address capable (else, and when none is free, "cannot claim" from
  254 after a NAME-seeded 0..153 ms delay); requests for PGN 0xEE00 are answered, other
  requests sent to us are NACKed.
* A claim of our own address with our own NAME is a *twin* (two gateways configured alike):
  no NAME wins, so an arbitrary-address-capable node that hears it moves to a randomly
  chosen free address (when both claimed at once both move, each with its own random source,
  so they part), and one that is not goes to cannot claim; :attr:`GatewayCore.problem`
  says why. Every frame the core is fed is taken as another node's, except those marked
  ``is_rx=False`` (python-can's flag for our own transmissions on a bus opened with
  ``receive_own_messages``): udp_multicast's echoes are removed before, by
  :class:`~fieldgrid.protocol.bus.EchoFilterBus`.
* A :class:`~fieldgrid.protocol.transport.TransportReceiver` at our address reassembles BAM and the
  transfers to us (RTS/CTS, ETP). While our own subscription delivers nothing (not
  subscribed, refused, an ECU that does not answer such as a replayed log), a
  :class:`~fieldgrid.protocol.mirror.PassiveMap` rebuilds the mirror from the transfers the
  ECU sends another gateway.
* The ECU is found by the source of its FG_ messages (PGN 0xFF10..0xFF16) and followed by its
  NAME when it moves. :meth:`GatewayCore.subscribe` sends the Proprietary A subscribe command
  (with a refresh), renews it every 3 s, and asks for a full refresh when the summaries'
  sequence has a gap (docs/summaries.md).
* Deliveries: every reassembled message (:class:`~fieldgrid.protocol.transport.ReassembledMessage`)
  and every single frame the DBC decodes (:class:`~fieldgrid.protocol.messages.DecodedFrame`). DM1
  is always delivered as a ReassembledMessage (PGN 0xFECA), single frame or BAM, so one decoder
  (:func:`fieldgrid.protocol.summaries.decode_dm1`) takes both.
"""

from __future__ import annotations

import enum
import hashlib
import logging
import queue
import random
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import TypeVar

import can
from can.interfaces.udp_multicast import UdpMulticastBus

from fieldgrid.errors import InvalidValueError, MessageDecodeError
from fieldgrid.protocol import j1939
from fieldgrid.protocol.bus import EchoFilterBus
from fieldgrid.protocol.messages import DecodedFrame, MessageCodec
from fieldgrid.protocol.mirror import PassiveMap, TileMirror
from fieldgrid.protocol.summaries import (
    ALL_LAYERS,
    CMD_NEW_FIELD,
    KIND_TILES,
    MAX_TRANSFER,
    MIN_TRANSFER,
    PRIOR_REPORT_KIND,
    SUBSCRIBE_FLAG_REFRESH,
    TP_ONLY_TRANSFER,
    decode_summary,
    encode_refresh,
    encode_subscribe,
    encode_unsubscribe,
    peek_sequence,
)
from fieldgrid.protocol.transport import (
    ETP_DEFAULT_MAX_PAYLOAD,
    ReassembledMessage,
    TransportCounters,
    TransportReceiver,
)
from fieldgrid.protocol.transport_tx import TransferState, TransportSender

DEFAULT_ADDRESS = 0xA0
"""Preferred source address of the gateway: in the arbitrary range 128..247, away from the
addresses ISO 11783 reserves for the virtual terminal (0x26) and the task controller (0xF7)."""
GATEWAY_FUNCTION = 28
"""NAME function "off-vehicle gateway" (J1939 global function 28): not 29 (virtual terminal),
so implements looking for a VT by NAME do not take us for one."""
GATEWAY_MANUFACTURER = 0x7FE
"""Manufacturer code of the project's nodes (as the simulator's)."""
ARBITRARY_FIRST = 128
ARBITRARY_LAST = 247
IDENTITY_BITS = 21
MACHINE_ID_FILES = ("/etc/machine-id", "/var/lib/dbus/machine-id")
"""Where :func:`host_identity` reads the host's stable id (systemd's, then D-Bus's)."""
CLAIM_SETTLE_S = 0.250
RANDOM_DELAY_STEP_S = 0.0006
"""Cannot-claim delay: 0.6 ms x (0..255), 0..153 ms (as the firmware's claimer)."""
RENEW_PERIOD_S = 3.0
REFRESH_RETRY_S = 2.0
"""A refresh asked for whose start did not come is asked again after this, on a new gap."""
ECU_PGNS = range(0xFF10, 0xFF17)
"""The ECU's FG_ single frames (processed area .. machine pose)."""
COMMAND_PRIORITY = 6
CLAIM_PRIORITY = 6
ACK_PRIORITY = 6
ACK_NACK = 1

Delivery = ReassembledMessage | DecodedFrame
_T = TypeVar("_T")
_log = logging.getLogger(__name__)


def default_name(
    identity: int = 0, *, function: int = GATEWAY_FUNCTION, arbitrary_address_capable: bool = True
) -> j1939.Name:
    """The gateway's NAME: agriculture, off-vehicle gateway, arbitrary address capable.

    Raises:
        ValueError: ``identity`` is not 21 bits.
    """
    return j1939.Name(
        identity_number=identity,
        manufacturer_code=GATEWAY_MANUFACTURER,
        function=function,
        industry_group=j1939.INDUSTRY_GROUP_AGRICULTURE,
        arbitrary_address_capable=int(arbitrary_address_capable),
    )


def machine_id() -> str:
    """The host's stable id: the first non-empty :data:`MACHINE_ID_FILES`, else its hostname."""
    for path in MACHINE_ID_FILES:
        try:
            text = Path(path).read_text(encoding="ascii", errors="replace").strip()
        except OSError:
            continue
        if text:
            return text
    return "hostname:" + socket.gethostname()


def host_identity(purpose: str, host: str | None = None) -> int:
    """Default NAME identity number of a gateway of ``purpose`` on this host.

    The low 21 bits of SHA-256 of ``"fieldgrid-gateway/<host>/<purpose>"``, ``host`` being
    :func:`machine_id` unless given: the same on every run, different between hosts and
    between purposes (``monitor``, ``export``, ``record``). Two processes of one purpose on
    one host share it (they are twins: see :class:`GatewayCore`); give one ``--identity``.
    """
    host = machine_id() if host is None else host
    digest = hashlib.sha256(f"fieldgrid-gateway/{host}/{purpose}".encode()).digest()
    return int.from_bytes(digest[:4], "little") & ((1 << IDENTITY_BITS) - 1)


@dataclass(frozen=True, slots=True)
class NodeOptions:
    """How a gateway node presents itself: NAME identity, preferred address, AAC bit.

    Raises (constructor): ValueError for an identity over 21 bits or an address over 253.
    """

    identity: int | None = None
    """NAME identity number; None: :func:`host_identity` of the node's purpose."""
    preferred_address: int = DEFAULT_ADDRESS
    arbitrary_address_capable: bool = True
    """False: a lost contention ends in cannot-claim instead of a move."""

    def __post_init__(self) -> None:
        """Check the ranges."""
        if self.identity is not None and not 0 <= self.identity < (1 << IDENTITY_BITS):
            raise InvalidValueError(
                f"identity {self.identity} must be 0..{(1 << IDENTITY_BITS) - 1}"
            )
        if not 0 <= self.preferred_address <= 253:
            raise InvalidValueError(f"address {self.preferred_address} must be 0..253")

    def name(self, purpose: str) -> j1939.Name:
        """The NAME of a node of ``purpose`` with these options."""
        identity = self.identity if self.identity is not None else host_identity(purpose)
        return default_name(identity, arbitrary_address_capable=self.arbitrary_address_capable)


def _mix(z: int) -> int:
    """splitmix64, as the firmware's claimer seeds its delays from the NAME."""
    mask = (1 << 64) - 1
    z = (z + 0x9E3779B97F4A7C15) & mask
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & mask
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & mask
    z ^= z >> 31
    return z or 0x9E3779B97F4A7C15


class ClaimState(enum.Enum):
    """Address-claim state of the node."""

    IDLE = "idle"
    CLAIMING = "claiming"
    CLAIMED = "claimed"
    CANNOT_CLAIM = "cannot claim"


@dataclass(slots=True)
class NodeCounters:
    """Monotonic counters of a :class:`GatewayCore`."""

    frames_in: int = 0
    frames_out: int = 0
    contentions_won: int = 0
    contentions_lost: int = 0
    duplicate_name: int = 0
    """Claims carrying our own NAME (a twin), at our address or another one."""
    twin_contentions: int = 0
    """Of those, claims of our address (we moved, or could not)."""
    claims_answered: int = 0
    requests_nacked: int = 0
    decode_errors: int = 0
    """Single frames of a DBC PGN that did not decode."""
    summaries: int = 0
    """Summary messages from the subscribed ECU to us."""
    summary_errors: int = 0
    """Of those, ones that did not decode (a refresh is asked for)."""
    sequence_gaps: int = 0
    subscribes_sent: int = 0
    refreshes_sent: int = 0
    subscribe_refused: int = 0
    """NACKs of the ECU to our subscribe (it has no subscriber slot left)."""
    deliveries_dropped: int = 0
    """Deliveries the full queue of a :class:`GatewayNode` could not take."""


@dataclass(slots=True)
class Subscription:
    """What :meth:`GatewayCore.subscribe` asked for and where it stands."""

    ecu_address: int | None
    """Fixed ECU address, or None to follow the discovered ECU."""
    max_transfer: int
    layers: int
    target: int | None = None
    """Address the subscription was last sent to."""
    next_renew: float = 0.0
    expected_sequence: int | None = None
    refresh_asked_at: float | None = None
    refused: bool = False


def _message(priority: int, pgn: int, source: int, destination: int, data: bytes) -> can.Message:
    return can.Message(
        arbitration_id=j1939.pack_id(priority, pgn, source, destination),
        is_extended_id=True,
        data=data,
    )


class GatewayCore:
    """The pure gateway node (see the module doc).

    Not thread safe: :class:`GatewayNode` serialises it.

    Args:
        name: our NAME (default :func:`default_name` of identity 0).
        preferred_address: claimed first.
        window, max_size: of the transport receiver (CTS window, largest message).
        codec: DBC codec for single frames (default: the fieldgrid DBC).
        mirror: if given, every summary the ECU sends us is applied to it; until the first
            one comes, the summaries it sends another gateway are (:attr:`passive`).
        ecu_name: the ECU's NAME, if known: its AddressClaimed also identifies the ECU.
        rng: where a twin's new address is drawn from (default: seeded by the OS, so two
            twins draw differently).

    Cost: :meth:`feed` O(1) per frame except an address loss (scan of 120 addresses) and a
    completed summary (decoded and applied when a mirror is given); :meth:`tick` linear in the
    open transport sessions.
    """

    def __init__(
        self,
        name: j1939.Name | None = None,
        preferred_address: int = DEFAULT_ADDRESS,
        *,
        window: int = 16,
        max_size: int = ETP_DEFAULT_MAX_PAYLOAD,
        codec: MessageCodec | None = None,
        mirror: TileMirror | None = None,
        ecu_name: j1939.Name | None = None,
        rng: random.Random | None = None,
    ) -> None:
        """Set up an idle node; :meth:`start` claims."""
        if not 0 <= preferred_address <= 253:
            raise InvalidValueError(f"preferred_address={preferred_address} must be 0..253")
        self.name = name if name is not None else default_name()
        self._name_value = self.name.pack()
        self.preferred_address = preferred_address
        self.state = ClaimState.IDLE
        self._address = preferred_address
        self.transport = TransportReceiver(None, window=window, max_size=max_size)
        self.sender = TransportSender(None)
        """Our own outgoing TP / ETP transfer (one at a time: :meth:`start_transfer`)."""
        self.codec = codec if codec is not None else MessageCodec()
        self.mirror = mirror
        self.passive = PassiveMap(mirror) if mirror is not None else None
        """Rebuilds :attr:`mirror` from transfers to other gateways until :attr:`own_stream`."""
        self.own_stream = False
        """True once a summary of our own subscription came (the passive map stops then)."""
        self.problem: str | None = None
        """The latest address-claim trouble, one line for the operator (None: none)."""
        self.counters = NodeCounters()
        self.names = j1939.AddressTable()
        """NAME claimed at each address seen (a twin's included; not ours)."""
        self.ecu_address: int | None = None
        self.ecu_name = ecu_name
        self.subscription: Subscription | None = None
        self._settle_at = 0.0
        self._cannot_claim_due: float | None = None
        self._prng = _mix(self._name_value)
        # not cryptographic: only so that two twins draw different addresses
        self._rng = rng if rng is not None else random.Random()  # noqa: S311
        self._deliveries: list[Delivery] = []
        self._started = False
        self._announced = False

    # ------------------------------------------------------------------ state
    @property
    def address(self) -> int | None:
        """Our address while claiming or claimed; None idle or cannot claim."""
        if self.state in (ClaimState.CLAIMING, ClaimState.CLAIMED):
            return self._address
        return None

    @property
    def claimed(self) -> bool:
        """True once the address is ours (250 ms after the claim without contention)."""
        return self.state is ClaimState.CLAIMED

    def deliveries(self) -> list[Delivery]:
        """Drain the deliveries collected by :meth:`feed`, in order."""
        out, self._deliveries = self._deliveries, []
        return out

    # ------------------------------------------------------------------ frames
    def _claim_frame(self, source: int) -> can.Message:
        return _message(
            CLAIM_PRIORITY,
            j1939.PGN_ADDRESS_CLAIMED,
            source,
            j1939.GLOBAL_ADDRESS,
            self.name.to_bytes(),
        )

    def _command(self, destination: int, data: bytes) -> can.Message:
        return _message(COMMAND_PRIORITY, j1939.PGN_PROPRIETARY_A, self._address, destination, data)

    def _random_delay(self) -> float:
        p = self._prng
        p ^= (p << 13) & ((1 << 64) - 1)
        p ^= p >> 7
        p ^= (p << 17) & ((1 << 64) - 1)
        self._prng = p
        return (p >> 56) * RANDOM_DELAY_STEP_S

    def _send(self, out: list[can.Message], msgs: list[can.Message]) -> list[can.Message]:
        out.extend(msgs)
        self.counters.frames_out += len(msgs)
        return out

    # ------------------------------------------------------------------ address claim
    def start(self, now: float) -> list[can.Message]:
        """Claim the preferred address. Returns the AddressClaimed to send."""
        self._started = True
        self._address = self.preferred_address
        return self._send([], self._begin_claim(now))

    def _begin_claim(self, now: float) -> list[can.Message]:
        self.state = ClaimState.CLAIMING
        self._settle_at = now + CLAIM_SETTLE_S
        self.transport.address = self._address
        if self.subscription is not None:
            self.subscription.target = None  # subscribe again from the new address
        return [self._claim_frame(self._address)]

    def _lose(self, now: float, *, twin: bool = False) -> list[can.Message]:
        """Give our address up: claim another one of 128..247, or go to cannot claim.

        After a lower NAME: the next address we could win, in order from ours. After a twin:
        a random free one (a twin scanning in the same order would follow us there).
        """
        self.counters.contentions_lost += 1
        lost = self._address
        if self.name.arbitrary_address_capable:
            span = ARBITRARY_LAST - ARBITRARY_FIRST + 1
            start = (
                self._address - ARBITRARY_FIRST + 1
                if ARBITRARY_FIRST <= self._address <= ARBITRARY_LAST
                else 0
            )
            order = [ARBITRARY_FIRST + (start + k) % span for k in range(span)]
            winnable = [a for a in order if a != lost and self._winnable(a)]
            if twin:
                free = [a for a in winnable if a not in self.names]
                winnable = [self._rng.choice(free or winnable)] if winnable else []
            if winnable:
                self._address = winnable[0]
                if twin:
                    self.problem = (
                        f"another node claimed 0x{lost:02X} with our NAME 0x{self._name_value:016X}"
                        f"; moved to 0x{self._address:02X} (give each gateway its own --identity)"
                    )
                return self._begin_claim(now)
        if twin:
            self.problem = (
                f"cannot claim: another node claimed 0x{lost:02X} with our NAME "
                f"0x{self._name_value:016X} (give each gateway its own --identity)"
            )
        elif self.name.arbitrary_address_capable:
            self.problem = f"cannot claim: 0x{lost:02X} lost and no address of 128..247 free"
        else:
            self.problem = (
                f"cannot claim: 0x{lost:02X} is held by a lower NAME and this gateway is not "
                "arbitrary-address capable (choose another --address)"
            )
        self.state = ClaimState.CANNOT_CLAIM
        self.transport.address = None
        self._cannot_claim_due = now + self._random_delay()
        return []

    def _winnable(self, address: int) -> bool:
        holder = self.names.get(address)
        return holder is None or holder.pack() > self._name_value

    def _on_claim(self, ident: j1939.J1939Id, data: bytes, now: float) -> list[can.Message]:
        if len(data) != 8:
            return []
        their = int.from_bytes(data, "little")
        their_name = j1939.Name.unpack(their)
        self.names.claim(ident.source, their_name)  # a twin's too: it moves like any node
        active = self.state in (ClaimState.CLAIMING, ClaimState.CLAIMED)
        if their == self._name_value:
            # Not our echo (those never get here): another node with our NAME.
            self.counters.duplicate_name += 1
            if not (active and ident.source == self._address):
                return []
            self.counters.twin_contentions += 1
            return self._lose(now, twin=True)
        self._follow_ecu_claim(ident.source, their_name)
        contending = active and ident.source == self._address
        if not contending:
            return []
        if self._name_value < their:
            self.counters.contentions_won += 1
            return [self._claim_frame(self._address)]
        return self._lose(now)

    def _follow_ecu_claim(self, source: int, name: j1939.Name) -> None:
        if self.ecu_name is None:
            if source == self.ecu_address:
                self.ecu_name = name  # the claim behind the FG_ messages seen first
            return
        if name == self.ecu_name:  # the ECU moved (or cannot claim: 254)
            self.ecu_address = None if source >= j1939.NULL_ADDRESS else source

    def _on_request(  # noqa: PLR0911 - one exit per kind of request
        self, ident: j1939.J1939Id, data: bytes, now: float
    ) -> list[can.Message]:
        if len(data) < 3 or ident.source == self.address:
            return []
        requested = data[0] | (data[1] << 8) | (data[2] << 16)
        to_us = ident.destination == self.address and self.address is not None
        if requested == j1939.PGN_ADDRESS_CLAIMED:
            if not (to_us or ident.destination == j1939.GLOBAL_ADDRESS):
                return []
            self.counters.claims_answered += 1
            if self.state is ClaimState.CANNOT_CLAIM:
                self._cannot_claim_due = now + self._random_delay()
                return []
            if self.address is not None:
                return [self._claim_frame(self._address)]
            return []
        if to_us and self.claimed:
            self.counters.requests_nacked += 1
            nack = bytes((ACK_NACK, 0xFF, 0xFF, 0xFF, ident.source))
            nack += requested.to_bytes(3, "little")
            return [
                _message(
                    ACK_PRIORITY,
                    j1939.PGN_ACKNOWLEDGEMENT,
                    self._address,
                    j1939.GLOBAL_ADDRESS,
                    nack,
                )
            ]
        return []

    # ------------------------------------------------------------------ feed / tick
    def feed(self, msg: can.Message, now: float) -> list[can.Message]:
        """Handle one received frame; returns the frames to send.

        Single frames the DBC decodes are delivered (claims and requests included, our own
        frames not); DM1 is delivered as a ReassembledMessage; TP/ETP frames to us or global
        go to the transport receiver (while claiming or claimed), their messages are
        delivered; those between other nodes feed :attr:`passive` (not delivered).
        """
        out: list[can.Message] = []
        if not self._started or not msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
            return out
        if not msg.is_rx:
            return out  # our own transmission, handed back by the bus
        self.counters.frames_in += 1
        ident = j1939.unpack_id(msg.arbitration_id & 0x1FFFFFFF)
        data = bytes(msg.data)
        own = ident.source == self.address
        if ident.pgn in (j1939.PGN_TP_CM, j1939.PGN_TP_DT, j1939.PGN_ETP_CM, j1939.PGN_ETP_DT):
            self._feed_transport(msg, ident, own, now, out)
            return out
        if ident.pgn == j1939.PGN_ADDRESS_CLAIMED:
            # every claim is another node's (a twin's too): handled, then delivered
            self._send(out, self._on_claim(ident, data, now))
            self._deliver_single(msg, ident, data, now)
            return out
        if self.passive is not None and not self.own_stream:
            self.passive.on_command(ident, data)
        if own:
            return out  # a node squatting our address
        if ident.pgn == j1939.PGN_REQUEST:
            self._send(out, self._on_request(ident, data, now))
        elif ident.pgn == j1939.PGN_ACKNOWLEDGEMENT:
            self._on_ack(ident, data)
        elif ident.pgn in ECU_PGNS and self.ecu_address != ident.source:
            self._discover_ecu(ident.source)
        self._deliver_single(msg, ident, data, now)
        return out

    def _feed_transport(
        self,
        msg: can.Message,
        ident: j1939.J1939Id,
        own: bool,
        now: float,
        out: list[can.Message],
    ) -> None:
        ours = self.state in (ClaimState.CLAIMING, ClaimState.CLAIMED)
        if ours and not own and self.sender.owns(msg):
            self._send(out, self.sender.feed(msg, now))  # the receiver's CTS / EoMA / Abort
            return
        # J1939-81: an address of 128..247 is ours 250 ms after its claim. Until then a transfer
        # to it is not answered: a twin that still holds it would answer too, and the sender
        # would get two CTS (abort reason 4). Broadcasts are taken at once (nothing is sent).
        to_us = ident.destination == self._address and self.state == ClaimState.CLAIMED
        if ours and not own and (to_us or ident.destination == j1939.GLOBAL_ADDRESS):
            self._send(out, self.transport.feed(msg, now))
            for m in self.transport.messages():
                self._send(out, self._on_reassembled(m, now))
        elif self.passive is not None and not self.own_stream and not own:
            # between two other nodes (or any, while we hold no address): the passive map's
            self.passive.feed(msg, now)

    def _deliver_single(
        self, msg: can.Message, ident: j1939.J1939Id, data: bytes, now: float
    ) -> None:
        if ident.pgn == j1939.PGN_DM1:
            self._deliveries.append(ReassembledMessage(ident.pgn, ident.source, 0xFF, data, now))
            return
        try:
            frame = self.codec.decode_frame(msg)
        except MessageDecodeError:
            self.counters.decode_errors += 1
            return
        if frame is not None:
            self._deliveries.append(frame)

    def _discover_ecu(self, source: int) -> None:
        self.ecu_address = source
        name = self.names.get(source)
        if name is not None:
            self.ecu_name = name

    def _on_ack(self, ident: j1939.J1939Id, data: bytes) -> None:
        sub = self.subscription
        if (
            sub is None
            or len(data) < 8
            or ident.source != sub.target
            or data[0] != ACK_NACK
            or data[1] == CMD_NEW_FIELD  # the new field command's own answer, not ours
            or data[4] != self.address
            or (data[5] | (data[6] << 8) | (data[7] << 16)) != j1939.PGN_PROPRIETARY_A
        ):
            return
        self.counters.subscribe_refused += 1
        sub.refused = True

    def _on_reassembled(self, m: ReassembledMessage, now: float) -> list[can.Message]:
        self._deliveries.append(m)
        sub = self.subscription
        if (
            m.data[:1] == bytes((PRIOR_REPORT_KIND,))  # the prior list's answer (priors.py)
            or m.pgn != j1939.PGN_PROPRIETARY_A
            or sub is None
            or m.source != sub.target
            or m.destination != self.address
        ):
            return []
        self.counters.summaries += 1
        sub.refused = False
        if not self.own_stream:
            self.own_stream = True  # our refresh starts with a Layout: it resets the mirror
            if self.mirror is not None:
                self.mirror.last_sequence.pop(m.source, None)
                self.mirror.layers = sub.layers  # the followed stream's mask set it till now
        seq = peek_sequence(m.data)
        gap = seq is None
        if seq is not None:
            # A repeat of the previous number is the ECU retrying a transfer that failed on its
            # side (docs/summaries.md): applied again, not a gap.
            expected = sub.expected_sequence
            repeat = expected is not None and seq == (expected - 1) & 0xFFFF
            if expected is not None and seq != expected and not repeat:
                self.counters.sequence_gaps += 1
                gap = True
            sub.expected_sequence = (seq + 1) & 0xFFFF
        if m.data[:1] == bytes((KIND_TILES,)) and len(m.data) > 3 and m.data[3] & 1:
            sub.refresh_asked_at = None  # the refresh we asked for (or any) has started
        if self.mirror is not None:
            try:
                self.mirror.apply(decode_summary(m.data), m.source)
            except MessageDecodeError:
                self.counters.summary_errors += 1
                gap = True
        elif seq is None:
            self.counters.summary_errors += 1
        if gap:
            return self._ask_refresh(sub, now)
        return []

    def _ask_refresh(self, sub: Subscription, now: float) -> list[can.Message]:
        if sub.target is None or not self.claimed:
            return []
        if sub.refresh_asked_at is not None and now - sub.refresh_asked_at < REFRESH_RETRY_S:
            return []
        sub.refresh_asked_at = now
        self.counters.refreshes_sent += 1
        return [self._command(sub.target, encode_refresh())]

    def tick(self, now: float) -> list[can.Message]:
        """Advance timers; returns the frames that are due.

        Claim settle (then a global request for address claims, once), the cannot-claim
        answer, transport timeouts, the subscription (first subscribe once claimed and the
        ECU known, renewals every 3 s).
        """
        out: list[can.Message] = []
        if self.state is ClaimState.CLAIMING and now >= self._settle_at:
            self.state = ClaimState.CLAIMED
            if not self._announced:
                # Joining a running bus: every node announces its NAME (finds the ECU's).
                self._announced = True
                request = j1939.PGN_ADDRESS_CLAIMED.to_bytes(3, "little")
                self._send(
                    out,
                    [_message(6, j1939.PGN_REQUEST, self._address, j1939.GLOBAL_ADDRESS, request)],
                )
        if (
            self.state is ClaimState.CANNOT_CLAIM
            and self._cannot_claim_due is not None
            and now >= self._cannot_claim_due
        ):
            self._cannot_claim_due = None
            self._send(out, [self._claim_frame(j1939.NULL_ADDRESS)])
        if self.state in (ClaimState.CLAIMING, ClaimState.CLAIMED):
            self._send(out, self.transport.poll(now))
            self._send(out, self.sender.poll(now))
        if self.passive is not None and not self.own_stream:
            self.passive.poll(now)
        self._send(out, self._tick_subscription(now))
        return out

    def start_transfer(
        self, pgn: int, destination: int, data: bytes, now: float
    ) -> list[can.Message]:
        """Send ``data`` as PGN ``pgn`` to ``destination`` by TP (<= 1785 B) or ETP.

        One transfer at a time (:attr:`sender`'s state says where it stands).

        Raises:
            InvalidValueError: not claimed, a transfer under way, a bad size.
        """
        if not self.claimed:
            raise InvalidValueError("the gateway holds no address: it cannot send a transfer")
        self.sender.address = self._address
        return self.sender.start(pgn, destination, data, now)

    def _tick_subscription(self, now: float) -> list[can.Message]:
        sub = self.subscription
        if sub is None or not self.claimed:
            return []
        target = sub.ecu_address if sub.ecu_address is not None else self.ecu_address
        if target is None:
            return []
        if target != sub.target:
            sub.target = target
            sub.expected_sequence = None
            sub.next_renew = now + RENEW_PERIOD_S
            sub.refresh_asked_at = now
            return [self._subscribe_frame(sub, SUBSCRIBE_FLAG_REFRESH)]
        if now >= sub.next_renew:
            sub.next_renew = now + RENEW_PERIOD_S
            return [self._subscribe_frame(sub, 0)]
        return []

    def _subscribe_frame(self, sub: Subscription, flags: int) -> can.Message:
        assert sub.target is not None
        self.counters.subscribes_sent += 1
        return self._command(sub.target, encode_subscribe(flags, sub.max_transfer, sub.layers))

    # ------------------------------------------------------------------ subscription
    def subscribe(
        self,
        ecu_address: int | None = None,
        max_transfer: int = MAX_TRANSFER,
        layers: int = ALL_LAYERS,
        *,
        now: float,
    ) -> list[can.Message]:
        """Subscribe to the ECU's summaries (``ecu_address`` None: the discovered ECU).

        The command (with a refresh) goes out now when the address is claimed and the ECU
        known, else at the first :meth:`tick` when they are; renewed every 3 s.

        Raises:
            ValueError: a field out of range (see
                :func:`~fieldgrid.protocol.summaries.encode_subscribe`).
        """
        if max_transfer != TP_ONLY_TRANSFER and not MIN_TRANSFER <= max_transfer <= MAX_TRANSFER:
            raise InvalidValueError(
                f"max_transfer={max_transfer} must be 0 or {MIN_TRANSFER}..{MAX_TRANSFER}"
            )
        if not 0 <= layers <= 0xFFFF:
            raise InvalidValueError(f"layers=0x{layers:X} is not 16 bits")
        if ecu_address is not None and not 0 <= ecu_address <= 253:
            raise InvalidValueError(f"ecu_address={ecu_address} must be 0..253")
        if self.mirror is not None:
            self.mirror.layers = layers
        self.subscription = Subscription(ecu_address, max_transfer, layers)
        return self._send([], self._tick_subscription(now))

    def unsubscribe(self) -> list[can.Message]:
        """End the subscription; returns the unsubscribe command if one was sent."""
        sub, self.subscription = self.subscription, None
        if sub is None or sub.target is None or not self.claimed:
            return []
        return self._send([], [self._command(sub.target, encode_unsubscribe())])

    def request_refresh(self, now: float) -> list[can.Message]:
        """Ask the subscribed ECU for a full refresh now (not rate limited)."""
        sub = self.subscription
        if sub is None:
            return []
        sub.refresh_asked_at = None
        return self._send([], self._ask_refresh(sub, now))


Listener = Callable[[Delivery], None]
FrameListener = Callable[[can.Message], None]


def _wrap_echoing(bus: can.BusABC) -> can.BusABC:
    """Wrap a bare udp_multicast bus in :class:`EchoFilterBus` (it hears its own frames)."""
    if isinstance(bus, EchoFilterBus):
        return bus
    if isinstance(bus, UdpMulticastBus):
        return EchoFilterBus(bus)
    return bus


class GatewayNode:
    """A :class:`GatewayCore` on a bus, run by one receive thread.

    Listeners (:meth:`add_listener`) get every delivery in the receive thread; the same
    deliveries go to :attr:`queue` (bounded; when full the oldest stay and new ones are
    counted in ``counters.deliveries_dropped``). Frame listeners get every received frame
    (before the node answers it), transmit listeners every frame the node sent. Read
    :attr:`core` (and its mirror) under :attr:`lock`.

    Args:
        bus: the bus; a bare udp_multicast bus is wrapped in :class:`EchoFilterBus`. The node
            shuts it down in :meth:`close`.
        options: identity, preferred address and AAC bit (default :class:`NodeOptions`()).
        purpose: what the node is for (``monitor``, ``export``, ``record``): with no
            identity anywhere, the NAME's identity is :func:`host_identity` of it.
        identity, preferred_address: override ``options``' (tests).
        name: the whole NAME, overriding the above.
        window, max_size, codec, mirror, ecu_name: see :class:`GatewayCore`.
        clock: monotonic seconds.
        tick_s: receive timeout of the thread, i.e. the timer resolution.
        queue_size: capacity of :attr:`queue`.
    """

    def __init__(
        self,
        bus: can.BusABC,
        *,
        options: NodeOptions | None = None,
        purpose: str = "gateway",
        identity: int | None = None,
        name: j1939.Name | None = None,
        preferred_address: int | None = None,
        window: int = 16,
        max_size: int = ETP_DEFAULT_MAX_PAYLOAD,
        codec: MessageCodec | None = None,
        mirror: TileMirror | None = None,
        ecu_name: j1939.Name | None = None,
        clock: Callable[[], float] = time.monotonic,
        tick_s: float = 0.01,
        queue_size: int = 10000,
    ) -> None:
        """Set up; nothing is sent before :meth:`start`."""
        self.bus = _wrap_echoing(bus)
        options = options if options is not None else NodeOptions()
        if name is None:
            name = (
                options.name(purpose)
                if identity is None
                else default_name(
                    identity, arbitrary_address_capable=options.arbitrary_address_capable
                )
            )
        self.core = GatewayCore(
            name,
            options.preferred_address if preferred_address is None else preferred_address,
            window=window,
            max_size=max_size,
            codec=codec,
            mirror=mirror,
            ecu_name=ecu_name,
        )
        self.lock = threading.RLock()
        self.queue: queue.Queue[Delivery] = queue.Queue(maxsize=queue_size)
        self._changed = threading.Condition(self.lock)
        self._send_lock = threading.Lock()
        self._listeners: list[Listener] = []
        self._frame_listeners: list[FrameListener] = []
        self._transmit_listeners: list[FrameListener] = []
        self._clock = clock
        self._tick_s = tick_s
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.send_errors = 0
        """Frames the bus refused (``can.CanError``)."""
        self.listener_errors = 0
        """Exceptions raised by listeners (logged, the node goes on)."""
        self.failure: BaseException | None = None
        """What the bus's ``recv`` raised (bus down): the receive thread ended with it."""

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> GatewayNode:
        """Claim and start the receive thread. Returns self."""
        if self._thread is not None:
            return self
        with self.lock:
            frames = self.core.start(self._clock())
        self._transmit(frames)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="fieldgrid-node", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the receive thread (the bus stays open)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None

    def close(self) -> None:
        """Stop and shut the bus down."""
        self.stop()
        self.bus.shutdown()

    def __enter__(self) -> GatewayNode:
        """Start the node."""
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        """Close the node."""
        self.close()

    # ------------------------------------------------------------------ API
    def add_listener(self, callback: Listener) -> None:
        """Call ``callback(delivery)`` for every delivery (in the receive thread)."""
        self._listeners.append(callback)

    def remove_listener(self, callback: Listener) -> None:
        """Stop calling ``callback``."""
        self._listeners.remove(callback)

    def add_frame_listener(self, callback: FrameListener) -> None:
        """Call ``callback(frame)`` for every received frame (in the receive thread).

        It is called before the node sends its answer to the frame (a CTS after an RTS), so
        a recorder of both sees them in bus order.
        """
        self._frame_listeners.append(callback)

    def remove_frame_listener(self, callback: FrameListener) -> None:
        """Stop calling ``callback`` for received frames."""
        self._frame_listeners.remove(callback)

    def send(self, frame: can.Message) -> None:
        """Send one frame of our own (a command) as the node sends its own frames.

        Under the send lock, and to the transmit listeners (a recorder logs it).
        """
        self._transmit([frame])

    def raise_failure(self) -> None:
        """Re-raise the bus error that stopped the receive thread, if one did.

        In the caller's thread, where the CLI turns it into its one line.
        """
        if self.failure is not None:
            raise self.failure

    def add_transmit_listener(self, callback: FrameListener) -> None:
        """Call ``callback(frame)`` for every frame the node sent (in the sending thread).

        ``frame`` is a copy marked ``is_rx=False`` with the wall-clock time of the send (a
        bus does not hand a node its own frames back: a recorder logs them from here).
        """
        self._transmit_listeners.append(callback)

    def subscribe(
        self,
        ecu_address: int | None = None,
        max_transfer: int = MAX_TRANSFER,
        layers: int = ALL_LAYERS,
    ) -> None:
        """Subscribe to the ECU (None: the discovered one). See :meth:`GatewayCore.subscribe`."""
        with self.lock:
            frames = self.core.subscribe(ecu_address, max_transfer, layers, now=self._clock())
        self._transmit(frames)

    def unsubscribe(self) -> None:
        """Send the unsubscribe command and stop renewing."""
        with self.lock:
            frames = self.core.unsubscribe()
        self._transmit(frames)

    def request_refresh(self) -> None:
        """Ask the ECU for a full refresh now."""
        with self.lock:
            frames = self.core.request_refresh(self._clock())
        self._transmit(frames)

    def start_transfer(self, pgn: int, destination: int, data: bytes) -> None:
        """Start sending ``data`` by TP / ETP (:meth:`GatewayCore.start_transfer`)."""
        with self.lock:
            frames = self.core.start_transfer(pgn, destination, data, self._clock())
        self._transmit(frames)

    def wait_transfer(self, timeout: float) -> TransferState:
        """Wait until the transfer under way ends (DONE / ABORTED); SENDING on timeout."""
        self.wait_for(lambda c: not c.sender.busy, timeout)
        with self.lock:
            return self.core.sender.state

    @property
    def address(self) -> int | None:
        """Our address (None until claiming, or when we cannot claim)."""
        with self.lock:
            return self.core.address

    @property
    def claimed(self) -> bool:
        """True once the address is ours."""
        with self.lock:
            return self.core.claimed

    @property
    def ecu_address(self) -> int | None:
        """The ECU's address, once seen."""
        with self.lock:
            return self.core.ecu_address

    @property
    def counters(self) -> NodeCounters:
        """The core's counters (live object; read under :attr:`lock` for a consistent view)."""
        return self.core.counters

    @property
    def transport_counters(self) -> TransportCounters:
        """Counters of the transport receiver (live object, like :attr:`counters`)."""
        return self.core.transport.counters

    def wait_for(self, predicate: Callable[[GatewayCore], bool], timeout: float) -> bool:
        """Wait until ``predicate(core)`` holds; False on timeout.

        Checked under the lock after every frame or tick of the receive thread. A bus error
        that stopped the receive thread is raised here at once (it would never hold).
        """
        with self._changed:
            held = self._changed.wait_for(
                lambda: self.failure is not None or predicate(self.core), timeout
            )
        self.raise_failure()
        return held

    def wait_claimed(self, timeout: float = 1.0) -> bool:
        """Wait until the address is ours (or we cannot claim: False)."""
        return (
            self.wait_for(
                lambda c: c.state in (ClaimState.CLAIMED, ClaimState.CANNOT_CLAIM), timeout
            )
            and self.claimed
        )

    def wait_ecu(self, timeout: float) -> int | None:
        """Wait until the ECU is seen; its address or None."""
        self.wait_for(lambda c: c.ecu_address is not None, timeout)
        return self.ecu_address

    # ------------------------------------------------------------------ thread
    def _transmit(self, frames: list[can.Message]) -> None:
        for frame in frames:
            try:
                with self._send_lock:
                    self.bus.send(frame)
            except can.CanError:
                self.send_errors += 1
                continue
            if self._transmit_listeners:
                sent = can.Message(
                    timestamp=time.time(),
                    arbitration_id=frame.arbitration_id,
                    is_extended_id=frame.is_extended_id,
                    is_rx=False,
                    dlc=frame.dlc,
                    data=bytes(frame.data),
                )
                for listener in list(self._transmit_listeners):
                    self._call(listener, sent)

    def _call(self, callback: Callable[[_T], None], arg: _T) -> None:
        # A failing listener must not stop the node (claims and transfers go on).
        try:
            callback(arg)
        except Exception:
            self.listener_errors += 1
            _log.exception("fieldgrid node listener %r failed", callback)

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.bus.recv(self._tick_s)
            except (can.CanError, OSError) as exc:
                # kept for the caller's thread, which reports it (a thread's traceback would not)
                with self._changed:
                    self.failure = exc
                    self._changed.notify_all()
                return
            now = self._clock()
            with self._changed:
                frames = self.core.feed(msg, now) if msg is not None else []
                frames += self.core.tick(now)
                deliveries = self.core.deliveries()
                self._changed.notify_all()
            if msg is not None:
                for frame_listener in list(self._frame_listeners):
                    self._call(frame_listener, msg)
            self._transmit(frames)
            for delivery in deliveries:
                for listener in list(self._listeners):
                    self._call(listener, delivery)
                try:
                    self.queue.put_nowait(delivery)
                except queue.Full:
                    with self.lock:
                        self.core.counters.deliveries_dropped += 1
