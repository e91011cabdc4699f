"""`fieldgrid config sensor EDS`: the [[canopen.sensors]] table from a sensor's EDS, offline.

On the two shipped EDS files, and on variants of them written to tmp_path. The expected
mappings are read from the EDS text with configparser, not through canopen."""

from __future__ import annotations

import configparser
import tomllib
from pathlib import Path
from typing import Any

import pytest

from fieldgrid.cli import main
from fieldgrid.sim.canopen_sensors import eds_path


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(["config", "sensor", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def _table(out: str) -> dict[str, Any]:
    sensors = tomllib.loads(out)["canopen"]["sensors"]
    assert len(sensors) == 1
    table: dict[str, Any] = sensors[0]
    return table


def _read(path: Path) -> configparser.ConfigParser:
    eds = configparser.ConfigParser(interpolation=None)
    eds.optionxform = str  # type: ignore[assignment,method-assign]
    eds.read(path, encoding="utf-8")
    return eds


def _mapping(path: Path, section: str = "1A00") -> list[int]:
    eds = _read(path)
    count = int(eds[f"{section}sub0"]["DefaultValue"], 0)
    return [int(eds[f"{section}sub{k}"]["DefaultValue"], 0) for k in range(1, count + 1)]


def _variant(tmp_path: Path, name: str, changes: dict[str, dict[str, str]],
             drop: tuple[str, ...] = ()) -> Path:
    """A copy of the shipped EDS ``name`` with sections dropped and entries set or added."""
    eds = _read(eds_path(name))
    for section in drop:
        eds.remove_section(section)
    for section, values in changes.items():
        if not eds.has_section(section):
            eds.add_section(section)
        for key, value in values.items():
            eds[section][key] = value
    out = tmp_path / f"variant-{name}"
    with out.open("w", encoding="utf-8") as f:
        eds.write(f, space_around_delimiters=False)
    return out


def _entry(name: str, value: str, data_type: str = "0x0007") -> dict[str, str]:
    return {"ParameterName": name, "ObjectType": "0x7", "DataType": data_type,
            "AccessType": "rw", "DefaultValue": value, "PDOMapping": "0"}


def test_the_inclinometer_eds_gives_its_table(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _run(capsys, str(eds_path("inclinometer.eds")), "--node-id", "32")
    assert (code, err) == (0, "")
    assert out.startswith("# from inclinometer.eds: fieldgrid inclinometer (CiA 410), "
                          "TPDO1 COB-ID 0x1A0\n")
    table = _table(out)
    assert table == {
        "node_id": 32,
        "kind": "inclinometer",  # 1000h = 0x0002019A, profile 410
        "mapping": _mapping(eds_path("inclinometer.eds")),
        "resolution_deg": 0.01,  # 6000h = 10
        "heartbeat_timeout_ms": 300,  # 3 x 1017h = 100 ms
    }
    assert table["mapping"] == [0x60100010, 0x60200010]
    assert "tpdo_cob_id" not in out  # 0x180 + 32: the default
    assert "mapping = [0x60100010, 0x60200010]   # 6010h Slope long16, 6020h Slope lateral16" \
        in out.splitlines()


def test_the_distance_eds_gives_its_table_with_a_note_on_the_scale(
        capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _run(capsys, str(eds_path("distance.eds")), "--node-id", "33",
                          "--ultrasonic-sensor", "2")
    assert (code, err) == (0, "")
    table = _table(out)
    assert table == {
        "node_id": 33,
        "kind": "distance",  # 1000h = 0x00000194, profile 404
        "mapping": _mapping(eds_path("distance.eds")),
        "ultrasonic_sensor": 2,
        "heartbeat_timeout_ms": 300,
    }
    assert table["mapping"] == [0x91300120]
    note = next(line for line in out.splitlines() if "distance_scale_m" in line)
    assert note.startswith("#")  # left at its default
    assert "9130h:01 AI input PV 1" in note
    assert "INTEGER32" in note


def test_options_override_the_eds(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _variant(tmp_path, "distance.eds", {
        "1A00sub1": {"DefaultValue": "0x20000020"},
        "2000": {**_entry("Distance mm", "0", "0x0004"), "PDOMapping": "1"},
    })
    code, out, err = _run(capsys, str(path), "--node-id", "40", "--distance-object", "2000:0",
                          "--heartbeat-timeout-ms", "0")
    assert (code, err) == (0, "")
    table = _table(out)
    assert (table["distance_index"], table["distance_subindex"]) == (0x2000, 0)
    assert table["heartbeat_timeout_ms"] == 0
    assert "2000h Distance mm (INTEGER32)" in out


def test_a_tpdo2_on_nodeid_plus_0x280_gives_its_cob_id(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _variant(tmp_path, "inclinometer.eds", {
        "1801": {"ParameterName": "TPDO2 communication parameter", "ObjectType": "0x9",
                 "SubNumber": "0x2"},
        "1801sub0": {**_entry("Highest sub-index supported", "1", "0x0005"),
                     "AccessType": "const"},
        "1801sub1": _entry("COB-ID used by TPDO", "$NODEID+0x280"),
        "1A01": {"ParameterName": "TPDO2 mapping parameter", "ObjectType": "0x9",
                 "SubNumber": "0x3"},
        "1A01sub0": _entry("Number of mapped objects", "2", "0x0005"),
        "1A01sub1": _entry("Mapped object 1", "0x60200010"),
        "1A01sub2": _entry("Mapped object 2", "0x60100010"),
        "1017": {"DefaultValue": "0"},
    }, drop=("6000",))
    code, out, err = _run(capsys, str(path), "--node-id", "5", "--tpdo", "2")
    assert (code, err) == (0, "")
    table = _table(out)
    assert table["tpdo_cob_id"] == 0x285
    assert "tpdo_cob_id = 0x285" in out
    assert "TPDO2 COB-ID 0x285" in out
    assert table["mapping"] == _mapping(path, "1A01") == [0x60200010, 0x60100010]
    assert "resolution_deg" not in table  # no 6000h: the firmware's default
    assert "heartbeat_timeout_ms" not in table  # 1017h = 0: no heartbeat to watch


def _error(capsys: pytest.CaptureFixture[str], path: Path, *argv: str) -> str:
    code, out, err = _run(capsys, str(path), "--node-id", "32", *argv)
    assert code == 2
    assert out == ""  # no table
    assert err.startswith("fieldgrid config sensor: error: ")
    return err


def test_a_disabled_tpdo_is_an_error(tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    path = _variant(tmp_path, "inclinometer.eds",
                    {"1800sub1": {"DefaultValue": "$NODEID+0x80000180"}})
    err = _error(capsys, path)
    assert "TPDO 1 is disabled in the EDS (COB-ID bit 31)" in err


def test_an_inclinometer_mapping_one_slope_is_an_error_naming_what_it_maps(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _variant(tmp_path, "inclinometer.eds", {"1A00sub0": {"DefaultValue": "1"}},
                    drop=("1A00sub2",))
    err = _error(capsys, path)
    assert "TPDO1 (1A00h) maps 6010h Slope long16 (16 bits)" in err
    assert "6010h and 6020h (16 bit) or 6110h and 6120h (32 bit)" in err


def test_a_distance_mapped_as_8_bits_is_an_error(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    path = _variant(tmp_path, "distance.eds", {"1A00sub1": {"DefaultValue": "0x91300108"}})
    err = _error(capsys, path)
    assert "9130h:01 AI input PV 1 is mapped as 8 bits" in err
    assert "16 or 32 bits" in err


def test_an_unknown_profile_needs_kind(tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    path = _variant(tmp_path, "distance.eds", {"1000": {"DefaultValue": "0x00000191"}})
    err = _error(capsys, path)
    assert "device profile 401" in err
    assert "pass --kind" in err
    code, out, _ = _run(capsys, str(path), "--node-id", "32", "--kind", "distance")
    assert code == 0
    assert _table(out)["kind"] == "distance"
    assert "(CiA 401)" in out.splitlines()[0]


def test_a_missing_mapping_object_is_an_error_naming_it(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _variant(tmp_path, "inclinometer.eds", {},
                    drop=("1A00", "1A00sub0", "1A00sub1", "1A00sub2"))
    err = _error(capsys, path)
    assert "inclinometer.eds has no 1A00h (TPDO1 mapping parameter" in err


def test_a_missing_eds_is_an_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    err = _error(capsys, tmp_path / "none.eds")
    assert "none.eds" in err


def test_a_tpdo_without_the_slopes_names_the_tpdo_that_has_them(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _variant(tmp_path, "inclinometer.eds", {
        "1A00sub1": {"DefaultValue": "0x10010008"},  # 1001h Error register
        "1A00sub0": {"DefaultValue": "1"},
        "1801": {"ParameterName": "TPDO2 communication parameter", "ObjectType": "0x9",
                 "SubNumber": "0x2"},
        "1801sub1": _entry("COB-ID used by TPDO", "$NODEID+0x280"),
        "1A01": {"ParameterName": "TPDO2 mapping parameter", "ObjectType": "0x9",
                 "SubNumber": "0x3"},
        "1A01sub0": _entry("Number of mapped objects", "2", "0x0005"),
        "1A01sub1": _entry("Mapped object 1", "0x60100010"),
        "1A01sub2": _entry("Mapped object 2", "0x60200010"),
    }, drop=("1A00sub2",))
    err = _error(capsys, path)
    assert "TPDO1 (1A00h) maps 1001h Error register (8 bits)" in err
    assert "TPDO2 does: pass --tpdo 2" in err
