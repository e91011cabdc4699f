"""Hatch build hook: ship the repository's DBC inside the package.

The DBC lives once, in the repository's ``dbc/`` folder. From a source tree it is
``../dbc/fieldgrid.dbc``; an sdist carries it as ``dbc/fieldgrid.dbc`` so that a wheel built
from the sdist (``python -m build``) finds it too. Wheels get it as
``fieldgrid/data/fieldgrid.dbc`` (see ``fieldgrid.protocol.dbc.dbc_path``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hatchling.builders.hooks.plugin.interface import BuildHookInterface


class DbcBuildHook(BuildHookInterface):  # type: ignore[misc]
    """Force-include the DBC from wherever this build finds it."""

    PLUGIN_NAME = "custom"

    def initialize(self, version: str, build_data: dict[str, Any]) -> None:
        """Add the DBC to the wheel or sdist. Raises FileNotFoundError if there is none."""
        if version == "editable":
            return  # an editable install reads ../dbc directly
        root = Path(self.root)
        for candidate in (root.parent / "dbc" / "fieldgrid.dbc", root / "dbc" / "fieldgrid.dbc"):
            if candidate.is_file():
                break
        else:
            raise FileNotFoundError(f"fieldgrid.dbc not found in {root.parent / 'dbc'} or {root}")
        target = (
            "fieldgrid/data/fieldgrid.dbc" if self.target_name == "wheel" else "dbc/fieldgrid.dbc"
        )
        build_data["force_include"][str(candidate)] = target
