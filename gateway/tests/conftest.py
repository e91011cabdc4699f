"""Shared fixtures: a fake clock, isolated virtual buses and a recording bus.

Property tests draw new examples on every run; ``HYPOTHESIS_PROFILE=ci`` (tools/test-all.sh)
makes them draw the same ones every run instead, so that CI's verdict on a commit does not
depend on the day's luck. A case a random run finds is pinned with ``@example``.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Callable, Iterator
from typing import Any

import can
import pytest
from hypothesis import settings

from fieldgrid.protocol.messages import MessageCodec

settings.register_profile("ci", derandomize=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "default"))


class FakeClock:
    """Monotonic clock advanced only by ``sleep`` (so tests never wait)."""

    def __init__(self, start: float = 1000.0) -> None:
        self.now_s = start

    def now(self) -> float:
        return self.now_s

    def sleep(self, seconds: float) -> None:
        assert seconds >= 0
        self.now_s += seconds


class RecordingBus(can.BusABC):
    """A send-only bus that records (fake time, message) for every send."""

    def __init__(self, clock: FakeClock) -> None:
        self.clock = clock
        self.sent: list[tuple[float, can.Message]] = []
        super().__init__(channel="recording")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append((self.clock.now(), msg))

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return None, False

    def __del__(self) -> None:  # nothing to shut down
        self._is_shutdown = True


@pytest.fixture(scope="session")
def codec() -> MessageCodec:
    return MessageCodec()


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


@pytest.fixture
def virtual_bus() -> Iterator[Callable[..., can.BusABC]]:
    """Factory of virtual buses on one private channel; all are shut down afterwards."""
    channel = f"fg-{uuid.uuid4().hex}"
    opened: list[can.BusABC] = []

    def make(**kwargs: Any) -> can.BusABC:
        bus = can.Bus(interface="virtual", channel=channel, **kwargs)
        opened.append(bus)
        return bus

    yield make
    for bus in opened:
        bus.shutdown()


def drain(bus: can.BusABC) -> list[can.Message]:
    """Every message queued on ``bus`` now."""
    out = []
    while (msg := bus.recv(0.0)) is not None:
        out.append(msg)
    return out
