"""`fieldgrid gnss-bridge` feeding the real daemon: the retrofit of a serial GNSS receiver.

The simulator drives the tractor without GNSS of its own (heading, rate of turn and attitude
still come from its navigation node); a receiver on a pseudo-terminal writes GGA + RMC at
10 Hz from the tractor's true pose, with a corrupted sentence in every burst; the bridge reads
it and puts 129025 / 129029 on the bus from its own claimed address. The daemon draws its
global map only in an anchored frame, so the processed area it reports is the proof that the
bridged fixes anchored it; it must also sit where the fixes put the machine.
"""

from __future__ import annotations

import functools
import operator
import os
import signal
import subprocess
import threading
import time
import tty
from collections.abc import Callable

import can
import pytest
from test_record_replay import fieldgrid

from conftest import Daemon, Recorder
from fieldgrid.protocol import j1939
from fieldgrid.protocol.geodesy import Geodetic, LocalEnu
from fieldgrid.protocol.messages import MessageCodec
from fieldgrid.sim.geometry import Pose, Straight, all_on
from fieldgrid.sim.navigation import NavigationConfig
from fieldgrid.sim.tractor import Simulator

ECU = 0x80
ORIGIN = Geodetic(52.0, 10.0, 100.0)
PASS_M = 40.0
WIDTH_M = 12.0


def nmea(body: str) -> str:
    return f"${body}*{functools.reduce(operator.xor, body.encode(), 0):02X}"


def degrees_minutes(value: float, width: int) -> str:
    """NMEA's (d)ddmm.mmmmmmm: 7 decimals of a minute, 0.2 mm of latitude (RTK receivers)."""
    whole = int(abs(value))
    return f"{whole:0{width}d}{(abs(value) - whole) * 60.0:010.7f}"


class Receiver:
    """A GNSS receiver at the tractor's true position, on the master side of a pty."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.port = os.ttyname(self.slave)
        self.enu = LocalEnu(ORIGIN)
        self.sim: Simulator | None = None
        self.bursts = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.1):
            sim = self.sim
            stamp = getattr(sim, "pose_stamp", None)
            if sim is None or stamp is None:
                continue
            pose = stamp.extrapolate(time.monotonic(), sim.time_scale)
            g = self.enu.to_geodetic((pose.x, pose.y, 0.0))
            utc = time.strftime("%H%M%S", time.gmtime()) + ".00"
            lat = degrees_minutes(g.latitude_deg, 2) + ",N"
            lon = degrees_minutes(g.longitude_deg, 3) + ",E"
            gga = nmea(f"GNGGA,{utc},{lat},{lon},4,14,0.7,{g.height_m - 45.0:.3f},M,45.0,M,1.0,"
                       "0001")
            rmc = nmea(f"GNRMC,{utc},A,{lat},{lon},0.0,0.0,241226,,,R")
            burst = f"{rmc}\r\n{gga}\r\n{gga[:-2]}00\r\n".encode()  # the last one hit by noise
            os.write(self.master, burst[:20])  # a read boundary inside the first sentence
            os.write(self.master, burst[20:])
            self.bursts += 1

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        os.close(self.master)
        os.close(self.slave)


def drive_pass(open_peer_bus: Callable[[], can.BusABC], receiver: Receiver) -> Pose:
    """The pass both serial GNSS tests drive, the receiver sending the simulator's fixes and
    the bus none: anchored standing, then PASS_M north with all sections on. The end pose."""
    # real time: the daemon does not compensate GNSS latency, and at 4 m/s a fix 0.1 s old is
    # 0.4 m off (at a time scale of 4, 1.6 m: the gate would re-anchor)
    sim = Simulator(open_peer_bus(), time_scale=1.0, navigation=NavigationConfig(gnss=False))
    sim.claim_addresses()
    receiver.sim = sim
    sim.stand(1.5)  # fixes first: anchored before the sections go on
    sim.drive([Straight(PASS_M, all_on(8))], speed_mps=4.0)
    sim.stand(2.0)  # the last sweeps and the status
    end = sim.pose
    sim.stop()
    return end


def test_the_daemon_anchors_on_a_serial_gnss_through_the_bridge(
        request: pytest.FixtureRequest, start_daemon: Callable[..., Daemon],
        open_peer_bus: Callable[[], can.BusABC], recorder: Recorder) -> None:
    d = start_daemon()
    d.wait_for_line(r"address claimed 0x80", timeout=3)
    receiver = Receiver()
    bridge = subprocess.Popen(fieldgrid(request, "gnss-bridge", "--port", receiver.port),
                              stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        time.sleep(1.5)  # python-can up, the bridge's address claimed
        assert bridge.poll() is None, bridge.communicate()
        end = drive_pass(open_peer_bus, receiver)
    finally:
        bridge.send_signal(signal.SIGINT)
        try:
            _, err = bridge.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            bridge.kill()  # a hung bridge must not outlive the test
            _, err = bridge.communicate()
        receiver.close()
    assert bridge.returncode == 0, err
    counts = dict(part.rsplit(" ", 1) for part in err.strip().split("gnss-bridge: ")[1].split(", "))
    assert int(counts["fixes"]) >= 0.8 * receiver.bursts > 20
    assert int(counts["bad checksum"]) >= receiver.bursts - 2

    codec = MessageCodec()
    claims = [m for m in recorder.select(j1939.PGN_ADDRESS_CLAIMED)
              if m.data != bytes(8) and j1939.unpack_id(m.arbitration_id).source not in (ECU,)]
    rapid = recorder.select(j1939.PGN_POSITION_RAPID)
    sources = {j1939.unpack_id(m.arbitration_id).source for m in rapid}
    assert len(sources) == 1, "the fixes come from the bridge alone (the sim sends none)"
    assert sources <= {j1939.unpack_id(m.arbitration_id).source for m in claims}
    integrity = recorder.select(j1939.PGN_FG_MAP_INTEGRITY, ECU)
    last = codec.decode(integrity[-1])
    assert last is not None
    assert last[1]["MapAnchor"] == 0, last  # anchored by the bridged fixes
    assert last[1]["AnchorResets"] == 0
    status = recorder.select(j1939.PGN_FG_PROCESSED_AREA_STATUS, ECU)
    decoded = codec.decode(status[-1])
    assert decoded is not None
    assert decoded[1]["ProcessedArea"] == pytest.approx(WIDTH_M * PASS_M, rel=0.05)
    # where the fixes put it: the map's origin is the first fix, the start of the drive
    pose = codec.decode(recorder.select(j1939.PGN_FG_MACHINE_POSE, ECU)[-1])
    assert pose is not None
    assert (pose[1]["PoseX"], pose[1]["PoseY"]) == (pytest.approx(end.x, abs=0.3),
                                                    pytest.approx(end.y, abs=0.3))
    assert d.stop() == 0
    assert "gnss gated 0, anchor resets 0" in "\n".join(d.lines)
