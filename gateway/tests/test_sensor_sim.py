"""What the sensor simulators share: the periodic schedule and running on the sensor bus."""

from __future__ import annotations

import argparse
import itertools
import threading
from collections.abc import Callable

import can
import pytest

from conftest import FakeClock
from fieldgrid.commands.sensors import running_on_sensor_bus
from fieldgrid.sim.geometry import Pose
from fieldgrid.sim.sensor import PeriodicStream, PoseSource

PERIOD = 0.1  # 10 Hz at time scale 1


class Stream:
    """A 10 Hz stream whose n-th preparation costs ``cost(n)`` s of fake time."""

    def __init__(self, clock: FakeClock, cost: Callable[[int], float]) -> None:
        self.clock, self.cost = clock, cost
        self.deadlines: list[float] = []  # of every item prepared
        self.sent: list[tuple[float, int]] = []  # (time, item)
        self.stream = PeriodicStream(
            "test", 10.0, 1.0, self.prepare, self.send,
            stop=threading.Event(), clock=clock.now, sleep=clock.sleep, min_lead=0.5,
        )  # fmt: skip

    def prepare(self, _pose: Pose, deadline: float) -> int:
        self.clock.now_s += self.cost(len(self.deadlines))
        self.deadlines.append(deadline)
        return len(self.deadlines) - 1

    def send(self, item: int) -> None:
        self.sent.append((self.clock.now(), item))

    def lateness(self) -> list[float]:
        return [t - self.deadlines[item] for t, item in self.sent]


def test_on_time_items_go_out_one_period_apart(clock: FakeClock) -> None:
    poses: list[float] = []

    def source(t: float) -> Pose | None:
        poses.append(t)
        return None if len(poses) == 3 else Pose()

    s = Stream(clock, lambda _n: 0.01)
    s.stream.run(source, slots=6)
    assert [item for _, item in s.sent] == [0, 1, 2, 3, 4]  # the third slot had no pose
    times = [t for t, _ in s.sent]
    gaps = [b - a for a, b in itertools.pairwise(times)]
    assert gaps == pytest.approx([0.1, 0.2, 0.1, 0.1])
    assert poses == pytest.approx([1000.05 + PERIOD * k for k in range(6)])  # half a period lead
    assert times == pytest.approx([poses[k] for k in (0, 1, 3, 4, 5)])  # sent at the pose's time
    st = s.stream
    assert (st.slots, st.skipped, st.late, st.dropped_late) == (6, 1, 0, 0)


def test_an_item_late_by_more_than_a_quarter_period_is_dropped(clock: FakeClock) -> None:
    s = Stream(clock, lambda n: 0.09 if n == 2 else 0.01)  # lead 0.05 s: 40 ms late
    s.stream.run(lambda _t: Pose(), slots=5)
    assert [item for _, item in s.sent] == [0, 1, 3, 4]
    assert s.stream.dropped_late == 1
    assert s.lateness() == pytest.approx([0.0] * 4)


def test_overloaded_stream_still_sends_on_time(clock: FakeClock) -> None:
    """Every item costs 1.6 periods: the rate cannot be kept, but some go out, on time."""
    s = Stream(clock, lambda _n: 0.16)
    s.stream.run(lambda _t: Pose(), slots=21)
    assert s.stream.late >= 5  # restarts
    assert len(s.sent) >= 5  # about one item in three
    assert len(s.sent) + s.stream.dropped_late == 21
    assert all(0 <= late <= PERIOD / 4 for late in s.lateness())


class _Sim:
    address = 0x2A

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.started: PoseSource | None = None
        self.stopped = False

    def start(self, pose_source: PoseSource) -> None:
        self.started = pose_source

    def stop(self, timeout: float = 2.0) -> None:
        self.stopped = True


def test_running_on_sensor_bus_reports_and_shuts_down() -> None:
    args = argparse.Namespace(sensor_interface="virtual", sensor_channel="fg-sensor-sim")
    lines: list[str] = []
    made: list[_Sim] = []

    def make(bus: can.BusABC) -> _Sim:
        made.append(_Sim(bus))
        return made[-1]

    def source(_t: float) -> Pose | None:
        return None

    with running_on_sensor_bus(
        args, source, make, describe=lambda _s: "x: 1 thing",
        summarize=lambda _s: "x: 3 sent", progress=lines.append,
    ) as sim:  # fmt: skip
        assert sim.started is source
        assert not sim.stopped
    assert sim.stopped
    assert lines == ["x: 1 thing, on virtual fg-sensor-sim, source 0x2A", "x: 3 sent"]
    assert made[0].bus._is_shutdown


def test_running_on_sensor_bus_shuts_the_bus_when_make_fails() -> None:
    args = argparse.Namespace(sensor_interface="virtual", sensor_channel="fg-sensor-sim-2")
    buses: list[can.BusABC] = []

    def make(bus: can.BusABC) -> _Sim:
        buses.append(bus)
        raise ValueError("--x-rate must be positive")

    with pytest.raises(ValueError, match="x-rate"):  # noqa: SIM117 - the raise is the point
        with running_on_sensor_bus(
            args, lambda _t: None, make, describe=str, summarize=str
        ):
            pytest.fail("the block must not run")
    assert buses[0]._is_shutdown
