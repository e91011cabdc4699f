"""Fixtures for fault injection, shared by every test of this tier.

- ``fault_daemon``: starts fieldgridd like ``start_daemon`` does (same bus options), but a test
  may run it inside another namespace (an argv prefix) and state the exit status it expects
  (a failed final save exits 3). At teardown each daemon is stopped and its status asserted.
- ``small_disk``: a private mount namespace holding a small tmpfs (a full disk on demand,
  without touching the host's mounts); the daemon runs inside it through ``nsenter``, the test
  reaches the files through ``/proc/<pid>/root``. Needs root (CI runs as root); otherwise the
  test skips and says why (``--no-skips`` then fails it).
- ``dm1_spns``: the SPNs of the daemon's DM1 messages seen on the bus, single frame or BAM.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import subprocess
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from conftest import Daemon, Recorder
from fieldgrid.protocol import j1939
from fieldgrid.protocol.summaries import decode_dm1
from fieldgrid.protocol.transport import TransportReceiver

ECU = 0x80


def wait_until(predicate: Callable[[], bool], timeout: float, step: float = 0.01) -> bool:
    """Polls ``predicate`` until it is true (True) or ``timeout`` s passed (False)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step)
    return predicate()


@dataclass
class FaultDaemons:
    """Starts daemons; remembers the exit status each one must end with."""

    binary: Path
    isobus: str
    sensor: str | None
    tmp: Path
    started: list[tuple[Daemon, int]] = field(default_factory=list)

    def start(self, config_text: str = "", state_dir: Path | None = None, *,
              prefix: list[str] | None = None, extra_args: list[str] | None = None,
              expect_exit: int = 0) -> Daemon:
        cfg = self.tmp / f"fault-daemon-{len(self.started)}.toml"
        cfg.write_text(config_text)
        state = state_dir or self.tmp / f"fault-state-{len(self.started)}"
        # Absolute: entering a mount namespace (nsenter -m) resets the working directory.
        argv = [*(prefix or []), str(self.binary.resolve()), "--config", str(cfg),
                "--isobus", self.isobus, "--state-dir", str(state)]
        if self.sensor:
            argv += ["--sensor", self.sensor]
        d = Daemon(argv + (extra_args or []))
        self.started.append((d, expect_exit))
        return d

    def expect(self, daemon: Daemon, code: int) -> None:
        """Changes the exit status ``daemon`` must end with."""
        self.started = [(d, code if d is daemon else c) for d, c in self.started]

    def stop(self, daemon: Daemon) -> int:
        """SIGTERM and wait; the status is returned (and no longer checked at teardown)."""
        code = daemon.stop()
        daemon.killed = True  # done with: teardown leaves it alone
        return code


@pytest.fixture
def fault_daemon(request: pytest.FixtureRequest, daemon_binary: Path, tmp_path: Path
                 ) -> Iterator[FaultDaemons]:
    isobus = str(request.config.getoption("--can"))
    sensor = request.config.getoption("--sensor-can")
    if sensor is None and isobus.startswith("udp_multicast"):
        sensor = "udp_multicast:239.74.163.3"
    daemons = FaultDaemons(daemon_binary, isobus, sensor, tmp_path)
    yield daemons
    for d, code in daemons.started:
        if not d.killed:
            assert d.stop() == code, d.lines


@dataclass
class MountNamespace:
    """A process holding a private mount namespace with a tmpfs at ``mountpoint``."""

    holder: subprocess.Popen[bytes]
    mountpoint: Path

    @property
    def prefix(self) -> list[str]:
        """Runs a command inside the namespace (nsenter execs it: signals reach it directly)."""
        return ["nsenter", "-t", str(self.holder.pid), "-m", "--"]

    def path(self, *parts: str) -> Path:
        """A path under the mountpoint as this (outside) process reaches it."""
        root = Path(f"/proc/{self.holder.pid}/root")
        return root / self.mountpoint.relative_to("/") / Path(*parts)

    def run(self, *argv: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([*self.prefix, *argv], capture_output=True, text=True, check=False)

    def fill(self, name: str = "filler") -> int:
        """Writes ``name`` until the file system is full; returns the bytes it took."""
        written = 0
        chunk = b"\xa5" * 65536
        with self.path(name).open("wb", buffering=0) as f:
            while True:
                try:
                    n = f.write(chunk)
                except OSError as e:
                    if e.errno != errno.ENOSPC:
                        raise
                    # the last partial chunk: byte by byte into the last free page
                    for k in range(65536):
                        try:
                            f.write(b"\xa5")
                        except OSError:
                            return written + k
                    return written
                written += n or 0

    def free(self, name: str = "filler") -> None:
        self.path(name).unlink()


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Callable[[str], MountNamespace]]:
    """small_disk("4m") -> a MountNamespace with a tmpfs of that size (tmpfs size= syntax)."""
    if os.geteuid() != 0:
        pytest.skip("a small tmpfs in a private mount namespace needs root (CI runs as root)")
    for tool in ("unshare", "nsenter", "mount"):
        if shutil.which(tool) is None:
            pytest.skip(f"{tool} (util-linux) is missing")
    holders: list[MountNamespace] = []

    def make(size: str) -> MountNamespace:
        mountpoint = tmp_path / f"disk-{len(holders)}"
        mountpoint.mkdir()
        script = f"mount -t tmpfs -o size={size},mode=0755 fieldgrid-test {mountpoint} && " \
                 "echo ready && exec sleep 3600"
        holder = subprocess.Popen(["unshare", "-m", "--propagation", "private", "sh", "-c", script],
                                  stdout=subprocess.PIPE)
        assert holder.stdout is not None
        line = holder.stdout.readline()
        if line.strip() != b"ready":
            holder.kill()
            holder.wait()
            pytest.skip(f"cannot mount a tmpfs in a private mount namespace: {line!r}")
        ns = MountNamespace(holder, mountpoint)
        holders.append(ns)
        return ns

    yield make
    for ns in holders:  # the tmpfs goes with its namespace
        ns.holder.kill()
        with contextlib.suppress(subprocess.TimeoutExpired):
            ns.holder.wait(timeout=5)


def dm1_spns(recorder: Recorder, since: float, source: int = ECU) -> list[set[int]]:
    """The SPNs of each DM1 the daemon sent since ``since`` (single frames and BAM transfers)."""
    out: list[set[int]] = []
    rx = TransportReceiver(None)
    for m in recorder.select(since=since):
        if m.arbitration_id & 0xFF != source:
            continue
        if j1939.pgn_of(m.arbitration_id) == j1939.PGN_DM1 and len(m.data) == 8:
            out.append({f.spn for f in decode_dm1(bytes(m.data)).faults})
        rx.feed(m, m.timestamp)
    for r in rx.messages():
        if r.pgn == j1939.PGN_DM1 and r.source == source:
            out.append({f.spn for f in decode_dm1(bytes(r.data)).faults})
    return out
