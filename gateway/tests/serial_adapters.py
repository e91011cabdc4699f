"""USB-serial CAN adapters for the tests: a pseudo-terminal whose far end speaks an adapter's
protocol, bridged to a python-can virtual bus.

The gateway opens the pty's name with python-can's ``slcan`` or ``serial`` interface (through
pyserial), as it would a ``/dev/ttyACM0``; what it sends comes out on the virtual channel, and
what the virtual channel carries goes back to it in the adapter's framing:

* ``slcan`` (LAWICEL ASCII, ``\\r``-terminated): ``S0``..``S8`` bitrate, ``O`` / ``L`` open,
  ``C`` close, ``V`` / ``v`` / ``N`` / ``F`` identification and status, ``t`` / ``T`` / ``r`` /
  ``R`` frames (answered ``z\\r`` / ``Z\\r`` once sent); an unknown command or a frame while
  closed is answered with BEL, as the adapters do. Received frames are only forwarded while open.
* ``serial`` (python-can's own binary framing): ``0xAA``, timestamp (4 bytes LE, ms), DLC,
  identifier (4 bytes LE, bit 31 extended), data, ``0xBB`` in both directions.
"""

from __future__ import annotations

import contextlib
import os
import select
import struct
import threading
import time
import tty

import can

SLCAN_BITRATES = {"S0": 10_000, "S1": 20_000, "S2": 50_000, "S3": 100_000, "S4": 125_000,
                  "S5": 250_000, "S6": 500_000, "S7": 750_000, "S8": 1_000_000}


SLCAN_ANSWERS = {"V": b"V1013\r", "v": b"v1013\r", "N": b"NA123\r", "F": b"F00\r"}
"""Identification and status: version, serial number, no error flags."""


class PtyAdapter:
    """One adapter: ``port`` is the name to open, ``channel`` the virtual bus it bridges."""

    def __init__(self, protocol: str, channel: str) -> None:
        if protocol not in ("slcan", "serial"):
            raise ValueError(f"unknown adapter protocol {protocol!r}")
        self.protocol = protocol
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.port = os.ttyname(self._slave)
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.opened = protocol == "serial"  # the binary framing has no open command
        self.bitrate: int | None = None
        self.commands: list[str] = []
        self.to_bus = 0
        self.to_host = 0
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._from_host, daemon=True),
                         threading.Thread(target=self._to_host, daemon=True)]
        for t in self._threads:
            t.start()

    # ------------------------------------------------------------------ host -> bus
    def _from_host(self) -> None:
        buffer = bytearray()
        while not self._stop.is_set():
            ready, _, _ = select.select([self._master], [], [], 0.05)
            if not ready:
                continue
            try:
                buffer += os.read(self._master, 4096)
            except OSError:  # the host closed its end
                time.sleep(0.01)
                continue
            if self.protocol == "slcan":
                while b"\r" in buffer:
                    line, _, rest = bytes(buffer).partition(b"\r")
                    buffer = bytearray(rest)
                    self._write(self._slcan_command(line.decode("ascii", "replace")))
            else:
                buffer = self._serial_frames(buffer)

    def _slcan_command(self, line: str) -> bytes:
        if not line:
            return b"\r"
        head = line[0]
        self.commands.append(head)
        answer = SLCAN_ANSWERS.get(head, b"\a")
        if line in SLCAN_BITRATES:
            self.bitrate = SLCAN_BITRATES[line]
            answer = b"\r"
        elif head in "OLC":
            self.opened = head != "C"
            answer = b"\r"
        elif head in "tTrR" and self.opened:
            answer = self._slcan_frame(line)
        return answer

    def _slcan_frame(self, line: str) -> bytes:
        extended = line[0] in "TR"
        width = 8 if extended else 3
        try:
            arbitration_id = int(line[1 : 1 + width], 16)
            dlc = int(line[1 + width])
            data = bytes.fromhex(line[2 + width : 2 + width + 2 * dlc]) if line[0] in "tT" else b""
        except ValueError:
            return b"\a"
        self.bus.send(can.Message(arbitration_id=arbitration_id, is_extended_id=extended,
                                  is_remote_frame=line[0] in "rR", dlc=dlc, data=data))
        self.to_bus += 1
        return b"Z\r" if extended else b"z\r"

    def _serial_frames(self, buffer: bytearray) -> bytearray:
        while len(buffer) >= 11:  # 0xAA, 4, dlc, 4, (data), 0xBB
            if buffer[0] != 0xAA:
                del buffer[0]
                continue
            dlc = buffer[5]
            end = 10 + dlc
            if len(buffer) <= end:
                break
            (raw_id,) = struct.unpack_from("<I", buffer, 6)
            if buffer[end] == 0xBB and dlc <= 8:
                self.bus.send(can.Message(arbitration_id=raw_id & 0x1FFFFFFF,
                                          is_extended_id=bool(raw_id & 0x80000000),
                                          data=bytes(buffer[10:end])))
                self.to_bus += 1
            del buffer[: end + 1]
        return buffer

    # ------------------------------------------------------------------ bus -> host
    def _to_host(self) -> None:
        while not self._stop.is_set():
            msg = self.bus.recv(0.05)
            if msg is None or not self.opened or msg.is_error_frame:
                continue
            self._write(self._encode(msg))
            self.to_host += 1

    def _encode(self, msg: can.Message) -> bytes:
        data = bytes(msg.data)
        if self.protocol == "slcan":
            kind = "rt"[not msg.is_remote_frame]
            if msg.is_extended_id:
                kind, ident = kind.upper(), f"{msg.arbitration_id:08X}"
            else:
                ident = f"{msg.arbitration_id:03X}"
            payload = "" if msg.is_remote_frame else data.hex().upper()
            return f"{kind}{ident}{msg.dlc}{payload}\r".encode()
        raw_id = msg.arbitration_id | (0x80000000 if msg.is_extended_id else 0)
        stamp = int(time.monotonic() * 1000) & 0xFFFFFFFF
        return (bytes([0xAA]) + struct.pack("<I", stamp) + bytes([len(data)])
                + struct.pack("<I", raw_id) + data + bytes([0xBB]))

    def _write(self, data: bytes) -> None:
        with contextlib.suppress(OSError):  # the host went away: unplugged, from its view
            os.write(self._master, data)

    def close(self) -> None:
        """Stop the threads, close the pty and the virtual bus."""
        self._stop.set()
        for t in self._threads:
            t.join()
        os.close(self._master)
        os.close(self._slave)
        self.bus.shutdown()
