"""The parts of ``fieldgrid demo`` (daemon + simulator + monitor on a private loopback bus).

The demo itself, which drives the simulator, is :mod:`fieldgrid.commands.demo`:

1. Unless the network namespace already holds only ``lo``, re-run itself inside a new one
   (``unshare -rn``, works as root and as a user), with lo up, multicast on and a route for
   224.0.0.0/4.
2. Start the daemon with ``--config CFG --isobus udp_multicast:239.74.163.2
   --sensor udp_multicast:239.74.163.3`` and wait for its first frame.
3. Run the simulator's scenario and the monitor concurrently.
4. SIGTERM the daemon (the process started here, by PID), wait, and print the ECU's final
   processed area and overlap against the scenario's truth.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path
from typing import Protocol

import fieldgrid
from fieldgrid.area import format_summary
from fieldgrid.errors import DemoError
from fieldgrid.operator.monitor import MonitorState
from fieldgrid.protocol.bus import DEFAULT_SENSOR_GROUP, DEFAULT_UDP_GROUP, UDP_MULTICAST

REEXEC_ENV = "FIELDGRID_DEMO_NETNS"
NETNS_SCRIPT = (
    "ip link set lo up && ip link set lo multicast on && "
    'ip route add 224.0.0.0/4 dev lo && exec "$@"'
)
DEFAULT_DAEMON = "build/host/firmware/app/fieldgridd"
DEFAULT_CONFIG = "firmware/app/fieldgridd.toml"
INSTALLED_CONFIG = Path("/etc/fieldgrid/fieldgridd.toml")
"""The Debian package's configuration: the demo's default where no source tree is."""
BUILD_HINT = "build it with: cmake --preset host && cmake --build build/host"


def repo_root() -> Path:
    """The repository holding this source file, else the current directory.

    The repository is the first parent folder with ``firmware/`` and ``dbc/``.
    """
    for folder in Path(__file__).resolve().parents:
        if (folder / "firmware").is_dir() and (folder / "dbc").is_dir():
            return folder
    return Path.cwd()


def find_daemon(given: str | None) -> Path:
    """The daemon binary: ``given``, else the source tree's build, else ``fieldgridd`` on PATH.

    Raises:
        DemoError: ``given`` is not a file, or neither a build nor an installed daemon is there.
    """
    if given:
        daemon = Path(given)
        if not daemon.is_file():
            raise DemoError(f"daemon binary {daemon} not found (--daemon); {BUILD_HINT}")
        return daemon
    built = repo_root() / DEFAULT_DAEMON
    if built.is_file():
        return built
    installed = shutil.which("fieldgridd")
    if installed is not None:
        return Path(installed)
    raise DemoError(
        f"daemon binary {built} not found and no fieldgridd on PATH; {BUILD_HINT}, "
        "install the fieldgridd package, or pass --daemon"
    )


def find_config(given: str | None) -> Path:
    """The daemon config: ``given``, else the source tree's, else the installed package's.

    Without either, the source tree's path (which :func:`start_daemon` reports as missing).
    """
    if given:
        return Path(given)
    shipped = repo_root() / DEFAULT_CONFIG
    if not shipped.is_file() and INSTALLED_CONFIG.is_file():
        return INSTALLED_CONFIG
    return shipped


def reexec_in_private_netns(argv: list[str]) -> int:
    """Run ``python -m fieldgrid ARGV`` in a new lo-only network namespace; its exit code.

    Raises:
        DemoError: ``unshare`` or ``ip`` is missing, or this is already the re-run.
    """
    if os.environ.get(REEXEC_ENV):
        raise DemoError("inside the private namespace there are still interfaces besides lo")
    for tool in ("unshare", "ip"):
        if shutil.which(tool) is None:
            raise DemoError(
                f"`{tool}` not found (util-linux / iproute2); it makes the "
                "private network namespace the demo runs in"
            )
    command = [
        "unshare",
        "-rn",
        "sh",
        "-c",
        NETNS_SCRIPT,
        "sh",
        sys.executable,
        "-m",
        "fieldgrid",
        *argv,
    ]
    env = dict(os.environ, **{REEXEC_ENV: "1"})
    # the package must be importable by the child even from a bare source tree
    src = str(Path(fieldgrid.__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [src, env.get("PYTHONPATH")]))
    return subprocess.call(command, env=env)


DAEMON_MAX_SPEED_MPS = 20.0
"""The daemon's ``pose.max_speed_mps`` when its config does not set it (docs/configuration.md)."""


def check_speed(config: Path, speed_mps: float, time_scale: float) -> None:
    """Refuse a speed x time scale the daemon would reject as implausible.

    The simulator sends its speed scaled to wall time (4 m/s at time scale 8 reads as 32 m/s);
    the daemon rejects readings above ``pose.max_speed_mps``, loses its pose and maps nothing.

    Raises:
        DemoError: the scaled speed is above the config's limit, or the config is not TOML.
    """
    try:
        with config.open("rb") as f:
            pose = tomllib.load(f).get("pose", {})
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise DemoError(f"daemon config {config}: {exc}") from exc
    limit = float(pose.get("max_speed_mps", DAEMON_MAX_SPEED_MPS))
    if speed_mps * time_scale > limit:
        raise DemoError(
            f"--speed {speed_mps:g} m/s at --time-scale {time_scale:g} reads as "
            f"{speed_mps * time_scale:g} m/s on the bus, above the daemon's pose.max_speed_mps "
            f"({limit:g} m/s in {config}), which it rejects: use --time-scale "
            f"{limit / speed_mps:g} or less"
        )


def start_daemon(daemon: Path, config: Path, state_dir: Path) -> subprocess.Popen[bytes]:
    """Start the daemon on the demo's channels, persisting its map in ``state_dir``.

    Raises:
        DemoError: the binary or the config is missing, or it cannot be executed.
    """
    if not daemon.is_file():
        raise DemoError(f"daemon binary {daemon} not found; {BUILD_HINT} (or pass --daemon)")
    if not os.access(daemon, os.X_OK):
        raise DemoError(f"daemon {daemon} is not executable")
    if not config.is_file():
        raise DemoError(f"daemon config {config} not found (pass --config)")
    command = [
        str(daemon),
        "--config",
        str(config),
        "--isobus",
        f"{UDP_MULTICAST}:{DEFAULT_UDP_GROUP}",
        "--sensor",
        f"{UDP_MULTICAST}:{DEFAULT_SENSOR_GROUP}",
        "--state-dir",
        str(state_dir),
    ]
    print("demo: starting " + " ".join(command), file=sys.stderr, flush=True)
    try:
        return subprocess.Popen(command)
    except OSError as exc:
        raise DemoError(f"cannot start {daemon}: {exc}") from exc


def stop_daemon(process: subprocess.Popen[bytes], timeout_s: float = 5.0) -> int:
    """SIGTERM the daemon we started, wait; SIGKILL after ``timeout_s``. Its exit code."""
    if process.poll() is None:
        os.kill(process.pid, signal.SIGTERM)
        try:
            process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            print(f"demo: daemon ignored SIGTERM for {timeout_s:g} s; killing it", file=sys.stderr)
            os.kill(process.pid, signal.SIGKILL)
            process.wait()
    return int(process.returncode)


def wait_for_ecu(state: MonitorState, process: subprocess.Popen[bytes], timeout_s: float) -> None:
    """Wait until the monitor's ``state`` knows the ECU (or that it cannot claim).

    Raises:
        DemoError: the daemon exited first, or sent nothing within ``timeout_s``.
    """
    deadline = time.monotonic() + timeout_s
    while state.ecu_address is None and state.cannot_claim is None:
        if process.poll() is not None:
            raise DemoError(
                f"the daemon exited with code {process.returncode} before it sent anything"
            )
        if time.monotonic() > deadline:
            raise DemoError(f"no heartbeat or FG_ message from the daemon in {timeout_s:g} s")
        time.sleep(0.05)


class AreaTruth(Protocol):
    """What the report compares against (the scenario's :class:`fieldgrid.sim.truth.Truth`)."""

    @property
    def processed_m2(self) -> float: ...

    @property
    def overlap_m2(self) -> float: ...


def report(state: MonitorState, truth: AreaTruth) -> tuple[str, float | None]:
    """Final lines and the processed-area error in percent (None without a status)."""
    lines = []
    name = state.ecu_name
    if state.ecu_address is not None:
        lines.append(f"demo: ECU 0x{state.ecu_address:02X} NAME {name or '(no claim seen)'}")
    truth_line = format_summary(truth.processed_m2, truth.overlap_m2)
    if state.processed_m2 is None:
        lines.append("demo: no FG_ProcessedAreaStatus received from the daemon")
        lines.append(f"demo: truth:    {truth_line}")
        return "\n".join(lines), None
    processed, overlap = state.processed_m2, state.overlap_m2 or 0.0
    err = 100.0 * (processed - truth.processed_m2) / truth.processed_m2
    overlap_err = (
        100.0 * (overlap - truth.overlap_m2) / truth.overlap_m2
        if truth.overlap_m2
        else float("nan")
    )
    lines.append(f"demo: measured: {format_summary(processed, overlap)}")
    lines.append(f"demo: truth:    {truth_line}")
    lines.append(f"demo: difference: processed {err:+.2f} %, overlap {overlap_err:+.2f} %")
    return "\n".join(lines), err
