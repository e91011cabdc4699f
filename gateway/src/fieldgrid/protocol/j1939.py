"""SAE J1939 / ISO 11783 identifiers: 29-bit CAN id, PGN and NAME.

The 29-bit identifier is ``priority(3) EDP(1) DP(1) PF(8) PS(8) SA(8)``. PF < 240 is PDU1:
PS is the destination address and is *not* part of the PGN (the PGN's low byte is 0).
PF >= 240 is PDU2: PS is the group extension, part of the PGN, and the frame is a broadcast.

All functions are pure and constant time. Values outside their field raise ``ValueError``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from fieldgrid.errors import InvalidValueError

# --- addresses -------------------------------------------------------------------------
NULL_ADDRESS = 0xFE
"""Source address of an "address claimed" that means *cannot claim*."""
GLOBAL_ADDRESS = 0xFF
"""Destination address "all nodes"."""

# --- PGNs (J1939-71, ISO 11783-7) ---------------------------------------------------------------
PGN_ACKNOWLEDGEMENT = 0xE800
PGN_REQUEST = 0xEA00
PGN_TP_DT = 0xEB00
PGN_TP_CM = 0xEC00
PGN_ADDRESS_CLAIMED = 0xEE00
PGN_PROPRIETARY_A = 0xEF00
PGN_ETP_DT = 0xC700
PGN_ETP_CM = 0xC800
PGN_PROCESS_DATA = 0xCB00
PGN_HEARTBEAT = 0xF0E4
PGN_MSS = 0xF022
PGN_DM1 = 0xFECA
PGN_WBSD = 0xFE48
PGN_GBSD = 0xFE49
PGN_VEHICLE_HEADING = 127250  # 0x1F112, NMEA 2000
PGN_POSITION_RAPID = 129025
PGN_COG_SOG_RAPID = 129026
PGN_FG_PROCESSED_AREA_STATUS = 0xFF10
PGN_FG_DIAGNOSTICS = 0xFF11
PGN_FG_BUS_HEALTH = 0xFF12
PGN_FG_LAYER_STATS = 0xFF13
PGN_FG_CYCLE_HEALTH = 0xFF14
PGN_FG_SECTION_HINTS = 0xFF15
PGN_FG_MACHINE_POSE = 0xFF16
PGN_FG_MAP_INTEGRITY = 0xFF17
PGN_FG_INPUT_TRUST = 0xFF18
PGN_FG_LAYER_REFUSED = 0xFF19
PGN_FG_MAP_SCHEDULE = 0xFF1A

PDU2_THRESHOLD = 240
MAX_PGN = 0x3FFFF
MAX_PRIORITY = 7

# --- process data DDIs -----------------------------------------------------------------
DDI_ACTUAL_WORKING_WIDTH = 67
DDI_ACTUAL_WORK_STATE = 141
DDI_ACTUAL_CONDENSED_WORK_STATE_1_16 = 161

# --- industry groups -------------------------------------------------------------------
INDUSTRY_GROUP_AGRICULTURE = 2


def _check(name: str, value: int, bits: int) -> None:
    if not 0 <= value < (1 << bits):
        raise InvalidValueError(f"{name}={value!r} does not fit in {bits} bits")


def is_pdu1(pgn: int) -> bool:
    """True when ``pgn`` is PDU1 (destination specific), i.e. PF < 240."""
    return ((pgn >> 8) & 0xFF) < PDU2_THRESHOLD


@dataclass(frozen=True, slots=True)
class J1939Id:
    """A decoded 29-bit J1939 identifier.

    ``pgn`` never contains a destination; ``destination`` is PS for PDU1 and
    :data:`GLOBAL_ADDRESS` for PDU2.
    """

    priority: int
    pgn: int
    source: int
    destination: int = GLOBAL_ADDRESS

    def pack(self) -> int:
        """Return the 29-bit CAN id. Raises ``ValueError`` like :func:`pack_id`."""
        return pack_id(self.priority, self.pgn, self.source, self.destination)


def pack_id(priority: int, pgn: int, source: int, destination: int = GLOBAL_ADDRESS) -> int:
    """Build a 29-bit CAN identifier.

    Args:
        priority: 0 (highest) .. 7.
        pgn: 18-bit PGN. For PDU1 its low byte must be 0 (the destination goes in
            ``destination``).
        source: source address 0..255.
        destination: destination address for PDU1; for PDU2 only ``GLOBAL_ADDRESS`` is allowed.

    Raises:
        ValueError: a field is out of range, a PDU1 PGN has a non-zero low byte, or a PDU2
            PGN is given a specific destination.
    """
    _check("priority", priority, 3)
    _check("pgn", pgn, 18)
    _check("source", source, 8)
    _check("destination", destination, 8)
    if is_pdu1(pgn):
        if pgn & 0xFF:
            raise InvalidValueError(f"PDU1 PGN 0x{pgn:05X} must have a zero PS byte")
        ps = destination
    else:
        if destination != GLOBAL_ADDRESS:
            raise InvalidValueError(f"PDU2 PGN 0x{pgn:05X} is broadcast only (destination 0xFF)")
        ps = pgn & 0xFF
    return (priority << 26) | ((pgn & 0x3FF00) << 8) | (ps << 8) | source


def unpack_id(can_id: int) -> J1939Id:
    """Split a 29-bit CAN identifier into priority, PGN, source and destination.

    Raises:
        ValueError: ``can_id`` does not fit in 29 bits.
    """
    _check("can_id", can_id, 29)
    priority = (can_id >> 26) & 0x7
    edp_dp_pf = (can_id >> 16) & 0x3FF
    ps = (can_id >> 8) & 0xFF
    source = can_id & 0xFF
    if (edp_dp_pf & 0xFF) < PDU2_THRESHOLD:
        return J1939Id(priority, edp_dp_pf << 8, source, ps)
    return J1939Id(priority, (edp_dp_pf << 8) | ps, source, GLOBAL_ADDRESS)


def pgn_of(can_id: int) -> int:
    """PGN of a 29-bit id (PDU1 without destination). Raises ``ValueError`` like unpack_id."""
    return unpack_id(can_id).pgn


# --- NAME (J1939-81), bit layout as in the DBC message AddressClaimed --------------------
_NAME_FIELDS: tuple[tuple[str, int, int], ...] = (
    # (attribute, start bit, length)
    ("identity_number", 0, 21),
    ("manufacturer_code", 21, 11),
    ("ecu_instance", 32, 3),
    ("function_instance", 35, 5),
    ("function", 40, 8),
    ("reserved", 48, 1),
    ("vehicle_system", 49, 7),
    ("vehicle_system_instance", 56, 4),
    ("industry_group", 60, 3),
    ("arbitrary_address_capable", 63, 1),
)


@dataclass(frozen=True, slots=True)
class Name:
    """A J1939-81 NAME (64 bits, sent little-endian as the address-claimed payload).

    A lower packed NAME wins an address contention.
    """

    identity_number: int = 0
    manufacturer_code: int = 0
    ecu_instance: int = 0
    function_instance: int = 0
    function: int = 0
    reserved: int = 0
    vehicle_system: int = 0
    vehicle_system_instance: int = 0
    industry_group: int = 0
    arbitrary_address_capable: int = 0

    def __post_init__(self) -> None:
        """Validate every field. Raises ``ValueError`` when one does not fit."""
        for attr, _start, length in _NAME_FIELDS:
            _check(attr, int(getattr(self, attr)), length)

    def pack(self) -> int:
        """Return the NAME as a 64-bit integer."""
        value = 0
        for attr, start, _length in _NAME_FIELDS:
            value |= int(getattr(self, attr)) << start
        return value

    def to_bytes(self) -> bytes:
        """Return the 8-byte little-endian address-claimed payload."""
        return self.pack().to_bytes(8, "little")

    @classmethod
    def unpack(cls, value: int) -> Name:
        """Build a NAME from its 64-bit integer. Raises ``ValueError`` if it exceeds 64 bits."""
        _check("name", value, 64)
        fields = {
            attr: (value >> start) & ((1 << length) - 1) for attr, start, length in _NAME_FIELDS
        }
        return cls(**fields)

    @classmethod
    def from_bytes(cls, data: bytes | bytearray) -> Name:
        """Build a NAME from the 8-byte payload. Raises ``ValueError`` if not 8 bytes."""
        if len(data) != 8:
            raise InvalidValueError(f"a NAME is 8 bytes, got {len(data)}")
        return cls.unpack(int.from_bytes(bytes(data), "little"))

    def to_signals(self) -> dict[str, int]:
        """Signal dict for the DBC message ``AddressClaimed``."""
        return {_SIGNAL_OF[attr]: int(getattr(self, attr)) for attr, _s, _l in _NAME_FIELDS}

    @classmethod
    def from_signals(cls, signals: Mapping[str, int | float | str]) -> Name:
        """Build a NAME from decoded ``AddressClaimed`` signals.

        Raises:
            KeyError: a signal is missing.
            ValueError: a value does not fit its field.
        """
        return cls(**{attr: int(signals[_SIGNAL_OF[attr]]) for attr, _s, _l in _NAME_FIELDS})

    def __str__(self) -> str:
        """Hex NAME plus the fields an operator reads."""
        return (
            f"0x{self.pack():016X} (ig {self.industry_group}, fn {self.function}, "
            f"mfr {self.manufacturer_code}, id {self.identity_number}"
            f"{', AAC' if self.arbitrary_address_capable else ''})"
        )


_SIGNAL_OF = {
    "identity_number": "IdentityNumber",
    "manufacturer_code": "ManufacturerCode",
    "ecu_instance": "EcuInstance",
    "function_instance": "FunctionInstance",
    "function": "Function",
    "reserved": "NameReserved",
    "vehicle_system": "VehicleSystem",
    "vehicle_system_instance": "VehicleSystemInstance",
    "industry_group": "IndustryGroup",
    "arbitrary_address_capable": "ArbitraryAddressCapable",
}


class AddressTable:
    """Who holds which address, from the AddressClaimed frames heard (J1939-81).

    The one record of claims for the gateway node, the monitor and a log's export. A NAME
    claimed at a new address leaves its old one (it moved); a claim from the null address
    (cannot claim) frees every address of its NAME. Cost: O(addresses held) per claim, at most
    :data:`NULL_ADDRESS` entries.
    """

    def __init__(self) -> None:
        """No claim heard yet."""
        self._names: dict[int, Name] = {}

    def claim(self, source: int, name: Name) -> None:
        """Record ``name`` claimed from ``source`` (254: it cannot claim; 255 is no source)."""
        if source > NULL_ADDRESS:
            return
        for address in [a for a, n in self._names.items() if n == name and a != source]:
            del self._names[address]
        if source < NULL_ADDRESS:
            self._names[source] = name

    def get(self, address: int | None) -> Name | None:
        """The NAME holding ``address`` (None: no claim heard there, or no address)."""
        return None if address is None else self._names.get(address)

    def address_of(self, name: Name) -> int | None:
        """Where ``name`` was last claimed (None: nowhere, or it cannot claim)."""
        return next((a for a, n in self._names.items() if n == name), None)

    def as_dict(self) -> dict[int, Name]:
        """Address -> NAME, a copy."""
        return dict(self._names)

    def __contains__(self, address: object) -> bool:
        """True when a claim holds ``address``."""
        return address in self._names
