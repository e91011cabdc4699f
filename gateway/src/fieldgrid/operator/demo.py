"""``fieldgrid demo``: daemon + simulator + monitor on a private loopback bus.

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

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import tomllib
from pathlib import Path

import fieldgrid
from fieldgrid.errors import DemoError
from fieldgrid.operator.monitor import Monitor, MonitorState
from fieldgrid.protocol.bus import (
    DEFAULT_SENSOR_GROUP,
    DEFAULT_UDP_GROUP,
    UDP_MULTICAST,
    in_loopback_only_namespace,
    open_bus,
)
from fieldgrid.sim.tractor import (
    Simulator,
    add_sim_arguments,
    navigation_from_args,
    scenario_from_args,
)
from fieldgrid.sim.truth import Truth, format_summary

REEXEC_ENV = "FIELDGRID_DEMO_NETNS"
NETNS_SCRIPT = (
    "ip link set lo up && ip link set lo multicast on && "
    'ip route add 224.0.0.0/4 dev lo && exec "$@"'
)
DEFAULT_DAEMON = "build/host/firmware/app/fieldgridd"
DEFAULT_CONFIG = "firmware/app/fieldgridd.toml"
BUILD_HINT = "build it with: cmake --preset host && cmake --build build/host"


def repo_root() -> Path:
    """The repository holding this source file, else the current directory.

    The repository is the first parent folder with ``firmware/`` and ``dbc/``.
    """
    for folder in Path(__file__).resolve().parents:
        if (folder / "firmware").is_dir() and (folder / "dbc").is_dir():
            return folder
    return Path.cwd()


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


def _wait_for_ecu(state: MonitorState, process: subprocess.Popen[bytes], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while state.ecu_address is None and state.cannot_claim is None:
        if process.poll() is not None:
            raise DemoError(
                f"the daemon exited with code {process.returncode} before it sent anything"
            )
        if time.monotonic() > deadline:
            raise DemoError(f"no heartbeat or FG_ message from the daemon in {timeout_s:g} s")
        time.sleep(0.05)


def report(state: MonitorState, truth: Truth) -> tuple[str, float | None]:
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


def run_demo(args: argparse.Namespace) -> int:
    """The demo inside a lo-only namespace. Raises DemoError (see the module docstring)."""
    root = repo_root()
    daemon = Path(args.daemon) if args.daemon else root / DEFAULT_DAEMON
    config = Path(args.config) if args.config else root / DEFAULT_CONFIG
    scenario = scenario_from_args(args)
    truth = scenario.truth()
    time_scale = args.time_scale or 4.0
    if config.is_file():  # start_daemon names a missing one
        check_speed(config, args.speed, time_scale)
    bus_config = {"interface": UDP_MULTICAST, "channel": DEFAULT_UDP_GROUP}
    # A fresh state directory: the demo field starts unprocessed every time.
    state_dir = Path(tempfile.mkdtemp(prefix="fieldgrid-demo-"))
    process = start_daemon(daemon, config, state_dir)
    monitor_bus = sim_bus = None
    try:
        monitor_bus = open_bus(bus_config)
        sim_bus = open_bus(bus_config)
        monitor = Monitor(monitor_bus, mode="lines", interval_s=args.interval)
        listener = threading.Thread(target=monitor.run, name="monitor", daemon=True)
        listener.start()
        _wait_for_ecu(monitor.state, process, args.startup_timeout)
        sim = Simulator(
            sim_bus,
            time_scale=time_scale,
            speed_mps=args.speed,
            implement=scenario.implement,
            progress=lambda line: print(line, file=sys.stderr, flush=True),
            navigation=navigation_from_args(args),
        )

        def watchdog() -> None:
            while process.poll() is None and not sim.stopped:
                time.sleep(0.1)
            sim.stop()

        threading.Thread(target=watchdog, name="watchdog", daemon=True).start()
        sim.run_scenario(scenario, lead_in_s=args.lead_in, lead_out_s=args.lead_out)
        sim.stand(args.settle * time_scale)  # let the last status frames arrive
        died = process.poll()
        sim.stop()
        monitor.stop()
        listener.join(2.0)
        if died is not None:
            raise DemoError(f"the daemon exited with code {died} during the scenario")
    finally:
        code = stop_daemon(process)
        shutil.rmtree(state_dir, ignore_errors=True)
        for bus in (monitor_bus, sim_bus):
            if bus is not None:
                bus.shutdown()
    if code not in (0, -signal.SIGTERM):
        print(f"demo: warning: daemon exit code {code} after SIGTERM", file=sys.stderr)
    text, err = report(monitor.state, truth)
    print(text)
    if err is None:
        return 1
    if args.max_error is not None and abs(err) > args.max_error:
        print(f"demo: processed area off by more than {args.max_error:g} %", file=sys.stderr)
        return 1
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``demo`` subcommand."""
    parser = subparsers.add_parser(
        "demo",
        help="run daemon + simulator + monitor on a private loopback bus",
        description="Start fieldgridd, drive a scenario and show the ECU's processed area, "
        "all inside a private network namespace.",
    )
    parser.add_argument(
        "--daemon",
        default=None,
        help="daemon binary (default <repo>/build/host/firmware/app/fieldgridd)",
    )
    parser.add_argument(
        "--config", default=None, help="daemon config (default <repo>/firmware/app/fieldgridd.toml)"
    )
    parser.add_argument(
        "--startup-timeout",
        type=float,
        default=10.0,
        help="seconds to wait for the daemon's first frame",
    )
    parser.add_argument(
        "--settle",
        type=float,
        default=1.5,
        help="seconds to stand still after the scenario before reading",
    )
    parser.add_argument("--interval", type=float, default=2.0, help="status line period, s")
    parser.add_argument(
        "--max-error",
        type=float,
        default=None,
        metavar="PCT",
        help="exit 1 if the processed area is off the truth by more than PCT %%",
    )
    add_sim_arguments(parser)
    parser.set_defaults(func=_main, time_scale=None)


def _main(args: argparse.Namespace) -> int:
    root = repo_root()
    daemon = Path(args.daemon) if args.daemon else root / DEFAULT_DAEMON
    if not daemon.is_file():  # fail before making a namespace
        raise DemoError(f"daemon binary {daemon} not found; {BUILD_HINT} (or pass --daemon)")
    if not in_loopback_only_namespace():
        return reexec_in_private_netns(list(args.argv))
    return run_demo(args)
