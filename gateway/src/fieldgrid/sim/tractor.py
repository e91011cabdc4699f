"""Tractor + 8-section implement simulator that drives a scenario onto the bus as real frames.

Nodes (fixed addresses, not arbitrary-address capable, industry group 2):

* tractor ECU 0xF0: WheelBasedSpeedDistance (PGN 0xFE48) every tick;
* navigation 0x1C: VehicleHeading (PGN 127250) every tick, sent before the WBSD; and, unless
  switched off (:class:`~fieldgrid.sim.navigation.NavigationConfig`), before the heading: RateOfTurn
  (127251) and Attitude (127257) every tick, PositionRapid (129025) every tick and GNSS Position
  Data (129029, a fast packet of 7 frames) every 10th tick, i.e. once per scenario second;
* implement 0x86: ProcessData (PGN 0xCB00 to 0xFF) DDI 161 every tick and at once on a change.

Order within a tick: [RateOfTurn, Attitude, PositionRapid, 129029 frames], VehicleHeading,
WBSD, ProcessData, so the heading still comes right before the WBSD.

Navigation values (NMEA 2000 signs): the rate of turn is the path's heading rate, positive turning
to starboard (clockwise, as the heading), in rad per *wall* second (scenario rate x ``time_scale``,
like the speed field); attitude yaw = heading (wrapped to +-pi), pitch = roll = 0 (a flat field);
the positions are the reference point's: local x east, y north, z = 0 on the tangent plane at
:attr:`~fieldgrid.sim.navigation.NavigationConfig.origin`, converted exactly to WGS84
(:class:`fieldgrid.protocol.geodesy.LocalEnu`), optionally with Gaussian horizontal noise
(``gnss_sigma_m``, seeded, drawn once per fix so 129025 and 129029 of one tick agree). The 129029
says RTK fixed, 14 satellites, HDOP 0.8, the height above the ellipsoid, one reference station; its
UTC is ``utc_start`` + the simulator clock time since construction.

A tick is 100 ms of scenario time, i.e. ``0.1 / time_scale`` s of wall time. With
``time_scale`` k the vehicle moves k times faster in wall time and the frames say so: the
speed field is k x the scenario speed and each tick's distance increment is speed x tick
period, the same per frame as at k = 1. When a section mask changes between two ticks and
``sync_switches`` is on (default), the switch is sent at the moment the reference point
crosses the boundary, preceded by a PositionRapid (when GNSS is on), a heading and a WBSD for
that exact position, so that a receiver loses nothing to tick quantisation.

The simulator reads and discards whatever arrives on its bus (answering a request for
address claimed), so give it a bus of its own. Time is injected (``clock``/``sleep``) so tests
run it instantly with a fake clock.
"""

from __future__ import annotations

import datetime as dt
import itertools
import math
import random
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import can

from fieldgrid.errors import InvalidValueError
from fieldgrid.protocol import j1939
from fieldgrid.protocol import nmea2000 as n2k
from fieldgrid.protocol.geodesy import Geodetic, LocalEnu
from fieldgrid.protocol.messages import MessageCodec
from fieldgrid.sim.geometry import ALL_OFF, Arc, Implement, PlacedSegment, Pose, Segment, place
from fieldgrid.sim.navigation import DEFAULT_GNSS_ORIGIN, DEFAULT_NAVIGATION, NavigationConfig
from fieldgrid.sim.scenarios import Scenario, get_scenario
from fieldgrid.sim.truth import Truth

TICK_S = 0.1
"""Scenario time of one tick (the 100 ms period of WBSD, heading and process data)."""
WBSD_DISTANCE_WRAP = 0xFB000000  # raw values above 0xFAFFFFFF are not available
WBSD_MAX_SPEED_RAW = 0xFAFF
HEADING_RAW_FULL_TURN = 62832  # round(2*pi / 1e-4)
NOT_AVAILABLE_16_SIGNED = 0x7FFF
SECTION_NOT_INSTALLED = 3
RATE_OF_TURN_SCALE = 3.125e-8  # rad/s per bit
RATE_OF_TURN_RAW_MIN = -0x80000000
RATE_OF_TURN_RAW_MAX = 0x7FFFFFFC  # above: reserved / error / not available
ANGLE16_RAW_MAX = 31416  # int16 1e-4 rad within +-pi
POSITION_RAPID_SCALE = 1e-7  # deg per bit
_EPOCH = dt.datetime(1970, 1, 1, tzinfo=dt.UTC)


@dataclass(frozen=True, slots=True)
class SimNode:
    """One simulated node: its source address and NAME."""

    label: str
    address: int
    name: j1939.Name


def default_nodes() -> tuple[SimNode, SimNode, SimNode]:
    """Tractor 0xF0, navigation 0x1C, implement 0x86; distinct NAMEs, industry group 2."""
    ig = j1939.INDUSTRY_GROUP_AGRICULTURE
    return (
        SimNode(
            "tractor",
            0xF0,
            j1939.Name(
                identity_number=0x1F0,
                manufacturer_code=0x7FE,
                function=134,
                vehicle_system=1,
                industry_group=ig,
            ),
        ),
        SimNode(
            "navigation",
            0x1C,
            j1939.Name(
                identity_number=0x11C,
                manufacturer_code=0x7FE,
                function=23,
                vehicle_system=0,
                industry_group=ig,
            ),
        ),
        SimNode(
            "implement",
            0x86,
            j1939.Name(
                identity_number=0x186,
                manufacturer_code=0x7FE,
                function=128,
                vehicle_system=4,
                industry_group=ig,
            ),
        ),
    )


@dataclass(frozen=True, slots=True)
class PoseStamp:
    """The vehicle pose at a clock instant and the motion that continues it.

    Published by :class:`Simulator` as one immutable object at every pose change, so another
    thread (the LiDAR simulator) reads a consistent snapshot without a lock.
    """

    time_s: float
    """Simulator clock time at which :attr:`pose` was reached."""
    pose: Pose
    speed_mps: float
    """Scenario speed (m/s of scenario time)."""
    yaw_rate: float
    """Heading rate, rad per scenario second, clockwise positive (as the heading)."""

    def extrapolate(self, time_s: float, time_scale: float, horizon_s: float = TICK_S) -> Pose:
        """Pose at clock ``time_s``: the motion continued for at most ``horizon_s`` scenario s."""
        dt = min(max((time_s - self.time_s) * time_scale, 0.0), horizon_s)
        if dt == 0.0 or self.speed_mps == 0.0:
            return self.pose
        p, v, w = self.pose, self.speed_mps, self.yaw_rate
        h1 = p.heading + w * dt
        if abs(w * dt) < 1e-9:
            return Pose(p.x + v * dt * math.sin(p.heading), p.y + v * dt * math.cos(p.heading), h1)
        r = v / w
        return Pose(
            p.x + r * (math.cos(p.heading) - math.cos(h1)),
            p.y + r * (math.sin(h1) - math.sin(p.heading)),
            h1,
        )


class Simulator:
    """Drives paths onto a bus as WBSD, heading and process data frames.

    Args:
        bus: a bus used by this simulator alone.
        time_scale: wall-time speed-up (> 0); tick period is ``0.1 / time_scale`` s.
        speed_mps: scenario speed used by :meth:`drive` when none is given.
        implement: section count and geometry (the frames carry ``implement.sections``).
        codec: DBC codec (default: the fieldgrid DBC).
        clock, sleep: monotonic clock and sleep (inject fakes in tests).
        progress: called with one line per phase; None for silence.
        sync_switches: send a section change at the exact crossing (see module docstring).
        answer_requests: answer a request for PGN 0xEE00 with address claims.
        nodes: source addresses and NAMEs (default :func:`default_nodes`).
        navigation: rate of turn, attitude and GNSS frames of the navigation node (default
            :data:`DEFAULT_NAVIGATION`: all on, origin 52 N 10 E 100 m, no noise); None for the
            heading only.
        wheel_slip: the wheels slip this fraction: WBSD reports speed and distance
            ``1 + wheel_slip`` times the true ones (0.05: 5 % fast), as a tractor under draft.

    Raises:
        ValueError: ``time_scale`` or ``speed_mps`` not positive, or the scaled speed does not
            fit the WBSD speed field (64.255 m/s).
    """

    def __init__(
        self,
        bus: can.BusABC,
        *,
        time_scale: float = 1.0,
        speed_mps: float = 4.0,
        implement: Implement | None = None,
        codec: MessageCodec | None = None,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        progress: Callable[[str], None] | None = None,
        sync_switches: bool = True,
        answer_requests: bool = True,
        nodes: Sequence[SimNode] | None = None,
        navigation: NavigationConfig | None = DEFAULT_NAVIGATION,
        wheel_slip: float = 0.0,
    ) -> None:
        """Set up; sends nothing yet."""
        if time_scale <= 0:
            raise InvalidValueError(f"time_scale must be positive, got {time_scale}")
        self.bus = bus
        self.time_scale = time_scale
        self.speed_mps = self._check_speed(speed_mps)
        self.implement = implement or Implement()
        self.codec = codec or MessageCodec()
        self._clock = clock
        self._sleep = sleep
        self._progress = progress
        self.sync_switches = sync_switches
        self.answer_requests = answer_requests
        self.nodes = tuple(nodes) if nodes is not None else default_nodes()
        self._address = {node.label: node.address for node in self.nodes}
        self._stop = threading.Event()
        # vehicle state
        self.pose = Pose()
        self.distance_m = 0.0
        """Cumulative path distance of the reference point (what WBSD reports)."""
        self.sections = ALL_OFF
        self.speed_now_mps = 0.0
        """Scenario speed of the current motion (0 while standing)."""
        self._sid = 0
        self._next_tick: float | None = None
        self.frames_sent = 0
        self.late_ticks = 0
        """Ticks that were more than a period late (the schedule was then reset)."""
        self.pose_stamp: PoseStamp | None = None
        """Latest pose with its time and motion (None before the first tick); thread safe."""
        self.navigation = navigation
        self.wheel_slip = wheel_slip
        self.speed_heading_silent = False
        """True: the tractor's WBSD and the heading are not sent (a dropout); the machine moves
        on and every other frame goes out. Thread safe to toggle while driving."""
        self.enu = LocalEnu(navigation.origin if navigation else DEFAULT_GNSS_ORIGIN)
        """The local frame's tangent plane: pose x east, y north."""
        self._rng = random.Random(navigation.seed if navigation else 0)  # noqa: S311 - noise
        self._ticks = 0
        self._fast_packet_sequence = 0
        self._clock_at_start = clock()

    # ------------------------------------------------------------------ helpers
    def _check_speed(self, speed_mps: float) -> float:
        if speed_mps < 0 or round(speed_mps * self.time_scale * 1000) > WBSD_MAX_SPEED_RAW:
            raise InvalidValueError(
                f"speed {speed_mps} m/s x time scale {self.time_scale} does not fit WBSD"
            )
        return speed_mps

    @property
    def tick_period_s(self) -> float:
        """Wall time between ticks."""
        return TICK_S / self.time_scale

    def stop(self) -> None:
        """Ask a running :meth:`drive`/:meth:`stand` to return soon (thread safe)."""
        self._stop.set()

    @property
    def stopped(self) -> bool:
        """True after :meth:`stop`."""
        return self._stop.is_set()

    def _say(self, line: str) -> None:
        if self._progress is not None:
            self._progress(line)

    def _send(self, msg: can.Message) -> None:
        self.bus.send(msg)
        self.frames_sent += 1

    def _wait_until(self, deadline: float) -> None:
        now = self._clock()
        if deadline > now:
            self._sleep(deadline - now)

    def _next_deadline(self, fraction: float = 1.0) -> float:
        """Deadline of the next tick, ``fraction`` of a period after the previous one."""
        now = self._clock()
        if self._next_tick is None or now - self._next_tick > self.tick_period_s:
            if self._next_tick is not None:
                self.late_ticks += 1
            self._next_tick = now
        self._next_tick += self.tick_period_s * fraction
        return self._next_tick

    def _publish_pose(self, yaw_rate: float = 0.0) -> None:
        self.pose_stamp = PoseStamp(self._clock(), self.pose, self.speed_now_mps, yaw_rate)

    def pose_at_time(self, time_s: float) -> Pose | None:
        """Vehicle pose at clock ``time_s``; None before the first tick.

        The last tick's pose, its motion continued for at most one tick. Thread safe: use it
        as the LiDAR simulator's pose source.
        """
        stamp = self.pose_stamp
        return None if stamp is None else stamp.extrapolate(time_s, self.time_scale)

    # ------------------------------------------------------------------ single frames
    def claim_addresses(self) -> None:
        """Send an AddressClaimed (PGN 0xEE00 to global) for each node."""
        for node in self.nodes:
            self._send(
                self.codec.encode("AddressClaimed", node.name.to_signals(), source=node.address)
            )

    def send_wbsd(self, speed_mps: float | None = None, distance_m: float | None = None) -> None:
        """Send WheelBasedSpeedDistance.

        ``speed_mps`` is the *reported* (wall-time) speed; default: current scenario speed x
        time scale. ``distance_m`` default: the cumulative distance. Direction forward, other
        fields not available.
        """
        factor = 1.0 + self.wheel_slip
        speed = self.speed_now_mps * self.time_scale * factor if speed_mps is None else speed_mps
        distance = self.distance_m * factor if distance_m is None else distance_m
        self._send(
            self.codec.encode(
                "WheelBasedSpeedDistance",
                {
                    "WheelBasedSpeed": min(round(speed * 1000), WBSD_MAX_SPEED_RAW),
                    "WheelBasedDistance": round(distance * 1000) % WBSD_DISTANCE_WRAP,
                    "MaxTimeOfTractorPower": 0xFF,
                    "MachineDirection": 1,
                    "KeySwitchState": 3,
                    "StartStopState": 3,
                    "OperatorDirectionReversed": 3,
                },
                source=self._address["tractor"],
                scaling=False,
                strict=False,
            )
        )

    def send_heading(self, heading_rad: float | None = None) -> None:
        """Send VehicleHeading (true, clockwise from north); default the current heading."""
        heading = self.pose.heading if heading_rad is None else heading_rad
        raw = round((heading % math.tau) * 1e4) % HEADING_RAW_FULL_TURN
        self._send(
            self.codec.encode(
                "VehicleHeading",
                {
                    "HeadingSID": self._sid,
                    "Heading": raw,
                    "Deviation": NOT_AVAILABLE_16_SIGNED,
                    "Variation": NOT_AVAILABLE_16_SIGNED,
                    "HeadingReference": 0,
                },
                source=self._address["navigation"],
                scaling=False,
                strict=False,
            )
        )

    # ------------------------------------------------------------------ navigation frames
    @property
    def yaw_rate_now(self) -> float:
        """Heading rate of the current motion, rad per scenario s, clockwise positive."""
        stamp = self.pose_stamp
        return 0.0 if stamp is None else stamp.yaw_rate

    def geodetic_of(self, pose: Pose | None = None) -> Geodetic:
        """WGS84 position of ``pose`` (default the current one) on the origin's tangent plane."""
        pose = self.pose if pose is None else pose
        return self.enu.to_geodetic((pose.x, pose.y, 0.0))

    def _fix(self) -> Geodetic:
        """The GNSS fix of the current pose: exact, or with the configured noise."""
        sigma = self.navigation.gnss_sigma_m if self.navigation else 0.0
        if sigma == 0.0:
            return self.geodetic_of()
        east = self.pose.x + self._rng.gauss(0.0, sigma)
        north = self.pose.y + self._rng.gauss(0.0, sigma)
        return self.enu.to_geodetic((east, north, 0.0))

    def send_rate_of_turn(self, rate_rad_s: float | None = None) -> None:
        """Send RateOfTurn 127251 (rad/s, positive clockwise = to starboard).

        Default: the current heading rate x time scale (the wall-time rate, like the speed).
        """
        rate = self.yaw_rate_now * self.time_scale if rate_rad_s is None else rate_rad_s
        raw = n2k.to_raw_signed(
            rate, RATE_OF_TURN_SCALE, RATE_OF_TURN_RAW_MIN, RATE_OF_TURN_RAW_MAX
        )
        self._send(
            self.codec.encode(
                "RateOfTurn",
                {"RateOfTurnSID": self._sid, "RateOfTurn": raw},
                source=self._address["navigation"],
                scaling=False,
                strict=False,
            )
        )

    def send_attitude(self, yaw_rad: float | None = None) -> None:
        """Send Attitude 127257: yaw (default the heading, clockwise), pitch = roll = 0."""
        yaw = self.pose.heading if yaw_rad is None else yaw_rad
        wrapped = math.remainder(yaw, math.tau)  # [-pi, pi]
        raw = n2k.to_raw_signed(wrapped, 1e-4, -ANGLE16_RAW_MAX, ANGLE16_RAW_MAX)
        self._send(
            self.codec.encode(
                "Attitude",
                {
                    "AttitudeSID": self._sid,
                    "AttitudeYaw": raw,
                    "AttitudePitch": 0,
                    "AttitudeRoll": 0,
                },
                source=self._address["navigation"],
                scaling=False,
                strict=False,
            )
        )

    def send_position_rapid(self, position: Geodetic | None = None) -> None:
        """Send PositionRapid 129025 of ``position`` (default: the current pose's fix)."""
        g = self._fix() if position is None else position
        lat = n2k.to_raw_signed(g.latitude_deg, POSITION_RAPID_SCALE, -900_000_000, 900_000_000)
        lon = n2k.to_raw_signed(
            g.longitude_deg, POSITION_RAPID_SCALE, -1_800_000_000, 1_800_000_000
        )
        self._send(
            self.codec.encode(
                "PositionRapid",
                {"Latitude": lat, "Longitude": lon},
                source=self._address["navigation"],
                scaling=False,
                strict=False,
            )
        )

    def gnss_position(self, position: Geodetic | None = None) -> n2k.GnssPosition:
        """The 129029 content the simulator sends now for ``position`` (default: a new fix)."""
        nav = self.navigation or DEFAULT_NAVIGATION
        g = self._fix() if position is None else position
        elapsed = dt.timedelta(seconds=self._clock() - self._clock_at_start)
        utc = (nav.utc_start + elapsed).astimezone(dt.UTC)
        since_epoch = utc - _EPOCH
        midnight = utc.replace(hour=0, minute=0, second=0, microsecond=0)
        stations = (
            ()
            if nav.correction_age_s is None
            else (n2k.ReferenceStation(0, 0xFFF, nav.correction_age_s),)
        )
        return n2k.GnssPosition(
            sid=self._sid,
            days_since_1970=since_epoch.days,
            seconds_since_midnight=(utc - midnight).total_seconds(),
            latitude_deg=g.latitude_deg,
            longitude_deg=g.longitude_deg,
            altitude_m=g.height_m,
            gnss_type=nav.gnss_type,
            method=nav.method,
            integrity=0,
            satellites=nav.satellites,
            hdop=nav.hdop,
            pdop=nav.pdop,
            reference_stations=stations,
        )

    def send_gnss_position(self, position: Geodetic | None = None) -> None:
        """Send GNSS Position Data 129029 as a fast packet (priority 3, next sequence counter)."""
        payload = n2k.encode_gnss_position(self.gnss_position(position))
        frames = n2k.encode_fast_packet(
            n2k.PGN_GNSS_POSITION_DATA,
            payload,
            source=self._address["navigation"],
            sequence=self._fast_packet_sequence,
            priority=n2k.PRIORITY_GNSS_POSITION_DATA,
        )
        self._fast_packet_sequence = (self._fast_packet_sequence + 1) % 8
        for frame in frames:
            self._send(frame)

    def _send_navigation(self) -> None:
        """The navigation frames of one tick (before its heading)."""
        nav = self.navigation
        if nav is None:
            return
        if nav.rate_of_turn:
            self.send_rate_of_turn()
        if nav.attitude:
            self.send_attitude()
        if nav.gnss:
            fix = self._fix()
            self.send_position_rapid(fix)
            if self._ticks % nav.gnss_every_ticks == 0:
                self.send_gnss_position(fix)

    def send_sections(self, mask: int | None = None) -> None:
        """Send ProcessData DDI 161 (value command, element 1) for ``mask`` (default current).

        Sections beyond the implement's count are sent as 3 (not installed).
        """
        mask = self.sections if mask is None else mask
        signals: dict[str, int | float | str] = {
            "PD_Command": 3,
            "PD_ElementNumber": 1,
            "PD_DDI": j1939.DDI_ACTUAL_CONDENSED_WORK_STATE_1_16,
        }
        for i in range(16):
            state = (mask >> i) & 1 if i < self.implement.sections else SECTION_NOT_INSTALLED
            signals[f"SectionState_{i + 1}"] = state
        self._send(
            self.codec.encode(
                "ProcessData",
                signals,
                source=self._address["implement"],
                destination=j1939.GLOBAL_ADDRESS,
            )
        )

    def set_sections(self, mask: int) -> None:
        """Change the section mask and send it at once if it changed."""
        if mask != self.sections:
            self.sections = mask
            self.send_sections()

    def _send_switch(self) -> None:
        """The frames of a section switch at the exact crossing (between two ticks)."""
        if self.navigation is not None and self.navigation.gnss:
            self.send_position_rapid()
        if not self.speed_heading_silent:
            self.send_heading()
            self.send_wbsd()
        self.send_sections()

    def _send_tick(self) -> None:
        self._send_navigation()
        if not self.speed_heading_silent:
            self.send_heading()
            self.send_wbsd()
        self.send_sections()
        self._sid = (self._sid + 1) % 253
        self._ticks += 1
        self._serve_requests()

    def _serve_requests(self) -> None:
        if not self.answer_requests:
            return
        while (msg := self.bus.recv(0.0)) is not None:
            try:
                frame = self.codec.decode_frame(msg)
            except Exception:  # noqa: S112 - whatever others send must not stop us
                continue
            if frame is None or frame.name != "Request":
                continue
            if int(frame.signals["RequestedPGN"]) != j1939.PGN_ADDRESS_CLAIMED:
                continue
            for node in self.nodes:
                if frame.id.destination in (j1939.GLOBAL_ADDRESS, node.address):
                    self._send(
                        self.codec.encode(
                            "AddressClaimed", node.name.to_signals(), source=node.address
                        )
                    )

    # ------------------------------------------------------------------ motion
    def stand(self, duration_s: float, until: Callable[[], bool] | None = None) -> None:
        """Keep sending standing-still ticks (speed 0, same distance) for ``duration_s``.

        ``duration_s`` is scenario time (wall time ``duration_s / time_scale``); returns early
        when ``until()`` becomes true (checked every tick) or after :meth:`stop`.
        """
        self.speed_now_mps = 0.0
        ticks = max(1, round(duration_s / TICK_S))
        for _ in range(ticks):
            if self._stop.is_set() or (until is not None and until()):
                return
            self._wait_until(self._next_deadline())
            self._publish_pose()
            self._send_tick()

    def drive(self, segments: Sequence[Segment], speed_mps: float | None = None) -> Pose:
        """Drive ``segments`` from the current pose at ``speed_mps`` (scenario m/s).

        Blocks for about ``length / speed / time_scale`` s. Returns the final pose; the
        section mask of the last segment stays set.

        Raises:
            ValueError: speed not positive or too high for WBSD.
        """
        speed = self._check_speed(self.speed_mps if speed_mps is None else speed_mps)
        if speed <= 0:
            raise InvalidValueError("drive needs a positive speed")
        placed = place(segments, self.pose)
        if not placed:
            return self.pose
        total = placed[-1].s1
        step = speed * TICK_S
        self.speed_now_mps = speed
        base_distance = self.distance_m
        self._publish_pose(_yaw_rate(placed[0].segment, speed))  # motion starts now
        index = 0

        def pose_at(s: float) -> tuple[Pose, int]:
            nonlocal index
            while index + 1 < len(placed) and s >= placed[index].s1:
                index += 1
            return placed[index].pose_at(s), placed[index].segment.sections

        def move_to(s: float) -> None:
            self.pose, mask = pose_at(s)
            self.distance_m = base_distance + s
            self.sections = mask
            self._publish_pose(_yaw_rate(placed[index].segment, speed))

        first_mask = placed[0].segment.sections
        self.set_sections(first_mask)
        boundaries = _switch_points(placed)
        eps = 1e-9
        k = 0
        s = 0.0
        while s < total and not self._stop.is_set():
            k += 1
            s_next = k * step
            if s_next > total - eps:
                s_next = total
            # a short last step takes a proportionally shorter time: speed stays exact
            deadline = self._next_deadline((s_next - s) / step)
            if self.sync_switches:
                for b in boundaries:
                    if s + eps < b < s_next - eps:
                        self._wait_until(deadline - self.tick_period_s * (s_next - b) / step)
                        move_to(b)
                        self._send_switch()
            self._wait_until(deadline)
            move_to(s_next)
            if s_next >= total:
                # the end pose belongs to the last segment, not a following one
                self.pose = placed[-1].end
                self.sections = placed[-1].segment.sections
                self._publish_pose(_yaw_rate(placed[-1].segment, speed))
            self._send_tick()
            s = s_next
        return self.pose

    def run_phases(self, scenario: Scenario, *, speed_mps: float | None = None) -> None:
        """Drive every phase of ``scenario``, announcing each through ``progress``."""
        for number, phase in enumerate(scenario.phases, 1):
            if self._stop.is_set():
                return
            self._say(f"sim: phase {number}/{len(scenario.phases)}: {phase.name}")
            self.drive(phase.segments, speed_mps)

    def run_scenario(
        self,
        scenario: str | Scenario = "field",
        *,
        speed_mps: float | None = None,
        lead_in_s: float = 1.0,
        lead_out_s: float = 1.0,
    ) -> Truth:
        """Claim addresses, stand ``lead_in_s``, drive all phases, switch off, stand ``lead_out_s``.

        Durations are scenario seconds. Returns the scenario's truth (also reported through
        ``progress``).

        Raises:
            KeyError: unknown scenario name.
        """
        if isinstance(scenario, str):
            scenario = get_scenario(scenario)
        truth = scenario.truth()
        self._say(
            f"sim: scenario {scenario.name}, {len(scenario.phases)} phases, "
            f"time scale {self.time_scale:g}"
        )
        self.claim_addresses()
        self.stand(lead_in_s)
        self.run_phases(scenario, speed_mps=speed_mps)
        self.set_sections(ALL_OFF)
        self._say("sim: stop")
        self.stand(lead_out_s)
        self._say(f"sim: truth: {truth.summary()}")
        return truth


def _yaw_rate(segment: Segment, speed_mps: float) -> float:
    """Heading rate (rad/s, clockwise positive) of driving ``segment`` at ``speed_mps``."""
    if isinstance(segment, Arc):
        return (1.0 if segment.turn == "right" else -1.0) * speed_mps / segment.radius_m
    return 0.0


def _switch_points(placed: Sequence[PlacedSegment]) -> list[float]:
    points = []
    for before, after in itertools.pairwise(placed):
        if before.segment.sections != after.segment.sections:
            points.append(after.s0)
    return points
