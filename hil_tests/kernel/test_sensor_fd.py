"""CAN FD on vcan1 reaches the daemon's sensor port: LiDAR scans clear the missing-LiDAR fault.

Seen from the outside: with lidar.enabled and no scans, the DM1 carries SPN 520195 (LiDAR
missing); 64-byte FD scan frames on vcan1 (a classic frame cannot carry them) make it go away.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

import can

from conftest import Daemon
from fieldgrid.protocol import sensor_frames

from .support import ECU, decode_dm1, j1939_socket, recv_until

PGN_DM1 = 0xFECA
LIDAR_MISSING = 520195
CONFIG = """
[storage]
enabled = false
[grid]
size_cells = 64
[[grid.layers]]
name = "processed"
[[grid.layers]]
name = "ground"
[lidar]
enabled = true
beam_count = 19
ground_layer = "ground"
[diagnostics]
sensor_timeout_ms = 1500
"""


def dm1_spns(data: bytes) -> set[int]:
    return {spn for spn, _, _ in decode_dm1(data)[1]}


def test_fd_scans_on_vcan1_reach_the_sensor_port(start_daemon: Callable[..., Daemon]) -> None:
    with j1939_socket() as s:
        d = start_daemon(CONFIG)
        d.wait_for_line(r"address claimed 0x80", timeout=20)

        def dm1(want_lidar_missing: bool) -> Callable[[bytes, tuple[str, int, int, int]], bool]:
            return lambda data, a: a[2] == PGN_DM1 and a[3] == ECU and \
                (LIDAR_MISSING in dm1_spns(data)) == want_lidar_missing

        recv_until(s, dm1(True), timeout=30)  # no scans yet: missing
        stop = threading.Event()
        sent = 0

        def stream() -> None:
            nonlocal sent
            beams = [sensor_frames.Beam(3000 + 10 * k, 1) for k in range(19)]
            with can.Bus(interface="socketcan", channel="vcan1", fd=True) as bus:
                while not stop.is_set():
                    for msg in sensor_frames.encode_scan(sent, beams):  # one 64-byte frame
                        assert msg.is_fd
                        assert len(msg.data) == 64
                        bus.send(msg)
                    sent += 1
                    stop.wait(0.1)

        t = threading.Thread(target=stream, daemon=True)
        t.start()
        try:
            data, _ = recv_until(s, dm1(False), timeout=30)
        finally:
            stop.set()
            t.join(timeout=5)
    assert sent >= 1
    assert LIDAR_MISSING not in dm1_spns(data)
