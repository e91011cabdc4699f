"""Drives an ISOBUS test peer binary (isobus_vt_peer, isobus_tc_peer, isobus_client_peer).

A peer prints one JSON object a line on stdout (an ``event`` and ``t``, CLOCK_MONOTONIC seconds:
the clock of ``time.monotonic()``), reads JSON command lines on stdin and logs AgIsoStack++'s own
messages on stderr. ``Peer`` reads both streams in threads and keeps every line.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent.parent
PEER_BINARIES = ("isobus_vt_peer", "isobus_tc_peer", "isobus_client_peer")
ARCHIVE_GLOB = "AgIsoStack-plus-plus-*.tar.gz"

Event = dict[str, Any]


def vendor_dir() -> Path:
    """Where the AgIsoStack++ archive is looked for: $FIELDGRID_VENDOR_DIR or ../shared/vendor."""
    return Path(os.environ.get("FIELDGRID_VENDOR_DIR", REPO.parent / "shared" / "vendor"))


def find_archive() -> Path | None:
    archives = sorted(vendor_dir().glob(ARCHIVE_GLOB))
    return archives[-1] if archives else None


def default_build_dir() -> Path:
    return Path(os.environ.get("FIELDGRID_ISOBUS_PEER_DIR", REPO / "build" / "isobus-peer"))


def missing_binaries(build_dir: Path) -> list[str]:
    return [b for b in PEER_BINARIES if not (build_dir / b).is_file()]


class Peer:
    """One running peer process: its events, its stderr, commands to it, stop by PID."""

    def __init__(self, argv: Sequence[str], name: str | None = None) -> None:
        self.argv = [str(a) for a in argv]
        self.name = name or Path(self.argv[0]).name
        self.events: list[Event] = []
        self.stderr_lines: list[str] = []
        self.bad_lines: list[str] = []
        self._cond = threading.Condition()
        self.proc = subprocess.Popen(self.argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, bufsize=1)
        self.pid = self.proc.pid
        self._out = threading.Thread(target=self._read_stdout, daemon=True)
        self._err = threading.Thread(target=self._read_stderr, daemon=True)
        self._out.start()
        self._err.start()

    def _read_stdout(self) -> None:
        assert self.proc.stdout
        for line in self.proc.stdout:
            line = line.strip()
            if not line:
                continue
            try:
                event = json.loads(line)
            except json.JSONDecodeError:
                self.bad_lines.append(line)
                continue
            with self._cond:
                self.events.append(event)
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def _read_stderr(self) -> None:
        assert self.proc.stderr
        for line in self.proc.stderr:
            self.stderr_lines.append(line.rstrip("\n"))

    def select(self, event: str, where: Callable[[Event], bool] = lambda e: True,
               since: float = 0.0) -> list[Event]:
        """Every event named `event` so far (t >= since) that `where` accepts."""
        with self._cond:
            return [e for e in self.events
                    if e.get("event") == event and e.get("t", 0.0) >= since and where(e)]

    def wait_for(self, event: str, where: Callable[[Event], bool] = lambda e: True,
                 timeout: float = 10.0, since: float = 0.0) -> Event:
        """The first event named `event` (t >= since) that `where` accepts, waiting up to
        `timeout` s; AssertionError with the peer's recent output if none comes."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                for e in self.events:
                    if e.get("event") == event and e.get("t", 0.0) >= since and where(e):
                        return e
                remaining = deadline - time.monotonic()
                if remaining <= 0 or (self.proc.poll() is not None and not self._out.is_alive()):
                    break
                self._cond.wait(min(remaining, 0.1))
        raise AssertionError(
            f"{self.name} (pid {self.pid}) logged no matching {event!r} within {timeout} s; "
            f"exit={self.proc.poll()}\nevents: {self.events[-20:]}\n"
            f"stderr: {self.stderr_lines[-30:]}")

    def send(self, command: dict[str, Any]) -> None:
        """Writes one command line to the peer's stdin."""
        assert self.proc.stdin
        self.proc.stdin.write(json.dumps(command) + "\n")
        self.proc.stdin.flush()

    def stop(self, timeout: float = 5.0) -> int:
        """SIGTERM to our own PID, SIGKILL after `timeout` s; returns the exit status."""
        if self.proc.poll() is None:
            os.kill(self.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                os.kill(self.pid, signal.SIGKILL)
                self.proc.wait(timeout=timeout)
        self._out.join(timeout=2)
        self._err.join(timeout=2)
        if self.proc.stdin:
            with contextlib.suppress(BrokenPipeError):
                self.proc.stdin.close()
        return self.proc.returncode

    def __enter__(self) -> Peer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def describe(self) -> str:
        """Its argv, events and stderr, for a failing test's report."""
        events = "\n".join(json.dumps(e) for e in self.events)
        stderr = "\n".join(self.stderr_lines[-200:])
        return (f"--- {self.name} pid {self.pid} exit {self.proc.returncode}: {' '.join(self.argv)}\n"
                f"events:\n{events}\nstderr (last 200):\n{stderr}")
