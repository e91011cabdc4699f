"""A ``[[canopen.sensors]]`` table of fieldgridd's configuration from a sensor's EDS.

:func:`sensor_table` reads the EDS offline (``canopen.import_od``, no bus), takes the kind
from ``--kind`` or 1000h's device profile (CiA 410 inclinometer, CiA 404 distance), one
TPDO's COB-ID (1800h + n - 1 sub 1) and mapping (1A00h + n - 1 sub 0 .. count), checks them
against the firmware's rules (docs/canopen.md, "CANopen sensors") and returns the table as
TOML text. A value is the entry's ParameterValue (a DCF) or else its DefaultValue. Anything
that would not work in the ECU is a :class:`SensorEdsError` in words, naming the objects.
"""

from __future__ import annotations

import configparser
import contextlib
from dataclasses import dataclass
from pathlib import Path

import canopen
from canopen.objectdictionary import ObjectDictionary, ODVariable

from fieldgrid.errors import InvalidValueError

KINDS = ("inclinometer", "distance")
PROFILE_KINDS = {410: "inclinometer", 404: "distance"}
"""1000h's low 16 bits (the device profile, CiA 301) -> the kind."""
SLOPES = (((0x6010, 0, 16), (0x6020, 0, 16)), ((0x6110, 0, 32), (0x6120, 0, 32)))
"""An inclinometer's TPDO maps one of these pairs (CiA 410: 16-bit or 32-bit slopes)."""
DISTANCE_OBJECT = (0x9130, 1)
"""distance_index:distance_subindex's default (CiA 404 AI input PV 1)."""
TPDO_COUNT = 4
MAX_ENTRIES = 8
"""canopen::PdoMapping::kMaxEntries: at most 8 entries, 64 bits in all, each 8/16/32 bits."""
COB_ID_INVALID = 1 << 31
COB_ID_29BIT = 1 << 29
MIN_HEARTBEAT_TIMEOUT_MS = 300
DATA_TYPES = {
    0x1: "BOOLEAN", 0x2: "INTEGER8", 0x3: "INTEGER16", 0x4: "INTEGER32", 0x5: "UNSIGNED8",
    0x6: "UNSIGNED16", 0x7: "UNSIGNED32", 0x8: "REAL32", 0x9: "VISIBLE_STRING",
    0xA: "OCTET_STRING", 0xF: "DOMAIN", 0x11: "REAL64", 0x15: "INTEGER64", 0x1B: "UNSIGNED64",
}


class SensorEdsError(InvalidValueError):
    """The EDS cannot give a working ``[[canopen.sensors]]`` table (the message says why)."""


@dataclass(frozen=True)
class SensorOptions:
    """What the command line adds to the EDS."""

    node_id: int
    kind: str | None = None
    tpdo: int = 1
    ultrasonic_sensor: int | None = None
    distance_object: tuple[int, int] | None = None
    heartbeat_timeout_ms: int | None = None


def parse_object(text: str) -> tuple[int, int]:
    """``9130:1`` / ``0x9130:0x01`` / ``9130h:01`` -> (index, subindex); the index is hex."""
    index, colon, sub = text.strip().partition(":")
    try:
        pair = (int(index.lower().removesuffix("h").removeprefix("0x"), 16),
                int(sub.lower().removesuffix("h"), 0 if sub.lower().startswith("0x") else 16))
    except ValueError:
        pair = (-1, -1)
    if not colon or not 0x1000 <= pair[0] <= 0xFFFF or not 0 <= pair[1] <= 0xFF:
        raise SensorEdsError(f"{text!r}: write the object as INDEX:SUB in hex, e.g. 9130:1")
    return pair


def _clean(text: str) -> str:
    """``text`` as printable ASCII, for a TOML comment fieldgridd's lexical check passes."""
    return "".join(c if " " <= c <= "~" else "?" for c in text).strip()


def _object_name(index: int, sub: int) -> str:
    return f"{index:04X}h" if sub == 0 else f"{index:04X}h:{sub:02X}"


def _find(od: ObjectDictionary, index: int, sub: int = 0) -> ODVariable | None:
    """The entry index:sub, None when the EDS has none (an array's subs are not made up)."""
    if index not in od.indices:
        return None
    obj = od.indices[index]
    if isinstance(obj, ODVariable):
        return obj if sub == 0 else None
    var: ODVariable | None = obj.subindices.get(sub)
    return var


def _value(var: ODVariable) -> int | None:
    value = var.value if var.value is not None else var.default
    return value if isinstance(value, int) else None


class _Eds:
    """The EDS's dictionary and the words for its objects."""

    def __init__(self, path: Path, node_id: int) -> None:
        self.name = path.name
        try:
            self.od = canopen.import_od(str(path), node_id)
        except OSError as exc:
            raise SensorEdsError(f"{path}: {exc.strerror or exc}") from exc
        except (configparser.Error, ValueError, KeyError) as exc:
            raise SensorEdsError(f"{path}: not a readable EDS ({exc})") from exc

    def integer(self, index: int, sub: int, what: str) -> int:
        """The value of index:sub; a missing entry or one without a value is an error."""
        var = _find(self.od, index, sub)
        where = f"{index:04X}h sub {sub}"
        if var is None:
            missing = f"{index:04X}h" if index not in self.od.indices else where
            raise SensorEdsError(f"{self.name} has no {missing} ({what})")
        value = _value(var)
        if value is None:
            raise SensorEdsError(f"{self.name}: {where} ({what}) has no integer DefaultValue")
        return value

    def optional(self, index: int) -> int | None:
        var = _find(self.od, index)
        return None if var is None else _value(var)

    def words(self, index: int, sub: int) -> str:
        """``6010h Slope long16``, ``9130h:01 AI input PV 1`` (or that the EDS lacks it)."""
        if 1 <= index <= 7 and sub == 0:
            return f"{index:04X}h dummy {DATA_TYPES.get(index, '')}".rstrip()
        var = _find(self.od, index, sub)
        name = "(not in the EDS)" if var is None else _clean(var.name)
        return f"{_object_name(index, sub)} {name}"

    def described(self, entries: list[int]) -> str:
        """The entries in words with their lengths: ``6010h Slope long16 (16 bits), ...``."""
        return ", ".join(f"{self.words(e >> 16, e >> 8 & 0xFF)} ({e & 0xFF} bits)"
                         for e in entries) or "nothing"

    def tpdo(self, n: int) -> tuple[int, list[int]]:
        """TPDO n's COB-ID (11 bits) and mapping entries, checked as the ECU takes them."""
        cob = self.integer(0x1800 + n - 1, 1, f"TPDO{n} communication parameter, COB-ID")
        if cob & COB_ID_INVALID:
            raise SensorEdsError(f"TPDO {n} is disabled in the EDS (COB-ID bit 31): "
                                 f"{self.name} {0x1800 + n - 1:04X}h sub 1 = 0x{cob:08X}")
        if cob & COB_ID_29BIT or cob & 0x1FFFFFFF > 0x7FF:
            raise SensorEdsError(f"TPDO {n}: {self.name} gives a 29-bit COB-ID 0x{cob:08X}; "
                                 "the ECU takes TPDOs on 11-bit COB-IDs")
        cob &= 0x7FF
        if not 0x181 <= cob <= 0x57F:
            raise SensorEdsError(f"TPDO {n}: COB-ID 0x{cob:03X} in {self.name}; the ECU "
                                 "takes a TPDO on 0x181 .. 0x57F (the PDO COB-IDs)")
        mapping = 0x1A00 + n - 1
        count = self.integer(mapping, 0, f"TPDO{n} mapping parameter, number of entries")
        if not 1 <= count <= MAX_ENTRIES:
            raise SensorEdsError(f"TPDO {n}: {self.name} {mapping:04X}h sub 0 = {count}: "
                                 f"the ECU takes 1 .. {MAX_ENTRIES} mapped objects")
        entries = [self.integer(mapping, k, f"TPDO{n} mapped object {k}")
                   for k in range(1, count + 1)]
        bad = [e for e in entries if e & 0xFF not in (8, 16, 32)]
        if bad or sum(e & 0xFF for e in entries) > 64:
            raise SensorEdsError(
                f"TPDO {n} ({mapping:04X}h) maps {self.described(entries)}: the ECU takes "
                "entries of 8, 16 or 32 bits, 64 bits in all at most")
        return cob, entries

    def other_tpdos(self, n: int) -> list[tuple[int, list[int]]]:
        """The EDS's other valid TPDOs 1..4, each (number, entries); the broken are skipped."""
        found = []
        for k in range(1, TPDO_COUNT + 1):
            if k != n:
                with contextlib.suppress(SensorEdsError):  # a broken one is no help
                    found.append((k, self.tpdo(k)[1]))
        return found


def _maps(entries: list[int], wanted: tuple[tuple[int, int, int], ...]) -> bool:
    return all((i << 16 | s << 8 | bits) in entries for i, s, bits in wanted)


def _distance_bits(entries: list[int], index: int, sub: int) -> int | None:
    return next((e & 0xFF for e in entries if e >> 8 == index << 8 | sub), None)


def _check_kind(eds: _Eds, kind: str, n: int, entries: list[int],
                distance: tuple[int, int]) -> None:
    """The firmware's rule for the kind, or an error saying what TPDO n maps instead."""
    maps = f"TPDO{n} (1A{n - 1:02X}h) maps {eds.described(entries)}"
    if kind == "inclinometer":
        if any(_maps(entries, pair) for pair in SLOPES):
            return
        need = "the slopes 6010h and 6020h (16 bit) or 6110h and 6120h (32 bit)"
        others = [k for k, e in eds.other_tpdos(n) if any(_maps(e, p) for p in SLOPES)]
        present = [eds.words(i, s) for pair in SLOPES for i, s, _ in pair
                   if _find(eds.od, i, s) is not None]
        where = (f"TPDO{others[0]} does: pass --tpdo {others[0]}" if others else
                 "no TPDO of the EDS does; the sensor's TPDO must be mapped to them"
                 + (f" ({', '.join(present)} are in the EDS)" if present else
                    " (the EDS has none of these objects)"))
        raise SensorEdsError(f"{maps}; an inclinometer's TPDO must map {need}: {where}")
    index, sub = distance
    bits = _distance_bits(entries, index, sub)
    if bits in (16, 32):
        return
    target = eds.words(index, sub)
    if bits is not None:
        raise SensorEdsError(f"{maps}; the distance {target} is mapped as {bits} bits, the "
                             "ECU takes it as 16 or 32 bits")
    others = [k for k, e in eds.other_tpdos(n) if _distance_bits(e, index, sub) in (16, 32)]
    where = (f"TPDO{others[0]} does: pass --tpdo {others[0]}" if others else
             "no TPDO of the EDS does; pass --distance-object INDEX:SUB for the object "
             "holding the distance")
    raise SensorEdsError(f"{maps}; a distance sensor's TPDO must map the distance {target} "
                         f"as 16 or 32 bits: {where}")


def _kind(eds: _Eds, given: str | None) -> tuple[str, str]:
    """The kind and the profile's words (``CiA 410``) for the header."""
    device_type = eds.optional(0x1000)
    profile = None if device_type is None else device_type & 0xFFFF
    words = "" if not profile else f"CiA {profile}"
    if given is not None:
        if given not in KINDS:
            raise SensorEdsError(f"--kind {given}: one of {', '.join(KINDS)}")
        return given, words
    if profile in PROFILE_KINDS:
        return PROFILE_KINDS[profile], words
    found = ("no 1000h (device type)" if device_type is None else
             f"1000h (device type) 0x{device_type:08X}, device profile {profile}")
    raise SensorEdsError(f"{eds.name}: {found}, neither CiA 410 (inclinometer) nor CiA 404 "
                         "(distance); pass --kind inclinometer or --kind distance")


def sensor_table(path: Path, options: SensorOptions) -> str:
    """The ``[[canopen.sensors]]`` table for the sensor of EDS ``path`` as TOML text.

    Raises:
        SensorEdsError: the EDS or the options give no table the ECU would take.
    """
    if not 1 <= options.node_id <= 127:
        raise SensorEdsError(f"--node-id {options.node_id}: a CANopen node id is 1..127")
    if not 1 <= options.tpdo <= TPDO_COUNT:
        raise SensorEdsError(f"--tpdo {options.tpdo}: 1 .. {TPDO_COUNT}")
    if options.heartbeat_timeout_ms is not None and \
            not 0 <= options.heartbeat_timeout_ms <= 0xFFFF:
        raise SensorEdsError(f"--heartbeat-timeout-ms {options.heartbeat_timeout_ms}: "
                             "0 .. 65535 (0 = not watched)")
    if options.ultrasonic_sensor is not None and not 0 <= options.ultrasonic_sensor <= 15:
        raise SensorEdsError(f"--ultrasonic-sensor {options.ultrasonic_sensor}: 0 .. 15")
    eds = _Eds(path, options.node_id)
    kind, profile = _kind(eds, options.kind)
    if kind == "inclinometer" and (options.ultrasonic_sensor is not None
                                   or options.distance_object is not None):
        raise SensorEdsError("--ultrasonic-sensor and --distance-object are for a distance "
                             "sensor; this is an inclinometer")
    n = options.tpdo
    distance = options.distance_object or DISTANCE_OBJECT
    cob, entries = eds.tpdo(n)
    _check_kind(eds, kind, n, entries, distance)

    product = _clean(eds.od.device_information.product_name or "")
    about = f"{product} ({profile})" if product and profile else product or profile
    lines = [f"# from {_clean(path.name)}: " + (f"{about}, " if about else "")
             + f"TPDO{n} COB-ID 0x{cob:03X}",
             "[[canopen.sensors]]",
             f"node_id = {options.node_id}",
             f'kind = "{kind}"']
    if cob != 0x180 + options.node_id:
        lines.append(f"tpdo_cob_id = 0x{cob:03X}")
    names = ", ".join(eds.words(e >> 16, e >> 8 & 0xFF) for e in entries)
    lines.append(f"mapping = [{', '.join(f'0x{e:08X}' for e in entries)}]   # {names}")
    if kind == "inclinometer":
        counts = eds.optional(0x6000)
        if counts is not None:
            resolution = counts / 1000
            if not 0.0001 <= resolution <= 1:
                raise SensorEdsError(f"{eds.name}: 6000h (resolution) = {counts} x 0.001 deg; "
                                     "the ECU takes 0.0001 .. 1 deg per count")
            lines.append(f"resolution_deg = {resolution!r}   # its 6000h: {counts} x 0.001 deg")
    else:
        lines.append(f"ultrasonic_sensor = {options.ultrasonic_sensor or 0}   "
                     "# the [[ultrasonic.sensors]] table with its mount and cone")
        if distance != DISTANCE_OBJECT:
            lines += [f"distance_index = 0x{distance[0]:04X}",
                      f"distance_subindex = {distance[1]}"]
        lines.append(_scale_note(eds, distance))
    heartbeat = _heartbeat(eds, options.heartbeat_timeout_ms)
    if heartbeat is not None:
        lines.append(heartbeat)
    return "\n".join(lines) + "\n"


def _scale_note(eds: _Eds, distance: tuple[int, int]) -> str:
    """The EDS gives no unit: the default scale stays, with a comment saying what to check."""
    var = _find(eds.od, *distance)
    kind = "" if var is None else DATA_TYPES.get(var.data_type or 0, f"type {var.data_type}")
    unit = "" if var is None or not var.unit else f", unit {_clean(var.unit)!r} in the EDS"
    return (f"# distance_scale_m = 0.001   # default (mm): must match the unit of "
            f"{eds.words(*distance)} ({kind}{unit}), which the EDS does not give")


def _heartbeat(eds: _Eds, given: int | None) -> str | None:
    if given is not None:
        return f"heartbeat_timeout_ms = {given}"
    period = eds.optional(0x1017)
    if not period or period <= 0:
        return None
    timeout = min(0xFFFF, max(MIN_HEARTBEAT_TIMEOUT_MS, 3 * period))
    return (f"heartbeat_timeout_ms = {timeout}   # 3 x its 1017h producer heartbeat "
            f"{period} ms, at least {MIN_HEARTBEAT_TIMEOUT_MS}")
