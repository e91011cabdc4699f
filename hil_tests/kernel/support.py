"""Helpers of the real-kernel tier: kernel J1939 sockets, DM1 decoding, a gpio-sim chip."""

from __future__ import annotations

import itertools
import os
import socket
import time
from collections.abc import Callable
from pathlib import Path

from fieldgrid.protocol import j1939

# Python exports CAN_J1939 and the J1939 options but not their socket level.
SOL_CAN_J1939 = socket.SOL_CAN_BASE + socket.CAN_J1939
ECU = 0x80
PEER = 0x90  # the kernel J1939 peer's static address
DAEMON_NAME = j1939.Name(identity_number=1, manufacturer_code=1407, function=130,
                         industry_group=2, arbitrary_address_capable=1).pack()

Address = tuple[str, int, int, int]  # (interface, NAME, PGN, address) of an AF_CAN J1939 socket


def j1939_socket(address: int = PEER, *, promisc: bool = False,
                 interface: str = "vcan0") -> socket.socket:
    """A kernel J1939 socket bound to `address` (static, no claim), broadcasts received."""
    s = socket.socket(socket.AF_CAN, socket.SOCK_DGRAM, socket.CAN_J1939)
    if promisc:
        s.setsockopt(SOL_CAN_J1939, socket.SO_J1939_PROMISC, 1)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
    s.bind((interface, socket.J1939_NO_NAME, socket.J1939_NO_PGN, address))
    return s


def recv_until(sock: socket.socket, where: Callable[[bytes, Address], bool],
               timeout: float) -> tuple[bytes, Address]:
    """The first message (reassembled by the kernel) for which `where` holds."""
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        sock.settimeout(left)
        try:
            data, addr = sock.recvfrom(4096)
        except TimeoutError:
            break
        if where(data, addr):
            return data, addr
    raise AssertionError(f"no matching J1939 message within {timeout} s")


def decode_dm1(data: bytes) -> tuple[int, list[tuple[int, int, int]]]:
    """Lamp byte and (SPN, FMI, occurrence count) of each fault (J1939-73, 4 bytes each)."""
    # A single frame holds one fault and 0xFF padding; a BAM exactly 2 + 4 n bytes.
    assert len(data) == 8 or (len(data) > 8 and (len(data) - 2) % 4 == 0), f"DM1 of {len(data)} bytes"
    faults = []
    for k in range(2, 6 if len(data) == 8 else len(data), 4):
        b = data[k:k + 4]
        spn = b[0] | b[1] << 8 | (b[2] >> 5) << 16
        faults.append((spn, b[2] & 0x1F, b[3] & 0x7F))
    return data[0], [f for f in faults if f[0] != 0]  # no fault: SPN 0 placeholder


CONFIGFS = Path("/sys/kernel/config/gpio-sim")


class SimChip:
    """A live gpio-sim chip made through configfs: lines named by `names`, a unique label."""

    def __init__(self, names: list[str], label: str | None = None) -> None:
        """Create the chip; removed by close()."""
        self.label = label or f"fg-hil-{os.getpid()}"
        self.dir = CONFIGFS / self.label
        self.names = names
        (self.dir / "bank0").mkdir(parents=True)
        (self.dir / "bank0" / "label").write_text(self.label)
        (self.dir / "bank0" / "num_lines").write_text(str(len(names)))
        for i, name in enumerate(names):
            (self.dir / "bank0" / f"line{i}").mkdir()
            (self.dir / "bank0" / f"line{i}" / "name").write_text(name)
        (self.dir / "live").write_text("1")
        self.chip = (self.dir / "bank0" / "chip_name").read_text().strip()
        self.device = (self.dir / "dev_name").read_text().strip()

    def _sim(self, offset: int, attr: str) -> Path:
        return Path("/sys/devices/platform") / self.device / self.chip / f"sim_gpio{offset}" / attr

    def pull(self, offset: int, up: bool) -> None:
        """Drive input `offset` like a pull resistor (what a switch would do)."""
        self._sim(offset, "pull").write_text("pull-up" if up else "pull-down")

    def value(self, offset: int) -> int:
        """The physical level of line `offset` (an output: as its user drives it)."""
        return int(self._sim(offset, "value").read_text())

    def samples(self, offset: int, seconds: float, period: float = 0.01) -> list[int]:
        """Levels of line `offset` every `period` s for `seconds`."""
        out = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            out.append(self.value(offset))
            time.sleep(period)
        return out

    def close(self) -> None:
        """Take the chip down and remove its configfs entries."""
        (self.dir / "live").write_text("0")
        for i in range(len(self.names)):
            (self.dir / "bank0" / f"line{i}").rmdir()
        (self.dir / "bank0").rmdir()
        self.dir.rmdir()


def edges(levels: list[int]) -> int:
    """Level changes in a list of samples."""
    return sum(a != b for a, b in itertools.pairwise(levels))
