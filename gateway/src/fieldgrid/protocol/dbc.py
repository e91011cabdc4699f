"""Locate the fieldgrid DBC (the single source of truth for every single-frame message).

Search order of :func:`dbc_path`:

1. the environment variable ``FIELDGRID_DBC`` (must name an existing file);
2. package data ``fieldgrid/data/fieldgrid.dbc`` (present in a built wheel);
3. walking up from this source file to a folder holding ``dbc/fieldgrid.dbc``
   (a source checkout or an editable install).
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

from fieldgrid.errors import DbcNotFoundError

ENV_VAR = "FIELDGRID_DBC"
DBC_NAME = "fieldgrid.dbc"


def _package_data() -> Path | None:
    try:
        candidate = resources.files("fieldgrid").joinpath("data", DBC_NAME)
    except (ModuleNotFoundError, FileNotFoundError):  # pragma: no cover - broken install
        return None
    if candidate.is_file():
        return Path(str(candidate))
    return None


def _source_tree(start: Path) -> Path | None:
    for folder in start.resolve().parents:
        candidate = folder / "dbc" / DBC_NAME
        if candidate.is_file():
            return candidate
    return None


def dbc_path() -> Path:
    """Return the path of the fieldgrid DBC.

    Cost: a few ``stat`` calls.

    Raises:
        DbcNotFoundError: ``FIELDGRID_DBC`` names a missing file, or no DBC was found in the
            package data nor in a parent folder of the source file.
    """
    override = os.environ.get(ENV_VAR)
    if override:
        path = Path(override)
        if not path.is_file():
            raise DbcNotFoundError(f"{ENV_VAR}={override!r} is not a file")
        return path
    found = _package_data() or _source_tree(Path(__file__))
    if found is None:
        raise DbcNotFoundError(
            f"{DBC_NAME} not found in the package data nor above {Path(__file__).parent}; "
            f"set {ENV_VAR}=/path/to/{DBC_NAME}"
        )
    return found
