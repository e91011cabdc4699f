"""The new field command's frame and the parsing of the ECU's acknowledgement."""

from __future__ import annotations

import threading

import can
import pytest

from fieldgrid.cli import main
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


class FakeEcu:
    """An ECU at 0x80 on a python-can virtual bus: status frames, and ``answer`` to a command."""

    def __init__(self, channel: str, answer: bytes | None) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.answer = answer
        self.commands: list[can.Message] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        status = can.Message(arbitration_id=j1939.pack_id(6, 0xFF10, ECU), is_extended_id=True,
                             data=bytes(8))
        while not self._stop.is_set():
            self.bus.send(status)
            msg = self.bus.recv(0.05)
            if msg is None or j1939.unpack_id(msg.arbitration_id).pgn != 0xEF00:
                continue
            self.commands.append(msg)
            if self.answer is not None:
                commander = j1939.unpack_id(msg.arbitration_id).source
                data = self.answer[:4] + bytes([commander]) + self.answer[5:]
                self.bus.send(ack(data))

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self.bus.shutdown()


@pytest.mark.parametrize(("answer", "code", "line"), [
    (bytes([0, 4, 7, 0, 0, 0x00, 0xEF, 0x00]), 0,
     "new field started on ECU 0x80: the previous map is archive 7"),
    (bytes([1, 4, 1, 0xFF, 0, 0x00, 0xEF, 0x00]), 1,
     f"new field refused by ECU 0x80: {REFUSALS[1]} (reason 1)"),
])
def test_field_new_prints_the_answer_and_exits_by_it(
        answer: bytes, code: int, line: str, capsys: pytest.CaptureFixture[str]) -> None:
    ecu = FakeEcu("field-new", answer)
    try:
        assert main(["field", "new", "-i", "virtual", "-c", "field-new", "--timeout", "2"]) == code
    finally:
        ecu.close()
    assert capsys.readouterr().out == line + "\n"
    assert len(ecu.commands) == 1
    ident = j1939.unpack_id(ecu.commands[0].arbitration_id)
    assert ident.destination == ECU
    assert bytes(ecu.commands[0].data) == bytes([4]) + b"\xff" * 7


def test_field_new_without_an_answer_fails_with_one_line(
        capsys: pytest.CaptureFixture[str]) -> None:
    ecu = FakeEcu("field-silent", None)
    try:
        assert main(["field", "new", "-i", "virtual", "-c", "field-silent", "--timeout",
                     "0.5"]) == 1
    finally:
        ecu.close()
    err = capsys.readouterr().err
    assert err == ("fieldgrid field: error: ECU 0x80 did not answer the new field command "
                   "within 0.5 s\n")


def test_field_new_without_an_ecu_fails_with_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["field", "new", "-i", "virtual", "-c", "field-empty", "--timeout", "0.3"]) == 1
    err = capsys.readouterr().err
    assert err == "fieldgrid field: error: no ECU seen on the bus within 0.3 s\n"
