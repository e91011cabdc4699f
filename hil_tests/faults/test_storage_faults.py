"""Storage fault injection on the real daemon: its state directory removed mid-drive, a journal
block and the datum damaged, kill -9 while snapshots are written, a full disk (a small tmpfs)
and a failed final save. Every test asserts its outcome on the bus, in the daemon's lines and
exit status, and in the map a restart restores."""

from __future__ import annotations

import random
import shutil
import signal
import struct
import subprocess
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import can
import pytest
from test_foundation import ECU, TIME_SCALE, claimed, decoded, settle

from conftest import Daemon, Recorder
from fieldgrid.protocol import j1939
from fieldgrid.sim.geometry import Pose, Straight, all_on
from fieldgrid.sim.tractor import Simulator

from .conftest import FaultDaemons, MountNamespace, dm1_spns, wait_until

STORAGE_SPN = 520202
CELL_M2 = 0.25 * 0.25
WIDTH_M = 12.0
BLOCK_HEADER = 28
SNAP_HEADER = 48


def first_status(rec: Recorder, d: Daemon) -> dict[str, float]:
    return decoded(rec.wait_for(j1939.PGN_FG_PROCESSED_AREA_STATUS, ECU, since=d.started_at,
                                timeout=3))


def storage_fault_seen(rec: Recorder, since: float, value: int, timeout: float) -> bool:
    """An FG_Diagnostics since ``since`` says StorageFault = ``value``."""
    try:
        rec.wait_for(j1939.PGN_FG_DIAGNOSTICS, ECU, since=since, timeout=timeout,
                     where=lambda m: decoded(m)["StorageFault"] == value)
    except AssertionError:
        return False
    return True


def start_driving(sim: Simulator, length_m: float) -> threading.Thread:
    t = threading.Thread(target=sim.drive, args=([Straight(length_m, all_on(8))],), daemon=True)
    t.start()
    return t


@dataclass
class Block:
    offset: int
    size: int
    sequence: int
    records: list[tuple[int, int]]


def journal_blocks(data: bytes) -> list[Block]:
    """The journal's blocks in order, up to a torn tail (the layout of coverage_store.h)."""
    blocks = []
    at = 0
    while at + BLOCK_HEADER <= len(data) and data[at:at + 4] == b"FGJ1":
        seq, count = struct.unpack_from("<II", data, at + 16)
        size = BLOCK_HEADER + 5 * count
        if at + size > len(data):
            break
        records = [struct.unpack_from("<IB", data, at + BLOCK_HEADER + 5 * k) for k in range(count)]
        blocks.append(Block(at, size, seq, records))
        at += size
    return blocks


def cells_on_disk(state: Path, skip: set[int] | None = None) -> dict[int, int]:
    """Pass counts the files hold: the snapshot, then every journal block but those skipped."""
    cells: dict[int, int] = {}
    snap = state / "coverage.snap"
    if snap.exists():
        payload = snap.read_bytes()[SNAP_HEADER:-4]
        cells = {k: v for k, v in enumerate(payload) if v}
    journal = state / "coverage.journal"
    for n, b in enumerate(journal_blocks(journal.read_bytes() if journal.exists() else b"")):
        if skip and n in skip:
            continue
        for index, passes in b.records:
            cells[index] = passes
    return {k: v for k, v in cells.items() if v}


def area_at(rec: Recorder, d: Daemon, t: float) -> float:
    """ProcessedArea of the last status the daemon sent at or before ``t`` (0 before any)."""
    frames = [m for m in rec.select(j1939.PGN_FG_PROCESSED_AREA_STATUS, ECU, since=d.started_at)
              if m.timestamp <= t]
    return decoded(frames[-1])["ProcessedArea"] if frames else 0.0


def no_rejected_files(state: Path) -> list[str]:
    return sorted(p.name for p in state.glob("*.rejected-*"))


# ---- 1. the state directory removed while the daemon runs ----------------------------------

def test_state_dir_removed_mid_drive_is_rewritten_whole_and_raises_the_fault(
        recorder: Recorder, fault_daemon: FaultDaemons,
        open_peer_bus: Callable[[], can.BusABC], tmp_path: Path) -> None:
    state = tmp_path / "field-state"
    d = fault_daemon.start(state_dir=state)
    claimed(d)
    sim = Simulator(open_peer_bus(), time_scale=TIME_SCALE)
    sim.claim_addresses()
    sim.stand(1.0)
    removed: list[float] = []

    def remove() -> None:  # rm -rf while the tractor is half-way up the pass
        removed.append(time.time())
        shutil.rmtree(state)

    timer = threading.Timer(40.0 / (4.0 * TIME_SCALE), remove)
    timer.start()
    sim.drive([Straight(80.0, all_on(8))])
    timer.join()
    live = settle(sim, recorder)
    assert live["ProcessedArea"] == pytest.approx(960, rel=0.02)
    # Raised while it was missing (held 2 s, so a 1 s FG_Diagnostics and DM1 show it) ...
    assert storage_fault_seen(recorder, removed[0], 1, timeout=3)
    assert any(STORAGE_SPN in spns for spns in dm1_spns(recorder, removed[0]))
    # ... and repaired from the writer's copy: everything is back on disk.
    assert wait_until(lambda: all((state / n).exists() for n in ("coverage.snap", "map.datum")), 2)
    assert storage_fault_seen(recorder, time.time(), 0, timeout=4)
    assert fault_daemon.stop(d) == 0
    again = fault_daemon.start(state_dir=state)
    again.wait_for_line(r"snapshot loaded")
    again.wait_for_line(r"map datum .* \(restored\)")
    claimed(again)
    restored = first_status(recorder, again)
    assert restored["ProcessedArea"] == live["ProcessedArea"]  # the map on disk = the live map
    assert restored["OverlapArea"] == live["OverlapArea"]
    again.wait_for_line(r"storage faults on record .*state directory lost 1")


# ---- 2. a damaged journal block ------------------------------------------------------------

@pytest.mark.parametrize("where", ["a middle block", "the first block's magic"])
def test_a_damaged_journal_block_loses_only_that_block(
        where: str, recorder: Recorder, fault_daemon: FaultDaemons,
        open_peer_bus: Callable[[], can.BusABC], tmp_path: Path) -> None:
    state = tmp_path / "field-state"
    d = fault_daemon.start(state_dir=state)
    claimed(d)
    sim = Simulator(open_peer_bus(), time_scale=TIME_SCALE)
    sim.claim_addresses()
    sim.stand(1.0)
    sim.drive([Straight(100.0, all_on(8))])
    live = settle(sim, recorder)["ProcessedArea"]
    d.kill()  # SIGKILL keeps the journal (SIGTERM would fold it into a snapshot)
    journal = (state / "coverage.journal").read_bytes()
    blocks = journal_blocks(journal)
    assert len(blocks) >= 30, len(blocks)
    k = 0 if where.startswith("the first") else len(blocks) // 2
    expected_m2 = len(cells_on_disk(state, skip={k})) * CELL_M2
    damaged = bytearray(journal)
    if k == 0:
        damaged[0] ^= 0x01  # "FGJ1" -> "GGJ1": the whole journal was taken as foreign before
    else:
        damaged[blocks[k].offset + BLOCK_HEADER + 2] ^= 0x10  # a cell index in its records
    (state / "coverage.journal").write_bytes(bytes(damaged))

    again = fault_daemon.start(state_dir=state)
    m = again.wait_for_line(r"(\d+) journal blocks replayed.*journal DAMAGED \((\d+) blocks lost, "
                            r"(\d+) bytes skipped; set aside\)")
    assert int(m.group(1)) == len(blocks) - 1
    assert (int(m.group(2)), int(m.group(3))) == (1, blocks[k].size)
    claimed(again)
    restored = first_status(recorder, again)["ProcessedArea"]
    assert restored == pytest.approx(expected_m2, abs=1.0)  # every other block's cells
    lost_block_m2 = len({i for i, _ in blocks[k].records}) * CELL_M2
    assert restored >= live - lost_block_m2 - 1.0
    print(f"{where}: {len(blocks)} blocks, 1 lost; restored {restored:.0f} of {live:.0f} m2")
    assert (state / "coverage.journal.rejected-1").read_bytes() == bytes(damaged)  # kept
    assert storage_fault_seen(recorder, time.time(), 1, timeout=3)
    assert any(STORAGE_SPN in spns for spns in dm1_spns(recorder, again.started_at))


# ---- 3. the datum deleted: the map is set aside, and brought back by the operator ----------

def test_a_map_without_its_datum_is_set_aside_and_set_datum_brings_it_back(
        recorder: Recorder, fault_daemon: FaultDaemons, daemon_binary: Path,
        open_peer_bus: Callable[[], can.BusABC], tmp_path: Path) -> None:
    state = tmp_path / "field-state"
    d = fault_daemon.start(state_dir=state)
    claimed(d)
    sim = Simulator(open_peer_bus(), time_scale=TIME_SCALE)
    sim.claim_addresses()
    sim.stand(1.0)
    sim.drive([Straight(50.0, all_on(8))])  # y 0 .. 50
    first = settle(sim, recorder)["ProcessedArea"]
    assert first == pytest.approx(600, rel=0.02)
    assert fault_daemon.stop(d) == 0
    lat, lon, height = struct.unpack_from("<ddd", (state / "map.datum").read_bytes(), 8)
    (state / "map.datum").unlink()  # deleted: the cells could land anywhere

    again = fault_daemon.start(state_dir=state)
    m = again.wait_for_line(r"map datum MISSING: ([\d.]+) m2 of stored coverage cannot be placed "
                            r"and is set aside \(([^)]*)\), starting with an empty map")
    assert float(m.group(1)) == pytest.approx(first, abs=1.0)
    assert "coverage.snap.rejected-1" in m.group(2)
    claimed(again)
    assert first_status(recorder, again)["ProcessedArea"] == 0
    assert storage_fault_seen(recorder, again.started_at, 1, timeout=3)
    # A restart 30 m away: before, ~800 m2 of untreated ground showed as processed here.
    sim.pose = Pose(0.0, 30.0, 0.0)
    sim.stand(1.0)
    sim.drive([Straight(50.0, all_on(8))])
    s = settle(sim, recorder)
    assert s["ProcessedArea"] == pytest.approx(600, rel=0.02)
    assert s["OverlapArea"] <= 5
    assert fault_daemon.stop(again) == 0

    # The operator's way back (docs/deployment.md): refused while a valid datum is there ...
    def set_datum() -> subprocess.CompletedProcess[str]:
        return subprocess.run([str(daemon_binary), "--state-dir", str(state), "--set-datum",
                               f"{lat!r},{lon!r},{height!r}"], capture_output=True, text=True,
                              check=False, timeout=10)

    refused = set_datum()
    assert refused.returncode == 1
    assert "already holds a valid datum" in refused.stderr
    # ... so the new run's map goes aside, the old one comes back with its datum.
    aside = tmp_path / "second-run"
    aside.mkdir()
    for name in ("coverage.snap", "coverage.journal", "map.datum"):
        if (state / name).exists():
            (state / name).rename(aside / name)
    (state / "coverage.snap.rejected-1").rename(state / "coverage.snap")
    if (state / "coverage.journal.rejected-1").exists():
        (state / "coverage.journal.rejected-1").rename(state / "coverage.journal")
    done = set_datum()
    assert done.returncode == 0, done.stderr
    third = fault_daemon.start(state_dir=state)
    third.wait_for_line(r"snapshot loaded")
    third.wait_for_line(r"map datum .* \(restored\)")
    claimed(third)
    assert first_status(recorder, third)["ProcessedArea"] == first
    third.wait_for_line(r"storage faults on record .*datum missing or set aside 1")


# ---- 4. kill -9 while snapshots are written ------------------------------------------------

SNAPSHOT_EVERY_10_S = "[storage]\nsnapshot_interval_s = 10\n"  # the key's minimum


def test_kill_9_during_periodic_snapshots_loses_nothing_that_was_on_disk(
        recorder: Recorder, fault_daemon: FaultDaemons,
        open_peer_bus: Callable[[], can.BusABC], tmp_path: Path) -> None:
    """The default 16 Mi-cell map's snapshot (16 MiB) takes long enough to be caught: each run
    is killed right after coverage.snap.tmp appears. Lanes 14 m apart never overlap, so the
    areas add up."""
    state = tmp_path / "field-state"
    tmp = state / "coverage.snap.tmp"
    rng = random.Random(7)
    floor_m2 = ceiling_m2 = live_m2 = 0.0
    inside = 0
    runs = 3
    for run in range(runs + 1):
        d = fault_daemon.start(SNAPSHOT_EVERY_10_S, state_dir=state)
        line = d.wait_for_line(r"storage .*: snapshot \w+.*processed [\d.]+ m2 restored").group(0)
        assert "REJECTED" not in line, line
        assert "DAMAGED" not in line, line
        claimed(d)
        restored = first_status(recorder, d)["ProcessedArea"]
        assert floor_m2 - 1 <= restored <= ceiling_m2 + 1, (run, floor_m2, restored, ceiling_m2)
        if run:
            print(f"  restored {restored:.0f} m2 (live at the kill {live_m2:.0f} m2)")
        assert no_rejected_files(state) == []  # no file was found corrupt
        assert wait_until(lambda: not tmp.exists(), 1), "the killed snapshot's temporary stays"
        if run == runs:
            break
        sim = Simulator(open_peer_bus(), time_scale=2.0)
        sim.claim_addresses()
        sim.pose = Pose(14.0 * run, 0.0, 0.0)
        driving = start_driving(sim, 300.0)
        assert wait_until(tmp.exists, timeout=15, step=0.0005), "no snapshot within 15 s"
        time.sleep(rng.uniform(0.0, 0.01))
        t_kill = time.time()
        d.kill()
        inside += tmp.exists()  # killed before the rename: a partial temporary is left
        driven_m2 = WIDTH_M * sim.distance_m
        sim.stop()
        driving.join(timeout=5)
        # On disk before the kill: everything older than the loss bound (1 s of driving).
        floor_m2 = area_at(recorder, d, t_kill - 1.0)
        ceiling_m2 = restored + driven_m2 + 6.0  # never more than was driven (+ edge cells)
        live_m2 = area_at(recorder, d, t_kill)
        print(f"run {run}: killed {t_kill - d.started_at:.1f} s after start, "
              f"{'inside' if tmp.exists() else 'after'} the snapshot's write, floor "
              f"{floor_m2:.0f} m2, live {live_m2:.0f} m2")
    print(f"{inside} of {runs} kills inside a snapshot write")
    assert inside >= 1, "no kill landed inside a snapshot write"


def test_kill_9_during_the_final_snapshot_keeps_the_whole_map(
        recorder: Recorder, fault_daemon: FaultDaemons,
        open_peer_bus: Callable[[], can.BusABC], tmp_path: Path) -> None:
    """SIGTERM, then SIGKILL as soon as the final snapshot's temporary appears (a stop timeout
    running out): the journal was drained and fsynced before the snapshot, so nothing is lost."""
    state = tmp_path / "field-state"
    tmp = state / "coverage.snap.tmp"
    expected = 0.0
    caught = 0
    for run in range(5):
        d = fault_daemon.start(state_dir=state)
        line = d.wait_for_line(r"storage .*processed ([\d.]+) m2 restored").group(0)
        assert "REJECTED" not in line, line
        assert "DAMAGED" not in line, line
        claimed(d)
        assert first_status(recorder, d)["ProcessedArea"] == expected, run
        assert no_rejected_files(state) == []
        if run == 4:
            break
        sim = Simulator(open_peer_bus(), time_scale=TIME_SCALE)
        sim.claim_addresses()
        sim.pose = Pose(14.0 * run, 0.0, 0.0)
        sim.stand(1.0)
        sim.drive([Straight(30.0, all_on(8))])
        expected = settle(sim, recorder)["ProcessedArea"]
        d.proc.send_signal(signal.SIGTERM)
        if wait_until(tmp.exists, timeout=5, step=0.0005):
            caught += 1
        d.kill()
    assert caught >= 2, f"only {caught} of 4 kills caught the final snapshot"


# ---- 5. a full disk ------------------------------------------------------------------------

SMALL_MAP = "[global_map]\nwidth_cells = 1024\nheight_cells = 1024\n"  # 1 MiB snapshot


def test_a_full_disk_raises_the_fault_and_the_map_is_saved_whole_once_there_is_room(
        recorder: Recorder, fault_daemon: FaultDaemons, small_disk: Callable[[str], MountNamespace],
        open_peer_bus: Callable[[], can.BusABC]) -> None:
    disk = small_disk("4m")
    state = disk.mountpoint / "state"  # as the daemon (inside the namespace) sees it
    d = fault_daemon.start(SMALL_MAP, state_dir=state, prefix=disk.prefix)
    claimed(d)
    sim = Simulator(open_peer_bus(), time_scale=TIME_SCALE)
    sim.claim_addresses()
    sim.stand(1.0)
    sim.drive([Straight(20.0, all_on(8))])
    filled = disk.fill()
    t_full = time.time()
    sim.drive([Straight(40.0, all_on(8))])  # journal appends fail: kept in the writer's copy
    assert storage_fault_seen(recorder, t_full, 1, timeout=4), f"filled {filled} bytes"
    assert any(STORAGE_SPN in spns for spns in dm1_spns(recorder, t_full))
    disk.free()
    t_free = time.time()
    sim.drive([Straight(20.0, all_on(8))])
    live = settle(sim, recorder)
    assert live["ProcessedArea"] == pytest.approx(960, rel=0.02)
    assert storage_fault_seen(recorder, max(t_free + 2.5, time.time()), 0, timeout=5)
    assert fault_daemon.stop(d) == 0
    again = fault_daemon.start(SMALL_MAP, state_dir=state, prefix=disk.prefix)
    again.wait_for_line(r"snapshot loaded")
    claimed(again)
    assert first_status(recorder, again)["ProcessedArea"] == live["ProcessedArea"]  # whole
    again.wait_for_line(r"storage faults on record .*write errors 1")


def test_a_failed_final_save_exits_3_names_the_directory_and_keeps_the_previous_snapshot(
        recorder: Recorder, fault_daemon: FaultDaemons, small_disk: Callable[[str], MountNamespace],
        open_peer_bus: Callable[[], can.BusABC]) -> None:
    disk = small_disk("4m")
    state = disk.mountpoint / "state"
    d = fault_daemon.start(SMALL_MAP, state_dir=state, prefix=disk.prefix)
    claimed(d)
    sim = Simulator(open_peer_bus(), time_scale=TIME_SCALE)
    sim.claim_addresses()
    sim.stand(1.0)
    sim.drive([Straight(30.0, all_on(8))])
    saved = settle(sim, recorder)["ProcessedArea"]
    assert fault_daemon.stop(d) == 0  # a good snapshot
    snapshot = disk.path("state", "coverage.snap").read_bytes()

    second = fault_daemon.start(SMALL_MAP, state_dir=state, prefix=disk.prefix, expect_exit=3)
    claimed(second)
    sim.pose = Pose(14.0, 0.0, 0.0)
    sim.stand(1.0)
    sim.drive([Straight(10.0, all_on(8))])
    disk.fill()
    sim.drive([Straight(30.0, all_on(8))])
    live = settle(sim, recorder)["ProcessedArea"]
    assert fault_daemon.stop(second) == 3, second.lines
    line = second.wait_for_line(r"final save in (\S+) FAILED \((\w[\w ]*): ([^)]+)\)")
    assert line.group(1) == str(state)
    assert line.group(3) == "No space left on device"
    assert disk.path("state", "coverage.snap").read_bytes() == snapshot  # never a partial one
    assert not disk.path("state", "coverage.snap.tmp").exists()
    disk.free()
    third = fault_daemon.start(SMALL_MAP, state_dir=state, prefix=disk.prefix)
    third.wait_for_line(r"snapshot loaded")
    claimed(third)
    restored = first_status(recorder, third)["ProcessedArea"]
    assert saved <= restored < live  # the previous snapshot (+ what the journal took)
    third.wait_for_line(r"storage faults on record .*final save failed 1")
    print(f"final save failed: {saved:.0f} m2 in the previous snapshot, restored {restored:.0f} "
          f"of {live:.0f} m2")
