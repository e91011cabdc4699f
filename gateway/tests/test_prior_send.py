"""Prior tiles over the bus from the gateway's side: the FG_PriorAck / prior list codec, the
TP / ETP sender against the gateway's own receiver, the DBC codec telling FG_PriorAck from
FG_Command, and ``fieldgrid prior send`` / ``prior list`` against a fake ECU on a virtual bus.
"""

from __future__ import annotations

import re
import threading
from pathlib import Path

import can
import numpy as np
import pytest

from fieldgrid.cli import main
from fieldgrid.errors import MessageDecodeError
from fieldgrid.maps.tiles import (
    Encoding,
    Kind,
    Tile,
    TileFormatError,
    encode_tile,
    layer_crc,
    tile_path,
)
from fieldgrid.maps.wire import expand_run_length_form
from fieldgrid.protocol import j1939
from fieldgrid.protocol.geodesy import Geodetic
from fieldgrid.protocol.messages import MessageCodec
from fieldgrid.protocol.priors import (
    CMD_PRIOR_LIST,
    REPORT_HEADER_BYTES,
    STATUS_NO_LAYER,
    STATUS_OK,
    PriorAck,
    PriorReport,
    decode_ack,
    decode_report,
    encode_ack,
    encode_list_command,
    encode_report,
)
from fieldgrid.protocol.summaries import PRIOR_REPORT_KIND
from fieldgrid.protocol.transport import T3_S, TransportReceiver
from fieldgrid.protocol.transport_tx import TransferState, TransportSender

ECU = 0x80
GW = 0xA0
DATUM = Geodetic(52.0, 10.0, 100.0)


def test_ack_and_report_round_trip_and_the_command_bytes() -> None:
    ack = PriorAck(result=6, layer=1, tx=-3, ty=32767, sequence=200)
    data = encode_ack(ack)
    assert data == bytes([0x30, 6, 1, 0xFD, 0xFF, 0xFF, 0x7F, 200])
    assert decode_ack(data) == ack
    assert decode_ack(bytes([0x20]) + data[1:]) is None
    assert decode_ack(data[:7]) is None
    report = PriorReport(2, STATUS_OK, 0xDEADBEEF, 10, 4, ((1, -1), (-32768, 5)))
    raw = encode_report(report)
    assert len(raw) == REPORT_HEADER_BYTES + 8
    assert raw[0] == PRIOR_REPORT_KIND
    assert decode_report(raw) == report
    with pytest.raises(MessageDecodeError, match="2 tiles in 22 bytes"):
        decode_report(raw[:-4])
    with pytest.raises(MessageDecodeError, match="not a prior list report"):
        decode_report(bytes([0x20]) + raw[1:])
    assert encode_list_command(3, 0x01020304, 441) == bytes([5, 3, 4, 3, 2, 1, 0xB9, 0x01])


def test_the_dbc_codec_tells_the_ack_from_a_command_on_one_pgn() -> None:
    codec = MessageCodec()
    ack = can.Message(arbitration_id=j1939.pack_id(6, 0xEF00, ECU, GW), is_extended_id=True,
                      data=encode_ack(PriorAck(0, 0, 5, -6, 1)))
    frame = codec.decode_frame(ack)
    assert frame is not None
    assert frame.name == "FG_PriorAck"
    assert (frame.signals["TileX"], frame.signals["TileY"]) == (5, -6)
    cmd = can.Message(arbitration_id=j1939.pack_id(6, 0xEF00, GW, ECU), is_extended_id=True,
                      data=encode_list_command(1, 7, 0))
    frame = codec.decode_frame(cmd)
    assert frame is not None
    assert frame.name == "FG_Command"
    assert (frame.signals["Command"], frame.signals["PriorStart"]) == (CMD_PRIOR_LIST, 7)


def _pump(sender: TransportSender, receiver: TransportReceiver, first: list[can.Message],
          now: float) -> None:
    to_rx: list[can.Message] = list(first)
    to_tx: list[can.Message] = []
    while to_rx or to_tx:
        for m in to_rx:
            to_tx += receiver.feed(m, now)
        to_rx = []
        for m in to_tx:
            to_rx += sender.feed(m, now)
        to_tx = []


@pytest.mark.parametrize("size", [9, 100, 1785, 1786, 4164, 8260])
def test_the_sender_delivers_to_the_receiver_by_tp_or_etp(size: int) -> None:
    data = bytes((k * 31 + 7) & 0xFF for k in range(size))
    sender = TransportSender(GW)
    receiver = TransportReceiver(ECU, window=16)
    _pump(sender, receiver, sender.start(0xEF00, ECU, data, 0.0), 0.0)
    assert sender.state is TransferState.DONE
    messages = receiver.messages()
    assert [(m.pgn, m.source, m.destination, m.data) for m in messages] == [
        (0xEF00, GW, ECU, data)]
    packets = (size + 6) // 7
    windows = (packets + 15) // 16
    # the RTS, every DT, and for ETP one DPO a window (the receiver sends CTS and EoMA)
    assert sender.frames_sent == 1 + packets + windows * (1 if size > 1785 else 0)


def test_the_sender_times_out_without_cts_and_ends_on_a_peer_abort() -> None:
    sender = TransportSender(GW)
    sender.start(0xEF00, ECU, bytes(4164), 0.0)
    assert sender.poll(T3_S) == []
    (abort,) = sender.poll(T3_S + 0.01)
    assert bytes(abort.data)[:2] == bytes([0xFF, 3])
    assert sender.state is TransferState.ABORTED
    sender.start(0xEF00, ECU, bytes(4164), 1.0)
    peer = can.Message(arbitration_id=j1939.pack_id(7, j1939.PGN_ETP_CM, ECU, GW),
                       is_extended_id=True, data=bytes([0xFF, 2, 0xFF, 0xFF, 0xFF, 0, 0xEF, 0]))
    assert sender.owns(peer)
    sender.feed(peer, 1.1)
    assert (sender.state, sender.abort_reason) == (TransferState.ABORTED, 2)


class FakeEcu:
    """An ECU at 0x80 on a virtual bus with global layers ``layers`` (name, held tiles): it
    reassembles tiles (the gateway's receiver at 0x80), expands a run-length form, acks them
    (``refuse``: tile -> result; 1 for a form that does not expand) and answers the prior
    list by TP / ETP (the gateway's sender at 0x80).

    ``received``: the tile files (expanded); ``wire``: the FG_PriorTile messages as they came.
    ``hold``: seconds the ECU holds each transfer with CTS(0) every 0.5 s (pacing it to its
    share of the bus) before it grants the first window; ``holds`` counts them.
    """

    def __init__(self, channel: str, layers: list[tuple[str, set[tuple[int, int]]]],
                 refuse: dict[tuple[int, int], int] | None = None, page: int = 3,
                 hold: float = 0.0) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.layers = layers
        self.refuse = refuse or {}
        self.page = page
        self.hold = hold
        self.holds = 0
        self._held: tuple[can.Message, float, float] | None = None
        self.received: list[bytes] = []
        self.wire: list[bytes] = []
        self.rx = TransportReceiver(ECU, window=16)
        self.tx = TransportSender(ECU)
        self.reports: list[tuple[int, int, bytes]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _send(self, frames: list[can.Message]) -> None:
        for f in frames:
            self.bus.send(f)

    def _report(self, layer: int, start: int) -> bytes:
        if layer >= len(self.layers):
            return encode_report(PriorReport(layer, STATUS_NO_LAYER, 0, 0, start, ()))
        name, held = self.layers[layer]
        tiles = tuple(sorted(held))
        return encode_report(PriorReport(layer, STATUS_OK, layer_crc(name), len(tiles), start,
                                         tiles[start:start + self.page]))

    def _on_tile(self, source: int, data: bytes) -> None:
        self.wire.append(data)
        corrupt = False
        if data[:4] == b"FGTR":
            try:
                data = expand_run_length_form(data)
            except TileFormatError:
                corrupt = True
        self.received.append(data)
        tx = int.from_bytes(data[20:24], "little", signed=True)
        ty = int.from_bytes(data[24:28], "little", signed=True)
        crc = int.from_bytes(data[52:56], "little")
        layer = next((k for k, (n, _) in enumerate(self.layers) if layer_crc(n) == crc), 0xFF)
        result = 1 if corrupt else self.refuse.get((tx, ty), 0 if layer != 0xFF else 2)
        if result == 0:
            self.layers[layer][1].add((tx, ty))
        ack = encode_ack(PriorAck(result, layer, tx, ty, len(self.received) & 0xFF))
        self._send([can.Message(arbitration_id=j1939.pack_id(6, 0xEF00, ECU, source),
                                is_extended_id=True, data=ack)])

    def _pace(self, now: float) -> None:
        """While a transfer is held: CTS(0) every 0.5 s; then the RTS goes to the receiver."""
        if self._held is None:
            return
        rts, until, due = self._held
        if now >= until:
            self._held = None
            self._send(self.rx.feed(rts, now))
        elif now >= due:
            ident = j1939.unpack_id(rts.arbitration_id)
            etp = ident.pgn == j1939.PGN_ETP_CM
            head = bytes((0x15, 0, 1, 0, 0)) if etp else bytes((0x11, 0, 0xFF, 0xFF, 0xFF))
            self._send([can.Message(arbitration_id=j1939.pack_id(7, ident.pgn, ECU,
                                                                 ident.source),
                                    is_extended_id=True, data=head + bytes(rts.data[5:8]))])
            self.holds += 1
            self._held = (rts, until, due + 0.5)

    def _run(self) -> None:
        import time

        status = can.Message(arbitration_id=j1939.pack_id(6, 0xFF10, ECU), is_extended_id=True,
                             data=bytes(8))
        last_status = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now - last_status > 0.1:
                self.bus.send(status)
                last_status = now
            msg = self.bus.recv(0.01)
            now = time.monotonic()
            self._send(self.rx.poll(now) + self.tx.poll(now))
            if not self.tx.busy and self.reports:
                source, _, data = self.reports.pop(0)
                self._send(self.tx.start(0xEF00, source, data, now))
            self._pace(now)
            if msg is None or not msg.is_extended_id:
                continue
            ident = j1939.unpack_id(msg.arbitration_id)
            if self.tx.owns(msg):
                self._send(self.tx.feed(msg, now))
                continue
            if self.hold and ident.pgn in (j1939.PGN_TP_CM, j1939.PGN_ETP_CM) \
                    and msg.data[0] in (0x10, 0x14) and ident.destination == ECU:
                self._held = (msg, now + self.hold, now)  # an RTS: held before it is answered
                self._pace(now)
                continue
            if ident.pgn in (j1939.PGN_TP_CM, j1939.PGN_TP_DT, j1939.PGN_ETP_CM,
                             j1939.PGN_ETP_DT):
                self._send(self.rx.feed(msg, now))
                for m in self.rx.messages():
                    if m.data[:4] in (b"FGTL", b"FGTR"):
                        self._on_tile(m.source, m.data)
            elif (ident.pgn == 0xEF00 and ident.destination == ECU and len(msg.data) == 8
                  and msg.data[0] == CMD_PRIOR_LIST):
                layer = msg.data[1]
                start = int.from_bytes(bytes(msg.data[2:6]), "little")
                self.reports.append((ident.source, layer, self._report(layer, start)))

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self.bus.shutdown()


def _tile_dir(root: Path, layer: str, tiles: list[tuple[int, int]]) -> dict[tuple[int, int], bytes]:
    out = {}
    for tx, ty in tiles:
        payload = np.full((64, 64), (tx * 7 + ty) % 250 + 1, dtype=np.uint8)
        data = encode_tile(Tile(layer=layer, kind=Kind.PRIOR, encoding=Encoding.PROBABILITY8,
                                resolution_m=0.1, tx=tx, ty=ty, datum=DATUM, payload=payload))
        path = tile_path(root, layer, Kind.PRIOR, tx, ty)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
        out[(tx, ty)] = data
    return out


def test_prior_send_sends_only_what_the_ecu_lacks_then_list_shows_all(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    tiles = [(tx, ty) for tx in range(-2, 2) for ty in range(2)]
    files = _tile_dir(tmp_path, "crop", tiles)
    ecu = FakeEcu("prior-send", [("weeds", set()), ("crop", {(-2, 0), (1, 1)})])
    try:
        assert main(["prior", "send", str(tmp_path), "-i", "virtual", "-c", "prior-send",
                     "--timeout", "2"]) == 0
        out = capsys.readouterr().out
        assert "prior send: layer crop (ECU layer 1): 8 tiles, 2 held by the ECU, 6 to send" in out
        assert "prior send: 6 tiles, 24984 bytes stored by ECU 0x80" in out
        # uniform tiles: the run-length form, 17 runs of (count, cell) = 102 bytes, by TP: RTS,
        # 15 DT, CTS, EoMA and the ack are 19 frames a tile
        assert re.search(r"prior send: on the wire 612 bytes, 2\.4 % of the raw \(6 tiles "
                         r"run-length, 0 raw\), [\d.]+ kB/s; 114 frames, [\d.]+ % of 250 kbit/s "
                         r"\(160 bits a frame\)", out), out
        assert [len(w) for w in ecu.wire] == [102] * 6
        assert all(w[:4] == b"FGTR" for w in ecu.wire)
        assert sorted(expand_run_length_form(w) for w in ecu.wire) == sorted(ecu.received)
        assert sorted(ecu.received) == sorted(files[t] for t in tiles if t not in {(-2, 0), (1, 1)})
        assert ecu.layers[1][1] == set(tiles)
        assert main(["prior", "send", str(tmp_path), "-i", "virtual", "-c", "prior-send",
                     "--timeout", "2"]) == 0
        assert "8 tiles, 8 held by the ECU, 0 to send" in capsys.readouterr().out
        assert main(["prior", "list", "--dir", str(tmp_path), "--tiles", "-i", "virtual", "-c",
                     "prior-send", "--timeout", "2"]) == 0
    finally:
        ecu.close()
    lines = capsys.readouterr().out.splitlines()
    weeds = layer_crc("weeds")
    assert lines[0] == f"prior list: ECU 0x80 layer 0 ? (CRC 0x{weeds:08X}): 0 prior tiles"
    crop = layer_crc("crop")
    assert lines[1] == f"prior list: ECU 0x80 layer 1 crop (CRC 0x{crop:08X}): 8 prior tiles"
    assert lines[2:] == [f"  {tx} {ty}" for tx, ty in sorted(tiles)]


def test_a_refused_tile_ends_the_send_with_its_file_and_result(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _tile_dir(tmp_path, "crop", [(0, 0), (5, 5)])
    ecu = FakeEcu("prior-refuse", [("crop", set())], refuse={(5, 5): 4})
    try:
        assert main(["prior", "send", str(tmp_path), "-i", "virtual", "-c", "prior-refuse",
                     "--timeout", "2"]) == 1
    finally:
        ecu.close()
    err = capsys.readouterr().err
    assert "crop/prior/5_5.tile (layer crop, tile 5, 5): another datum than the ECU's store" in err
    assert ecu.layers[0][1] == {(0, 0)}


def test_a_layer_the_ecu_lacks_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _tile_dir(tmp_path, "tramline", [(0, 0)])
    ecu = FakeEcu("prior-nolayer", [("crop", set())])
    try:
        assert main(["prior", "send", str(tmp_path), "-i", "virtual", "-c", "prior-nolayer",
                     "--timeout", "2"]) == 1
    finally:
        ecu.close()
    err = capsys.readouterr().err
    assert "layer tramline: ECU 0x80 has no global layer of that name" in err
    assert ecu.received == []


def _noise_tile(root: Path, layer: str, tx: int, ty: int) -> bytes:
    payload = np.random.default_rng(tx).integers(1, 256, (64, 64)).astype(np.uint8)
    data = encode_tile(Tile(layer=layer, kind=Kind.PRIOR, encoding=Encoding.PROBABILITY8,
                            resolution_m=0.1, tx=tx, ty=ty, datum=DATUM, payload=payload))
    tile_path(root, layer, Kind.PRIOR, tx, ty).write_bytes(data)
    return data


def test_prior_send_sends_noise_raw_and_everything_raw_with_raw(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    files = _tile_dir(tmp_path, "crop", [(0, 0)])
    files[(3, 0)] = _noise_tile(tmp_path, "crop", 3, 0)
    ecu = FakeEcu("prior-raw", [("crop", set())])
    try:
        assert main(["prior", "send", str(tmp_path), "-i", "virtual", "-c", "prior-raw",
                     "--timeout", "2"]) == 0
        out = capsys.readouterr().out
        # the noise tile's run-length form would be longer: it goes as the file (ETP: 674
        # frames, docs/maps.md), the uniform one as 102 bytes (19 frames)
        assert "on the wire 4266 bytes, 51.2 % of the raw (1 tiles run-length, 1 raw)" in out
        assert "; 693 frames, " in out
        assert sorted(ecu.wire) == sorted([files[(3, 0)], expand_and_back(files[(0, 0)])])
        assert sorted(ecu.received) == sorted(files.values())
        ecu.wire.clear()
        ecu.received.clear()
        assert main(["prior", "send", str(tmp_path), "--replace", "--raw", "-i", "virtual", "-c",
                     "prior-raw", "-b", "500000", "--timeout", "2"]) == 0
        out = capsys.readouterr().out
        assert re.search(r"on the wire 8328 bytes, 100\.0 % of the raw \(0 tiles run-length, "
                         r"2 raw\), [\d.]+ kB/s; 1348 frames, [\d.]+ % of 500 kbit/s", out), out
        assert sorted(ecu.wire) == sorted(files.values())  # byte for byte the files
        assert ecu.received == ecu.wire
    finally:
        ecu.close()


def expand_and_back(tile: bytes) -> bytes:
    """The run-length form of ``tile``, checked to expand to it."""
    from fieldgrid.maps.wire import run_length_form

    form = run_length_form(tile)
    assert expand_run_length_form(form) == tile
    return form


def test_the_sender_is_held_by_cts0_every_half_second_as_long_as_they_come() -> None:
    sender = TransportSender(GW)
    sender.start(0xEF00, ECU, bytes(4164), 0.0)
    hold = can.Message(arbitration_id=j1939.pack_id(7, j1939.PGN_ETP_CM, ECU, GW),
                       is_extended_id=True, data=bytes([0x15, 0, 1, 0, 0, 0, 0xEF, 0]))
    now = 0.0
    for _ in range(40):  # 20 s of holds, each 0.5 s after the last
        now += 0.5
        assert sender.poll(now) == []
        assert sender.feed(hold, now) == []
        assert sender.state is TransferState.SENDING
    assert sender.frames_received == 40
    assert sender.poll(now + 1.05) == []  # T4 after the last hold, not T3
    (abort,) = sender.poll(now + 1.06)
    assert bytes(abort.data)[:2] == bytes([0xFF, 3])


def test_prior_send_waits_out_an_ecu_that_holds_longer_than_the_timeout(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    files = _tile_dir(tmp_path, "crop", [(0, 0), (1, 0)])
    ecu = FakeEcu("prior-hold", [("crop", set())], hold=2.2)
    try:
        # each transfer held 2.2 s, CTS(0) every 0.5 s: longer than --timeout 1
        assert main(["prior", "send", str(tmp_path), "-i", "virtual", "-c", "prior-hold",
                     "--raw", "--timeout", "1"]) == 0
    finally:
        ecu.close()
    out = capsys.readouterr().out
    assert "prior send: 2 tiles, 8328 bytes stored by ECU 0x80" in out
    assert ecu.holds >= 2 * 4
    assert f"; {2 * 674 + ecu.holds} frames, " in out  # the holds are bus frames too
    assert sorted(ecu.received) == sorted(files.values())


def test_the_summary_states_the_ratio_rate_and_share_of_the_bus() -> None:
    from fieldgrid.commands.prior import send_summary

    lines = send_summary(tiles=10, raw_bytes=41640, wire_bytes=1020, run_length=10,
                         frames=1000, seconds=6.4, bitrate=250_000, ecu=0x80)
    assert lines == [
        "prior send: 10 tiles, 41640 bytes stored by ECU 0x80 in 6.4 s (6.5 kB/s, 1.56 tiles/s)",
        "prior send: on the wire 1020 bytes, 2.4 % of the raw (10 tiles run-length, 0 raw), "
        "0.2 kB/s; 1000 frames, 10.0 % of 250 kbit/s (160 bits a frame)",
    ]
