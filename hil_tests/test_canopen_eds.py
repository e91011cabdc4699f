"""The shipped EDS against the firmware: byte for byte what `fieldgridd --print-eds` writes, and
through the canopen library one object per key of the configuration reference, with the key's
type and range (docs/canopen.md)."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import canopen
from canopen.objectdictionary import ODRecord, ODVariable, datatypes

from fieldgrid.protocol.eds import eds_path

KIND_TYPES = {
    "float": {datatypes.REAL64},
    "integer": {datatypes.INTEGER32, datatypes.UNSIGNED32},
    "bool": {datatypes.BOOLEAN},
    "string": {datatypes.VISIBLE_STRING},
    "array of float": {datatypes.VISIBLE_STRING},
}


def test_shipped_eds_is_the_firmwares(daemon_binary: Path) -> None:
    generated = subprocess.run([str(daemon_binary), "--print-eds"], check=True,
                               capture_output=True, text=True).stdout
    assert eds_path().read_text() == generated, "run tools/gen_docs.py"


def test_every_configuration_key_is_an_object_of_its_type(daemon_binary: Path) -> None:
    reference = subprocess.run([str(daemon_binary), "--print-config-reference"], check=True,
                               capture_output=True, text=True).stdout
    top_level = reference.split("\n\n")[0]  # the keys' table; the arrays of tables follow
    rows = re.findall(r"^\| `([a-z0-9_.]+)` \| ([a-z ]+) \| `[^`]*` \| ([^|]*) \|", top_level,
                      re.MULTILINE)
    assert len(rows) > 150
    od = canopen.import_od(str(eds_path()), node_id=16)
    objects: dict[str, ODVariable] = {}
    for index in range(0x2000, 0x2100):
        section = od.get(index)
        if isinstance(section, ODRecord):
            objects.update({v.name: v for sub, v in section.items() if sub != 0})
    assert sorted(objects) == sorted(key for key, _, _ in rows)
    for key, kind, allowed in rows:
        var = objects[key]
        assert var.data_type in KIND_TYPES[kind], key
        if kind == "integer":  # the canopen library reads integer limits only
            limits = re.match(r"(-?\d+) \.\. (-?\d+)", allowed)
            assert limits is not None, key
            assert (var.min, var.max) == (int(limits[1]), int(limits[2])), key
