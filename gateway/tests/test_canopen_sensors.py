"""The simulated CANopen sensors (canopen LocalNode): EDS, NMT, heartbeat, TPDO1, SDO, CLI."""

from __future__ import annotations

import itertools
import statistics
import threading
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass

import can
import canopen
import pytest

from conftest import drain
from fieldgrid.cli import main
from fieldgrid.sim.camera_world import CameraScene
from fieldgrid.sim.canopen_sensors import (
    NO_ECHO,
    CanopenDistanceSensor,
    CanopenInclinometer,
    eds_path,
)
from fieldgrid.sim.geometry import Pose
from fieldgrid.sim.ultrasonic import UltrasonicMount, UltrasonicReading, UltrasonicSimulator

START, STOP, PRE_OP, RESET_NODE, RESET_COMM = 0x01, 0x02, 0x80, 0x81, 0x82


@dataclass(frozen=True)
class Frame:
    t: float
    cob: int
    data: bytes


def _bus(channel: str) -> can.BusABC:
    return can.Bus(interface="virtual", channel=channel, receive_own_messages=False)


def collect(bus: can.BusABC, seconds: float) -> list[Frame]:
    """Every frame on ``bus`` for ``seconds``, timed on arrival."""
    out: list[Frame] = []
    end = time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        msg = bus.recv(left)
        if msg is not None:
            out.append(Frame(time.monotonic(), msg.arbitration_id, bytes(msg.data)))
    return out


def nmt(bus: can.BusABC, command: int, node_id: int) -> None:
    bus.send(can.Message(arbitration_id=0x000, data=[command, node_id], is_extended_id=False))


def of(frames: list[Frame], cob: int) -> list[Frame]:
    return [f for f in frames if f.cob == cob]


def mean_interval(frames: list[Frame]) -> float:
    return statistics.mean(b.t - a.t for a, b in itertools.pairwise(frames))


@pytest.fixture
def channel() -> str:
    return f"co-{uuid.uuid4().hex}"


@pytest.fixture
def peer(channel: str) -> Iterator[can.BusABC]:
    bus = _bus(channel)
    yield bus
    bus.shutdown()


@pytest.fixture
def inclinometer(channel: str) -> Iterator[CanopenInclinometer]:
    with CanopenInclinometer(_bus(channel)) as sensor:
        yield sensor


def test_eds_files_load_with_the_contract() -> None:
    inc = canopen.import_od(str(eds_path("inclinometer.eds")), 32)
    dist = canopen.import_od(str(eds_path("distance.eds")), 33)

    def default(od: canopen.ObjectDictionary, index: int, sub: int | None = None) -> object:
        obj = od[index]
        var = obj if sub is None else obj[sub]  # type: ignore[index]
        return var.default  # type: ignore[union-attr]

    assert [default(inc, 0x1A00, s) for s in range(3)] == [2, 0x60100010, 0x60200010]
    assert [default(dist, 0x1A00, s) for s in range(2)] == [1, 0x91300120]
    assert (default(inc, 0x1000), default(dist, 0x1000)) == (0x0002019A, 0x00000194)
    assert [default(inc, 0x1800, s) for s in (1, 2, 5)] == [0x1A0, 0xFE, 50]
    assert [default(dist, 0x1800, s) for s in (1, 2, 5)] == [0x1A1, 0xFE, 100]
    assert default(inc, 0x1017) == default(dist, 0x1017) == 100
    assert default(inc, 0x6000) == 10
    assert default(inc, 0x1018, 2) == 0x46470410
    for index in (0x6010, 0x6020):
        slope = inc[index]
        assert isinstance(slope, canopen.objectdictionary.ODVariable)
        assert slope.pdo_mappable
        assert slope.data_type == canopen.objectdictionary.INTEGER16
    assert isinstance(dist[0x9130], canopen.objectdictionary.ODArray)
    pv = dist[0x9130][1]
    assert (pv.data_type, pv.pdo_mappable, pv.default) == (
        canopen.objectdictionary.INTEGER32, True, NO_ECHO)  # fmt: skip


def test_boot_up_then_pre_operational_heartbeat_without_tpdo(
    inclinometer: CanopenInclinometer, peer: can.BusABC
) -> None:
    assert inclinometer.nmt_state == "OFF"
    assert collect(peer, 0.1) == []  # silent until powered
    inclinometer.start()
    frames = collect(peer, 0.55)
    assert (frames[0].cob, frames[0].data) == (0x720, b"\x00")
    beats = of(frames, 0x720)[1:]
    assert {f.data for f in beats} == {b"\x7f"}
    assert len(beats) >= 4
    assert 0.07 < mean_interval(beats) < 0.14  # 100 ms; a loaded machine jitters
    assert of(frames, 0x1A0) == []
    assert (inclinometer.nmt_state, inclinometer.boot_ups_sent) == ("PRE-OPERATIONAL", 1)


def test_nmt_start_sends_slopes_at_the_event_timer(
    inclinometer: CanopenInclinometer, peer: can.BusABC
) -> None:
    inclinometer.set_slopes(3.0, -2.5)
    inclinometer.start()
    nmt(peer, START, 32)
    frames = collect(peer, 0.6)
    pdos = of(frames, 0x1A0)
    assert {f.data for f in pdos} == {bytes.fromhex("2c0106ff")}  # 300, -250 counts
    assert len(pdos) >= 8
    assert 0.035 < mean_interval(pdos) < 0.075  # 50 ms
    assert of(frames, 0x720)[-1].data == b"\x05"
    assert inclinometer.nmt_state == "OPERATIONAL"
    assert inclinometer.pdos_sent >= len(pdos)
    inclinometer.set_slopes(-0.006, 400.0)  # -0.6 counts rounds to -1; 40000 clamps
    time.sleep(0.12)
    latest = of(collect(peer, 0.2), 0x1A0)  # its heartbeat may come last
    assert latest
    assert latest[-1].data == bytes.fromhex("ffffff7f")  # -1, 0x7FFF


def test_commands_for_another_node_are_ignored_broadcast_is_not(
    inclinometer: CanopenInclinometer, peer: can.BusABC
) -> None:
    inclinometer.start()
    nmt(peer, START, 33)
    assert of(collect(peer, 0.2), 0x1A0) == []
    nmt(peer, START, 0)
    assert of(collect(peer, 0.2), 0x1A0)


def test_nmt_stop_and_pre_operational_end_the_tpdo(
    inclinometer: CanopenInclinometer, peer: can.BusABC
) -> None:
    inclinometer.start()
    nmt(peer, START, 32)
    assert of(collect(peer, 0.2), 0x1A0)
    nmt(peer, STOP, 32)
    time.sleep(0.02)
    drain(peer)  # sent before the command was taken
    frames = collect(peer, 0.3)
    assert of(frames, 0x1A0) == []
    assert {f.data for f in of(frames, 0x720)} == {b"\x04"}
    assert inclinometer.nmt_state == "STOPPED"
    nmt(peer, PRE_OP, 32)
    time.sleep(0.02)
    drain(peer)
    frames = collect(peer, 0.3)
    assert of(frames, 0x1A0) == []
    assert {f.data for f in of(frames, 0x720)} == {b"\x7f"}


@pytest.mark.parametrize("command", [RESET_NODE, RESET_COMM])
def test_reset_boots_again_pre_operational(
    inclinometer: CanopenInclinometer, peer: can.BusABC, command: int
) -> None:
    inclinometer.start()
    nmt(peer, START, 32)
    assert of(collect(peer, 0.2), 0x1A0)
    nmt(peer, command, 32)
    frames = collect(peer, 0.35)
    # A TPDO, or a heartbeat (operational) already on its way, may precede the boot-up.
    boot = [k for k, f in enumerate(frames) if f.cob == 0x720 and f.data == b"\x00"]
    assert len(boot) == 1, frames
    assert {f.data for f in of(frames[:boot[0]], 0x720)} <= {b"\x05"}
    after = frames[boot[0]:]
    assert {f.data for f in of(after, 0x720)[1:]} == {b"\x7f"}
    assert of(after, 0x1A0) == []
    assert (inclinometer.boot_ups_sent, inclinometer.nmt_state) == (2, "PRE-OPERATIONAL")


def test_power_off_is_silent_and_a_restart_boots(
    inclinometer: CanopenInclinometer, peer: can.BusABC
) -> None:
    inclinometer.start()
    nmt(peer, START, 32)
    assert of(collect(peer, 0.2), 0x1A0)
    inclinometer.power_off()
    drain(peer)  # sent before
    assert inclinometer.nmt_state == "OFF"
    nmt(peer, RESET_NODE, 32)  # not answered either
    assert collect(peer, 0.4) == []
    inclinometer.start()
    first = collect(peer, 0.05)[0]
    assert (first.cob, first.data, inclinometer.boot_ups_sent) == (0x720, b"\x00", 2)


def test_remote_node_reads_the_slopes_over_sdo(
    inclinometer: CanopenInclinometer, channel: str
) -> None:
    inclinometer.set_slopes(3.0, -2.5)
    inclinometer.start()
    network = canopen.Network(_bus(channel))
    network.connect()
    try:
        node = network.add_node(32, str(eds_path("inclinometer.eds")))
        node.sdo.RESPONSE_TIMEOUT = 1.0
        assert node.sdo[0x6010].raw == 300
        assert node.sdo[0x6020].raw == -250
        assert node.sdo[0x1018][2].raw == 0x46470410
        assert node.sdo[0x1000].raw == 0x0002019A
    finally:
        network.disconnect()


def test_distance_sensor_sends_mm_and_no_echo(channel: str, peer: can.BusABC) -> None:
    with CanopenDistanceSensor(_bus(channel), 34, period_ms=40) as sensor:
        sensor.set_distance(1.2346)
        sensor.start()
        nmt(peer, START, 0)
        pdos = of(collect(peer, 0.45), 0x1A2)
        assert {f.data for f in pdos} == {(1235).to_bytes(4, "little")}
        assert 0.028 < mean_interval(pdos) < 0.06  # 40 ms
        sensor.set_distance(None)
        time.sleep(0.06)
        drain(peer)  # what was sent before the change
        assert {f.data for f in of(collect(peer, 0.15), 0x1A2)} == {bytes.fromhex("ffffff7f")}
        sensor.power_off()
        drain(peer)
        assert collect(peer, 0.2) == []


def test_ultrasonic_readings_go_to_the_sink_instead_of_frames() -> None:
    got: list[UltrasonicReading] = []
    sim = UltrasonicSimulator(
        None, CameraScene.with_people((0.0, 5.0)), (UltrasonicMount(2.0, 0.0, 0.0),),
        noise=False, sink=got.append,
    )  # fmt: skip
    assert sim.send_slot(sim.read(Pose(0.0, 0.0, 0.0))) == 1
    assert [r.range_m for r in got] == [pytest.approx(2.75)]


def test_sim_command_runs_the_canopen_sensors(
    channel: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """``fieldgrid sim``: boot-ups from 32 and 33..36; after an NMT start their TPDOs."""
    master = _bus(channel + "-sensor")
    frames: list[Frame] = []
    done = threading.Event()

    def run_master() -> None:  # an NMT master: starts each node at its boot-up
        while not done.is_set():
            msg = master.recv(0.05)
            if msg is None:
                continue
            frames.append(Frame(time.monotonic(), msg.arbitration_id, bytes(msg.data)))
            if msg.arbitration_id & 0x780 == 0x700 and msg.data[0] == 0:
                nmt(master, START, msg.arbitration_id - 0x700)

    thread = threading.Thread(target=run_master, daemon=True)
    thread.start()
    try:
        code = main(
            ["sim", "-i", "virtual", "-c", channel, "--scenario", "straight", "--length", "4",
             "--time-scale", "2", "--lead-in", "0.3", "--lead-out", "0.3",
             "--sensor-channel", channel + "-sensor", "--person", "0.0,7.0",
             "--canopen-inclinometer", "--slope-long-deg", "3", "--slope-lat-deg=-2.5",
             "--canopen-distance"]
        )  # fmt: skip
    finally:
        done.set()
        thread.join()
        master.shutdown()
    err = capsys.readouterr().err
    assert code == 0
    assert "canopen inclinometer: node 32" in err
    assert "canopen distance: nodes 33..36, every 50 ms" in err
    assert "0 send errors" in err
    boot_ups = {f.cob - 0x700 for f in frames if f.cob & 0x780 == 0x700 and f.data == b"\x00"}
    assert boot_ups == {32, 33, 34, 35, 36}
    assert {f.data for f in of(frames, 0x1A0)} == {bytes.fromhex("2c0106ff")}
    assert all(f.cob < 0x800 for f in frames)  # no (29-bit) PGN 0xFF23 reading frames

    def mm(cob: int) -> list[int]:
        return [int.from_bytes(f.data, "little", signed=True) for f in of(frames, cob)]

    assert any(0 < d < 4000 for d in mm(0x1A1))  # node 33 looks forward at the person
    assert set(mm(0x1A3)) == {NO_ECHO}  # node 35 looks left: nothing
