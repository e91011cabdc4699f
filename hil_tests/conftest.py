"""HIL fixtures: the real fieldgridd binary and Python peers on one CAN bus.

Default bus: python-can udp_multicast inside a private network namespace that this test run
creates for itself (only `lo`, multicast routed to it), so nothing reaches a real network.
With `--can socketcan:vcan0` the same tests run on real SocketCAN (VM tier or a host with vcan).
"""

from __future__ import annotations

import ctypes
import os
import re
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import can
import pytest

from fieldgrid.protocol import bus as fgbus
from fieldgrid.protocol import j1939

REPO = Path(__file__).resolve().parent.parent
CLONE_NEWNET = 0x40000000
CLONE_NEWUSER = 0x10000000


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--can", default="udp_multicast:239.74.163.2",
                     help="ISOBUS channel, python-can style: udp_multicast:GROUP or socketcan:IF")
    parser.addoption("--sensor-can", default=None,
                     help="sensor channel for the daemon (default: udp_multicast:239.74.163.3 "
                          "when --can is udp_multicast, none otherwise)")
    parser.addoption("--build-dir", default=os.environ.get("FIELDGRID_BUILD_DIR",
                                                           str(REPO / "build" / "host")))
    parser.addoption("--no-skips", action="store_true",
                     help="a skipped test fails (CI: what a tier is there to run must run)")
    parser.addoption("--isobus-peer-dir",
                     default=os.environ.get("FIELDGRID_ISOBUS_PEER_DIR",
                                            str(REPO / "build" / "isobus-peer")),
                     help="build dir of the AgIsoStack++ test peers (tools/build-isobus-peer.sh)")
    parser.addoption("--isobus-peer-can", default=None,
                     help="channel of the isobus peer tests (default: udp_multicast:239.74.163.9 "
                          "when --can is udp_multicast, else --can itself)")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Iterator[None]:
    """With --no-skips, a skip (a missing gpio-sim, not root, ...) is reported as a failure."""
    outcome = yield
    report = outcome.get_result()
    setattr(item, f"report_{report.when}", report)  # the daemon fixtures print lines on failure
    if report.skipped and not hasattr(report, "wasxfail") and item.config.getoption("no_skips"):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else report.longrepr
        report.outcome = "failed"
        report.longrepr = f"skipped under --no-skips: {reason}"


def _enter_private_netns() -> None:
    """Move this (still single-threaded) process into a new network namespace with only lo."""
    libc = ctypes.CDLL(None, use_errno=True)
    uid, gid = os.getuid(), os.getgid()
    flags = CLONE_NEWNET if os.geteuid() == 0 else CLONE_NEWUSER | CLONE_NEWNET
    if libc.unshare(flags) != 0:
        err = ctypes.get_errno()
        raise pytest.UsageError(f"cannot create a private network namespace: {os.strerror(err)}")
    if flags & CLONE_NEWUSER:
        Path("/proc/self/setgroups").write_text("deny")
        Path("/proc/self/uid_map").write_text(f"0 {uid} 1")
        Path("/proc/self/gid_map").write_text(f"0 {gid} 1")
    for cmd in (["ip", "link", "set", "lo", "up"], ["ip", "link", "set", "lo", "multicast", "on"],
                ["ip", "route", "add", "224.0.0.0/4", "dev", "lo"]):
        subprocess.run(cmd, check=True)
    if not fgbus.in_loopback_only_namespace():
        raise pytest.UsageError("private namespace holds more than lo; refusing multicast")


def pytest_configure(config: pytest.Config) -> None:
    if str(config.getoption("--can")).startswith("udp_multicast") and \
            not fgbus.in_loopback_only_namespace():
        _enter_private_netns()


def split_channel(text: str) -> dict[str, str]:
    interface, _, channel = text.partition(":")
    return {"interface": interface, "channel": channel.split(",")[0]}


@pytest.fixture(scope="session")
def build_dir(request: pytest.FixtureRequest) -> Path:
    return Path(request.config.getoption("--build-dir"))


@pytest.fixture(scope="session")
def dbc_path() -> Path:
    return REPO / "dbc" / "fieldgrid.dbc"


@pytest.fixture(scope="session")
def daemon_binary(build_dir: Path) -> Path:
    binary = build_dir / "firmware" / "app" / "fieldgridd"
    assert binary.exists(), f"{binary} missing: cmake --preset host && cmake --build build/host"
    return binary


@pytest.fixture
def open_peer_bus(request: pytest.FixtureRequest) -> Iterator[Callable[[], can.BusABC]]:
    """Opens python-can buses on the test channel (echo-filtered on udp_multicast)."""
    opened: list[can.BusABC] = []

    def open_one() -> can.BusABC:
        b = fgbus.open_bus(split_channel(request.config.getoption("--can")))
        opened.append(b)
        return b

    yield open_one
    for b in opened:
        b.shutdown()


@dataclass
class Recorder:
    """Collects every frame of a bus in a thread, with receive timestamps."""

    bus: can.BusABC
    frames: list[can.Message] = field(default_factory=list)
    _stop: threading.Event = field(default_factory=threading.Event)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def start(self) -> Recorder:
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self.bus.recv(0.05)
            if msg is not None and msg.is_extended_id:
                with self._lock:
                    self.frames.append(msg)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)

    def select(self, pgn: int | None = None, source: int | None = None,
               since: float = 0.0) -> list[can.Message]:
        with self._lock:
            frames = list(self.frames)
        return [m for m in frames if m.timestamp >= since
                and (pgn is None or j1939.pgn_of(m.arbitration_id) == pgn)
                and (source is None or m.arbitration_id & 0xFF == source)]

    def wait_for(self, pgn: int, source: int | None = None, since: float = 0.0,
                 timeout: float = 5.0, where: Callable[[can.Message], bool] = lambda m: True
                 ) -> can.Message:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            hits = [m for m in self.select(pgn, source, since) if where(m)]
            if hits:
                return hits[0]
            time.sleep(0.01)
        raise AssertionError(f"no PGN 0x{pgn:04X} from {source} within {timeout} s")


@pytest.fixture
def recorder(open_peer_bus: Callable[[], can.BusABC]) -> Iterator[Recorder]:
    r = Recorder(open_peer_bus()).start()
    yield r
    r.stop()


class Daemon:
    """A running fieldgridd: its process, the time it was started and its event lines."""

    def __init__(self, argv: list[str]) -> None:
        self.started_at = time.time()
        self.proc = subprocess.Popen(argv, stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        self.killed = False
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stderr
        for line in self.proc.stderr:
            self.lines.append(line.rstrip("\n"))

    def wait_for_line(self, pattern: str, timeout: float = 5.0) -> re.Match[str]:
        deadline = time.monotonic() + timeout
        while True:
            exited = self.proc.poll() is not None
            if exited:
                self._reader.join(timeout=1.0)  # its last lines may still be in the pipe
            for line in list(self.lines):
                if m := re.search(pattern, line):
                    return m
            if exited or time.monotonic() >= deadline:
                break
            time.sleep(0.01)
        raise AssertionError(f"daemon printed no line matching {pattern!r}: {self.lines}")

    def kill(self) -> None:
        """SIGKILL: a power cut as far as the process can tell."""
        self.killed = True
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(timeout=10)
        self._reader.join(timeout=2)

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        code = self.proc.wait(timeout=10)
        self._reader.join(timeout=2)
        return code


@pytest.fixture
def start_daemon(request: pytest.FixtureRequest, daemon_binary: Path, tmp_path: Path
                 ) -> Iterator[Callable[..., Daemon]]:
    """start_daemon(config_text="", state_dir=None) -> Daemon.

    Each daemon gets its own fresh state directory unless one is given (to test restarts).
    Every daemon must exit 0 on SIGTERM (unless the test killed it).
    """
    started: list[Daemon] = []

    def start(config_text: str = "", state_dir: Path | None = None,
              extra_args: list[str] | None = None) -> Daemon:
        cfg = tmp_path / f"fieldgridd-{len(started)}.toml"
        cfg.write_text(config_text)
        state = state_dir or tmp_path / f"state-{len(started)}"
        isobus = request.config.getoption("--can")
        sensor = request.config.getoption("--sensor-can")
        if sensor is None and isobus.startswith("udp_multicast"):
            sensor = "udp_multicast:239.74.163.3"
        argv = [str(daemon_binary), "--config", str(cfg), "--isobus", isobus,
                "--state-dir", str(state)]
        d = Daemon(argv + (["--sensor", sensor] if sensor else []) + (extra_args or []))
        started.append(d)
        return d

    yield start
    for d in started:
        if not d.killed:
            code = d.stop()
            failed = getattr(request.node, "report_call", None)
            if failed is not None and failed.failed:  # what the daemon said, for the diagnosis
                print("\n".join(["daemon lines:", *d.lines]))
            assert code == 0, d.lines
