"""What the sensor simulators (LiDAR, camera, ultrasonic) share: the schedule and the base class.

:class:`PeriodicStream` runs one periodic stream of items (scans, images, detection lists,
echo slots) on a clock, each prepared from the pose at the instant it goes out: the daemon dates
sensor data by its arrival. :class:`SensorSimulator` is the simulators' base: their streams
started and stopped together, the frames sent with errors counted, and one set of schedule
counts (``late``, ``dropped_late``, ``skipped``) summed over the streams.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any, ClassVar, Generic, TypeVar

import can

from fieldgrid.errors import InvalidValueError
from fieldgrid.sim.geometry import Pose

PoseSource = Callable[[float], Pose | None]
"""The vehicle pose at a clock time, None while there is none (the slot is skipped)."""

T = TypeVar("T")


class PeriodicStream(Generic[T]):
    """One periodic item stream: prepare an item from the pose ahead of its slot, send on time.

    Slots every ``1 / (rate_hz * time_scale)`` s of ``clock`` time. ``pose_source(deadline)``
    gives the pose for the instant the item is sent; None skips the slot (``skipped``). The
    item is prepared ``max(min_lead * period, 1.5 x the last prepare cost)`` (at most 0.9
    periods) before its deadline; one still not ready a quarter period after it is dropped
    (``dropped_late``). A slot more than a period late restarts the schedule one preparation
    ahead (counted in ``late``).
    """

    def __init__(
        self,
        name: str,
        rate_hz: float,
        time_scale: float,
        prepare: Callable[[Pose, float], T],
        send: Callable[[T], object],
        *,
        stop: threading.Event,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] | None = None,
        min_lead: float = 0.0,
    ) -> None:
        """Raises ValueError for a non-positive rate or time scale."""
        if rate_hz <= 0 or time_scale <= 0:
            raise InvalidValueError("rate_hz and time_scale must be positive")
        self.name = name
        self.period_s = 1.0 / (rate_hz * time_scale)
        self._prepare, self._send = prepare, send
        self._stop, self._clock, self._sleep = stop, clock, sleep
        self._min_lead = min_lead
        self._next: float | None = None
        self._cost = 0.0
        self.slots = 0
        self.late = 0
        self.dropped_late = 0
        """Items prepared too slowly to go out within ``max_lateness_s`` of their slot."""
        self.skipped = 0
        self._thread: threading.Thread | None = None

    @property
    def max_lateness_s(self) -> float:
        """Lateness after its slot beyond which an item is dropped: a quarter of a period.

        50 ms for 5 Hz images, i.e. 0.2 m at 4 m/s.
        """
        return 0.25 * self.period_s

    @property
    def lead_s(self) -> float:
        """How long before its deadline the next item is prepared."""
        return min(0.9 * self.period_s, max(self._min_lead * self.period_s, 1.5 * self._cost))

    def _wait(self, seconds: float) -> None:
        if seconds <= 0:
            return
        if self._sleep is not None:
            self._sleep(seconds)
        else:
            self._stop.wait(seconds)

    def _next_slot(self) -> tuple[float, float]:
        """The next slot's deadline, and when to start preparing its item."""
        now = self._clock()
        if self._next is not None and now - self._next <= self.period_s:
            self._next += self.period_s
            return self._next, self._next - self.lead_s
        if self._next is not None:
            self.late += 1
        # (Re)start: prepare now, due when ready. Restarted at `now`, the item would be late by
        # its whole cost, and with items that cost more than a period (an overloaded host)
        # every one would be dropped.
        self._next = now + max(self.lead_s, 1.5 * self._cost)
        return self._next, now

    def run(self, pose_source: PoseSource, *, slots: int | None = None) -> None:
        """Run slots until stopped (or ``slots`` slots have passed)."""
        done = 0
        while not self._stop.is_set() and (slots is None or done < slots):
            deadline, prepare_at = self._next_slot()
            self._wait(prepare_at - self._clock())
            if self._stop.is_set():
                return
            done += 1
            self.slots += 1
            pose = pose_source(deadline)
            if pose is None:
                self.skipped += 1
                continue
            start = self._clock()
            item = self._prepare(pose, deadline)
            cost = self._clock() - start
            self._cost = cost if self._cost == 0.0 else 0.7 * self._cost + 0.3 * cost
            self._wait(deadline - self._clock())
            if self._stop.is_set():
                return
            if self._clock() - deadline > self.max_lateness_s:
                # Rendered for the pose at the deadline: sent later, it would be placed where
                # the machine is at its arrival. A real driver drops a frame that missed its slot.
                self.dropped_late += 1
                continue
            self._send(item)

    def start(self, pose_source: PoseSource) -> None:
        """Run in a daemon thread (the stop event is the owner's)."""
        self._next = None
        self._thread = threading.Thread(
            target=self.run, args=(pose_source,), name=self.name, daemon=True
        )
        self._thread.start()

    def join(self, timeout: float) -> None:
        """Wait for the thread (after the owner set the stop event)."""
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None

    @property
    def running(self) -> bool:
        """The thread is alive."""
        return self._thread is not None and self._thread.is_alive()


class SensorSimulator:
    """Base of the sensor simulators: their streams, the thread control, sending and counts.

    A subclass (a dataclass with ``bus``, ``address``, ``time_scale``, ``clock`` and ``sleep``
    fields) calls ``super().__post_init__()`` first, makes its streams with :meth:`_stream` and
    lists them in :attr:`streams`.
    """

    KIND: ClassVar[str]
    """What the simulator is, for messages (``"LiDAR simulator"``)."""
    bus: can.BusABC | None
    address: int
    time_scale: float
    clock: Callable[[], float]
    sleep: Callable[[float], None] | None

    def __post_init__(self) -> None:
        """The stop event all streams share, and the send-error count."""
        self._stop = threading.Event()
        self.send_errors = 0

    def _stream(
        self,
        name: str,
        rate_hz: float,
        prepare: Callable[[Pose, float], T],
        send: Callable[[T], object],
        *,
        min_lead: float = 0.0,
    ) -> PeriodicStream[T]:
        """A stream on the simulator's time scale, clock, sleep and stop event."""
        return PeriodicStream(
            name, rate_hz, self.time_scale, prepare, send,
            stop=self._stop, clock=self.clock, sleep=self.sleep, min_lead=min_lead,
        )  # fmt: skip

    @property
    def streams(self) -> list[PeriodicStream[Any]]:
        """The streams this simulator runs."""
        raise NotImplementedError

    @property
    def late(self) -> int:
        """Slots more than a period late (each stream then restarted its schedule)."""
        return sum(s.late for s in self.streams)

    @property
    def dropped_late(self) -> int:
        """Items prepared too slowly to go out within a quarter period of their slot."""
        return sum(s.dropped_late for s in self.streams)

    @property
    def skipped(self) -> int:
        """Slots without a pose."""
        return sum(s.skipped for s in self.streams)

    def start(self, pose_source: PoseSource) -> None:
        """Run every stream in a daemon thread. Raises RuntimeError if already running."""
        if any(s.running for s in self.streams):
            raise RuntimeError(f"{self.KIND} already running")
        self._stop.clear()
        for stream in self.streams:
            stream.start(pose_source)

    def stop(self, timeout: float = 2.0) -> None:
        """Stop the threads and wait up to ``timeout`` s for each."""
        self._stop.set()
        for stream in self.streams:
            stream.join(timeout)

    def _send_frame(self, msg: can.Message) -> bool:
        """Send one frame; False (and counted in ``send_errors``) when the bus refused it."""
        if self.bus is None:
            return False
        try:
            self.bus.send(msg)
        except can.CanError:
            self.send_errors += 1
            return False
        return True
