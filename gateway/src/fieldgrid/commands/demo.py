"""``fieldgrid demo``: daemon + simulator + monitor on a private loopback bus.

1. Unless the network namespace already holds only ``lo``, re-run itself inside a new one
   (``unshare -rn``, works as root and as a user), with lo up, multicast on and a route for
   224.0.0.0/4.
2. Start the daemon with ``--config CFG --isobus udp_multicast:239.74.163.2
   --sensor udp_multicast:239.74.163.3`` and wait for its first frame.
3. Run the simulator's scenario and the monitor concurrently.
4. SIGTERM the daemon (the process started here, by PID), wait, and print the ECU's final
   processed area and overlap against the scenario's truth.

The parts that do not drive the simulator are :mod:`fieldgrid.operator.demo`.
"""

from __future__ import annotations

import argparse
import shutil
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

from fieldgrid.commands import CommandParser
from fieldgrid.errors import DemoError

if TYPE_CHECKING:
    import subprocess

    import can

    from fieldgrid.operator.monitor import MonitorState
    from fieldgrid.sim.scenarios import Scenario


def register(subparsers: argparse._SubParsersAction[CommandParser]) -> None:
    """Add the ``demo`` subcommand."""
    subparsers.add_parser(
        "demo",
        help="run daemon + simulator + monitor on a private loopback bus",
        description="Start fieldgridd, drive a scenario and show the ECU's processed area, "
        "all inside a private network namespace.",
    ).defer_arguments(_add_arguments)


def _add_arguments(parser: CommandParser) -> None:
    from fieldgrid.commands.scenario_options import add_scenario_arguments

    parser.add_argument(
        "--daemon",
        default=None,
        metavar="PATH",
        help="daemon binary (default: <repo>/build/host/firmware/app/fieldgridd, else "
        "fieldgridd on PATH)",
    )
    parser.add_argument(
        "--config",
        default=None,
        metavar="TOML",
        help="daemon config (default: <repo>/firmware/app/fieldgridd.toml, else "
        "/etc/fieldgrid/fieldgridd.toml)",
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
    add_scenario_arguments(parser)
    parser.set_defaults(func=run, time_scale=None)


def run(args: argparse.Namespace) -> int:
    """Check the daemon is there, enter a private namespace (re-run) and run the demo."""
    from fieldgrid.operator.demo import find_daemon, reexec_in_private_netns
    from fieldgrid.protocol.bus import in_loopback_only_namespace

    find_daemon(args.daemon)  # fail before making a namespace
    if not in_loopback_only_namespace():
        return reexec_in_private_netns(list(args.argv))
    return run_demo(args)


def run_demo(args: argparse.Namespace) -> int:
    """The demo inside a lo-only namespace. Raises DemoError (see the module docstring)."""
    from fieldgrid.commands.scenario_options import scenario_from_args
    from fieldgrid.operator.demo import (
        check_speed,
        find_config,
        find_daemon,
        report,
        start_daemon,
        stop_daemon,
    )

    daemon = find_daemon(args.daemon)
    config = find_config(args.config)
    scenario = scenario_from_args(args)
    truth = scenario.truth()
    time_scale = args.time_scale or 4.0
    if config.is_file():  # start_daemon names a missing one
        check_speed(config, args.speed, time_scale)
    # A fresh state directory: the demo field starts unprocessed every time.
    state_dir = Path(tempfile.mkdtemp(prefix="fieldgrid-demo-"))
    process = start_daemon(daemon, config, state_dir)
    buses: list[can.BusABC] = []
    try:
        state = _drive(args, scenario, time_scale, process, buses)
    finally:
        code = stop_daemon(process)
        shutil.rmtree(state_dir, ignore_errors=True)
        for bus in buses:
            bus.shutdown()
    if code not in (0, -signal.SIGTERM):
        print(f"demo: warning: daemon exit code {code} after SIGTERM", file=sys.stderr)
    text, err = report(state, truth)
    print(text)
    if err is None:
        return 1
    if args.max_error is not None and abs(err) > args.max_error:
        print(f"demo: processed area off by more than {args.max_error:g} %", file=sys.stderr)
        return 1
    return 0


def _drive(
    args: argparse.Namespace,
    scenario: Scenario,
    time_scale: float,
    process: subprocess.Popen[bytes],
    buses: list[can.BusABC],
) -> MonitorState:
    """Monitor and simulator beside the running daemon; the monitor's state at the end.

    The buses it opens go into ``buses``: the caller shuts them down after the daemon.
    """
    from fieldgrid.commands.scenario_options import navigation_from_args
    from fieldgrid.operator.demo import wait_for_ecu
    from fieldgrid.operator.monitor import Monitor
    from fieldgrid.protocol.bus import DEFAULT_UDP_GROUP, UDP_MULTICAST, open_bus
    from fieldgrid.sim.tractor import Simulator

    bus_config = {"interface": UDP_MULTICAST, "channel": DEFAULT_UDP_GROUP}
    monitor_bus = open_bus(bus_config)
    buses.append(monitor_bus)
    sim_bus = open_bus(bus_config)
    buses.append(sim_bus)
    monitor = Monitor(monitor_bus, mode="lines", interval_s=args.interval)
    listener = threading.Thread(target=monitor.run, name="monitor", daemon=True)
    listener.start()
    wait_for_ecu(monitor.state, process, args.startup_timeout)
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
    return monitor.state
