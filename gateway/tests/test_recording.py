"""Record and replay: round trips through .log/.asc/.blf, replay timing, progress, signals."""

from __future__ import annotations

import io
import itertools
import os
import signal
import struct
import subprocess
import sys
import textwrap
import threading
import time
import uuid
from collections.abc import Callable
from pathlib import Path

import can
import can.interfaces.virtual
import pytest
from rich.console import Console

import fieldgrid
from fieldgrid.cli import main
from fieldgrid.operator.recording import (
    Recorder,
    Replayer,
    RichProgress,
    count_frames,
    log_format,
    read_log,
)
from fieldgrid.protocol import j1939

T0 = 1_760_000_000.0  # a Unix time: BLF stores the start as a calendar date


def sample_frames() -> list[can.Message]:
    """Extended and standard ids, dlc 0..8, one CAN FD frame, uneven spacing."""
    frames = [
        can.Message(
            timestamp=T0 + 0.001 * i * i + 0.000017 * i,
            arbitration_id=0x18EF0080 | i,
            data=bytes(range(i, i + i % 9)),
        )
        for i in range(12)
    ]
    frames.append(
        can.Message(timestamp=T0 + 0.5, arbitration_id=0x123, is_extended_id=False, data=b"\x01")
    )
    frames.append(
        can.Message(
            timestamp=T0 + 0.75,
            arbitration_id=0x0CFF1580,
            is_fd=True,
            bitrate_switch=True,
            data=bytes(range(64)),
        )
    )
    return frames


# ASC stores times relative to the first frame (6 decimals); candump .log absolute with 6
# decimals; BLF absolute in ns on a start time truncated to ms (float rounding ~0.3 us).
PRECISION = {".log": 1e-6, ".asc": 1e-6, ".blf": 1e-6}
ABSOLUTE = {".log": True, ".asc": False, ".blf": True}


def _record(
    virtual_bus: Callable[..., can.BusABC], path: Path, frames: list[can.Message]
) -> Recorder:
    sender = virtual_bus(preserve_timestamps=True)  # the log gets the frames' own times
    listener = virtual_bus()
    for msg in frames:
        sender.send(msg)
    recorder = Recorder(listener, path)
    assert recorder.run(duration_s=0.2) == len(frames)
    return recorder


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_round_trip(virtual_bus: Callable[..., can.BusABC], tmp_path: Path, suffix: str) -> None:
    frames = sample_frames()
    path = tmp_path / f"bus{suffix}"
    _record(virtual_bus, path, frames)
    back = list(read_log(path))
    assert count_frames(path) == len(frames) == len(back)
    for sent, got in zip(frames, back, strict=True):
        assert got.arbitration_id == sent.arbitration_id
        assert got.is_extended_id == sent.is_extended_id
        assert got.is_fd == sent.is_fd
        assert got.dlc == sent.dlc
        assert bytes(got.data) == bytes(sent.data)
    base_sent = frames[0].timestamp if not ABSOLUTE[suffix] else 0.0
    base_got = back[0].timestamp if not ABSOLUTE[suffix] else 0.0
    for sent, got in zip(frames, back, strict=True):
        assert got.timestamp - base_got == pytest.approx(
            sent.timestamp - base_sent, abs=PRECISION[suffix]
        )
    if not ABSOLUTE[suffix]:
        assert back[0].timestamp == 0.0


def test_asc_and_blf_record_a_named_channel_as_channel_1(
    virtual_bus: Callable[..., can.BusABC], tmp_path: Path
) -> None:
    # the virtual bus's channel is a name; ASC/BLF number channels
    for suffix in (".asc", ".blf"):
        path = tmp_path / f"x{suffix}"
        _record(virtual_bus, path, sample_frames()[:2])
        assert [m.channel for m in read_log(path)] == [0, 0]  # python-can counts from 0
    path = tmp_path / "x.log"
    _record(virtual_bus, path, sample_frames()[:1])
    assert path.read_text().split()[1].startswith("fg-")  # the fixture's channel name


def test_the_written_channel_is_a_copy_the_shared_frame_keeps_its_own(
    virtual_bus: Callable[..., can.BusABC], tmp_path: Path
) -> None:
    recorder = Recorder(virtual_bus(), tmp_path / "x.blf")
    heard = can.Message(arbitration_id=0x18FF1480, data=bytes(8), channel="239.74.163.2")
    written = recorder._prepare(heard)
    assert written.channel is None  # BLF numbers its channels
    assert heard.channel == "239.74.163.2"  # the node's other listeners see it unchanged
    numbered = can.Message(arbitration_id=0x18FF1480, data=bytes(8), channel=2)
    assert recorder._prepare(numbered) is numbered


def test_unsupported_suffix(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"unsupported log format '\.csv'"):
        log_format(tmp_path / "x.csv")
    assert main(["record", "-i", "virtual", "-c", "x", str(tmp_path / "bus.trc")]) == 1


def _write_log(path: Path, frames: list[can.Message]) -> None:
    with can.Logger(path) as logger:
        for msg in frames:
            logger(msg)


def _spaced(n: int, period_s: float) -> list[can.Message]:
    return [
        can.Message(
            timestamp=T0 + i * period_s,
            arbitration_id=0x18FF1080 + (i << 8 & 0xF00),
            data=bytes([i, 0xA5, i ^ 0xFF]),
        )
        for i in range(n)
    ]


def _drain(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (msg := bus.recv(0.0)) is not None:
        out.append(msg)
    return out


def test_replay_speed_factor(virtual_bus: Callable[..., can.BusABC], tmp_path: Path) -> None:
    path = tmp_path / "spaced.blf"
    frames = _spaced(21, 0.05)  # 1.0 s recorded
    _write_log(path, frames)
    sender, receiver = virtual_bus(), virtual_bus()
    start = time.monotonic()
    result = Replayer(sender, path, speed=5.0).run()
    elapsed = time.monotonic() - start
    got = _drain(receiver)
    assert (result.sent, result.loops, result.skipped, result.failed) == (21, 1, 0, 0)
    assert [m.arbitration_id for m in got] == [m.arbitration_id for m in frames]
    assert [bytes(m.data) for m in got] == [bytes(m.data) for m in frames]
    assert all(m.is_extended_id and m.dlc == 3 for m in got)
    # 1.0 s / 5 = 0.2 s: loose bounds (a loaded host may be late, never early)
    assert 0.18 <= elapsed < 0.9
    span = got[-1].timestamp - got[0].timestamp
    assert 0.18 <= span < 0.9
    gaps = sorted(b.timestamp - a.timestamp for a, b in itertools.pairwise(got))
    assert 0.005 < gaps[len(gaps) // 2] < 0.03  # median: 50 ms recorded / 5


def test_replay_as_fast_as_possible(virtual_bus: Callable[..., can.BusABC], tmp_path: Path) -> None:
    path = tmp_path / "slow.log"
    _write_log(path, _spaced(5, 10.0))  # 40 s recorded
    sender, receiver = virtual_bus(), virtual_bus()
    result = Replayer(sender, path, speed=0).run()
    assert result.sent == 5
    assert result.elapsed_s < 1.0
    assert [m.data[0] for m in _drain(receiver)] == [0, 1, 2, 3, 4]


def test_replay_skips_long_gaps(virtual_bus: Callable[..., can.BusABC], tmp_path: Path) -> None:
    path = tmp_path / "gap.log"
    _write_log(path, [*_spaced(2, 0.01), *[_spaced(3, 100.0)[2]]])  # a 200 s gap at the end
    sender, receiver = virtual_bus(), virtual_bus()
    result = Replayer(sender, path, skip_s=0.05).run()
    assert result.sent == 3
    assert result.elapsed_s < 1.0
    assert len(_drain(receiver)) == 3


def test_replay_error_frames_are_skipped(
    virtual_bus: Callable[..., can.BusABC], tmp_path: Path
) -> None:
    path = tmp_path / "err.log"
    frames = _spaced(3, 0.001)
    frames.insert(1, can.Message(timestamp=T0 + 0.0005, is_error_frame=True, data=b""))
    _write_log(path, frames)
    sender, receiver = virtual_bus(), virtual_bus()
    result = Replayer(sender, path, speed=0).run()
    assert (result.sent, result.skipped) == (3, 1)
    assert "1 error frames skipped" in result.summary()
    assert not any(m.is_error_frame for m in _drain(receiver))


def test_progress_reaches_the_total(virtual_bus: Callable[..., can.BusABC], tmp_path: Path) -> None:
    path = tmp_path / "p.asc"
    _write_log(path, _spaced(40, 0.001))
    sender = virtual_bus()
    out = io.StringIO()
    calls: list[tuple[int, int, int]] = []
    with RichProgress(Console(file=out, force_terminal=True, width=100)) as bar:

        def progress(done: int, total: int, loop: int) -> None:
            calls.append((done, total, loop))
            bar(done, total, loop)

        result = Replayer(sender, path, speed=0, progress=progress).run()
    assert result.sent == 40
    assert (bar.completed, bar.total) == (40, 40)
    assert calls[0] == (0, 40, 1)
    assert calls[-1] == (40, 40, 1)
    assert [c[0] for c in calls] == list(range(41))
    assert "40/40" in out.getvalue()


def test_loop_until_stopped(virtual_bus: Callable[..., can.BusABC], tmp_path: Path) -> None:
    path = tmp_path / "loop.log"
    frames = _spaced(4, 0.001)
    _write_log(path, frames)
    sender, receiver = virtual_bus(), virtual_bus()
    replayer: Replayer

    def progress(done: int, _total: int, loop: int) -> None:
        if loop == 3 and done == 0:
            replayer.stop()  # before the first frame of the third loop

    replayer = Replayer(sender, path, speed=0, loop=True, progress=progress)
    result = replayer.run()
    assert (result.sent, result.loops, result.interrupted) == (8, 3, True)
    assert [m.data[0] for m in _drain(receiver)] == [0, 1, 2, 3] * 2
    assert result.summary().startswith("replay: 8 frames sent (3 loops) in ")


def test_record_and_replay_commands(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    channel = f"fg-{uuid.uuid4().hex}"
    path = tmp_path / "cli.log"
    frames = _spaced(6, 0.001)
    with can.Bus(interface="virtual", channel=channel) as ecu:

        def send_later() -> None:
            _wait_for_listener(channel)
            for msg in frames:
                ecu.send(msg)

        sender = threading.Thread(target=send_later)
        sender.start()
        code = main(["record", "-i", "virtual", "-c", channel, str(path), "--duration", "1.0",
                     "--no-subscribe"])
        sender.join()
    assert code == 0
    assert capsys.readouterr().out.strip() == f"record: 6 frames written to {path}"
    assert [bytes(m.data) for m in read_log(path)] == [bytes(m.data) for m in frames]

    with can.Bus(interface="virtual", channel=channel) as listener:
        code = main(["replay", str(path), "-i", "virtual", "-c", channel, "--speed", "10"])
        got = _drain(listener)
    assert code == 0
    err = capsys.readouterr().err
    assert err.startswith("replay: 6 frames sent in ")
    assert "\x1b" not in err  # not a terminal: no progress bar
    assert [m.arbitration_id for m in got] == [m.arbitration_id for m in frames]


def _wait_for_listener(channel: str, timeout_s: float = 20.0) -> None:
    """Until a second bus (the command's) is open on the virtual ``channel``."""
    deadline = time.monotonic() + timeout_s
    while len(can.interfaces.virtual.channels.get(channel, [])) < 2:
        assert time.monotonic() < deadline, "the command never opened its bus"
        time.sleep(0.01)


def _signal_when_handled(sig: int, settle_s: float = 0.0, timeout_s: float = 20.0) -> None:
    """Send ``sig`` to this process once the command installed its own handler for it."""
    deadline = time.monotonic() + timeout_s
    default = signal.default_int_handler if sig == signal.SIGINT else signal.SIG_DFL
    while signal.getsignal(sig) is default:
        assert time.monotonic() < deadline, "the command never installed its handler"
        time.sleep(0.01)
    time.sleep(settle_s)
    os.kill(os.getpid(), sig)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_record_ends_cleanly_on_a_signal(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], sig: int
) -> None:
    channel = f"fg-{uuid.uuid4().hex}"
    path = tmp_path / "sig.blf"
    frames = _spaced(5, 0.001)
    with can.Bus(interface="virtual", channel=channel, preserve_timestamps=True) as ecu:

        def send_then_signal() -> None:
            _wait_for_listener(channel)
            for msg in frames:
                ecu.send(msg)
            _signal_when_handled(sig, settle_s=0.3)  # the recorder reads the frames first

        sender = threading.Thread(target=send_then_signal)
        sender.start()
        start = time.monotonic()
        code = main(["record", "-i", "virtual", "-c", channel, str(path), "--no-subscribe"])
        elapsed = time.monotonic() - start
        sender.join()
    assert code == 0
    assert elapsed < 5.0
    assert capsys.readouterr().out.strip() == f"record: 5 frames written to {path}"
    back = list(read_log(path))  # the BLF header and last container were written
    assert [m.timestamp for m in back] == pytest.approx([m.timestamp for m in frames], abs=1e-6)
    assert signal.getsignal(sig) is not None  # handlers restored (not ours)
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL


def test_replay_loop_ends_on_sigint(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "long.log"
    _write_log(path, _spaced(3, 20.0))  # gaps of 20 s: the signal cuts the sleep short
    killer = threading.Thread(target=_signal_when_handled, args=(signal.SIGINT, 0.2))
    killer.start()
    start = time.monotonic()
    code = main(["replay", str(path), "-i", "virtual", "-c", f"fg-{uuid.uuid4().hex}", "--loop"])
    killer.join()
    assert code == 0
    assert time.monotonic() - start < 5.0
    err = capsys.readouterr().err.strip()
    assert err.startswith("replay: 1 frames sent in ")
    assert err.endswith("(interrupted)")


def test_record_subscribes_and_logs_its_own_frames_in_bus_order(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    channel = f"fg-{uuid.uuid4().hex}"
    path = tmp_path / "node.log"
    ecu, gw = 0x80, 0xA4
    pgn = j1939.PGN_PROPRIETARY_A.to_bytes(3, "little")
    rts = can.Message(arbitration_id=j1939.pack_id(7, j1939.PGN_TP_CM, ecu, gw),
                      data=bytes((0x10, 20, 0, 3, 0xFF)) + pgn)
    heard: list[can.Message] = []
    with can.Bus(interface="virtual", channel=channel) as peer:

        def be_the_ecu() -> None:
            _wait_for_listener(channel)
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline:
                msg = peer.recv(0.05)
                if msg is None:
                    continue
                heard.append(msg)
                ident = j1939.unpack_id(msg.arbitration_id)
                if ident.pgn == j1939.PGN_REQUEST:  # claimed: show up as the ECU
                    peer.send(can.Message(arbitration_id=j1939.pack_id(
                        6, j1939.PGN_FG_CYCLE_HEALTH, ecu), data=bytes(8)))
                elif ident.pgn == j1939.PGN_PROPRIETARY_A and msg.data[0] == 0x01:
                    peer.send(rts)  # subscribed: start a transfer to it
                elif ident.pgn == j1939.PGN_TP_CM and msg.data[0] == 0x11:
                    return

        ecu_thread = threading.Thread(target=be_the_ecu)
        ecu_thread.start()
        code = main(["record", "-i", "virtual", "-c", channel, str(path), "--duration", "1.5",
                     "--identity", "77", "--address", "0xA4"])
        ecu_thread.join()
    assert code == 0
    out = capsys.readouterr().out.strip()
    assert out.startswith(f"record: {count_frames(path)} frames written to {path} (")
    assert "sent by the recorder at 0xA4" in out
    logged = list(read_log(path))
    kinds = []
    for msg in logged:
        ident = j1939.unpack_id(msg.arbitration_id)
        kinds.append((ident.pgn, ident.source, msg.is_rx))
    claim_tx = (j1939.PGN_ADDRESS_CLAIMED, gw, False)
    assert claim_tx in kinds
    claim = logged[kinds.index(claim_tx)]
    assert j1939.Name.from_bytes(claim.data).identity_number == 77
    assert (j1939.PGN_FG_CYCLE_HEALTH, ecu, True) in kinds
    # the transfer to the recorder in bus order: the ECU's RTS, then the recorder's CTS
    rts_at = kinds.index((j1939.PGN_TP_CM, ecu, True))
    cts_at = kinds.index((j1939.PGN_TP_CM, gw, False))
    assert rts_at < cts_at
    assert bytes(logged[cts_at].data)[:3] == bytes((0x11, 3, 1))
    # the ECU heard the subscribe to it, which the log holds too
    assert any(j1939.unpack_id(m.arbitration_id).pgn == j1939.PGN_PROPRIETARY_A for m in heard)
    assert (j1939.PGN_PROPRIETARY_A, gw, False) in kinds


KILLED_RECORDER = textwrap.dedent(
    """
    import struct, sys, threading, time
    import can
    from fieldgrid.operator.recording import Recorder

    listener = can.Bus(interface="virtual", channel="killed")
    sender = can.Bus(interface="virtual", channel="killed")

    def send() -> None:
        k = 0
        while True:  # frame k carries its own send time: what the file holds is checkable
            now = struct.pack("<d", time.time())
            sender.send(can.Message(arbitration_id=0x100000 + k, data=now))
            k += 1
            time.sleep(0.05)  # slow: 4.5 s of frames fit a text file's 8 KiB buffer

    threading.Thread(target=send, daemon=True).start()
    print("recording", flush=True)
    Recorder(listener, sys.argv[1]).run()
    """
)


@pytest.mark.parametrize("suffix", [".blf", ".log", ".asc"])
def test_a_recording_killed_outright_keeps_all_but_its_last_second(
    tmp_path: Path, suffix: str
) -> None:
    path = tmp_path / f"killed{suffix}"
    src = str(Path(fieldgrid.__file__).resolve().parents[1])
    proc = subprocess.Popen(
        [sys.executable, "-c", KILLED_RECORDER, str(path)],
        stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": src},
    )
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "recording"
    time.sleep(4.5)  # between two flushes
    killed_at = time.time()
    proc.kill()  # SIGKILL: no handler, no close, as a power cut
    proc.wait(10)
    frames = list(read_log(path))
    ids = [m.arbitration_id - 0x100000 for m in frames]
    sent_at = [struct.unpack("<d", bytes(m.data))[0] for m in frames]
    assert ids == list(range(len(ids)))  # every frame up to the last one written, in order
    lost_s = killed_at - sent_at[-1]
    print(f"{suffix}: {len(frames)} frames kept, the last one sent {lost_s:.2f} s before the kill")
    assert lost_s <= 1.0 + 0.3  # the flush interval, plus the scheduling of a busy machine
    assert len(frames) >= 60  # 4.5 s at 20 frames/s, less that last second


class _DownBus(can.BusABC):
    """A bus whose interface went down: every receive fails."""

    def __init__(self) -> None:
        super().__init__(channel="down")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        raise can.CanOperationError("Failed to wait for IP/UDP socket: Network is down")


def test_a_bus_that_fails_in_the_node_thread_fails_the_recording(tmp_path: Path) -> None:
    from fieldgrid.protocol.node import GatewayNode

    path = tmp_path / "down.log"
    node = GatewayNode(_DownBus(), identity=3)
    try:
        with pytest.raises(can.CanOperationError, match="Network is down"):
            Recorder(node.bus, path, node=node).run(duration_s=5.0)
    finally:
        node.bus.shutdown()
    assert node.failure is not None
    frames = list(read_log(path))  # closed and readable: the claim the node sent
    assert [j1939.unpack_id(m.arbitration_id).pgn for m in frames] == [j1939.PGN_ADDRESS_CLAIMED]
    assert not frames[0].is_rx
