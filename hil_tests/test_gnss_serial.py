"""`fieldgridd --gnss serial:PTY,115200`: the daemon reads a serial GNSS receiver itself.

The same receiver as the gnss-bridge test (GGA + RMC at 10 Hz from the tractor's true pose on
the master of a pty, a read boundary inside the first sentence, a corrupted GGA in every burst),
but its slave is given to the daemon: no bridge, no NMEA 2000 on the bus. The simulator sends
no GNSS of its own. The processed area (drawn only in an anchored frame) and the published pose
prove that the serial fixes anchored the map, and where.
"""

from __future__ import annotations

import re
from collections.abc import Callable

import can
import pytest
from test_gnss_bridge import ECU, PASS_M, WIDTH_M, Receiver, drive_pass

from conftest import Daemon, Recorder
from fieldgrid.protocol import j1939
from fieldgrid.protocol.messages import MessageCodec


def test_the_daemon_anchors_on_its_own_serial_gnss(
        start_daemon: Callable[..., Daemon], open_peer_bus: Callable[[], can.BusABC],
        recorder: Recorder) -> None:
    receiver = Receiver()
    try:
        d = start_daemon(extra_args=["--gnss", f"serial:{receiver.port},115200"])
        d.wait_for_line(r"started, isobus .*, gnss serial:", timeout=3)
        d.wait_for_line(r"address claimed 0x80", timeout=3)
        end = drive_pass(open_peer_bus, receiver)
        bursts = receiver.bursts
        assert d.stop() == 0
    finally:
        receiver.close()

    assert not recorder.select(j1939.PGN_POSITION_RAPID), "no GNSS on the bus: the daemon read it"
    codec = MessageCodec()
    integrity = codec.decode(recorder.select(j1939.PGN_FG_MAP_INTEGRITY, ECU)[-1])
    assert integrity is not None
    assert integrity[1]["MapAnchor"] == 0, integrity  # anchored by the serial fixes
    assert integrity[1]["AnchorResets"] == 0
    status = codec.decode(recorder.select(j1939.PGN_FG_PROCESSED_AREA_STATUS, ECU)[-1])
    assert status is not None
    assert status[1]["ProcessedArea"] == pytest.approx(WIDTH_M * PASS_M, rel=0.05)
    pose = codec.decode(recorder.select(j1939.PGN_FG_MACHINE_POSE, ECU)[-1])
    assert pose is not None
    assert (pose[1]["PoseX"], pose[1]["PoseY"]) == (pytest.approx(end.x, abs=0.3),
                                                    pytest.approx(end.y, abs=0.3))
    text = "\n".join(d.lines)
    # A tty has no kernel receive stamp: a sentence is stamped at the cycle's read, up to a
    # cycle (4 cm at 4 m/s) after it arrived, where the bridge's frames carry the kernel's
    # stamp. Around the simulator's instant start one of the ~130 fixes may be gated (0 or 1
    # in five runs; the bridge test: 0); the anchor never resets.
    refused = re.search(r"refused: gnss gated (\d+), anchor resets 0,", text)
    assert refused is not None, text
    assert int(refused.group(1)) <= 2
    m = re.search(r"gnss serial: sentences (\d+), checksum errors (\d+), malformed (\d+), "
                  r"unsupported (\d+), overlong (\d+), read errors (\d+)", text)
    assert m is not None, text
    ok, bad_sum, malformed, _, overlong, read_errors = (int(g) for g in m.groups())
    assert ok >= 2 * (bursts - 2) > 40  # RMC + GGA of (nearly) every burst
    assert bursts - 2 <= bad_sum <= bursts
    assert (malformed, overlong, read_errors) == (0, 0, 0)
