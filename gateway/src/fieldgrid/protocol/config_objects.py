"""The ECU's configuration keys as CANopen objects, and their values as TOML (docs/canopen.md).

:func:`config_keys` builds the key -> (index, subindex) table from the shipped EDS: every
object of 2000h..20FFh is a configuration key, its ParameterName the key
(``pose.max_speed_mps``). Values convert between what the SDO carries (REAL64, INTEGER32,
UNSIGNED32, BOOLEAN, VISIBLE_STRING; an array of floats as its TOML text) and the TOML value
the daemon's file holds. :func:`to_toml` writes a file the daemon reads.
"""

from __future__ import annotations

import configparser
import json
import math
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import canopen
from canopen.objectdictionary import datatypes

from fieldgrid.errors import InvalidValueError
from fieldgrid.protocol.eds import eds_path

CONFIG_FIRST_INDEX = 0x2000
CONFIG_END_INDEX = 0x2100  # the live figures start here
UNLOCK_SUB = 1
RESTART_SUB = 3
PRODUCT_CODE = 0x46470001

Value = bool | int | float | str | list[float]

ABORT_WORDS: dict[int, str] = {
    0x05030000: "toggle bit not alternated",
    0x05040000: "SDO timeout (the transfer stalled)",
    0x05040001: "invalid command (block transfer is not supported)",
    0x06010001: "the object is write-only",
    0x06010002: "the object is read-only",
    0x06020000: "no such object on the ECU (an EDS of another firmware version?)",
    0x06070010: "the value's length does not match its type",
    0x06070012: "the value is too long",
    0x06090011: "no such subindex on the ECU (an EDS of another firmware version?)",
    0x06090030: "invalid value (a choice the key does not allow, a check across keys, a "
    "malformed value or a wrong unlock key; the ECU's log says which)",
    0x06090031: "value too high",
    0x06090032: "value too low",
    0x08000020: "cannot be stored (no configuration file, the file does not validate as it "
    "is, or writing it failed; the ECU's log says which)",
    0x08000022: "refused while the machine moves or the configuration is locked",
}

ARRAYS_OF_TABLES_NOTE = (
    "# Not in the ECU's object dictionary, so not read from it: the arrays of tables\n"
    "# ([[grid.layers]], [[camera.classes]], [[ultrasonic.sensors]]). Without them the\n"
    "# daemon's defaults apply; add them here or dump with --base FILE to copy a file's.\n"
)


@dataclass(frozen=True)
class ConfigKey:
    """One configuration key's object: where it is, its TOML kind, unit and range."""

    key: str
    index: int
    subindex: int
    kind: str  # "float", "int", "bool", "string" or "array" (of floats)
    unit: str
    low: float | None
    high: float | None
    signed: bool = True  # an integer's type: INTEGER32, else UNSIGNED32
    empty_unset: bool = False  # a string key whose default is empty: "" reads as unset

    @property
    def table(self) -> str:
        """The TOML table that holds the key (``pose``, ``j1939.name``)."""
        return self.key.rpartition(".")[0]

    @property
    def name(self) -> str:
        """The key's last segment, as its table writes it."""
        return self.key.rpartition(".")[2]

    def allowed(self) -> str:
        """``0.5 .. 40 m/s``: the range the EDS gives ('' when it gives none)."""
        if self.low is None and self.high is None:
            return ""
        low = "" if self.low is None else _number(self.low)
        high = "" if self.high is None else _number(self.high)
        return f"{low} .. {high}{' ' + self.unit if self.unit else ''}"

    def with_unit(self, value: Value | None) -> str:
        """The value as TOML writes it, then the unit (``20.0 m/s``; ``unset``)."""
        if value is None:
            return "unset"
        text = toml_value(value)
        return f"{text} {self.unit}" if self.unit else text

    def decode(self, raw: Any) -> Value | None:
        """The TOML value of what an SDO read gave; None for an unset key.

        Unset: an optional float (NaN), an empty string whose key defaults to empty (the
        daemon refuses ``= ""`` for some, e.g. ``gpio.chip``; left out it is the default).
        """
        if self.kind == "float":
            return None if math.isnan(raw) else float(raw)
        if self.kind == "array":
            return [float(v) for v in tomllib.loads(f"v = {raw}")["v"]]
        if self.empty_unset and raw == "":
            return None
        return raw  # type: ignore[no-any-return]  # int, bool, str as the OD converts them

    def encode(self, value: Value) -> Any:
        """What the SDO write carries for ``value`` (already :meth:`check`-ed)."""
        return toml_value(value) if self.kind == "array" else value

    def parse(self, text: str, ranged: bool = True) -> Value:
        """A value from the command line (``12.5``, ``true``, ``[1.5, 3]``, a bare string).

        ``ranged=False`` leaves the EDS's range to the ECU (its abort code says it).

        Raises:
            InvalidValueError: not a value of the key's kind, or outside its range.
        """
        if self.kind == "string":
            return self.check(text, ranged)
        try:
            literal = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            literal = text
        return self.check(literal, ranged)

    def check(self, value: Any, ranged: bool = True) -> Value:
        """``value`` as the key's kind when it is one and (``ranged``) inside the EDS's range.

        Raises:
            InvalidValueError: another kind, NaN, or outside the range (the words the ECU's
                abort code would give, with the range).
        """
        if self.kind == "bool":
            if not isinstance(value, bool):
                raise self._invalid(value, "true or false")
            return value
        if self.kind == "string":
            if not isinstance(value, str):
                raise self._invalid(value, "a string")
            return value
        if self.kind == "array":
            if not isinstance(value, list) or not value or not all(map(_is_number, value)):
                raise self._invalid(value, "an array of numbers, e.g. [1.5, 3]")
            return [float(v) for v in value]
        if not _is_number(value) or (self.kind == "int" and not isinstance(value, int)):
            raise self._invalid(value, "an integer" if self.kind == "int" else "a number")
        number = float(value) if self.kind == "float" else value
        if math.isnan(number):
            raise self._invalid(value, "a number (an unset key is unset in the file)")
        if self.kind == "int" and not (-(1 << 31) if self.signed else 0) <= number < (
                1 << (31 if self.signed else 32)):
            raise self._invalid(value, "a 32-bit " + ("integer" if self.signed else "unsigned"))
        if not ranged:
            return number
        if self.high is not None and number > self.high:
            raise InvalidValueError(f"{self.key} = {value}: {range_words(self, 0x06090031)}")
        if self.low is not None and number < self.low:
            raise InvalidValueError(f"{self.key} = {value}: {range_words(self, 0x06090032)}")
        return number

    def _invalid(self, value: Any, wanted: str) -> InvalidValueError:
        return InvalidValueError(f"{self.key} = {value!r}: not a value of this key ({wanted})")


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _number(value: float) -> str:
    return str(int(value)) if float(value).is_integer() else repr(float(value))


_KINDS = {
    datatypes.REAL64: "float",
    datatypes.INTEGER32: "int",
    datatypes.UNSIGNED32: "int",
    datatypes.BOOLEAN: "bool",
    datatypes.VISIBLE_STRING: "string",
}


def config_keys(eds: Path | None = None) -> dict[str, ConfigKey]:
    """The configuration keys of the EDS in index / subindex order, by key.

    The kind of a VISIBLE_STRING key is "array" when its default is a TOML array. The limits
    come from the EDS text: the ``canopen`` library keeps integer limits only.

    Raises:
        InvalidValueError: an object of the range has a data type no key has.
    """
    path = eds or eds_path()
    od = canopen.import_od(str(path))
    text = configparser.RawConfigParser()
    text.optionxform = str  # type: ignore[assignment,method-assign]  # keep the EDS's case
    text.read(path, encoding="utf-8")
    keys: dict[str, ConfigKey] = {}
    for index in sorted(i for i in od.indices if CONFIG_FIRST_INDEX <= i < CONFIG_END_INDEX):
        for sub, var in od[index].items():  # type: ignore[union-attr]  # records only here
            if sub == 0:
                continue
            kind = _KINDS.get(var.data_type)
            if kind is None:
                raise InvalidValueError(f"{var.name}: data type {var.data_type:#x} is no key's")
            if kind == "string" and str(var.default).startswith("["):
                kind = "array"
            row = text[f"{index:04X}sub{sub:X}"]
            low, high = row.get("LowLimit"), row.get("HighLimit")
            keys[var.name] = ConfigKey(
                key=var.name,
                index=index,
                subindex=sub,
                kind=kind,
                unit=var.unit or "",
                low=None if low is None else float(low),
                high=None if high is None else float(high),
                signed=var.data_type != datatypes.UNSIGNED32,
                empty_unset=kind == "string" and not var.default,
            )
    return keys


def abort_words(code: int, key: ConfigKey | None = None) -> str:
    """``0x06090031 value too high (allowed 0.5 .. 40 m/s)``: an abort code in words."""
    if key is not None and code in (0x06090031, 0x06090032):
        return f"{code:#010x} {range_words(key, code)}"
    return f"{code:#010x} {ABORT_WORDS.get(code, 'unknown abort code')}"


def range_words(key: ConfigKey, code: int) -> str:
    """``value too high (allowed 0.5 .. 40 m/s)``."""
    allowed = key.allowed()
    return ABORT_WORDS[code] + (f" (allowed {allowed})" if allowed else "")


def flatten(document: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """A parsed TOML document as dotted keys; an array of tables stays one value."""
    flat: dict[str, Any] = {}
    for name, value in document.items():
        key = f"{prefix}{name}"
        if isinstance(value, dict):
            flat.update(flatten(value, key + "."))
        else:
            flat[key] = value
    return flat


def is_array_of_tables(value: Any) -> bool:
    """Whether a TOML value is an array of tables (``[[grid.layers]]``)."""
    return isinstance(value, list) and bool(value) and all(isinstance(v, dict) for v in value)


def read_toml(path: Path) -> dict[str, Any]:
    """The flattened keys of a TOML file.

    Raises:
        InvalidValueError: the file is not TOML. (OSError: it cannot be read.)
    """
    try:
        return flatten(tomllib.loads(path.read_text(encoding="utf-8")))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InvalidValueError(f"{path}: not a TOML file: {exc}") from None


def toml_value(value: Any) -> str:
    """A TOML literal: ``12.5``, ``true``, ``"text"``, ``[1.5, 3.0]``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)  # a TOML basic string
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    raise InvalidValueError(f"{value!r}: no TOML value this file can hold")


def to_toml(values: Mapping[str, Any], header: Iterable[str] = ()) -> str:
    """A TOML file of dotted ``values`` after the ``header`` lines.

    One ``[table]`` per table in first-seen order, arrays of tables (``[[grid.layers]]``)
    last; None values are left out (unset).
    """
    tables: dict[str, list[str]] = {}
    arrays: list[str] = []
    for key, value in values.items():
        if value is None:
            continue
        table, _, name = key.rpartition(".")
        if is_array_of_tables(value):
            for element in value:
                arrays.append(f"\n[[{key}]]\n")
                arrays.extend(f"{k} = {toml_value(v)}\n" for k, v in element.items())
        else:
            tables.setdefault(table, []).append(f"{name} = {toml_value(value)}\n")
    out = list(header)
    for table, lines in tables.items():
        out.append(f"\n[{table}]\n" if table else "\n")
        out.extend(lines)
    out.extend(arrays)
    return "".join(out).lstrip("\n")
