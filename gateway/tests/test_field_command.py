"""The new field command's frame and the parsing of the ECU's acknowledgement."""

from __future__ import annotations

import can
import pytest

from fieldgrid.protocol import j1939
from fieldgrid.protocol.field_command import (
    REFUSALS,
    FieldAnswer,
    new_field_frame,
    parse_answer,
)

ECU = 0x80
GW = 0xA0


def ack(data: bytes, source: int = ECU) -> can.Message:
    return can.Message(arbitration_id=j1939.pack_id(6, j1939.PGN_ACKNOWLEDGEMENT, source),
                       is_extended_id=True, data=data)


def test_the_command_is_proprietary_a_to_the_ecu_with_command_4() -> None:
    msg = new_field_frame(GW, ECU)
    ident = j1939.unpack_id(msg.arbitration_id)
    assert (ident.pgn, ident.source, ident.destination, ident.priority) == (0xEF00, GW, ECU, 6)
    assert bytes(msg.data) == bytes([4, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF])


def test_an_ack_carries_the_archive_number() -> None:
    answer = parse_answer(ack(bytes([0, 4, 0x2A, 0x01, GW, 0x00, 0xEF, 0x00])), ecu=ECU,
                          commander=GW)
    assert answer == FieldAnswer(ECU, True, 0x12A, None)
    assert answer.text() == "new field started on ECU 0x80: the previous map is archive 298"


@pytest.mark.parametrize("reason", sorted(REFUSALS))
def test_a_nack_names_its_reason_in_words(reason: int) -> None:
    answer = parse_answer(ack(bytes([1, 4, reason, 0xFF, GW, 0x00, 0xEF, 0x00])), ecu=ECU,
                          commander=GW)
    assert answer is not None
    assert not answer.accepted
    assert answer.text() == (f"new field refused by ECU 0x80: {REFUSALS[reason]} "
                             f"(reason {reason})")


@pytest.mark.parametrize(("data", "source"), [
    (bytes([0, 4, 1, 0, 0xA1, 0x00, 0xEF, 0x00]), ECU),  # to another commander
    (bytes([0, 4, 1, 0, GW, 0x00, 0xEF, 0x00]), 0x81),  # from another node
    (bytes([0, 1, 1, 0, GW, 0x00, 0xEF, 0x00]), ECU),  # another command (a subscription)
    (bytes([0, 4, 1, 0, GW, 0x10, 0xFF, 0x00]), ECU),  # another PGN
    (bytes([3, 4, 1, 0, GW, 0x00, 0xEF, 0x00]), ECU),  # cannot respond: not ours
    (bytes([0, 4, 1, 0, GW, 0x00, 0xEF]), ECU),  # short
])
def test_other_acknowledgements_are_not_the_answer(data: bytes, source: int) -> None:
    assert parse_answer(ack(data, source), ecu=ECU, commander=GW) is None
