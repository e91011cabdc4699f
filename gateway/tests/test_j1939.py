"""29-bit id and NAME codecs."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fieldgrid.protocol import j1939
from fieldgrid.protocol.messages import MessageCodec

priorities = st.integers(0, 7)
addresses = st.integers(0, 255)


@given(priorities, st.integers(0, 3), st.integers(0, 239), addresses, addresses)
def test_pdu1_round_trip(prio: int, dp: int, pf: int, dest: int, sa: int) -> None:
    pgn = (dp << 16) | (pf << 8)
    can_id = j1939.pack_id(prio, pgn, sa, dest)
    assert can_id < 1 << 29
    assert j1939.unpack_id(can_id) == j1939.J1939Id(prio, pgn, sa, dest)
    assert (can_id >> 8) & 0xFF == dest


@given(priorities, st.integers(0, 3), st.integers(240, 255), addresses, addresses)
def test_pdu2_round_trip(prio: int, dp: int, pf: int, ge: int, sa: int) -> None:
    pgn = (dp << 16) | (pf << 8) | ge
    can_id = j1939.pack_id(prio, pgn, sa)
    decoded = j1939.unpack_id(can_id)
    assert decoded == j1939.J1939Id(prio, pgn, sa, j1939.GLOBAL_ADDRESS)
    assert decoded.pack() == can_id


@given(st.integers(0, (1 << 29) - 1))
def test_unpack_pack_is_identity(can_id: int) -> None:
    assert j1939.unpack_id(can_id).pack() == can_id


@pytest.mark.parametrize(
    ("can_id", "expected"),
    [
        (0x0CFE48F0, j1939.J1939Id(3, 0xFE48, 0xF0, 0xFF)),
        (0x09F1121C, j1939.J1939Id(2, 127250, 0x1C, 0xFF)),
        (0x0CCBFF86, j1939.J1939Id(3, 0xCB00, 0x86, 0xFF)),
        (0x18EEFF80, j1939.J1939Id(6, 0xEE00, 0x80, 0xFF)),
        (0x18EA8086, j1939.J1939Id(6, 0xEA00, 0x86, 0x80)),
        (0x1CFF1180, j1939.J1939Id(7, 0xFF11, 0x80, 0xFF)),
    ],
)
def test_known_ids(can_id: int, expected: j1939.J1939Id) -> None:
    assert j1939.unpack_id(can_id) == expected
    assert expected.pack() == can_id


def test_pgn_constants_match_dbc(codec: MessageCodec) -> None:
    assert codec.pgn("WheelBasedSpeedDistance") == j1939.PGN_WBSD
    assert codec.pgn("VehicleHeading") == j1939.PGN_VEHICLE_HEADING == 0x1F112
    assert codec.pgn("ProcessData") == j1939.PGN_PROCESS_DATA
    assert codec.pgn("AddressClaimed") == j1939.PGN_ADDRESS_CLAIMED
    assert codec.pgn("Request") == j1939.PGN_REQUEST
    assert codec.pgn("Heartbeat") == j1939.PGN_HEARTBEAT
    assert codec.pgn("FG_ProcessedAreaStatus") == j1939.PGN_FG_PROCESSED_AREA_STATUS
    assert codec.pgn("FG_Diagnostics") == j1939.PGN_FG_DIAGNOSTICS


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((8, 0xFE48, 0), "priority"),
        ((3, 1 << 18, 0), "pgn"),
        ((3, 0xFE48, 256), "source"),
        ((3, 0xCB01, 0), "zero PS"),
        ((3, 0xFE48, 0, 0x80), "broadcast only"),
    ],
)
def test_pack_rejects(args: tuple[int, ...], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        j1939.pack_id(*args)


def test_unpack_rejects_more_than_29_bits() -> None:
    with pytest.raises(ValueError, match="29 bits"):
        j1939.unpack_id(1 << 29)


names = st.builds(
    j1939.Name,
    identity_number=st.integers(0, (1 << 21) - 1),
    manufacturer_code=st.integers(0, (1 << 11) - 1),
    ecu_instance=st.integers(0, 7),
    function_instance=st.integers(0, 31),
    function=st.integers(0, 255),
    reserved=st.integers(0, 1),
    vehicle_system=st.integers(0, 127),
    vehicle_system_instance=st.integers(0, 15),
    industry_group=st.integers(0, 7),
    arbitrary_address_capable=st.integers(0, 1),
)


@given(names)
def test_name_round_trip(name: j1939.Name) -> None:
    assert j1939.Name.unpack(name.pack()) == name
    assert j1939.Name.from_bytes(name.to_bytes()) == name
    assert j1939.Name.from_signals(name.to_signals()) == name


@given(names)
def test_name_layout_matches_dbc(name: j1939.Name) -> None:
    codec = MessageCodec()
    decoded = codec.message("AddressClaimed").decode(name.to_bytes(), decode_choices=False)
    assert decoded == name.to_signals()


@given(st.integers(0, (1 << 64) - 1))
def test_name_from_any_64_bit_value(value: int) -> None:
    assert j1939.Name.unpack(value).pack() == value


def test_name_known_bits() -> None:
    name = j1939.Name(identity_number=1, industry_group=2, arbitrary_address_capable=1)
    assert name.pack() == (1 << 63) | (2 << 60) | 1
    assert name.to_bytes() == bytes([1, 0, 0, 0, 0, 0, 0, 0xA0])


def test_name_rejects_out_of_range() -> None:
    with pytest.raises(ValueError, match="function"):
        j1939.Name(function=256)
    with pytest.raises(ValueError, match="8 bytes"):
        j1939.Name.from_bytes(b"\x00" * 7)
