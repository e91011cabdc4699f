"""Operator monitor: decode the fieldgrid ECU's messages and show its state live.

The ECU is recognised by the source address of its FG_ messages (processed-area status,
diagnostics, bus health): no address is hard-coded, and heartbeats (which every ISO 11783
node sends) count only from that address. Its
NAME comes from the AddressClaimed with that source address; an AddressClaimed from 254 with
the ECU's NAME (or before any ECU is known) shows "cannot claim".

:class:`MonitorState` is the pure, clock-free part (feed it frames); :class:`Monitor` reads
a bus and renders.
"""

from __future__ import annotations

import json
import math
import shutil
import sys
import textwrap
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TextIO

import can

from fieldgrid.area import format_summary
from fieldgrid.errors import InvalidValueError, MessageDecodeError
from fieldgrid.protocol import j1939
from fieldgrid.protocol.messages import DecodedFrame, MessageCodec, SignalValue
from fieldgrid.protocol.mirror import PassiveMap
from fieldgrid.protocol.summaries import Dm1, decode_dm1
from fieldgrid.protocol.transport import TransportReceiver

ECU_MESSAGES = (
    "FG_ProcessedAreaStatus",
    "FG_Diagnostics",
    "FG_BusHealth",
    "FG_LayerStats",
    "FG_CycleHealth",
    "FG_SectionHints",
    "FG_MachinePose",
    "FG_MapIntegrity",
    "FG_InputTrust",
    "FG_LayerRefused",
    "FG_MapSchedule",
)
"""Messages that identify the ECU."""
SPEED_MESSAGES = {
    # message: (source label, speed signal, direction signal); best first (as fieldgridd)
    "MachineSelectedSpeed": ("MSS", "MachineSelectedSpeed", "MssDirection"),
    "GroundBasedSpeedDistance": ("GBSD", "GroundBasedSpeed", "GroundBasedDirection"),
    "WheelBasedSpeedDistance": ("WBSD", "WheelBasedSpeed", "MachineDirection"),
}
"""The tractor's speed messages (from any source address)."""
SPEED_PREFERENCE = ("MSS", "GBSD", "WBSD")
SPEED_STALE_S = 1.0
"""A speed source older than this (by frame time, against the newest speed frame) is unused."""
SPEED_MAX_VALID = 64.255  # m/s; above: J1939 error / not available
DIRECTION_REVERSE = 0
POSE_NOT_AVAILABLE_M = 83886.07  # raw 0x7FFFFF
HEADING_MAX_VALID = 6.2832  # rad; raw 0xFFFF (6.5535) is not available
MAX_SECTIONS = 16
HINT_WORK, HINT_PROCESSED_AHEAD, HINT_NOT_AVAILABLE, HINT_NOT_INSTALLED = 0, 1, 2, 3
HINT_SYMBOLS = {
    HINT_WORK: ".",
    HINT_PROCESSED_AHEAD: "^",
    HINT_NOT_AVAILABLE: "?",
    HINT_NOT_INSTALLED: "-",
}
"""Plain-text section hint symbols: ^ = ahead already processed (the section may switch off)."""
FAULT_TEXT = {
    520192: "speed input missing",
    520193: "heading input missing",
    520194: "implement process data missing",
    520195: "LiDAR scans missing",
    520196: "camera images missing",
    520197: "ultrasonic readings missing",
    520200: "pose lost, mapping stopped",
    520201: "cycle deadline overrun",
    520202: "map storage fault",
    520203: "two nodes send one input: none used",
    520204: "an input source sends implausible values",
    520205: "speed or heading disagrees with GNSS",
    520206: "map not anchored: coverage held",
    520212: "map evidence refused (patch full)",
    520213: "CANopen sensor lost (heartbeat)",
    520214: "global map tile set aside (corrupt or foreign)",
    520215: "global map tiles failing (I/O, disk bound, lost cells)",
}
"""Plain words for fieldgridd's own SPNs (docs/summaries.md, DM1)."""


ADDRESS_VIOLATION_SPN = 2000
"""ISO 11783-5: SPN 2000 + SA, another node sends with the ECU's own source address."""
MAP_ANCHORED, MAP_NOT_ANCHORED, MAP_ODOM_FRAME = 0, 1, 2
"""FG_MapIntegrity.MapAnchor values."""


def heading_degrees(heading_rad: float) -> str:
    """``359.9°``: 0.0 .. 359.9, one decimal (2 pi - 0.0001 rad does not print as 360.0)."""
    text = f"{math.degrees(heading_rad) % 360.0:.1f}"
    return ("0.0" if text == "360.0" else text) + "°"


def fit_lines(lines: list[str], width: int) -> list[str]:
    """``lines`` broken so that none is longer than ``width`` characters.

    A line breaks first between its `` | `` parts, then (a part longer than ``width``)
    between words; its continuation lines are indented by two spaces.
    """
    width = max(width, 20)
    out: list[str] = []
    for line in lines:
        physical: list[str] = []
        current = ""
        for part in line.split(" | "):
            candidate = f"{current} | {part}" if current else ("  " if physical else "") + part
            if len(candidate) <= width:
                current = candidate
                continue
            if current:
                physical.append(current)
            lead = "  " if physical else ""
            pieces = textwrap.wrap(part, width, initial_indent=lead, subsequent_indent="  ")
            physical.extend(pieces[:-1])
            current = pieces[-1] if pieces else ""
        out.extend([*physical, current])
    return out


def fault_text(spn: int) -> str:
    """Plain words for ``spn`` (``SPN n`` for one that is not fieldgridd's own)."""
    if ADDRESS_VIOLATION_SPN <= spn <= ADDRESS_VIOLATION_SPN + 253:
        return f"another node uses address 0x{spn - ADDRESS_VIOLATION_SPN:02X}"
    return FAULT_TEXT.get(spn, f"SPN {spn}")


LATEST_SIGNALS = {
    "FG_BusHealth": "bus_health",
    "FG_CycleHealth": "cycle_health",
    "FG_MapIntegrity": "map_integrity",
    "FG_InputTrust": "input_trust",
    "FG_MapSchedule": "map_schedule",
}
"""ECU messages kept as their latest signals, and the MonitorState field that holds them."""
HEARTBEAT = "Heartbeat"
PROCESS_DATA = "ProcessData"
WORKING_WIDTH_MAX_M = 800.0
"""The widest implement fieldgridd can be configured for (16 sections of 50 m); a wider DDI 67
value is not an implement's."""
ADDRESS_CLAIMED = "AddressClaimed"
AREA_NOT_AVAILABLE = 0xFFFFFF
LATENCY_NOT_AVAILABLE_MS = 6553.5  # FG_MapSchedule LatencyMax raw 0xFFFF: nothing mapped
NOT_AVAILABLE_RAW = {
    ("FG_MachinePose", "PoseX"): 0x7FFFFF,
    ("FG_MachinePose", "PoseY"): 0x7FFFFF,
    ("FG_MapSchedule", "LatencyMax"): 0xFFFF,
}
"""Raw "not available" values that lie inside their signal's DBC range (docs/messages.md)."""
NOT_A_VALUE_CHOICES = frozenset({"notavailable", "error"})
"""Value-table names (lower case, letters only) that mean "no value" in JSON."""
DM1_LAMP_VALID_MAX = 1  # 2-bit lamp: 0 off, 1 on; 2 reserved, 3 not available
DM1_OCCURRENCE_NOT_AVAILABLE = 0x7F
HEARTBEAT_INITIAL = 251
HEARTBEAT_WRAP = 251  # 0..250
DEFAULT_SECTION_COUNT = 8


@dataclass
class MonitorState:
    """What the monitor knows about the ECU. ``feed`` costs O(1) per frame."""

    ecu_address: int | None = None
    names: j1939.AddressTable = field(default_factory=j1939.AddressTable)
    """NAME claimed at each address seen."""
    ecu_name: j1939.Name | None = None
    """The ECU's NAME: the claim at the address its messages came from first. Followed, not
    looked up, so another node winning the ECU's address does not take its place."""
    cannot_claim: j1939.Name | None = None
    heartbeat_sequence: int | None = None
    heartbeat_count: int = 0
    heartbeat_gaps: int = 0
    """Heartbeats whose sequence did not follow the previous one."""
    heartbeat_period_s: float | None = None
    """Smoothed interval between the ECU's heartbeats."""
    last_heartbeat_at: float | None = None
    processed_m2: float | None = None
    overlap_m2: float | None = None
    sections_on: list[int] = field(default_factory=list)
    section_count: int = DEFAULT_SECTION_COUNT
    diagnostics: dict[str, float | int | str] = field(default_factory=dict)
    bus_health: dict[str, float | int | str] = field(default_factory=dict)
    frames_decoded: int = 0
    frames_malformed: int = 0
    speeds: dict[str, tuple[float, float]] = field(default_factory=dict)
    """Latest signed speed (m/s, reverse negative) and frame time per source (MSS/GBSD/WBSD)."""
    cycle_health: dict[str, float | int | str] = field(default_factory=dict)
    """Latest FG_CycleHealth signals."""
    section_hints: list[int] = field(default_factory=list)
    """FG_SectionHints per section (16; ``HINT_*``), empty until one arrives."""
    look_ahead_m: float | None = None
    pose: tuple[float, float, float | None] | None = None
    """FG_MachinePose: x east, y north (m, map frame), heading (rad clockwise from north,
    None when not available); None while no pose or it is not available."""
    last_pose: tuple[float, float, float | None] | None = None
    """The latest available pose: kept when the pose is lost, so a map stays where it was."""
    working_width_m: float | None = None
    """The implement's actual working width (ProcessData DDI 67, from any node), if sent."""
    layer_stats: dict[int, dict[str, float | int | str]] = field(default_factory=dict)
    """Latest FG_LayerStats signals per layer index."""
    layer_refused: dict[int, int] = field(default_factory=dict)
    """FG_LayerRefused: cells a full patch refused per layer index (evidence lost), since start."""
    map_integrity: dict[str, float | int | str] = field(default_factory=dict)
    """Latest FG_MapIntegrity signals (anchor state, held / dropped area, refused fixes)."""
    input_trust: dict[str, float | int | str] = field(default_factory=dict)
    """Latest FG_InputTrust signals (refused frames, speed scale)."""
    map_schedule: dict[str, float | int | str] = field(default_factory=dict)
    """Latest FG_MapSchedule signals (sensor work the map budget deferred or dropped)."""
    dm1: Dm1 | None = None
    """The ECU's latest DM1 (None until one arrives)."""

    def _is_ecu(self, frame: DecodedFrame) -> bool:
        if frame.name in ECU_MESSAGES:
            self.ecu_address = frame.source
            if self.ecu_name is None:
                self.ecu_name = self.names.get(frame.source)  # the claim made there
            return True
        if frame.name == HEARTBEAT:
            # Every ISO 11783 node sends heartbeats: only the one from the address the
            # fieldgrid messages come from is the ECU's.
            return self.ecu_address is not None and frame.source == self.ecu_address
        if frame.name == ADDRESS_CLAIMED:
            return self._claim(frame)
        return False

    def _claim(self, frame: DecodedFrame) -> bool:
        try:
            name = j1939.Name.from_signals(frame.signals)
        except (KeyError, ValueError):
            return False
        self.names.claim(frame.source, name)
        if frame.source == j1939.NULL_ADDRESS:
            if self.ecu_name is None or self.ecu_name == name:
                self.cannot_claim = name
                if self.ecu_name is not None:
                    self.ecu_address = None
                return True
            return False
        if self.ecu_name is None and frame.source == self.ecu_address:
            self.ecu_name = name  # the claim behind the fieldgrid messages seen first
        if name in (self.ecu_name, self.cannot_claim):
            self.cannot_claim = None
            self.ecu_address = frame.source  # it claimed again, or moved
            return True
        return False  # another node's (one that took the ECU's address too)

    def feed(self, frame: DecodedFrame) -> bool:
        """Update from one decoded frame; True when it was the ECU's (or its claim).

        The tractor's speed messages are kept from whichever node sends them (they are not
        the ECU's, so they return False).
        """
        speed = SPEED_MESSAGES.get(frame.name)
        if speed is not None:
            self._speed(frame, *speed)
            return False
        if frame.name == PROCESS_DATA:
            self._process_data(frame.signals)
            return False
        if not self._is_ecu(frame):
            return False
        self.frames_decoded += 1
        signals = frame.signals
        if frame.name == HEARTBEAT and "HeartbeatSequence" in signals:
            self._heartbeat(int(signals["HeartbeatSequence"]), frame.timestamp)
        elif frame.name == "FG_ProcessedAreaStatus":
            area = int(signals["ProcessedArea"])
            overlap = int(signals["OverlapArea"])
            self.processed_m2 = None if area == AREA_NOT_AVAILABLE else float(area)
            self.overlap_m2 = None if overlap == AREA_NOT_AVAILABLE else float(overlap)
            self.sections_on = [int(signals[f"SectionOn_{i}"]) for i in range(1, 17)]
        elif frame.name in LATEST_SIGNALS:
            setattr(self, LATEST_SIGNALS[frame.name], dict(signals))
        elif frame.name == "FG_Diagnostics":
            self.diagnostics = dict(signals)
            count = int(signals["SectionCount"])
            if 1 <= count <= MAX_SECTIONS:
                self.section_count = count
        elif frame.name == "FG_SectionHints":
            self.section_hints = [
                int(signals[f"SectionHint_{i}"]) for i in range(1, MAX_SECTIONS + 1)
            ]
            self.look_ahead_m = float(signals["LookAheadDistance"])
        elif frame.name == "FG_MachinePose":
            self._pose(signals)
        elif frame.name == "FG_LayerStats":
            self.layer_stats[int(signals["LayerIndex"])] = dict(signals)
        elif frame.name == "FG_LayerRefused":
            self.layer_refused[int(signals["LayerIndex"])] = int(signals["RefusedCells"])
        return True

    @property
    def map_not_anchored(self) -> bool:
        """The ECU says its global map has no anchor for the present (coverage held)."""
        return int(self.map_integrity.get("MapAnchor", MAP_ANCHORED)) == MAP_NOT_ANCHORED

    def anchor_text(self) -> str:
        """``map anchored``, ``MAP NOT ANCHORED: 120 m² held`` or ``map in odom (no GNSS)``.

        The area never anchored (so never drawn) follows when there is any.
        """
        mi = self.map_integrity
        if not mi:
            return "map -"
        anchor = int(mi["MapAnchor"])
        text = {
            MAP_ANCHORED: "map anchored",
            MAP_NOT_ANCHORED: f"MAP NOT ANCHORED: {float(mi['HeldArea']):.0f} m² held",
            MAP_ODOM_FRAME: "map in odom (no GNSS)",
        }.get(anchor, "map -")
        if float(mi["DroppedArea"]) > 0:
            text += f", {float(mi['DroppedArea']):.0f} m² never anchored"
        return text

    def _speed(self, frame: DecodedFrame, label: str, speed_signal: str, dir_signal: str) -> None:
        value = float(frame.signals[speed_signal])
        if value > SPEED_MAX_VALID:
            self.speeds.pop(label, None)
            return
        if int(frame.signals.get(dir_signal, 1)) == DIRECTION_REVERSE:
            value = -value
        self.speeds[label] = (value, frame.timestamp)

    def _pose(self, signals: dict[str, float | int | str]) -> None:
        x, y = float(signals["PoseX"]), float(signals["PoseY"])
        heading = float(signals["PoseHeading"])
        if x >= POSE_NOT_AVAILABLE_M or y >= POSE_NOT_AVAILABLE_M:
            self.pose = None
        else:
            self.pose = (x, y, heading if heading <= HEADING_MAX_VALID else None)
            self.last_pose = self.pose

    def _process_data(self, signals: dict[str, float | int | str]) -> None:
        if int(signals.get("PD_DDI", -1)) != j1939.DDI_ACTUAL_WORKING_WIDTH:
            return
        width = float(signals["PD_ActualWorkingWidth"])
        if 0 < width <= WORKING_WIDTH_MAX_M:
            self.working_width_m = width

    @property
    def pose_lost(self) -> bool:
        """The ECU had a pose and lost it, or says its pose is not valid (mapping stopped)."""
        if self.ecu_address is None:
            return False
        if self.last_pose is not None and self.pose is None:
            return True
        return bool(self.diagnostics) and not int(self.diagnostics.get("PoseValid", 1))

    def feed_dm1(self, source: int, payload: bytes) -> bool:
        """Update from a DM1 payload (a single frame or reassembled); True when the ECU's.

        Raises: MessageDecodeError (from :func:`fieldgrid.protocol.summaries.decode_dm1`).
        """
        if self.ecu_address is None or source != self.ecu_address:
            return False
        self.dm1 = decode_dm1(payload)
        self.frames_decoded += 1
        return True

    @property
    def speed(self) -> tuple[float, str] | None:
        """Signed speed (m/s) and its source: the best fresh one (MSS > GBSD > WBSD)."""
        if not self.speeds:
            return None
        newest = max(t for _v, t in self.speeds.values())
        for label in SPEED_PREFERENCE:
            entry = self.speeds.get(label)
            if entry is not None and entry[1] >= newest - SPEED_STALE_S:
                return entry[0], label
        return None

    def _heartbeat(self, sequence: int, timestamp: float) -> None:
        previous = self.heartbeat_sequence
        if previous is not None and sequence != HEARTBEAT_INITIAL:
            expected = 0 if previous == HEARTBEAT_INITIAL else (previous + 1) % HEARTBEAT_WRAP
            if sequence != expected:
                self.heartbeat_gaps += 1
        if self.last_heartbeat_at is not None and timestamp > self.last_heartbeat_at:
            interval = timestamp - self.last_heartbeat_at
            self.heartbeat_period_s = (
                interval
                if self.heartbeat_period_s is None
                else 0.8 * self.heartbeat_period_s + 0.2 * interval
            )
        self.last_heartbeat_at = timestamp
        self.heartbeat_sequence = sequence
        self.heartbeat_count += 1

    # ------------------------------------------------------------------ rendering
    def section_bar(self) -> str:
        """``[##..####]``: section 1 leftmost, # on, . off, ? unknown."""
        if not self.sections_on:
            return "[" + "?" * self.section_count + "]"
        return (
            "[" + "".join("#" if on else "." for on in self.sections_on[: self.section_count]) + "]"
        )

    def status_lines(self) -> list[str]:
        """The live status block."""
        if self.ecu_address is not None:
            name = self.ecu_name
            ecu = f"ECU 0x{self.ecu_address:02X} NAME {name if name else '(no claim seen)'}"
        elif self.cannot_claim is not None:
            ecu = f"ECU cannot claim an address (NAME {self.cannot_claim})"
        else:
            ecu = "ECU not seen yet"
        if self.heartbeat_sequence is None:
            hb = "heartbeat -"
        else:
            period = (
                "-"
                if self.heartbeat_period_s is None
                else f"{self.heartbeat_period_s * 1000:.0f} ms"
            )
            hb = (
                f"heartbeat seq {self.heartbeat_sequence:3d} period {period} "
                f"({self.heartbeat_count} seen, {self.heartbeat_gaps} gaps)"
            )
        area = "processed n/a" if self.processed_m2 is None else self.summary_text()
        diag = self.diagnostics
        if diag:
            d = (
                f"rx malformed {diag.get('RxMalformed')} n/a {diag.get('RxNotAvailable')} "
                f"unknown {diag.get('RxUnknownPgn')} overruns {diag.get('DeadlineOverruns')} "
                f"pose {'ok' if diag.get('PoseValid') else 'invalid'} "
                f"mapping {'on' if diag.get('MappingActive') else 'off'}"
                + (" STORAGE FAULT" if diag.get("StorageFault") else "")
            )
        else:
            d = "diagnostics -"
        health = self.bus_health
        if health:
            d += (
                f" | bus rx-overflow {health.get('RxOverflow')} tx-failed {health.get('TxFailed')}"
                f" foreign-src {health.get('RxForeignSource')}"
            )
        trust = self.input_trust
        if trust:
            d += (
                f" | refused: implausible {trust.get('RxImplausible')} unclaimed "
                f"{trust.get('RxUnclaimed')} our-address {trust.get('AddressViolations')}"
            )
        return [ecu, hb, f"{area}  sections {self.section_bar()}  {self.anchor_text()}", d]

    def summary_text(self) -> str:
        """``processed X m² (Y ha), overlap Z m² (P %)`` (0 where not known)."""
        return format_summary(self.processed_m2 or 0.0, self.overlap_m2 or 0.0)

    @property
    def overlap_percent(self) -> float | None:
        """Overlap as a share of the processed area (None while not known or nothing done)."""
        if not self.processed_m2 or self.overlap_m2 is None:
            return None
        return 100.0 * self.overlap_m2 / self.processed_m2

    def hint_bar(self) -> str:
        """``[..^^....]``: section 1 leftmost, ^ ahead processed, . work, ? n/a, - none."""
        if not self.section_hints:
            return "[" + "?" * self.section_count + "]"
        hints = self.section_hints[: self.section_count]
        return "[" + "".join(HINT_SYMBOLS.get(h, "?") for h in hints) + "]"

    def speed_text(self) -> str:
        """``speed 2.50 m/s (9.0 km/h, MSS)`` or ``speed -``."""
        speed = self.speed
        if speed is None:
            return "speed -"
        value, label = speed
        return f"speed {value:.2f} m/s ({value * 3.6:.1f} km/h, {label})"

    def pose_text(self) -> str:
        """``pose x 12.30 y -4.50 m heading 90.0°`` or ``pose -``."""
        if self.pose is None:
            return "pose -"
        x, y, heading = self.pose
        hdg = "-" if heading is None else heading_degrees(heading)
        return f"pose x {x:.2f} y {y:.2f} m heading {hdg}"

    def health_text(self) -> str | None:
        """Cycle times, bus load and transport figures, None before FG_CycleHealth."""
        h = self.cycle_health
        if not h:
            return None
        return (
            f"cycle mean {float(h['CycleMeanTime']):.2f} max {float(h['CycleMaxTime']):.2f} ms"
            f" | bus load {float(h['BusLoad']):.1f} % (own {float(h['OwnBusLoad']):.1f} %)"
            f" | tp aborts {h['TpAborts']} blocks pending {h['BlocksPending']}"
            + (" throttled" if h.get("Throttled") else "")
            + self._schedule_text()
        )

    def _schedule_text(self) -> str:
        """`` | map deferred n late n dropped n latency x ms`` once FG_MapSchedule arrived."""
        s = self.map_schedule
        if not s:
            return ""
        latency = float(s["LatencyMax"])
        shown = "-" if latency >= LATENCY_NOT_AVAILABLE_MS else f"{latency:.1f} ms"
        return (
            f" | map deferred {s['DeferredCycles']} late {s['LateSteps']}"
            f" dropped {s['DroppedMeasurements']} latency {shown}"
        )

    def fault_lines(self) -> list[str]:
        """One line per active DM1 fault: ``SPN 520192 FMI 9 x3 speed input missing``."""
        if self.dm1 is None:
            return []
        return [
            f"SPN {f.spn} FMI {f.fmi} x{f.occurrence} {fault_text(f.spn)}" for f in self.dm1.faults
        ]

    def dm1_text(self) -> str | None:
        """``DM1 amber lamp, 2 faults: ...`` / ``DM1 no active faults``; None before a DM1."""
        if self.dm1 is None:
            return None
        faults = self.fault_lines()
        if not faults:
            return "DM1 no active faults"
        lamp = "amber lamp" if self.dm1.amber_on else "lamp off"
        return f"DM1 {lamp}, {len(faults)} fault{'s' if len(faults) != 1 else ''}: " + "; ".join(
            faults
        )

    def detail_lines(self) -> list[str]:
        """The status beyond :meth:`status_lines`; only what has been received."""
        lines: list[str] = []
        if self.speeds or self.pose is not None:
            lines.append(f"{self.speed_text()} | {self.pose_text()}")
        if self.section_hints:
            ahead = "-" if self.look_ahead_m is None else f"{self.look_ahead_m:.2f} m"
            lines.append(f"hints {self.hint_bar()} look-ahead {ahead}")
        health = self.health_text()
        if health:
            lines.append(health)
        if self.layer_stats:
            lines.append(
                "layers "
                + "; ".join(
                    f"{i}: occupied {st['OccupiedCells']} free {st['FreeCells']} "
                    f"fused {st['PatchesFused']}" + self._refused_text(i)
                    for i, st in sorted(self.layer_stats.items())
                )
            )
        dm1 = self.dm1_text()
        if dm1:
            lines.append(dm1)
        return lines

    def _refused_text(self, layer: int) -> str:
        """`` REFUSED n cells`` when the ECU lost evidence of the layer, else nothing."""
        cells = self.layer_refused.get(layer, 0)
        return f" REFUSED {cells} cells" if cells else ""

    def plain_lines(self) -> list[str]:
        """Everything the monitor shows, as text: :meth:`status_lines` + :meth:`detail_lines`."""
        return self.status_lines() + self.detail_lines()


def dm1_to_json(dm1: Dm1, source: int, timestamp: float) -> dict[str, Any]:
    """JSON-ready dict of the ECU's DM1, shaped like :func:`frame_to_json`.

    A lamp that is not available (or reserved) and an occurrence count of 127 (not
    available, J1939-73) are ``null``.
    """
    lamp = dm1.amber_warning_lamp
    return {
        "t": timestamp,
        "name": "DM1",
        "source": source,
        "pgn": j1939.PGN_DM1,
        "signals": {
            "AmberWarningLamp": lamp if lamp <= DM1_LAMP_VALID_MAX else None,
            "Faults": [
                {
                    "spn": f.spn,
                    "fmi": f.fmi,
                    "occurrence": (
                        None if f.occurrence == DM1_OCCURRENCE_NOT_AVAILABLE else f.occurrence
                    ),
                    "text": fault_text(f.spn),
                }
                for f in dm1.faults
            ],
        },
    }


def _not_a_value(message_name: str, signal: Any, value: SignalValue) -> bool:
    """True when ``value`` of cantools ``signal`` says error / not available.

    That is: outside the DBC's range (J1939 puts error / not available above the valid
    range), a value-table entry named NotAvailable or Error, or one of
    :data:`NOT_AVAILABLE_RAW`.
    """
    if isinstance(value, str):  # a value-table name (decode_choices)
        return "".join(ch for ch in value.lower() if ch.isalpha()) in NOT_A_VALUE_CHOICES
    number = float(value)
    if (signal.minimum is not None and number < signal.minimum - 1e-9 * abs(signal.scale)) or (
        signal.maximum is not None and number > signal.maximum + 1e-9 * abs(signal.scale)
    ):
        return True
    raw: int = round((number - signal.offset) / signal.scale)
    name = (signal.choices or {}).get(raw)
    if name is not None and _not_a_value(message_name, signal, str(name)):
        return True
    return NOT_AVAILABLE_RAW.get((message_name, signal.name)) == raw


def frame_to_json(frame: DecodedFrame, message: Any = None) -> dict[str, Any]:
    """JSON-ready dict of one decoded ECU frame.

    ``message``: the frame's cantools message; with it, every signal whose value means
    error / not available (see :func:`_not_a_value`) is ``null``, never its raw number.
    """
    signals: dict[str, SignalValue | None] = dict(frame.signals)
    if message is not None:
        for name, value in frame.signals.items():
            if _not_a_value(frame.name, message.get_signal_by_name(name), value):
                signals[name] = None
    return {
        "t": frame.timestamp,
        "name": frame.name,
        "source": frame.source,
        "pgn": frame.id.pgn,
        "signals": signals,
    }


class Monitor:
    """Read ``bus``, keep a :class:`MonitorState`, render it.

    Args:
        bus: the bus to listen on (only read).
        codec: DBC codec (default: the fieldgrid DBC).
        out: where status and JSON go.
        mode: ``"live"`` (redrawn block, for a terminal), ``"lines"`` (a status line every
            ``interval_s``), ``"json"`` (one object per ECU frame) or ``"quiet"``.
        columns: the width lines are broken to (None: the terminal's, read at every
            redraw, so a resized terminal never wraps them; lines mode into a pipe: a
            record is one line, unbroken).
    """

    def __init__(
        self,
        bus: can.BusABC,
        *,
        codec: MessageCodec | None = None,
        out: TextIO | None = None,
        mode: str = "live",
        interval_s: float = 0.5,
        clock: Callable[[], float] = time.monotonic,
        columns: int | None = None,
    ) -> None:
        """Set up; reads nothing yet."""
        if mode not in ("live", "lines", "json", "quiet"):
            raise InvalidValueError(f"unknown monitor mode {mode!r}")
        self.bus = bus
        self.codec = codec or MessageCodec()
        self.out = out if out is not None else sys.stdout
        self.mode = mode
        self.interval_s = interval_s
        self.state = MonitorState()
        self.transport = TransportReceiver(None)
        """Passive TP receiver: reassembles the ECU's DM1 BAM (answers nothing)."""
        self.passive: PassiveMap | None = None
        """If set, fed every frame: the map rebuilt from transfers to other gateways."""
        self.lock: threading.Lock | threading.RLock = threading.Lock()
        """Held by :meth:`run` while it feeds a frame: readers in other threads take it."""
        self.last_ecu_frame_at: float | None = None
        """``clock()`` when the latest ECU frame was fed."""
        self.columns = columns
        self._clock = clock
        self._stop = threading.Event()
        self._drawn_lines = 0

    def stop(self) -> None:
        """Make :meth:`run` return soon (thread safe)."""
        self._stop.set()

    def handle(self, msg: can.Message) -> DecodedFrame | None:
        """Decode and feed one frame; returns it when it was the ECU's (DBC messages only).

        DM1 (not in the DBC) is decoded from a single frame or, with more than one fault,
        from the BAM that the passive :attr:`transport` receiver reassembles.
        """
        if self.passive is not None:
            self.passive.feed(msg, self._clock())
        if msg.is_extended_id and not msg.is_error_frame and not msg.is_remote_frame:
            pgn = j1939.pgn_of(msg.arbitration_id & 0x1FFFFFFF)
            if pgn == j1939.PGN_DM1:
                self._dm1(msg.arbitration_id & 0xFF, bytes(msg.data), msg.timestamp)
                return None
            if pgn in (j1939.PGN_TP_CM, j1939.PGN_TP_DT):
                # broadcasts only (DM1 by BAM): transfers to a subscriber are its business
                if msg.arbitration_id & 0xFF00 == j1939.GLOBAL_ADDRESS << 8:
                    self.transport.feed(msg, self._clock())
                for done in self.transport.messages():
                    if done.pgn == j1939.PGN_DM1:
                        self._dm1(done.source, done.data, msg.timestamp)
                return None
        try:
            frame = self.codec.decode_frame(msg)
        except MessageDecodeError:
            # fieldgridd sends the heartbeat as 8 bytes (0xFF padded, like common ISOBUS
            # stacks); a node sending only the sequence byte decodes too
            frame = None
            if msg.arbitration_id >> 8 & 0x3FFFF == j1939.PGN_HEARTBEAT and msg.data:
                frame = self.codec.decode_frame(msg, allow_truncated=True)
            if frame is None:
                self.state.frames_malformed += 1
                return None
        if frame is None or not self.state.feed(frame):
            return None
        self.last_ecu_frame_at = self._clock()
        if self.mode == "json":
            message = self.codec.message(frame.name)
            self.out.write(json.dumps(frame_to_json(frame, message)) + "\n")
            self.out.flush()
        return frame

    def _dm1(self, source: int, payload: bytes, timestamp: float) -> None:
        try:
            if not self.state.feed_dm1(source, payload):
                return
        except MessageDecodeError:
            self.state.frames_malformed += 1
            return
        self.last_ecu_frame_at = self._clock()
        if self.mode == "json" and self.state.dm1 is not None:
            self.out.write(json.dumps(dm1_to_json(self.state.dm1, source, timestamp)) + "\n")
            self.out.flush()

    def poll(self) -> None:
        """Expire a DM1 BAM that stopped (T1); linear in the open sessions (0 or 1)."""
        self.transport.poll(self._clock())
        if self.passive is not None:
            self.passive.poll(self._clock())

    @property
    def ecu_seen(self) -> bool:
        """True once any frame of the ECU was fed."""
        return self.last_ecu_frame_at is not None

    def silence_s(self) -> float | None:
        """Seconds since the latest ECU frame (None: none yet)."""
        if self.last_ecu_frame_at is None:
            return None
        return self._clock() - self.last_ecu_frame_at

    def render(self) -> None:
        """Draw the status block once (live: in place on a terminal)."""
        lines = self.state.plain_lines()
        if self.mode == "live":
            # one column spare: some terminals wrap a line that fills the last column
            columns = self.columns or shutil.get_terminal_size().columns
            lines = fit_lines(lines, columns - 1)
            if self._drawn_lines:
                self.out.write(f"\x1b[{self._drawn_lines}F")
            # a block that shrank leaves its old last lines: clear to the end of the screen
            self.out.write("".join(f"\x1b[2K{line}\n" for line in lines) + "\x1b[J")
            self._drawn_lines = len(lines)
        elif self.mode == "lines":
            record = "monitor: " + " | ".join(lines)
            width = self.columns
            if width is None and self.out.isatty():
                width = shutil.get_terminal_size().columns
            # piped (a log, grep): one record a line; on a terminal, broken to its width
            physical = [record] if width is None else fit_lines([record], width - 1)
            self.out.write("".join(f"{line}\n" for line in physical))
        self.out.flush()

    def run(self, duration_s: float | None = None) -> MonitorState:
        """Listen until ``duration_s`` passed (None: until :meth:`stop`) and return the state.

        Raises: what the bus's ``recv`` raises (``can.CanOperationError``).
        """
        start = self._clock()
        next_render = start
        while not self._stop.is_set():
            now = self._clock()
            if duration_s is not None and now - start >= duration_s:
                break
            if self.mode in ("live", "lines") and now >= next_render:
                self.render()
                next_render = now + self.interval_s
            msg = self.bus.recv(0.05)
            with self.lock:
                if msg is not None:
                    self.handle(msg)
                self.poll()
        if self.mode in ("live", "lines"):
            self.render()
        return self.state

    def summary(self) -> str:
        """``summary: processed ... m² (... ha), overlap ... m² (... %)``."""
        return f"summary: {self.state.summary_text()}"
