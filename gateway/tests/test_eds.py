"""The shipped EDS loads with the canopen library and describes the ECU's dictionary."""

from __future__ import annotations

import canopen
import pytest
from canopen.objectdictionary import ODArray, ODRecord, ODVariable, datatypes

from fieldgrid.protocol.eds import LIVE_INDEX, UNLOCK_INDEX, eds_path


@pytest.fixture(scope="module")
def od() -> canopen.ObjectDictionary:
    return canopen.import_od(str(eds_path()), node_id=16)


def record(od: canopen.ObjectDictionary, key: int | str) -> ODRecord:
    r = od[key]
    assert isinstance(r, ODRecord)
    return r


def variable(od: canopen.ObjectDictionary, key: int) -> ODVariable:
    v = od[key]
    assert isinstance(v, ODVariable)
    return v


def test_identity_and_communication_objects(od: canopen.ObjectDictionary) -> None:
    assert od.device_information.product_name == "fieldgridd"
    assert od.device_information.vendor_number == 0
    identity = record(od, 0x1018)
    assert identity[1].default == 0  # vendor id: none assigned
    assert identity[2].default == 0x46470001
    assert identity[3].default == od.device_information.revision_number
    assert variable(od, 0x1000).data_type == datatypes.UNSIGNED32
    assert variable(od, 0x1001).data_type == datatypes.UNSIGNED8
    assert isinstance(od[0x1003], ODArray)
    assert variable(od, 0x1017).default == 1000


def test_every_configuration_object_is_writable_and_named_after_its_key(
        od: canopen.ObjectDictionary) -> None:
    keys = []
    for index in range(0x2000, 0x2100):
        if index not in od:
            continue
        section = record(od, index)
        for sub, var in section.items():
            if sub == 0:
                assert var.default == max(section.subindices)
                continue
            assert var.access_type == "rw"
            assert var.name.split(".")[0] in section.name
            assert "Takes effect at the next start." in var.description
            keys.append(var.name)
    assert len(keys) == len(set(keys)) > 150
    speed = record(od, "Configuration [pose]")["pose.max_speed_mps"]
    assert (speed.data_type, speed.default, speed.unit) == (datatypes.REAL64, 20.0, "m/s")
    node_id = record(od, "Configuration [canopen]")["canopen.node_id"]
    assert (node_id.data_type, node_id.min, node_id.max) == (datatypes.UNSIGNED32, 1, 127)
    source = record(od, "Configuration [ingest]")["ingest.speed_source_address"]
    assert (source.data_type, source.min, source.max) == (datatypes.INTEGER32, -1, 253)


def test_live_figures_and_the_lock(od: canopen.ObjectDictionary) -> None:
    live = record(od, LIVE_INDEX)
    assert live["Processed area"].data_type == datatypes.REAL64
    assert all(v.access_type == "ro" for v in live.values())
    lock = record(od, UNLOCK_INDEX)
    assert lock["Unlock key"].access_type == "wo"
    assert lock["Restart required"].data_type == datatypes.BOOLEAN
