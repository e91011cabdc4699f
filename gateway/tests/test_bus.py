"""Bus arguments, the udp_multicast safety refusal and the own-echo filter."""

from __future__ import annotations

import argparse
import shutil
import socket
import subprocess
import sys
import textwrap
from collections.abc import Callable
from pathlib import Path

import can
import pytest

import fieldgrid
from conftest import FakeClock
from fieldgrid.commands import bus_options
from fieldgrid.errors import BusConfigError, UnsafeNetworkError
from fieldgrid.protocol import bus as fbus


def _msg(can_id: int = 0x18FF1080, data: bytes = b"\x01\x02") -> can.Message:
    return can.Message(arbitration_id=can_id, is_extended_id=True, data=data)


@pytest.fixture
def echo_pair(
    virtual_bus: Callable[..., can.BusABC], clock: FakeClock
) -> tuple[fbus.EchoFilterBus, can.BusABC]:
    # a virtual bus that receives its own sends behaves like udp_multicast
    ours = fbus.EchoFilterBus(virtual_bus(receive_own_messages=True), clock=clock.now)
    other = virtual_bus()
    return ours, other


def test_drops_exactly_our_own_first_copy(echo_pair: tuple[fbus.EchoFilterBus, can.BusABC]) -> None:
    ours, other = echo_pair
    ours.send(_msg())
    other.send(_msg())  # another node sends the identical frame
    got = ours.recv(0.1)
    assert got is not None
    assert bytes(got.data) == b"\x01\x02"
    assert ours.recv(0.05) is None
    assert ours.echoes_dropped == 1


def test_passes_frames_we_did_not_send(echo_pair: tuple[fbus.EchoFilterBus, can.BusABC]) -> None:
    ours, other = echo_pair
    ours.send(_msg(data=b"\x01"))
    other.send(_msg(data=b"\x02"))
    other.send(_msg(can_id=0x18FF1081, data=b"\x01"))
    got = [ours.recv(0.1), ours.recv(0.1)]
    assert [(m.arbitration_id, bytes(m.data)) for m in got if m is not None] == [
        (0x18FF1080, b"\x02"),
        (0x18FF1081, b"\x01"),
    ]
    assert ours.recv(0.02) is None


def test_every_identical_send_has_its_echo(
    echo_pair: tuple[fbus.EchoFilterBus, can.BusABC],
) -> None:
    ours, other = echo_pair
    for _ in range(3):
        ours.send(_msg())
    other.send(_msg())
    got = ours.recv(0.1)
    assert got is not None
    assert ours.echoes_dropped == 3
    assert ours.recv(0.02) is None


def test_a_poll_with_timeout_zero_reads_past_our_echoes(
    echo_pair: tuple[fbus.EchoFilterBus, can.BusABC],
) -> None:
    ours, other = echo_pair
    for k in range(5):
        ours.send(_msg(data=bytes([k])))
    other.send(_msg(can_id=0x18EAFF80, data=b"\x00\xee\x00"))  # a request behind our echoes
    got = ours.recv(0.0)
    assert got is not None
    assert got.arbitration_id == 0x18EAFF80
    assert ours.echoes_dropped == 5
    assert ours.recv(0.0) is None


def test_standard_and_extended_ids_differ(echo_pair: tuple[fbus.EchoFilterBus, can.BusABC]) -> None:
    ours, other = echo_pair
    ours.send(can.Message(arbitration_id=0x100, is_extended_id=True, data=b"x"))
    other.send(can.Message(arbitration_id=0x100, is_extended_id=False, data=b"x"))
    got = ours.recv(0.1)
    assert got is not None
    assert not got.is_extended_id


def test_echo_expires(virtual_bus: Callable[..., can.BusABC], clock: FakeClock) -> None:
    inner = virtual_bus()  # no own echo: the remembered frame never comes back
    other = virtual_bus()
    ours = fbus.EchoFilterBus(inner, clock=clock.now, expiry_s=1.0)
    ours.send(_msg())
    clock.sleep(1.5)
    other.send(_msg())
    assert ours.recv(0.1) is not None  # after expiry an identical frame is someone else's
    assert ours.echoes_expired == 1


def test_memory_is_bounded(virtual_bus: Callable[..., can.BusABC], clock: FakeClock) -> None:
    ours = fbus.EchoFilterBus(virtual_bus(), clock=clock.now, capacity=4)
    for i in range(10):
        ours.send(_msg(data=bytes([i])))
    assert len(ours._order) == 4
    assert sum(len(v) for v in ours._pending.values()) == 4
    assert ours.echoes_expired == 6


def test_refuses_udp_multicast_with_other_interfaces(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(socket, "if_nameindex", lambda: [(1, "lo"), (2, "eth0")])
    with pytest.raises(UnsafeNetworkError, match=r"(?s)eth0.*unshare -rn.*fieldgrid demo"):
        fbus.open_bus({"interface": "udp_multicast", "channel": "239.74.163.2"})
    assert not fbus.in_loopback_only_namespace()


def test_lo_only_namespace_is_accepted(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(socket, "if_nameindex", lambda: [(1, "lo")])
    fbus.require_loopback_only_namespace()
    assert fbus.in_loopback_only_namespace()


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    bus_options.add_bus_arguments(parser)
    return parser.parse_args(argv)


def test_bus_flags(monkeypatch: pytest.MonkeyPatch) -> None:
    args = _parse(["-i", "virtual", "-c", "fg-flags", "-b", "250000"])
    config = bus_options.bus_config_from_namespace(args)
    assert config["interface"] == "virtual"
    assert config["channel"] == "fg-flags"
    assert config["bitrate"] == 250000
    bus = fbus.open_bus(config)
    try:
        assert not isinstance(bus, fbus.EchoFilterBus)  # only udp_multicast echoes
    finally:
        bus.shutdown()


def test_environment_config(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "fg-env")
    config = bus_options.bus_config_from_namespace(_parse([]))
    assert (config["interface"], config["channel"]) == ("virtual", "fg-env")


def test_no_interface_anywhere(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_CONFIG", "CAN_BITRATE"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setattr(can, "rc", {})
    monkeypatch.setattr("can.util.CONFIG_FILES", [])
    with pytest.raises(BusConfigError, match="-i/--interface"):
        bus_options.bus_config_from_namespace(_parse([]))


def _parse_node(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    bus_options.add_bus_arguments(parser)
    bus_options.add_node_arguments(parser)
    return parser.parse_args(argv)


@pytest.fixture
def no_can_config(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Path:
    """No python-can configuration but a config file the test may write (returned)."""
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_CONFIG", "CAN_BITRATE"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(can, "rc", {})
    canrc = tmp_path / "canrc"
    monkeypatch.setattr("can.util.CONFIG_FILES", [str(canrc)])
    return canrc


def test_node_options_flags_then_config_then_host_default(
    monkeypatch: pytest.MonkeyPatch, no_can_config: Path
) -> None:
    from fieldgrid.protocol.node import DEFAULT_ADDRESS, NodeOptions

    assert f"0x{DEFAULT_ADDRESS:02X}" == bus_options.DEFAULT_ADDRESS_TEXT
    bare = ["-i", "virtual", "-c", "fg-node"]
    assert bus_options.node_options_from_namespace(_parse_node(bare)) == NodeOptions()
    no_can_config.write_text(
        "[default]\nfieldgrid_identity = 1234\nfieldgrid_address = 0xB0\n"
        "fieldgrid_arbitrary_address = false\n"
    )
    from_file = bus_options.node_options_from_namespace(_parse_node(bare))
    assert from_file == NodeOptions(1234, 0xB0, False)
    monkeypatch.setenv("CAN_CONFIG", '{"fieldgrid_identity": 99}')  # the environment wins
    assert bus_options.node_options_from_namespace(_parse_node(bare)).identity == 99
    flags = _parse_node([*bare, "--identity", "17", "--address", "0xA3", "--fixed-address"])
    assert bus_options.node_options_from_namespace(flags) == NodeOptions(17, 0xA3, False)
    config = bus_options.bus_config_from_namespace(flags)
    assert not set(config) & set(bus_options.NODE_KEYS)  # never passed to the bus
    assert config["interface"] == "virtual"


@pytest.mark.parametrize(
    ("config", "message"),
    [
        ('{"fieldgrid_identity": "seven"}', "fieldgrid_identity = 'seven' is not a number"),
        ('{"fieldgrid_identity": 2097152}', "gateway node: identity 2097152 must be 0..2097151"),
        ('{"fieldgrid_address": 254}', "gateway node: address 254 must be 0..253"),
        ('{"fieldgrid_arbitrary_address": "maybe"}', "fieldgrid_arbitrary_address = 'maybe'"),
    ],
)
def test_bad_node_config_is_one_line(
    monkeypatch: pytest.MonkeyPatch, no_can_config: Path, config: str, message: str
) -> None:
    monkeypatch.setenv("CAN_CONFIG", config)
    with pytest.raises(BusConfigError, match=message.replace("(", r"\(")):
        bus_options.node_options_from_namespace(_parse_node(["-i", "virtual"]))


NETNS_PROBE = textwrap.dedent(
    """
    import can
    from fieldgrid.protocol.bus import open_bus
    a = open_bus({"interface": "udp_multicast"})
    b = open_bus({"interface": "udp_multicast"})
    msg = can.Message(arbitration_id=0x18FF1080, data=b"hello")
    a.send(msg)
    got_b = b.recv(1.0)
    got_a = a.recv(0.3)           # our own echo: dropped
    b.send(msg)                   # identical frame from another bus: passes
    got_a2 = a.recv(1.0)
    print(got_b is not None, got_a is None, got_a2 is not None)
    a.shutdown(); b.shutdown()
    """
)


@pytest.mark.skipif(shutil.which("unshare") is None, reason="needs util-linux unshare")
def test_udp_multicast_in_a_private_namespace() -> None:
    """Real udp_multicast, but only inside a new lo-only network namespace."""
    script = (
        "ip link set lo up && ip link set lo multicast on && "
        'ip route add 224.0.0.0/4 dev lo && exec "$@"'
    )
    src = str(Path(fieldgrid.__file__).resolve().parents[1])
    result = subprocess.run(
        ["unshare", "-rn", "sh", "-c", script, "sh", sys.executable, "-c", NETNS_PROBE],
        capture_output=True,
        text=True,
        timeout=30,
        env={"PYTHONPATH": src, "PATH": "/usr/sbin:/usr/bin:/sbin:/bin"},
        check=False,
    )
    if result.returncode != 0 and "unshare" in result.stderr:
        pytest.skip(f"cannot make a network namespace here: {result.stderr.strip()}")
    assert result.returncode == 0, result.stderr
    assert result.stdout.split() == ["True", "True", "True"]
