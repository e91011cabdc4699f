"""`fieldgrid config` against a stand-in ECU: a canopen LocalNode from the shipped EDS on a
python-can virtual bus, whose write callback refuses like the ECU (locked or moving 0x08000022,
above / below the range 0x06090031 / 0x06090032) and whose 2F00h sub 3 reads true after an
accepted write."""

from __future__ import annotations

import itertools
import struct
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import canopen
import pytest
from canopen.objectdictionary import ODVariable
from canopen.sdo.base import SdoRecord
from canopen.sdo.server import SdoServer

from fieldgrid.cli import main
from fieldgrid.protocol import config_node
from fieldgrid.protocol.config_objects import config_keys, flatten
from fieldgrid.protocol.eds import UNLOCK_INDEX, UNLOCK_KEY, eds_path

_channels = itertools.count()


class StandIn:
    """The ECU's SDO server as far as the gateway sees it."""

    def __init__(self, channel: str, node_id: int = 16) -> None:
        self.channel = channel
        self.network = canopen.Network()
        self.network.connect(interface="virtual", channel=channel)
        self.node = self.network.create_node(node_id, str(eds_path()))
        self.keys = {(k.index, k.subindex): k for k in config_keys().values()}
        self.unlocked = False
        self.moving = False
        self.accepted: list[str] = []
        self.unlocks = 0
        self.node.add_write_callback(self.on_write)  # type: ignore[no-untyped-call]
        self.node.add_read_callback(self.on_read)  # type: ignore[no-untyped-call]
        self.node.sdo.init_upload = self.init_upload  # type: ignore[method-assign]

    def init_upload(self, request: bytes) -> None:
        """As the ECU: an empty value (a string key left empty) is a segmented upload of 0
        bytes, where canopen's server aborts with 0x08000024."""
        server = self.node.sdo
        _, index, subindex = struct.unpack_from("<BHB", request)
        if self.node.get_data(index, subindex, check_readable=True):
            SdoServer.init_upload(server, request)  # type: ignore[no-untyped-call]
            return
        server._index, server._subindex = index, subindex
        server._buffer, server._toggle = bytearray(), 0
        server.send_response(  # type: ignore[no-untyped-call]
            struct.pack("<BHBL", 0x41, index, subindex, 0))

    def on_write(self, index: int, subindex: int, od: ODVariable, data: bytes) -> None:
        if (index, subindex) == (UNLOCK_INDEX, 1):
            self.unlocked = od.decode_raw(data) == UNLOCK_KEY
            self.unlocks += 1
            if not self.unlocked:
                raise canopen.SdoAbortedError(0x06090030)
            return
        key = self.keys[(index, subindex)]
        if not self.unlocked or self.moving:
            raise canopen.SdoAbortedError(0x08000022)
        value = od.decode_raw(data)
        if isinstance(value, int | float):
            if key.high is not None and value > key.high:
                raise canopen.SdoAbortedError(0x06090031)
            if key.low is not None and value < key.low:
                raise canopen.SdoAbortedError(0x06090032)
        self.accepted.append(key.key)

    def on_read(self, index: int, subindex: int, od: ODVariable) -> Any:
        if (index, subindex) == (UNLOCK_INDEX, 3):
            return bool(self.accepted)
        return None

    def value(self, name: str) -> Any:
        key = config_keys()[name]
        record = self.node.sdo[key.index]
        assert isinstance(record, SdoRecord)
        return record[key.subindex].raw


@pytest.fixture
def ecu() -> Iterator[StandIn]:
    stand_in = StandIn(f"fieldgrid-config-{next(_channels)}")
    yield stand_in
    stand_in.network.disconnect()


def config(ecu: StandIn, *args: str, node_id: int = 16, timeout: float = 1.0) -> int:
    return main(["config", *args, "-i", "virtual", "-c", ecu.channel,
                 "--node-id", str(node_id), "--timeout", str(timeout)])


def test_get_prints_values_with_units_and_tables(ecu: StandIn,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    assert config(ecu, "get", "pose.max_speed_mps", "lidar.model", "j1939.name") == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "pose.max_speed_mps = 20.0 m/s"
    assert out[1] == 'lidar.model = "full"'
    assert "j1939.name.identity_number = " in out[2]
    assert all(line.startswith("j1939.name.") for line in out[2:])
    assert config(ecu, "get", "pose.origin_latitude_deg", "implement.section_widths_m") == 0
    assert capsys.readouterr().out.splitlines() == [
        "pose.origin_latitude_deg = unset", "implement.section_widths_m = [" +
        ", ".join(["1.5"] * 8) + "] m"]


def test_an_unknown_key_is_a_clear_error_before_the_bus(capsys: pytest.CaptureFixture[str]
                                                        ) -> None:
    assert main(["config", "get", "pose.max_sped", "-i", "virtual", "-c", "nobody"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("fieldgrid config: error: pose.max_sped: no such configuration key")


def test_set_unlocks_writes_and_says_a_restart_is_needed(
        ecu: StandIn, capsys: pytest.CaptureFixture[str]) -> None:
    assert config(ecu, "set", "pose.max_speed_mps=12.5", "lidar.model=full",
                  "implement.section_widths_m=[3, 3]") == 0
    out = capsys.readouterr().out.splitlines()
    assert out == ["pose.max_speed_mps = 12.5 m/s: accepted", 'lidar.model = "full": accepted',
                   "implement.section_widths_m = [3.0, 3.0] m: accepted",
                   "restart needed: the ECU runs the old values until fieldgridd restarts "
                   "(systemctl restart fieldgridd when parked)"]
    assert ecu.value("pose.max_speed_mps") == 12.5
    assert ecu.value("implement.section_widths_m") == "[3.0, 3.0]"


def test_set_reports_each_refusal_in_words(ecu: StandIn,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    assert config(ecu, "set", "pose.max_speed_mps=50", "pose.speed_timeout_ms=99",
                  "cycle.period_ms=40") == 1
    out = capsys.readouterr().out.splitlines()
    assert out[0] == ("pose.max_speed_mps = 50.0 m/s: refused: 0x06090031 value too high "
                      "(allowed 0.5 .. 40 m/s)")
    assert out[1] == ("pose.speed_timeout_ms = 99 ms: refused: 0x06090032 value too low "
                      "(allowed 100 .. 10000 ms)")
    assert out[2].endswith(": accepted")
    assert ecu.value("pose.max_speed_mps") == 20.0
    ecu.moving = True
    assert config(ecu, "set", "pose.max_speed_mps=10") == 1
    assert capsys.readouterr().out.splitlines() == [
        "pose.max_speed_mps = 10.0 m/s: refused: 0x08000022 refused while the machine moves "
        "or the configuration is locked"]
    assert ecu.value("pose.max_speed_mps") == 20.0


def test_set_checks_kinds_before_anything_is_written(
        ecu: StandIn, capsys: pytest.CaptureFixture[str]) -> None:
    for bad in ("pose.max_speed_mps=fast", "canopen.enabled=2", "cycle.period_ms=1.5",
                "canopen.node_id=-1", "pose.max_speed_mps", "pose=1"):
        assert config(ecu, "set", "lidar.model=full", bad) == 1, bad
        assert "error: " in capsys.readouterr().err
    assert ecu.accepted == []
    assert not ecu.unlocked


def test_no_node_is_a_clear_error_naming_node_and_bus(
        ecu: StandIn, capsys: pytest.CaptureFixture[str]) -> None:
    assert config(ecu, "get", "pose.max_speed_mps", node_id=17, timeout=0.2) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"fieldgrid config: error: no answer from CANopen node 17 on bus "
                          f"virtual {ecu.channel}")
    assert "Traceback" not in err


def _dump(ecu: StandIn, tmp_path: Path, *extra: str) -> dict[str, Any]:
    out = tmp_path / "dump.toml"
    assert config(ecu, "dump", "-o", str(out), *extra) == 0
    return tomllib.loads(out.read_text())


def test_dump_writes_every_key_as_toml_and_round_trips(ecu: StandIn, tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    keys = config_keys()
    dumped = _dump(ecu, tmp_path)
    text = (tmp_path / "dump.toml").read_text()
    assert "# Not in the ECU's object dictionary" in text
    assert "[[grid.layers]]" in text
    flat = flatten(dumped)
    unset = {k for k in keys if k.startswith("pose.origin_l") or keys[k].empty_unset}
    assert "gpio.chip" in unset  # "" is unset: the daemon refuses gpio.chip = ""
    assert set(flat) == set(keys) - unset
    assert dumped["pose"]["max_speed_mps"] == 20.0
    assert dumped["implement"]["section_widths_m"] == [1.5] * 8
    assert isinstance(dumped["j1939"]["name"], dict)
    for name, value in flat.items():
        assert keys[name].check(value) == value
    # the file the dump wrote compares equal, a changed value differs
    assert config(ecu, "diff", str(tmp_path / "dump.toml")) == 0
    assert config(ecu, "load", str(tmp_path / "dump.toml")) == 0
    assert capsys.readouterr().out.startswith("nothing to write")
    assert ecu.accepted == []
    changed = tmp_path / "changed.toml"
    changed.write_text(text.replace("max_speed_mps = 20.0", "max_speed_mps = 12.5"))
    assert config(ecu, "diff", str(changed)) == 1
    assert capsys.readouterr().out == (
        "pose.max_speed_mps: ECU 20.0 m/s, changed.toml 12.5 m/s\n")


def test_dump_takes_the_arrays_of_tables_from_a_base_file(ecu: StandIn, tmp_path: Path) -> None:
    base = tmp_path / "base.toml"
    base.write_text('[pose]\nmax_speed_mps = 3.0\n\n[[grid.layers]]\nname = "processed"\n'
                    'kind = "log_odds"\n\n[[grid.layers]]\nname = "crop"\nkind = "log_odds"\n')
    dumped = _dump(ecu, tmp_path, "--base", str(base))
    assert dumped["grid"]["layers"] == [{"name": "processed", "kind": "log_odds"},
                                        {"name": "crop", "kind": "log_odds"}]
    assert dumped["pose"]["max_speed_mps"] == 20.0  # the ECU's value, not the base's
    assert "# Not in the ECU's object dictionary" not in (tmp_path / "dump.toml").read_text()


def test_load_writes_what_differs_and_stops_at_the_first_refusal(
        ecu: StandIn, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    good = tmp_path / "good.toml"
    good.write_text("[pose]\nmax_speed_mps = 12.5\nspeed_timeout_ms = 500\n"
                    "[cycle]\nperiod_ms = 40\n[[grid.layers]]\nname = \"processed\"\n")
    assert config(ecu, "load", str(good)) == 0
    out = capsys.readouterr().out
    assert "[1/2] pose.max_speed_mps = 12.5 m/s: accepted" in out
    assert "[2/2] cycle.period_ms = 40 ms: accepted" in out
    assert "restart needed" in out
    assert ecu.accepted == ["pose.max_speed_mps", "cycle.period_ms"]
    assert config(ecu, "load", str(good)) == 0
    assert capsys.readouterr().out.startswith("nothing to write")

    ecu.accepted.clear()
    ecu.moving = True
    good.write_text("[pose]\nmax_speed_mps = 10.0\n[cycle]\nperiod_ms = 50\n")
    assert config(ecu, "load", str(good)) == 1
    captured = capsys.readouterr()
    assert "[1/2] pose.max_speed_mps = 10.0 m/s: refused: 0x08000022" in captured.out
    assert "cycle.period_ms" not in captured.out
    assert captured.err == ("fieldgrid config: error: load stopped at pose.max_speed_mps, "
                            "refused: 0x08000022 refused while the machine moves or the "
                            "configuration is locked; 0 keys written before it stay written, "
                            "1 not written\n")
    assert ecu.value("cycle.period_ms") == 40


def test_load_checks_the_whole_file_before_the_first_write(
        ecu: StandIn, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    for text, words in (
            ("[pose]\nmax_speed_mps = 12.5\nspeed_timeout_ms = 20000\n",
             "pose.speed_timeout_ms = 20000: value too high (allowed 100 .. 10000 ms)"),
            ("[pose]\nmax_speed_mps = 12.5\nmax_sped = 3\n",
             "not in the ECU's dictionary: pose.max_sped"),
            ("[pose\n", "not a TOML file")):
        bad.write_text(text)
        assert config(ecu, "load", str(bad)) == 1
        assert words in capsys.readouterr().err
    assert ecu.accepted == []


def test_a_node_of_another_product_is_not_taken_for_the_ecu(
        ecu: StandIn, capsys: pytest.CaptureFixture[str]) -> None:
    ecu.node.data_store.setdefault(0x1018, {})[2] = (0x12345678).to_bytes(4, "little")
    assert config(ecu, "set", "pose.max_speed_mps=12.5") == 1
    assert capsys.readouterr().err == (
        f"fieldgrid config: error: node 16 on bus virtual {ecu.channel} is not a fieldgrid "
        "ECU (product code 0x12345678, not 0x46470001); check --node-id\n")
    assert ecu.accepted == []


def test_a_long_write_renews_the_unlock(ecu: StandIn, tmp_path: Path,
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(config_node, "UNLOCK_REFRESH_S", 0.0)
    assert config(ecu, "set", "pose.max_speed_mps=12.5", "cycle.period_ms=40") == 0
    assert ecu.unlocks == 3  # the first, then before each write
