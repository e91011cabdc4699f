"""Prior tiles over the bus: FG_PriorTile, FG_PriorAck and the prior list (docs/maps.md).

* FG_PriorTile (gateway -> ECU): one whole tile file v1 of kind prior (magic ``FGTL``), or its
  run-length form (``FGTR``, :mod:`fieldgrid.maps.wire`), by TP / ETP on Proprietary A (PGN
  0xEF00) to the ECU; the ECU checks it, writes it (tmp, fsync, rename) and answers.
* FG_PriorAck (ECU -> the sender): one frame on 0xEF00, ``[0x30, result, layer, tx i16, ty
  i16, sequence]`` (:func:`decode_ack`; :data:`RESULTS` names the result byte).
* Prior list: FG_Command 5 ``[0x05, layer, start u32, max_entries u16]``
  (:func:`encode_list_command`); the ECU answers the requester by TP / ETP on 0xEF00 with the
  report (:func:`decode_report`): kind 0x31, layer, status, 0xFF, layer name CRC u32, total
  u32, start u32, count u16, then count x (tx i16, ty i16).

:func:`list_layer` pages through a layer's report, :func:`send_tile` delivers one tile and
waits for its ack, both on a running :class:`~fieldgrid.protocol.node.GatewayNode`.
"""

from __future__ import annotations

import contextlib
import queue
import struct
from dataclasses import dataclass

import can

from fieldgrid.errors import FieldgridError, MessageDecodeError
from fieldgrid.protocol import j1939
from fieldgrid.protocol.node import GatewayNode
from fieldgrid.protocol.summaries import PRIOR_ACK_CODE, PRIOR_REPORT_KIND
from fieldgrid.protocol.transport import ReassembledMessage
from fieldgrid.protocol.transport_tx import TransferState

CMD_PRIOR_LIST = 0x05
COMMAND_PRIORITY = 6
REPORT_HEADER_BYTES = 18
REPORT_MAX_ENTRIES = (16384 - REPORT_HEADER_BYTES) // 4
MAX_GLOBAL_LAYERS = 8
"""The ECU's [[global_map.layers]] at most (firmware/io/tile_store.h)."""

STORED = 0
BUSY = 8
RESULTS = {
    0: "stored",
    1: "corrupt (magic, version, size or CRC)",
    2: "unknown layer (no [[global_map.layers]] of the ECU has its name's CRC)",
    3: "wrong encoding or resolution for the ECU's layer",
    4: "another datum than the ECU's store (another field)",
    5: "no datum yet (the ECU's store is not open: no origin, no GNSS fix)",
    6: "store full (the layer's max_tiles)",
    7: "storage error on the ECU (nothing changed)",
    8: "busy",
    9: "not a prior tile (kind)",
    10: "tile index beyond int16",
}
"""FG_PriorAck's result byte, in words."""
RETRIED = {BUSY}
"""Results worth sending the tile again for."""

STATUS_OK = 0
STATUS_NO_LAYER = 1
STATUS_NO_DATUM = 2

_REPORT_HEAD = struct.Struct("<BBBBIIIH")
assert _REPORT_HEAD.size == REPORT_HEADER_BYTES


class PriorDeliveryError(FieldgridError):
    """A prior tile could not be delivered, or the ECU did not answer."""


@dataclass(frozen=True, slots=True)
class PriorAck:
    """The ECU's FG_PriorAck."""

    result: int
    layer: int
    tx: int
    ty: int
    sequence: int

    @property
    def text(self) -> str:
        """The result in words."""
        return RESULTS.get(self.result, f"result {self.result}")


@dataclass(frozen=True, slots=True)
class PriorReport:
    """One page of the ECU's prior list."""

    layer: int
    status: int
    layer_crc: int
    total: int
    start: int
    tiles: tuple[tuple[int, int], ...]


def encode_list_command(layer: int, start: int = 0, max_entries: int = 0) -> bytes:
    """FG_Command 5's 8 bytes."""
    return bytes((CMD_PRIOR_LIST, layer)) + start.to_bytes(4, "little") + \
        max_entries.to_bytes(2, "little")


def encode_ack(ack: PriorAck) -> bytes:
    """FG_PriorAck's 8 bytes (a fake ECU's, tests)."""
    return struct.pack("<BBBhhB", PRIOR_ACK_CODE, ack.result, ack.layer, ack.tx, ack.ty,
                       ack.sequence)


def decode_ack(data: bytes) -> PriorAck | None:
    """The ack in an 8-byte 0xEF00 frame, or None for any other frame."""
    if len(data) != 8 or data[0] != PRIOR_ACK_CODE:
        return None
    _, result, layer, tx, ty, seq = struct.unpack("<BBBhhB", data)
    return PriorAck(result, layer, tx, ty, seq)


def encode_report(report: PriorReport) -> bytes:
    """The report message (a fake ECU's, tests)."""
    head = _REPORT_HEAD.pack(PRIOR_REPORT_KIND, report.layer, report.status, 0xFF,
                             report.layer_crc, report.total, report.start, len(report.tiles))
    return head + b"".join(struct.pack("<hh", tx, ty) for tx, ty in report.tiles)


def decode_report(data: bytes) -> PriorReport:
    """The report in a reassembled 0xEF00 message.

    Raises:
        MessageDecodeError: not a report, or its count disagrees with its length.
    """
    if len(data) < REPORT_HEADER_BYTES or data[0] != PRIOR_REPORT_KIND:
        raise MessageDecodeError(f"prior report: {len(data)} bytes, kind "
                                 f"0x{data[0] if data else 0:02X}: not a prior list report")
    _, layer, status, _, crc, total, start, count = _REPORT_HEAD.unpack_from(data)
    if len(data) != REPORT_HEADER_BYTES + 4 * count:
        raise MessageDecodeError(f"prior report: {count} tiles in {len(data)} bytes")
    tiles = tuple(struct.iter_unpack("<hh", data[REPORT_HEADER_BYTES:]))
    return PriorReport(layer, status, crc, total, start, tiles)


def _command(source: int, ecu: int, data: bytes) -> can.Message:
    return can.Message(
        arbitration_id=j1939.pack_id(COMMAND_PRIORITY, j1939.PGN_PROPRIETARY_A, source, ecu),
        is_extended_id=True, data=data)


def find_ecu(node: GatewayNode, ecu: int | None, timeout: float) -> int:
    """Claim, then the ECU's address (``ecu``, or the one found within ``timeout``).

    Raises:
        PriorDeliveryError: no address or no ECU.
    """
    if not node.wait_claimed(timeout=2.0):
        problem = node.core.problem
        raise PriorDeliveryError("the gateway could not claim an address on the bus"
                                 + (f": {problem}" if problem else ""))
    target = ecu if ecu is not None else node.wait_ecu(timeout)
    if target is None:
        raise PriorDeliveryError(f"no ECU seen on the bus within {timeout:g} s")
    return target


def list_layer(node: GatewayNode, ecu: int, layer: int, *, timeout: float = 3.0,
               page: int = 0) -> tuple[PriorReport, set[tuple[int, int]]]:
    """Every tile the ECU's global layer ``layer`` holds: its first report and the tiles.

    Pages until ``total`` tiles came (or a page is empty). ``page``: at most so many tiles a
    report (0: as many as fit).

    Raises:
        PriorDeliveryError: no report within ``timeout`` (each page, asked twice).
    """
    me = node.address
    assert me is not None
    reports: queue.Queue[PriorReport] = queue.Queue()

    def on_delivery(d: object) -> None:
        if (isinstance(d, ReassembledMessage) and d.pgn == j1939.PGN_PROPRIETARY_A
                and d.source == ecu and d.destination == me
                and d.data[:1] == bytes((PRIOR_REPORT_KIND,))):
            with contextlib.suppress(MessageDecodeError):
                reports.put(decode_report(d.data))

    node.add_listener(on_delivery)
    try:
        tiles: set[tuple[int, int]] = set()
        first: PriorReport | None = None
        start = 0
        while True:
            got = None
            for _ in range(2):
                node.send(_command(me, ecu, encode_list_command(layer, start, page)))
                try:
                    while True:
                        r = reports.get(timeout=timeout)
                        if r.layer == layer and r.start == start:
                            got = r
                            break
                except queue.Empty:
                    continue
                break
            if got is None:
                raise PriorDeliveryError(
                    f"ECU 0x{ecu:02X} did not answer the prior list of layer {layer} (from "
                    f"{start}) within {timeout:g} s")
            first = first or got
            tiles.update(got.tiles)
            start += len(got.tiles)
            if got.status != STATUS_OK or not got.tiles or start >= got.total:
                return first, tiles
    finally:
        node.remove_listener(on_delivery)


def send_tile(node: GatewayNode, ecu: int, data: bytes, *, timeout: float = 5.0) -> PriorAck:
    """Deliver one FG_PriorTile by TP / ETP and wait for its ack (no retries: the caller's).

    ``data``: a tile file or its run-length form (:mod:`fieldgrid.maps.wire`).

    Raises:
        PriorDeliveryError: the transfer aborted, or went ``timeout`` without a control frame
            from the ECU (a CTS, a hold, the EoMA), or no ack within ``timeout``.
    """
    me = node.address
    assert me is not None
    tx = int.from_bytes(data[20:24], "little", signed=True)
    ty = int.from_bytes(data[24:28], "little", signed=True)
    acks: queue.Queue[PriorAck] = queue.Queue()

    def on_frame(msg: can.Message) -> None:
        if not msg.is_extended_id:
            return
        ident = j1939.unpack_id(msg.arbitration_id & 0x1FFFFFFF)
        if ident.pgn == j1939.PGN_PROPRIETARY_A and ident.source == ecu and \
                ident.destination == me:
            ack = decode_ack(bytes(msg.data))
            if ack is not None:
                acks.put(ack)

    node.add_frame_listener(on_frame)
    try:
        node.start_transfer(j1939.PGN_PROPRIETARY_A, ecu, data)
        with node.lock:
            heard = node.core.sender.frames_received
        while True:
            # The ECU may hold the transfer with CTS(0) repeated every 0.5 s while its share of
            # the bus is spent: a transfer is waited for as long as the ECU keeps answering
            # within ``timeout`` (the sender's own T3 / T4 end it when the ECU goes silent).
            state = node.wait_transfer(timeout)
            with node.lock:
                before, heard = heard, node.core.sender.frames_received
            if state is not TransferState.SENDING or heard == before:
                break
        if state is TransferState.SENDING:
            with node.lock:
                node.core.sender.cancel()
            raise PriorDeliveryError(f"tile ({tx}, {ty}): the transfer stalled (nothing from "
                                     f"ECU 0x{ecu:02X} for {timeout:g} s)")
        if state is TransferState.ABORTED:
            with node.lock:
                reason = node.core.sender.abort_reason
            # A refused tile's ack can come with the abort's place taken: look for it first.
            try:
                return acks.get(timeout=0.2)
            except queue.Empty:
                raise PriorDeliveryError(f"tile ({tx}, {ty}): the transfer was aborted "
                                         f"(reason {reason})") from None
        while True:
            try:
                ack = acks.get(timeout=timeout)
            except queue.Empty:
                raise PriorDeliveryError(f"tile ({tx}, {ty}): no FG_PriorAck from ECU "
                                         f"0x{ecu:02X} within {timeout:g} s") from None
            if (ack.tx, ack.ty) == (tx, ty) or ack.result != STORED:
                return ack
    finally:
        node.remove_frame_listener(on_frame)
