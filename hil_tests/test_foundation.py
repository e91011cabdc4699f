"""Foundation HIL: the real fieldgridd on a bus with Python peers (address claim, heartbeat,
processed area of the reference scenario, robustness against garbage). Every assertion is on
frames seen on the bus or on the daemon's own event lines."""

from __future__ import annotations

import itertools
import threading
import time
from collections.abc import Callable

import can
import pytest

from conftest import Daemon, Recorder
from fieldgrid.protocol import j1939
from fieldgrid.protocol.messages import MessageCodec
from fieldgrid.sim.geometry import ALL_OFF, Straight, all_on, section_mask
from fieldgrid.sim.scenarios import field_scenario
from fieldgrid.sim.tractor import Simulator

ECU = 0x80
TIME_SCALE = 4.0  # 16 m/s with frames every 25 ms: 4x faster than the 4 m/s reference drive
DAEMON_NAME = j1939.Name(identity_number=1, manufacturer_code=1407, function=130,
                         industry_group=2, arbitrary_address_capable=1).pack()
codec = MessageCodec()


def claim(name: int, source: int) -> can.Message:
    return can.Message(arbitration_id=j1939.pack_id(6, j1939.PGN_ADDRESS_CLAIMED, source),
                       data=name.to_bytes(8, "little"), is_extended_id=True)


def decoded(msg: can.Message) -> dict[str, float]:
    result = codec.decode(msg)
    assert result is not None
    return {k: float(v) for k, v in result[1].items()}  # type: ignore[arg-type]


def claimed(daemon: Daemon, address: int = ECU) -> None:
    daemon.wait_for_line(rf"address claimed 0x{address:02X}", timeout=3)


def latest_status(rec: Recorder, since: float) -> dict[str, float]:
    msg = rec.wait_for(j1939.PGN_FG_PROCESSED_AREA_STATUS, ECU, since=since, timeout=2)
    frames = rec.select(j1939.PGN_FG_PROCESSED_AREA_STATUS, ECU, since=msg.timestamp)
    return decoded(frames[-1])


def settle(sim: Simulator, rec: Recorder, seconds: float = 2.0) -> dict[str, float]:
    """Stand still (pose stays fresh) long enough for a status that includes the last sweep."""
    sim.stand(seconds)
    return latest_status(rec, since=time.time() - 0.15)


# ---- address claim ------------------------------------------------------------------------

def test_claims_within_300_ms_and_reports_the_address(
        recorder: Recorder, start_daemon: Callable[..., Daemon]) -> None:
    d = start_daemon()
    msg = recorder.wait_for(j1939.PGN_ADDRESS_CLAIMED, ECU, timeout=3)
    assert msg.timestamp - d.started_at < 0.300
    assert int.from_bytes(msg.data, "little") == DAEMON_NAME
    assert j1939.unpack_id(msg.arbitration_id).destination == j1939.GLOBAL_ADDRESS
    claimed(d)
    first_hb = recorder.wait_for(j1939.PGN_HEARTBEAT, ECU, timeout=2)
    assert first_hb.data[0] == 251
    assert first_hb.timestamp - msg.timestamp >= 0.24  # silent until the 250 ms settle


def test_lower_name_takes_the_address_and_the_daemon_moves(
        recorder: Recorder, start_daemon: Callable[..., Daemon],
        open_peer_bus: Callable[[], can.BusABC]) -> None:
    d = start_daemon()
    claimed(d)
    peer = open_peer_bus()
    t = time.time()
    peer.send(claim(j1939.Name(identity_number=5, industry_group=2).pack(), ECU))
    moved = recorder.wait_for(j1939.PGN_ADDRESS_CLAIMED, 0x81, since=t, timeout=2)
    assert int.from_bytes(moved.data, "little") == DAEMON_NAME
    claimed(d, 0x81)
    hb = recorder.wait_for(j1939.PGN_HEARTBEAT, 0x81, since=t, timeout=2)
    assert hb.data[0] == 251  # a new address starts a new sequence
    time.sleep(0.5)
    assert recorder.select(j1939.PGN_HEARTBEAT, ECU, since=t + 0.05) == []
    assert recorder.select(j1939.PGN_FG_PROCESSED_AREA_STATUS, 0x81, since=t)


def test_higher_name_is_refused(recorder: Recorder, start_daemon: Callable[..., Daemon],
                                open_peer_bus: Callable[[], can.BusABC]) -> None:
    d = start_daemon()
    claimed(d)
    peer = open_peer_bus()
    t = time.time()
    higher = j1939.Name(identity_number=999_999, manufacturer_code=1407, function=130,
                        industry_group=2, arbitrary_address_capable=1).pack()
    peer.send(claim(higher, ECU))
    again = recorder.wait_for(j1939.PGN_ADDRESS_CLAIMED, ECU, since=t, timeout=1,
                              where=lambda m: int.from_bytes(m.data, "little") == DAEMON_NAME)
    assert again.timestamp - t < 0.1
    time.sleep(0.3)
    assert recorder.select(j1939.PGN_HEARTBEAT, ECU, since=t + 0.1)


def test_not_arbitrary_capable_sends_cannot_claim(
        recorder: Recorder, start_daemon: Callable[..., Daemon],
        open_peer_bus: Callable[[], can.BusABC]) -> None:
    d = start_daemon("[j1939.name]\narbitrary_address_capable = false\n")
    claimed(d)
    peer = open_peer_bus()
    t = time.time()
    peer.send(claim(1, ECU))  # the lowest possible NAME
    cannot = recorder.wait_for(j1939.PGN_ADDRESS_CLAIMED, j1939.NULL_ADDRESS, since=t, timeout=1)
    # the pseudo-random delay of at most 153 ms, plus the daemon's cycle (10 ms) and a loaded
    # host's receive and scheduling latency (CI measured 162 ms once)
    assert cannot.timestamp - t <= 0.153 + 0.01 + 0.04
    d.wait_for_line(r"address cannot-claim 0xFE")
    time.sleep(0.4)
    assert recorder.select(j1939.PGN_HEARTBEAT, since=t + 0.05) == []


def test_request_for_address_claim_is_answered(
        recorder: Recorder, start_daemon: Callable[..., Daemon],
        open_peer_bus: Callable[[], can.BusABC]) -> None:
    d = start_daemon()
    claimed(d)
    peer = open_peer_bus()
    t = time.time()
    peer.send(can.Message(arbitration_id=j1939.pack_id(6, j1939.PGN_REQUEST, 0x26, 0xFF),
                          data=bytes([0x00, 0xEE, 0x00]), is_extended_id=True))
    answer = recorder.wait_for(j1939.PGN_ADDRESS_CLAIMED, ECU, since=t, timeout=1)
    assert int.from_bytes(answer.data, "little") == DAEMON_NAME


# ---- heartbeat ----------------------------------------------------------------------------

def test_heartbeat_every_100_ms(recorder: Recorder, start_daemon: Callable[..., Daemon]) -> None:
    d = start_daemon()
    claimed(d)
    t0 = time.time() + 0.2
    time.sleep(5.3)
    beats = [m for m in recorder.select(j1939.PGN_HEARTBEAT, ECU, since=t0)
             if m.timestamp < t0 + 5.0]
    assert 49 <= len(beats) <= 51
    gaps = [b.timestamp - a.timestamp for a, b in itertools.pairwise(beats)]
    assert all(0.080 <= g <= 0.120 for g in gaps), [round(g, 4) for g in gaps]
    seq = [b.data[0] for b in beats]
    assert all(b == (a + 1) % 251 for a, b in itertools.pairwise(seq)), seq


# ---- processed area -----------------------------------------------------------------------

def test_reference_field_scenario(recorder: Recorder, start_daemon: Callable[..., Daemon],
                                  open_peer_bus: Callable[[], can.BusABC]) -> None:
    d = start_daemon()
    claimed(d)
    sim = Simulator(open_peer_bus(), time_scale=TIME_SCALE)
    phases = field_scenario().phases
    sim.claim_addresses()
    sim.stand(1.0)

    sim.drive(phases[0].segments)  # pass 1: 100 m, 8 sections
    s = settle(sim, recorder)
    assert s["ProcessedArea"] == pytest.approx(1200, rel=0.02)
    assert s["OverlapArea"] <= 2
    assert all(s[f"SectionOn_{i}"] == 1 for i in range(1, 9))

    sim.drive(phases[1].segments)  # headland turn, sections off: no area
    s = settle(sim, recorder)
    assert s["ProcessedArea"] == pytest.approx(1200, rel=0.02)
    assert all(s[f"SectionOn_{i}"] == 0 for i in range(1, 9))

    sim.drive(phases[2].segments)  # return pass overlapping pass 1 by 2 m
    s = settle(sim, recorder)
    assert s["OverlapArea"] == pytest.approx(200, rel=0.05)
    assert s["ProcessedArea"] == pytest.approx(2200, rel=0.02)
    before_pass3 = s["ProcessedArea"]

    sim.drive(phases[3].segments)
    on, right_half = all_on(8), all_on(8) & ~section_mask(1, 2, 3, 4)
    sim.drive([Straight(25.0, on), Straight(50.0, right_half)])
    s = settle(sim, recorder)  # standing with sections 1-4 off
    assert [s[f"SectionOn_{i}"] for i in range(1, 9)] == [0, 0, 0, 0, 1, 1, 1, 1]
    sim.drive([Straight(25.0, on)])
    sim.set_sections(ALL_OFF)
    s = settle(sim, recorder)
    assert s["ProcessedArea"] - before_pass3 == pytest.approx(900, rel=0.02)
    assert s["OverlapArea"] == pytest.approx(200, rel=0.05)
    truth = field_scenario().truth()
    assert s["ProcessedArea"] == pytest.approx(truth.processed_m2, rel=0.02)

    t = time.time()
    sim.stand(1.2 * TIME_SCALE)  # scenario seconds: keeps the pose fresh for 1.2 s
    diag = decoded(recorder.select(j1939.PGN_FG_DIAGNOSTICS, ECU, since=t)[-1])
    assert diag["RxMalformed"] == 0
    assert diag["RxNotAvailable"] == 0
    assert diag["PoseValid"] == 1
    assert diag["SectionCount"] == 8
    assert diag["MappingActive"] == 0  # sections off


def test_straight_pass_in_real_time(recorder: Recorder, start_daemon: Callable[..., Daemon],
                                    open_peer_bus: Callable[[], can.BusABC]) -> None:
    # The real ISOBUS cadence: 4 m/s, frames every 100 ms, no extra frames at switches.
    d = start_daemon()
    claimed(d)
    sim = Simulator(open_peer_bus(), time_scale=1.0, sync_switches=False)
    sim.claim_addresses()
    sim.stand(1.0)  # fieldgridd learns its sources first (8 frames)
    sim.drive([Straight(100.0, all_on(8))])
    s = settle(sim, recorder, seconds=0.5)
    assert s["ProcessedArea"] == pytest.approx(1200, rel=0.02)
    assert s["OverlapArea"] <= 2


# ---- robustness ---------------------------------------------------------------------------

def garbage_frames() -> tuple[list[can.Message], dict[str, int]]:
    """Frames that must change nothing but counters, and the counts they must add.

    The simulator's nodes (WBSD from 0xF0, heading from 0x1C, process data from 0x86) are the
    sources fieldgridd learned (they claimed their addresses); the rest of the bus is other
    nodes (the two that send speed and process data never claimed: "unclaimed") and noise.
    """
    def frame(pgn: int, data: bytes, source: int, dest: int = 0xFF,
              priority: int = 6) -> can.Message:
        return can.Message(arbitration_id=j1939.pack_id(priority, pgn, source, dest), data=data,
                           is_extended_id=True)
    far_ahead = (4_000_000).to_bytes(4, "little")  # 4 km: a second odometer
    all_off = bytes([0x03, 0x00, 0xA1, 0x00, 0x00, 0x00, 0xFF, 0xFF])  # DDI 161, sections off
    malformed = [
        frame(j1939.PGN_WBSD, bytes(5), 0xF0),                                   # wrong DLC
        frame(j1939.PGN_WBSD, bytes([0x00, 0xFC, 0, 0, 0, 0, 0xFF, 0xFD]), 0xF0),  # reserved
        frame(j1939.PGN_VEHICLE_HEADING, bytes([0, 0x00, 0xF6, 0xFF, 0x7F, 0xFF, 0x7F, 0xFC]),
              0x1C),                                                             # > 2 pi
        frame(j1939.PGN_PROCESS_DATA, bytes([0x13, 0x00, 0xA1, 0x00]), 0x86),   # wrong DLC
        frame(j1939.PGN_ADDRESS_CLAIMED, bytes(5), 0x33),                        # short claim
        frame(j1939.PGN_PROPRIETARY_A, bytes(8), 0x33, dest=ECU),  # to us, unknown command 0
    ]
    not_available = [
        frame(j1939.PGN_WBSD, bytes([0xFF] * 8), 0xF0),
        frame(j1939.PGN_VEHICLE_HEADING, bytes([0, 0xFF, 0xFF, 0xFF, 0x7F, 0xFF, 0x7F, 0xFC]),
              0x1C),
        # section 1 "error", the others on: ignored as a whole, the last states stand
        frame(j1939.PGN_PROCESS_DATA, bytes([0x03, 0x00, 0xA1, 0x00, 0x56, 0x55, 0xFF, 0xFF]),
              0x86),
    ]
    foreign = [
        frame(j1939.PGN_WBSD, bytes([0xA0, 0x0F]) + far_ahead + bytes([0xFF, 0xFD]), 0x2A),
        frame(j1939.PGN_PROCESS_DATA, all_off, 0x99),
    ]
    unknown = [
        frame(0xFEF1, bytes(8), 0x33),                       # CCVS: valid J1939, not used by us
        frame(j1939.PGN_PROPRIETARY_A, bytes(8), 0x33, dest=0x44),  # between other nodes
    ]
    ignored = [
        can.Message(arbitration_id=0x123, data=bytes(8), is_extended_id=False),  # 11-bit
        frame(j1939.PGN_PROCESS_DATA, bytes([0x02, 0x00, 0xA1, 0x00]) + bytes(4), 0x86),  # cmd 2
    ]
    frames = malformed + not_available + foreign + unknown + ignored
    return frames, {"RxMalformed": len(malformed), "RxNotAvailable": len(not_available),
                    "RxUnknownPgn": len(unknown), "RxUnclaimed": len(foreign),
                    "RxForeignSource": 0}


def test_garbage_changes_nothing_but_counters(
        recorder: Recorder, start_daemon: Callable[..., Daemon],
        open_peer_bus: Callable[[], can.BusABC]) -> None:
    d = start_daemon()
    claimed(d)
    sim = Simulator(open_peer_bus(), time_scale=TIME_SCALE)
    attacker = open_peer_bus()
    frames, per_round = garbage_frames()
    rounds = 0
    stop = threading.Event()

    def spray() -> None:
        nonlocal rounds
        while not stop.is_set():
            for f in frames:
                attacker.send(f)
            rounds += 1
            time.sleep(0.05)

    sim.claim_addresses()
    sim.stand(1.0)
    sprayer = threading.Thread(target=spray)
    sprayer.start()
    sim.drive([Straight(50.0, all_on(8))])
    stop.set()
    sprayer.join()
    s = settle(sim, recorder)
    assert rounds >= 20
    assert s["ProcessedArea"] == pytest.approx(600, rel=0.02)
    assert s["OverlapArea"] <= 2
    t = time.time()
    sim.stand(1.2 * TIME_SCALE)
    diag = decoded(recorder.select(j1939.PGN_FG_DIAGNOSTICS, ECU, since=t)[-1])
    health = decoded(recorder.select(j1939.PGN_FG_BUS_HEALTH, ECU, since=t)[-1])
    trust = decoded(recorder.select(j1939.PGN_FG_INPUT_TRUST, ECU, since=t)[-1])
    for key, count in per_round.items():
        assert {**diag, **health, **trust}[key] == count * rounds, key
    assert diag["PoseValid"] == 1
    assert health["PoseFaults"] == 0  # the foreign odometer and the n.a. speeds never hit the pose
    # Every layer reports its refused evidence beside its statistics: none on this drive.
    stats = {
        decoded(m)["LayerIndex"] for m in recorder.select(j1939.PGN_FG_LAYER_STATS, ECU, since=t)
    }
    refused = [decoded(m) for m in recorder.select(j1939.PGN_FG_LAYER_REFUSED, ECU, since=t)]
    assert stats
    assert {r["LayerIndex"] for r in refused} == stats
    assert all(r["RefusedCells"] == 0 and r["PatchesRefused"] == 0 for r in refused)
    # The map schedule beside the diagnostics: no sensor on this drive, nothing deferred.
    schedule = decoded(recorder.select(j1939.PGN_FG_MAP_SCHEDULE, ECU, since=t)[-1])
    assert schedule["DeferredCycles"] == schedule["LateSteps"] == 0
    assert schedule["DroppedMeasurements"] == 0
    assert schedule["LatencyMax"] == pytest.approx(6553.5)  # raw 0xFFFF: nothing mapped
    assert [s[f"SectionOn_{i}"] for i in range(1, 9)] == [1] * 8
