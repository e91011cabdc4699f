"""The new field command: the ECU archives its processed-area map and starts an empty one.

The command is the Proprietary A command 0x04 (PGN 0xEF00 to the ECU, bytes 1-7 0xFF; the
DBC's ``FG_FieldCommand``). The ECU answers with one J1939 acknowledgement (PGN 0xE800 to the
global address) of PGN 0xEF00 naming the commander in byte 4, group function 0x04 in byte 1:

* ACK (control 0): bytes 2-3 the number of the archive it wrote (docs/messages.md);
* NACK (control 1): byte 2 the reason (:data:`REFUSALS`).
"""

from __future__ import annotations

import queue
from dataclasses import dataclass

import can

from fieldgrid.errors import FieldgridError
from fieldgrid.protocol import j1939
from fieldgrid.protocol.node import GatewayNode

NEW_FIELD = 0x04
"""Command byte of "start a new field" (0x01..0x03 are the tile subscriptions)."""
COMMAND_PRIORITY = 6
ACK = 0
NACK = 1

REFUSALS = {
    1: "the machine is moving (faster than storage.new_field_max_speed_mps)",
    2: "busy: the previous field is still being archived",
    3: "the ECU's storage is failing: nothing changed",
    4: "the ECU keeps no map on disk (storage.enabled = false)",
    5: "the archive could not be written: the new field has started, the old map stays the "
    "current one on the ECU's disk until a retry succeeds",
}
"""The NACK's reason byte, in words."""


class NoAnswerError(FieldgridError):
    """The ECU did not acknowledge the command in time (or was not found)."""


@dataclass(frozen=True)
class FieldAnswer:
    """The ECU's acknowledgement of a new field command."""

    ecu: int
    accepted: bool
    archive: int | None
    """ACK: the number of the archive holding the previous field."""
    reason: int | None
    """NACK: the reason byte."""

    def text(self) -> str:
        """One line for the operator."""
        if self.accepted:
            return (
                f"new field started on ECU 0x{self.ecu:02X}: the previous map is archive "
                f"{self.archive}"
            )
        words = REFUSALS.get(self.reason or 0, "unknown reason")
        return f"new field refused by ECU 0x{self.ecu:02X}: {words} (reason {self.reason})"


def new_field_frame(source: int, ecu: int) -> can.Message:
    """The command frame from ``source`` to ``ecu``."""
    return can.Message(
        arbitration_id=j1939.pack_id(COMMAND_PRIORITY, j1939.PGN_PROPRIETARY_A, source, ecu),
        is_extended_id=True,
        data=bytes([NEW_FIELD]) + b"\xff" * 7,
    )


def parse_answer(msg: can.Message, *, ecu: int, commander: int) -> FieldAnswer | None:
    """The ECU's answer to ``commander``'s new field command, or None for any other frame."""
    if not msg.is_extended_id or len(msg.data) != 8:
        return None
    ident = j1939.unpack_id(msg.arbitration_id)
    data = bytes(msg.data)
    if (
        ident.pgn != j1939.PGN_ACKNOWLEDGEMENT
        or ident.source != ecu
        or data[1] != NEW_FIELD
        or data[4] != commander
        or int.from_bytes(data[5:8], "little") != j1939.PGN_PROPRIETARY_A
        or data[0] not in (ACK, NACK)
    ):
        return None
    if data[0] == ACK:
        return FieldAnswer(ecu, True, int.from_bytes(data[2:4], "little"), None)
    return FieldAnswer(ecu, False, None, data[2])


def start_new_field(node: GatewayNode, *, ecu: int | None, timeout: float) -> FieldAnswer:
    """Send the new field command from ``node`` and wait for the ECU's answer.

    ``ecu`` None: the ECU the node finds. ``timeout`` bounds the wait for the ECU and for the
    answer, each.

    Raises:
        NoAnswerError: no address, no ECU seen, or no answer within the timeout.
    """
    if not node.wait_claimed(timeout=2.0):
        raise NoAnswerError("the gateway could not claim an address on the bus")
    target = ecu if ecu is not None else node.wait_ecu(timeout)
    if target is None:
        raise NoAnswerError(f"no ECU seen on the bus within {timeout:g} s")
    commander = node.address
    assert commander is not None  # claimed
    answers: queue.Queue[FieldAnswer] = queue.Queue()

    def on_frame(msg: can.Message) -> None:
        answer = parse_answer(msg, ecu=target, commander=commander)
        if answer is not None:
            answers.put(answer)

    node.add_frame_listener(on_frame)
    node.bus.send(new_field_frame(commander, target))
    try:
        return answers.get(timeout=timeout)
    except queue.Empty:
        raise NoAnswerError(
            f"ECU 0x{target:02X} did not answer the new field command within {timeout:g} s"
        ) from None
