"""The package's layout: the import graph between fieldgrid modules, and what `--help` loads.

Import graph. Every ``import`` / ``from ... import`` of a fieldgrid module counts, at module
level and inside functions alike (a deferred import is still a dependency: the old
monitor <-> tui circle went through one), except under ``if TYPE_CHECKING:`` (never run).
``from pkg import name`` is an edge to ``pkg.name`` when that is a module, else to ``pkg``.
The subcommands that :mod:`fieldgrid.cli` imports by name (``SUBCOMMANDS``) count as its
imports. The graph must have no cycle, and every edge must follow the layers:

    base (fieldgrid, errors, area)  <-  protocol  <-  sim
                                    <-  protocol  <-  operator     (operator never sim)
                                    <-  protocol  <-  maps         (tiles, prior import)
                                    <-  protocol  <-  isobus       (the VT object pool)
    commands -> base, protocol, sim, operator, maps, isobus;  cli / __main__ -> base, commands

so nothing but the entry point imports the commands.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

import fieldgrid
from fieldgrid.cli import SUBCOMMANDS

PACKAGE = Path(fieldgrid.__file__).resolve().parent
SRC = PACKAGE.parent

LAYERS = {
    "base": ("fieldgrid", "fieldgrid.errors", "fieldgrid.area"),
    "protocol": ("fieldgrid.protocol",),
    "sim": ("fieldgrid.sim",),
    "operator": ("fieldgrid.operator",),
    "maps": ("fieldgrid.maps",),
    "isobus": ("fieldgrid.isobus",),
    "commands": ("fieldgrid.commands",),
    "entry": ("fieldgrid.cli", "fieldgrid.__main__"),
}
"""Each module's layer: the module itself or the package it is in."""
ALLOWED = {
    "base": {"base"},
    "protocol": {"base", "protocol"},
    "sim": {"base", "protocol", "sim"},
    "operator": {"base", "protocol", "operator"},
    "maps": {"base", "protocol", "maps"},
    "isobus": {"base", "protocol", "isobus"},
    "commands": {"base", "protocol", "sim", "operator", "maps", "isobus", "commands"},
    "entry": {"base", "commands", "entry"},
}
"""The layers a layer may import."""


def _module_names() -> dict[str, Path]:
    names = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(SRC).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        names[".".join(parts)] = path
    return names


MODULES = _module_names()


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(tree: ast.AST, module: str) -> set[str]:
    """The fieldgrid modules ``tree`` imports (see the module docstring for what counts)."""
    found: set[str] = set()
    package = module if MODULES[module].name == "__init__.py" else module.rpartition(".")[0]

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node):
            for statement in node.orelse:
                visit(statement)
            return
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                base = f"{anchor}.{base}" if base else anchor
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                found.add(sub if sub in MODULES else base)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return {name for name in found if name in MODULES}


def import_graph() -> dict[str, set[str]]:
    """Module -> the fieldgrid modules it imports."""
    graph = {
        name: _imports(ast.parse(path.read_text(encoding="utf-8")), name)
        for name, path in MODULES.items()
    }
    graph["fieldgrid.cli"] |= set(SUBCOMMANDS)
    return graph


def layer_of(module: str) -> str | None:
    """The layer ``module`` belongs to, None for a module no layer claims."""
    for layer, prefixes in LAYERS.items():
        for prefix in prefixes:
            if module == prefix or (prefix != "fieldgrid" and module.startswith(prefix + ".")):
                return layer
    return None


def test_the_graph_sees_deferred_imports() -> None:
    graph = import_graph()
    assert "fieldgrid.operator.tui" in graph["fieldgrid.commands.monitor"]  # inside a function
    assert "fieldgrid.commands.sim" in graph["fieldgrid.cli"]  # by name, SUBCOMMANDS
    assert "fieldgrid.protocol.j1939" in graph["fieldgrid.sim.tractor"]  # from pkg import mod


def test_every_module_has_a_layer() -> None:
    assert [m for m in MODULES if layer_of(m) is None] == []


def test_no_import_cycle() -> None:
    graph = import_graph()
    cycles: list[list[str]] = []
    state: dict[str, str] = {}  # "open" while on the path, "done" after
    path: list[str] = []

    def visit(module: str) -> None:
        state[module] = "open"
        path.append(module)
        for target in sorted(graph[module]):
            if state.get(target) == "open":
                cycles.append([*path[path.index(target) :], target])
            elif target not in state:
                visit(target)
        path.pop()
        state[module] = "done"

    for module in sorted(graph):
        if module not in state:
            visit(module)
    assert cycles == []


def test_imports_follow_the_layers() -> None:
    wrong = [
        f"{source} ({layer_of(source)}) imports {target} ({layer_of(target)})"
        for source, targets in sorted(import_graph().items())
        for target in sorted(targets)
        if layer_of(target) not in ALLOWED[layer_of(source) or ""]
    ]
    assert wrong == []


COMMAND_MODULES = {
    "fieldgrid",
    "fieldgrid.cli",
    "fieldgrid.errors",
    "fieldgrid.commands",
    "fieldgrid.commands.sim",
    "fieldgrid.commands.monitor",
    "fieldgrid.commands.demo",
    "fieldgrid.commands.export",
    "fieldgrid.commands.recording",
    "fieldgrid.commands.decode",
    "fieldgrid.commands.field",
    "fieldgrid.commands.gnss_bridge",
    "fieldgrid.commands.config",
    "fieldgrid.commands.prior",
    "fieldgrid.commands.vt",
}
"""What ``fieldgrid --help`` loads: the entry point and the command modules."""
BUS_OPTIONS = {"fieldgrid.commands.bus_options", "fieldgrid.protocol", "fieldgrid.protocol.bus"}
SCENARIO_OPTIONS = {
    "fieldgrid.area",
    "fieldgrid.commands.scenario_options",
    "fieldgrid.protocol",
    "fieldgrid.protocol.geodesy",
    "fieldgrid.protocol.j1939",
    "fieldgrid.protocol.nmea2000",
    "fieldgrid.sim",
    "fieldgrid.sim.geometry",
    "fieldgrid.sim.navigation",
    "fieldgrid.sim.scenarios",
    "fieldgrid.sim.truth",
}
SENSOR_OPTIONS = {
    "fieldgrid.commands.sensor_options",
    "fieldgrid.protocol.camera_frames",
    "fieldgrid.protocol.sensor_frames",
}
HEAVY = ("cantools", "textual", "PIL", "rich", "msgpack", "rasterio", "pyproj", "numpy")
"""Third-party packages no help needs (python-can only for the subcommands' bus flags)."""

PROBE = """
import contextlib, io, json, sys
from fieldgrid.cli import main
with contextlib.suppress(SystemExit), contextlib.redirect_stdout(io.StringIO()):
    main(sys.argv[1:])
print(json.dumps(sorted(m for m in sys.modules if m == "fieldgrid" or m.startswith("fieldgrid."))))
print(json.dumps(sorted(m for m in ("can", *HEAVY) if m in sys.modules)))
"""


def _loaded_by(argv: list[str]) -> tuple[set[str], set[str]]:
    """The fieldgrid modules and the third-party packages a fresh ``fieldgrid ARGV`` loads."""
    result = subprocess.run(
        [sys.executable, "-c", f"HEAVY = {HEAVY!r}\n{PROBE}", *argv],
        capture_output=True,
        text=True,
        timeout=60,
        env={"PYTHONPATH": str(SRC), "PATH": "/usr/bin:/bin"},
        check=True,
    )
    ours, theirs = result.stdout.splitlines()
    return set(json.loads(ours)), set(json.loads(theirs))


def test_top_level_help_loads_only_the_command_modules() -> None:
    ours, theirs = _loaded_by(["--help"])
    assert ours == COMMAND_MODULES
    assert theirs == set()


@pytest.mark.parametrize(
    ("command", "options"),
    [
        ("sim", BUS_OPTIONS | SCENARIO_OPTIONS | SENSOR_OPTIONS),
        ("demo", SCENARIO_OPTIONS),
        ("monitor", BUS_OPTIONS),
        ("export", BUS_OPTIONS),
        ("record", BUS_OPTIONS),
        ("replay", BUS_OPTIONS),
        ("config get", BUS_OPTIONS),
        ("config sensor", set()),  # offline: not even the bus flags
        ("prior import", set()),  # offline; rasterio and pyproj only when it runs
        ("vt pool", set()),  # offline; Pillow and rich only when show runs
        ("vt show", set()),
    ],
)
def test_command_help_loads_only_its_options(command: str, options: set[str]) -> None:
    ours, theirs = _loaded_by([*command.split(), "--help"])
    assert ours == COMMAND_MODULES | options  # no simulator, codec, terminal or exporter
    assert theirs <= {"can"}
