"""The kernel's own J1939 stack as an independent peer of fieldgridd on vcan0.

It sees the daemon's address claim with the right NAME (and so can address it by NAME),
reassembles the DM1 it broadcasts by BAM, and receives a tile-view transfer by RTS/CTS
after a Request for PGN 0xEF00, answering the CTS itself.
"""

from __future__ import annotations

import math
import socket
import struct
from collections.abc import Callable

from conftest import Daemon
from fieldgrid.protocol import j1939

from .support import DAEMON_NAME, ECU, PEER, decode_dm1, j1939_socket, recv_until

PGN_DM1 = 0xFECA
UNSERVED_PGN = 0xFEE6  # time / date: not fieldgridd's
SPEED_MISSING, HEADING_MISSING, POSE_LOST = (520192, 9), (520193, 9), (520200, 31)


def test_kernel_sees_the_address_claim_with_our_name(start_daemon: Callable[..., Daemon]
                                                      ) -> None:
    with j1939_socket(promisc=True) as s:
        d = start_daemon("[storage]\nenabled = false\n")
        data, addr = recv_until(s, lambda _, a: a[2] == j1939.PGN_ADDRESS_CLAIMED, timeout=20)
        assert addr[3] == ECU
        assert data == DAEMON_NAME.to_bytes(8, "little")
        d.wait_for_line(r"address claimed 0x80", timeout=10)
        # The kernel learned NAME -> address (once the claim stood 250 ms): then frames from
        # 0x80 carry the NAME as their source ...
        _, addr = recv_until(s, lambda _, a: a[2] == j1939.PGN_HEARTBEAT and a[1] != 0,
                             timeout=10)
        assert (addr[1], addr[3]) == (DAEMON_NAME, ECU)
        # ... and the daemon can be addressed by NAME alone (the kernel's table lives while a
        # J1939 socket is bound on the interface): a Request sent to the NAME for a PGN the
        # daemon does not serve is NACKed, which it does only for a request sent to 0x80.
        s.sendto(UNSERVED_PGN.to_bytes(3, "little"),
                 ("vcan0", DAEMON_NAME, j1939.PGN_REQUEST, socket.J1939_NO_ADDR))
        data, addr = recv_until(s, lambda _, a: a[2] == j1939.PGN_ACKNOWLEDGEMENT, timeout=10)
    assert addr[3] == ECU
    assert data[0] == 1  # NACK
    assert data[4] == PEER  # to the requester
    assert int.from_bytes(data[5:8], "little") == UNSERVED_PGN


def test_dm1_broadcast_by_bam_arrives_intact(start_daemon: Callable[..., Daemon]) -> None:
    # No tractor: speed and heading missing, pose lost (and, emulated, deadline overruns):
    # several faults, so the DM1 goes by BAM and the kernel reassembles it.
    with j1939_socket() as s:
        start_daemon("[storage]\nenabled = false\n")

        def has_inputs_faults(data: bytes, addr: tuple[str, int, int, int]) -> bool:
            if addr[2] != PGN_DM1 or addr[3] != ECU or len(data) <= 8:
                return False
            faults = {(spn, fmi) for spn, fmi, _ in decode_dm1(data)[1]}
            return {SPEED_MISSING, HEADING_MISSING, POSE_LOST} <= faults

        data, _ = recv_until(s, has_inputs_faults, timeout=30)
    lamps, faults = decode_dm1(data)
    assert len(data) == 2 + 4 * len(faults)
    assert data[1] == 0xFF  # flash byte
    assert lamps & 0x0C == 0x04  # amber warning lamp on
    for spn, fmi, occurrences in faults:
        assert 520192 <= spn <= 520202, spn
        assert fmi in (9, 12, 31)
        assert occurrences >= 1


# Eight layers with names of the longest length (23), odd ones evidence layers.
NAMES = ["processed", *(f"layer_{k}_with_a_long_name"[:23] for k in range(1, 8))]
EVIDENCE = 'kind = "evidence"\n'
LAYOUT_CONFIG = "[storage]\nenabled = false\n[grid]\nsize_cells = 64\n" + "".join(
    f'[[grid.layers]]\nname = "{n}"\n{EVIDENCE if k % 2 else ""}' for k, n in enumerate(NAMES))


def test_tile_view_transfer_by_rts_cts_after_a_kernel_request(
        start_daemon: Callable[..., Daemon]) -> None:
    names = NAMES
    with j1939_socket() as s:
        d = start_daemon(LAYOUT_CONFIG)
        d.wait_for_line(r"address claimed 0x80", timeout=20)
        # A Request for 0xEF00 subscribes the requester with a full refresh (docs/summaries.md).
        s.sendto(j1939.PGN_PROPRIETARY_A.to_bytes(3, "little"),
                 ("vcan0", socket.J1939_NO_NAME, j1939.PGN_REQUEST, ECU))

        def from_ecu(data: bytes, addr: tuple[str, int, int, int]) -> bool:
            return addr[2] == j1939.PGN_PROPRIETARY_A and addr[3] == ECU

        layout, _ = recv_until(s, from_ecu, timeout=20)
        tiles, _ = recv_until(s, from_ecu, timeout=20)
    # The layout: 40 bytes and each layer's kind, name length and name: 226 bytes in 33 TP.DT
    # packets, every byte where the format puts it.
    assert len(layout) == 40 + sum(2 + len(n) for n in names)
    kind, seq, version, count, cells, width, height = struct.unpack_from("<BHBBBHH", layout)
    assert (kind, seq, version, count, cells) == (0x10, 0, 1, 8, 4)
    assert (width, height) == (4096, 4096)
    coverage_res, local_res, side = struct.unpack_from("<ffH", layout, 10)
    assert (round(coverage_res, 6), round(local_res, 6), side) == (0.25, 0.2, 64)
    lat, lon = struct.unpack_from("<dd", layout, 20)
    assert math.isnan(lat)  # no GNSS anchor
    assert math.isnan(lon)
    at = 40
    for k, name in enumerate(names):
        assert layout[at] == k % 2  # 0 log-odds, 1 evidence
        assert layout[at + 1] == len(name)
        assert layout[at + 2:at + 2 + len(name)].decode() == name
        at += 2 + len(name)
    # Then the tiles of the refresh: nothing mapped, one message flagged start and end.
    kind, seq, flags, blocks = struct.unpack_from("<BHBH", tiles)
    assert (kind, seq, flags, blocks) == (0x20, 1, 0x03, 0)
    assert len(tiles) == 16
