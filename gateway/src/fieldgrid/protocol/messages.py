"""DBC-driven encode/decode of fieldgrid's J1939 messages (cantools over ``dbc/fieldgrid.dbc``).

Two messages may share a PGN when one of them has a fixed code in byte 0 (a signal at bit 0,
8 bits, whose range is one value: FG_PriorAck's ``AckCode`` 0x30 beside FG_Command on
0xEF00); a frame with that byte is that message, any other the PGN's other message.

Messages are looked up by PGN: the source address is ignored, and for PDU1 messages the
destination byte is not part of the PGN. Encoding pads unused bits with 1s (J1939 "not
available") and checks every value against the DBC's range.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import cantools
import cantools.database

from fieldgrid.errors import MessageDecodeError, MessageEncodeError, UnknownMessageError
from fieldgrid.protocol import j1939
from fieldgrid.protocol.dbc import dbc_path

SignalValue = int | float | str
Signals = dict[str, SignalValue]


@dataclass(frozen=True, slots=True)
class DecodedFrame:
    """One decoded frame: DBC message name, signals and the J1939 addressing it came with."""

    name: str
    signals: Signals
    id: j1939.J1939Id
    timestamp: float

    @property
    def source(self) -> int:
        """Source address of the frame."""
        return self.id.source


@functools.cache
def _load(path: str) -> Any:
    return cantools.database.load_file(path, strict=True)


def _fixed_code(message: Any) -> int | None:
    """Byte 0's one value, when the message's signal at bit 0 (8 bits) has a range of one."""
    for sig in message.signals:
        if (sig.start == 0 and sig.length == 8 and not sig.is_multiplexer
                and sig.minimum is not None and sig.minimum == sig.maximum):
            return int(sig.minimum)
    return None


class MessageCodec:
    """Encoder/decoder for the messages of one DBC.

    Construction parses the DBC (cached per path); lookups are dict accesses.

    Raises (constructor):
        DbcNotFoundError: no path given and :func:`fieldgrid.protocol.dbc.dbc_path` finds none.
        cantools errors (``cantools.database.UnsupportedDatabaseFormatError``) for a bad DBC.
    """

    def __init__(self, path: str | Path | None = None) -> None:
        """Load the DBC at ``path`` (default: :func:`fieldgrid.protocol.dbc.dbc_path`)."""
        self.path = Path(path) if path is not None else dbc_path()
        self.db: Any = _load(str(self.path))
        self._by_pgn: dict[int, Any] = {}
        self._by_code: dict[tuple[int, int], Any] = {}
        """(PGN, byte 0) -> the message with that fixed code."""
        self._by_name: dict[str, Any] = {}
        for message in self.db.messages:
            ident = j1939.unpack_id(message.frame_id)
            code = _fixed_code(message)
            if code is not None:
                self._by_code[(ident.pgn, code)] = message
                self._by_pgn.setdefault(ident.pgn, message)
            else:
                self._by_pgn[ident.pgn] = message
            self._by_name[message.name] = message

    @property
    def names(self) -> list[str]:
        """Names of every message in the DBC, in file order."""
        return list(self._by_name)

    def message(self, name: str) -> Any:
        """Return the cantools message ``name``. Raises UnknownMessageError."""
        try:
            return self._by_name[name]
        except KeyError:
            raise UnknownMessageError(f"no message {name!r} in {self.path.name}") from None

    def default_id(self, name: str) -> j1939.J1939Id:
        """Priority, PGN, source and destination as written in the DBC for ``name``."""
        return j1939.unpack_id(self.message(name).frame_id)

    def pgn(self, name: str) -> int:
        """PGN of message ``name``. Raises UnknownMessageError."""
        return self.default_id(name).pgn

    def name_of_pgn(self, pgn: int) -> str | None:
        """DBC message name for ``pgn``, or None."""
        message = self._by_pgn.get(pgn)
        return None if message is None else str(message.name)

    def decode_frame(
        self, msg: can.Message, *, decode_choices: bool = False, allow_truncated: bool = False
    ) -> DecodedFrame | None:
        """Decode ``msg`` by its PGN.

        Returns None for a standard (11-bit) frame, a remote/error frame or a PGN that the
        DBC does not define.

        Raises:
            MessageDecodeError: the PGN is known but the payload does not decode (too short
                unless ``allow_truncated``, or an unknown multiplexer value).
        """
        if not msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
            return None
        ident = j1939.unpack_id(msg.arbitration_id & 0x1FFFFFFF)
        message = self._by_pgn.get(ident.pgn)
        if message is None:
            return None
        if self._by_code and len(msg.data) > 0:
            message = self._by_code.get((ident.pgn, msg.data[0]), message)
        try:
            signals = message.decode(
                bytes(msg.data),
                decode_choices=decode_choices,
                allow_truncated=allow_truncated,
            )
        except (cantools.database.DecodeError, ValueError, KeyError) as exc:
            raise MessageDecodeError(f"{message.name} from 0x{ident.source:02X}: {exc}") from exc
        return DecodedFrame(message.name, dict(signals), ident, float(msg.timestamp))

    def decode(self, msg: can.Message) -> tuple[str, Signals] | None:
        """Decode ``msg`` to ``(message name, signals)``; None when not a DBC message.

        Raises:
            MessageDecodeError: as :meth:`decode_frame`.
        """
        frame = self.decode_frame(msg)
        return None if frame is None else (frame.name, frame.signals)

    def encode(
        self,
        name: str,
        signals: Mapping[str, SignalValue],
        *,
        source: int | None = None,
        destination: int = j1939.GLOBAL_ADDRESS,
        priority: int | None = None,
        scaling: bool = True,
        strict: bool = True,
    ) -> can.Message:
        """Encode message ``name`` into an extended :class:`can.Message`.

        Args:
            name: DBC message name.
            signals: physical values of every signal (for multiplexed messages: the
                multiplexer and the signals it selects).
            source: source address; default the DBC's.
            destination: for PDU1 messages; must stay ``GLOBAL_ADDRESS`` for PDU2.
            priority: 0..7; default the DBC's.
            scaling: False to pass raw integers instead of physical values.
            strict: False to skip the DBC range check (needed to send "not available"
                raw values such as 0x7FFF that lie outside a signal's physical range).

        Raises:
            UnknownMessageError: ``name`` is not in the DBC.
            MessageEncodeError: a signal is missing or out of range.
            ValueError: an address or priority out of range, or a destination for PDU2.
        """
        message = self.message(name)
        default = j1939.unpack_id(message.frame_id)
        can_id = j1939.pack_id(
            default.priority if priority is None else priority,
            default.pgn,
            default.source if source is None else source,
            destination,
        )
        try:
            data = message.encode(signals, scaling=scaling, padding=True, strict=strict)
        except (cantools.database.EncodeError, KeyError, ValueError) as exc:
            raise MessageEncodeError(f"{name}: {exc}") from exc
        return can.Message(arbitration_id=can_id, is_extended_id=True, data=data)
