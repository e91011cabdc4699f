"""The ECU's configuration over SDO: a ``canopen`` RemoteNode with the shipped EDS.

:class:`EcuConfig` reads keys, unlocks (2F00h sub 1) and writes them, and turns the SDO
client's errors into :class:`~fieldgrid.errors.FieldgridError` lines: a node that does not
answer names its id and the bus, an abort code comes in words (docs/canopen.md).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import can
import canopen

from fieldgrid.errors import FieldgridError
from fieldgrid.protocol.config_objects import (
    PRODUCT_CODE,
    RESTART_SUB,
    UNLOCK_SUB,
    ConfigKey,
    Value,
    abort_words,
    config_keys,
)
from fieldgrid.protocol.eds import UNLOCK_INDEX, UNLOCK_KEY, eds_path

UNLOCK_REFRESH_S = 5.0
"""Unlock again before a write this long after the last unlock: half the shortest
canopen.unlock_timeout_s (10 s), so a long load never runs into the lock."""


class NoAnswerError(FieldgridError):
    """The node did not answer an SDO request in time."""


class RefusedError(FieldgridError):
    """The ECU answered a request with an abort code."""

    def __init__(self, what: str, code: int, key: ConfigKey | None = None) -> None:
        """``what`` names the request (``pose.max_speed_mps = 50``)."""
        super().__init__(f"{what}: refused: {abort_words(code, key)}")
        self.code = code
        self.words = abort_words(code, key)


@dataclass(frozen=True)
class WriteResult:
    """One key's write: accepted, or refused with the abort code in words."""

    key: str
    value: Value
    refused: RefusedError | None

    def text(self, keys: dict[str, ConfigKey]) -> str:
        """``pose.max_speed_mps = 12.5 m/s: accepted`` / ``...: refused: 0x... words``."""
        head = f"{self.key} = {keys[self.key].with_unit(self.value)}"
        return f"{head}: refused: {self.refused.words}" if self.refused else f"{head}: accepted"


class EcuConfig:
    """The configuration objects of the ECU at ``node_id`` on ``bus`` (the sensor bus).

    ``where`` names the bus for error lines (``bus udp_multicast 239.74.163.3``). The
    network owns the bus once given; :meth:`close` shuts both.
    """

    def __init__(self, bus: can.BusABC, node_id: int, timeout: float, where: str) -> None:
        """Attach a RemoteNode with the shipped EDS; no frame is sent yet."""
        self.keys = config_keys()
        self.node_id = node_id
        self.where = where
        self.network = canopen.Network(bus)
        self.network.connect()
        self.node = self.network.add_node(node_id, str(eds_path()))
        self.node.sdo.RESPONSE_TIMEOUT = timeout
        self._unlocked_at: float | None = None

    def close(self) -> None:
        """Stop the network's notifier and shut the bus."""
        self.network.disconnect()

    def __enter__(self) -> EcuConfig:
        """Check that a fieldgrid ECU answers at the node id (raises as :meth:`_request`)."""
        try:
            product = self._request("the product code (1018h sub 2)", None,
                                    lambda: self.node.sdo[0x1018][2].raw)
        except FieldgridError:
            self.close()  # `with` calls __exit__ only once __enter__ returned
            raise
        if product != PRODUCT_CODE:
            self.close()
            raise FieldgridError(
                f"node {self.node_id} on {self.where} is not a fieldgrid ECU (product code "
                f"{product:#010x}, not {PRODUCT_CODE:#010x}); check --node-id"
            )
        return self

    def __exit__(self, *exc: object) -> None:
        """:meth:`close`."""
        self.close()

    def _request(self, what: str, key: ConfigKey | None, call: Callable[[], Any]) -> Any:
        try:
            return call()
        except canopen.SdoAbortedError as exc:
            raise RefusedError(what, exc.code, key) from None
        except canopen.SdoCommunicationError as exc:
            raise NoAnswerError(
                f"no answer from CANopen node {self.node_id} on {self.where} ({what}: {exc}); "
                "check --node-id, that -i/-c name the sensor bus (not the ISOBUS) and that "
                "fieldgridd runs with canopen.enabled = true and a --sensor channel"
            ) from None

    def key(self, name: str) -> ConfigKey:
        """The key named ``name``.

        Raises:
            FieldgridError: no such key in the dictionary.
        """
        try:
            return self.keys[name]
        except KeyError:
            raise FieldgridError(
                f"{name}: no such configuration key in the ECU's dictionary (keys look like "
                "pose.max_speed_mps; `fieldgrid config dump` lists them all)"
            ) from None

    def read(self, key: ConfigKey) -> Value | None:
        """The key's value on the ECU (None: an optional key left unset)."""
        raw = self._request(f"read {key.key}", key,
                            lambda: self.node.sdo[key.index][key.subindex].raw)
        return key.decode(raw)

    def read_all(self, keys: Iterable[ConfigKey],
                 progress: Callable[[int], None] | None = None) -> dict[str, Value | None]:
        """The values of ``keys``; ``progress(n)`` after the n-th."""
        values: dict[str, Value | None] = {}
        for n, key in enumerate(keys, 1):
            values[key.key] = self.read(key)
            if progress is not None:
                progress(n)
        return values

    def unlock(self) -> None:
        """Write the unlock key (2F00h sub 1): writes are open for canopen.unlock_timeout_s."""
        self._request("unlock (2F00h sub 1)", None, lambda: self._write_raw(
            UNLOCK_INDEX, UNLOCK_SUB, UNLOCK_KEY))
        self._unlocked_at = time.monotonic()

    def _write_raw(self, index: int, sub: int, raw: Any) -> None:
        self.node.sdo[index][sub].raw = raw

    def write(self, key: ConfigKey, value: Value) -> WriteResult:
        """Write one (checked) value; a refusal is in the result, no answer raises.

        After :meth:`unlock`, the unlock is renewed when it is :data:`UNLOCK_REFRESH_S` old.
        """
        if self._unlocked_at is not None and (
                time.monotonic() - self._unlocked_at > UNLOCK_REFRESH_S):
            self.unlock()
        try:
            self._request(f"{key.key} = {value}", key,
                          lambda: self._write_raw(key.index, key.subindex, key.encode(value)))
        except RefusedError as refused:
            return WriteResult(key.key, value, refused)
        return WriteResult(key.key, value, None)

    def restart_required(self) -> bool:
        """2F00h sub 3: a write was accepted since the daemon started."""
        return bool(self._request("restart required (2F00h sub 3)", None,
                                  lambda: self.node.sdo[UNLOCK_INDEX][RESTART_SUB].raw))
