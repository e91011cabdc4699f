"""Self-tests of the ISOBUS test peers, against AgIsoStack++'s own VT and TC clients.

They show that the harness is sound on its own, whatever fieldgridd does (its tests are
test_fieldgridd_vt.py and test_fieldgridd_tc.py): the VT server peer parses the pool a real (independent) client uploads, sees its
commands, stores and loads versions and presses soft keys on it; the TC server peer takes a
client's DDOP, activates it, sets measurement triggers and logs the values. The counterpart is
``isobus_client_peer`` (AgIsoStack++'s VirtualTerminalClient and TaskControllerClient).
"""

from __future__ import annotations

import os
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import can
from isobus_peer.peer import REPO, Peer

from conftest import split_channel
from fieldgrid.protocol import bus as fgbus

POOL_OBJECTS = {0: 0, 1000: 1, 2000: 4, 2100: 12, 3001: 5, 3002: 5, 4000: 23, 5000: 21}
CLIENT_ADDRESS = 0x81
# AgIsoStack++'s TC client waits 6 s after its address claim before it looks for a TC.
TC_TIMEOUT = 30.0


def test_vt_parses_uploaded_pool_and_logs_change_numeric_value(
        start_peer: Callable[..., Peer], tmp_path: Path) -> None:
    dump = tmp_path / "pool.iop"
    vt = start_peer("vt", "--storage", tmp_path / "versions", "--dump-pool", dump)
    vt.wait_for("address_claimed", lambda e: e["address"] == 0x26)
    client = start_peer("client", "--no-tc", "--numeric", "5000:42", "--initial-value", "7")
    started = client.wait_for("started")

    ws = vt.wait_for("ws_maintenance", lambda e: e["init"])
    assert ws["address"] == CLIENT_ADDRESS
    parsed = vt.wait_for("pool_parsed", timeout=15)
    assert parsed["ok"], parsed
    assert not parsed["loaded"]
    assert parsed["objects"] == len(POOL_OBJECTS)
    assert parsed["working_set"] == 0
    assert parsed["active_mask"] == 1000
    assert parsed["object_ids"] == sorted(POOL_OBJECTS)
    assert {int(k): v for k, v in parsed["object_types"].items()} == POOL_OBJECTS
    assert parsed["bytes"] == started["pool_bytes"]
    client.wait_for("vt_connected", timeout=15)

    change = vt.wait_for("change_numeric_value", lambda e: e["object"] == 5000)
    assert change["value"] == 42
    assert change["t"] >= parsed["t"]

    # The raw pool as the VT got it: what a Python renderer would be tested on.
    raw = dump.read_bytes()
    assert len(raw) == started["pool_bytes"]
    assert raw[:3] == bytes([0, 0, 0])  # the working set object: id 0, type 0

    vt.send({"dump_values": True})
    values = vt.wait_for("values")
    assert values["ok"]
    assert values["values"]["5000"] == 42  # the number variable, changed
    assert values["values"]["2100"] == 0  # the output number shows the variable


def test_vt_soft_key_press_reaches_the_client(start_peer: Callable[..., Peer],
                                              tmp_path: Path) -> None:
    vt = start_peer("vt", "--storage", tmp_path / "versions")
    client = start_peer("client", "--no-tc")
    vt.wait_for("pool_parsed", lambda e: e["ok"], timeout=15)
    client.wait_for("vt_connected", timeout=15)

    vt.send({"press_soft_key": 3001})
    sent = vt.wait_for("soft_key_sent")
    assert sent["ok"], sent
    assert sent["parent"] == 2000
    assert sent["key_code"] == 1
    pressed = client.wait_for("soft_key", lambda e: e["activation"] == 1)
    released = client.wait_for("soft_key", lambda e: e["activation"] == 0)
    for key in (pressed, released):
        assert key["object"] == 3001
        assert key["parent"] == 2000
        assert key["key_number"] == 1
    # AgIsoStack++'s client answers each activation (ISO 11783-6 asks for a response).
    answers = [vt.wait_for("key_activation_response", lambda e, a=a: e["activation"] == a)
               for a in (1, 0)]
    assert all(a["object"] == 3001 and a["kind"] == "soft_key" for a in answers), answers

    vt.send({"press_soft_key": 4000})  # a font attributes object is no key
    refused = vt.wait_for("soft_key_sent", lambda e: e["object"] == 4000)
    assert not refused["ok"]
    # An unknown object: AgIsoStack++'s get_object_by_id() would insert a null entry into the
    # object tree for it (and the next walk over the tree would crash the peer).
    vt.send({"press_soft_key": 4242})
    assert not vt.wait_for("soft_key_sent", lambda e: e["object"] == 4242)["ok"]
    vt.send({"dump_values": True})
    assert vt.wait_for("values")["values"] == {"2100": 0, "5000": 7}


def test_vt_stored_version_is_loaded_by_a_second_start(start_peer: Callable[..., Peer],
                                                       tmp_path: Path) -> None:
    storage = tmp_path / "versions"
    vt = start_peer("vt", "--storage", storage)
    client = start_peer("client", "--no-tc", "--version-label", "FGT1")
    vt.wait_for("pool_parsed", lambda e: e["ok"] and not e["loaded"], timeout=15)
    stored = vt.wait_for("version_stored")
    assert stored["ok"]
    assert stored["label"] == "FGT1   "
    client.wait_for("vt_connected", timeout=15)
    assert client.stop() == 0
    lost = vt.wait_for("ws_maintenance_lost", timeout=10)
    assert lost["address"] == CLIENT_ADDRESS
    assert vt.stop() == 0
    assert len(list(storage.rglob("*.iop"))) == 1

    # A new VT on the same storage, the same client (same NAME) again: load, no upload.
    vt2 = start_peer("vt", "--storage", storage)
    client2 = start_peer("client", "--no-tc", "--version-label", "FGT1", "--numeric", "5000:9")
    versions = vt2.wait_for("get_versions", timeout=15)
    assert versions["versions"] == ["FGT1   "]
    loaded = vt2.wait_for("version_loaded")
    assert loaded["ok"]
    assert loaded["bytes"] == stored["bytes"]
    parsed = vt2.wait_for("pool_parsed", timeout=15)
    assert parsed["ok"]
    assert parsed["loaded"]
    assert parsed["objects"] == len(POOL_OBJECTS)
    client2.wait_for("vt_connected", timeout=15)
    assert vt2.wait_for("change_numeric_value")["value"] == 9
    assert vt2.select("pool_transfer") == []


def test_tc_activates_ddop_and_logs_values(start_peer: Callable[..., Peer]) -> None:
    tc = start_peer("tc", "--time-trigger", "141:200", "--on-change", "67")
    tc.wait_for("address_claimed", lambda e: e["address"] == 0xF7)
    client = start_peer("client", "--no-vt", "--tc-value", "67:6000")

    ddop = tc.wait_for("ddop", timeout=TC_TIMEOUT)
    assert ddop["ok"], ddop
    assert ddop["objects"] == 7
    assert ddop["structure_label"] == "FGTST01"
    assert ddop["device"] == "FG test implement"
    assert [(e["number"], e["name"]) for e in ddop["elements"]] == [(0, "Sprayer"), (1, "Boom")]
    dpd = {d["ddi"]: d for d in ddop["dpd"]}
    assert set(dpd) == {141, 67}
    assert dpd[141]["element"] == 0
    assert dpd[141]["name"] == "Actual Work State"
    assert ddop["properties"][0]["element"] == 1
    tc.wait_for("ddop_activated")
    client.wait_for("tc_connected", timeout=10)
    triggers = [tc.wait_for("trigger_sent", lambda e, d=d: e["ddi"] == d) for d in (141, 67)]
    assert all(t["ok"] for t in triggers), triggers

    first = tc.wait_for("value", lambda e: e["ddi"] == 141)
    assert first["element"] == 0
    assert first["value"] == 1
    third = tc.wait_for("value", lambda e: e["ddi"] == 141 and e["t"] > first["t"] + 0.3)
    assert third["value"] == 1

    # On change: the client's value of DDI 67 changes, the TC hears of it.
    client.send({"tc_value": {"element": 0, "ddi": 67, "value": 6500}})
    changed = tc.wait_for("value", lambda e: e["ddi"] == 67 and e["value"] == 6500)
    assert changed["element"] == 0

    # Request value: answered with the client's current value.
    since = changed["t"]
    tc.send({"request_value": {"element": 0, "ddi": 67}})
    assert tc.wait_for("request_value_sent")["ok"]
    answer = tc.wait_for("value", lambda e: e["ddi"] == 67, since=since + 1e-6)
    assert answer["value"] == 6500


def test_tc_distance_trigger(start_peer: Callable[..., Peer]) -> None:
    tc = start_peer("tc", "--distance-trigger", "141:1000")
    client = start_peer("client", "--no-vt")
    client.wait_for("tc_connected", timeout=TC_TIMEOUT)
    trigger = tc.wait_for("trigger_sent")
    assert trigger == {**trigger, "ok": True, "kind": "distance", "element": 0, "ddi": 141}
    time.sleep(1.0)
    assert tc.select("value") == []  # standing still: nothing to report
    client.send({"distance": 400})
    client.wait_for("distance_set")
    time.sleep(1.0)
    assert tc.select("value") == []  # 400 mm < 1000 mm
    client.send({"distance": 1500})
    value = tc.wait_for("value", lambda e: e["ddi"] == 141, timeout=5)
    assert value["element"] == 0


def test_peers_speak_python_cans_wire(start_peer: Callable[..., Peer], isobus_channel: str
                                      ) -> None:
    """A python-can bus (what fieldgrid's HIL tests use) hears the VT's claim and status, and the
    VT hears a python-can sender: the plugin's encoding is python-can's, both ways."""
    bus = fgbus.open_bus(split_channel(isobus_channel))
    try:
        vt = start_peer("vt")
        vt.wait_for("address_claimed")
        seen: dict[int, can.Message] = {}
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and 0xE6 not in seen:
            msg = bus.recv(0.1)
            if msg is not None and msg.is_extended_id and msg.arbitration_id & 0xFF == 0x26:
                seen.setdefault((msg.arbitration_id >> 16) & 0xFF, msg)
        assert 0xEE in seen, "no address claim from 0x26"  # PGN 0xEE00, the VT's NAME
        assert seen[0xEE].data[5] == 29  # NAME function: virtual terminal
        status = seen[0xE6]  # VT to ECU, broadcast: VT status
        assert (status.arbitration_id >> 8) & 0xFF == 0xFF
        assert status.data[0] == 0xFE
        # A working set maintenance message from python-can (0x8A, init bit, version 4).
        name = bytes([0x01, 0x00, 0x00, 0x00, 0x00, 0x0C, 0x80, 0xA0])
        bus.send(can.Message(arbitration_id=0x18EEFF8A, data=name, is_extended_id=True))
        time.sleep(0.3)
        bus.send(can.Message(arbitration_id=0x18E7268A, data=bytes([0xFF, 1, 4, 0xFF, 0xFF, 0xFF,
                                                                    0xFF, 0xFF]),
                             is_extended_id=True))
        ws = vt.wait_for("ws_maintenance")
        assert ws == {**ws, "address": 0x8A, "init": True, "version": 4}
    finally:
        bus.shutdown()


def test_build_script_skips_without_archive(tmp_path: Path) -> None:
    env = dict(os.environ, FIELDGRID_VENDOR_DIR=str(tmp_path / "no-vendor"))
    result = subprocess.run(["bash", str(REPO / "tools" / "build-isobus-peer.sh"),
                             str(tmp_path / "build")], env=env, capture_output=True, text=True,
                            timeout=60, check=False)
    assert result.returncode == 0, result.stderr
    assert "isobus-peer: skipped: no AgIsoStack++ archive at" in result.stdout
    assert not (tmp_path / "build" / "build.ninja").exists()


def test_vt_reports_a_pool_that_does_not_parse(start_peer: Callable[..., Peer],
                                               tmp_path: Path) -> None:
    vt = start_peer("vt", "--storage", tmp_path / "versions")
    client = start_peer("client", "--no-tc", "--truncated-pool")
    started = client.wait_for("started")
    parsed = vt.wait_for("pool_parsed", timeout=15)
    assert not parsed["ok"]
    assert parsed["error"] == "parse failed"
    assert parsed["bytes"] == started["pool_bytes"]  # 2 bytes short of a whole pool
    assert parsed["faulting_object"] == 5000  # the number variable, cut short
    assert "objects" not in parsed
    assert client.select("vt_connected") == []
