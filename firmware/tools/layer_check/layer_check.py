#!/usr/bin/env python3
"""Layer check of the firmware's module graph (docs/architecture.md, "Module graph").

Reads the allowed dependency matrix (<root>/layers.txt: one module a line, bottom to top, each
with the modules it may include), the build's view of the targets (a manifest CMake writes at
configure time: firmware/tools/CMakeLists.txt) and every quoted #include of the source tree, and
fails, naming file:line or the target, when
  - the matrix itself is not one-way: a module lists itself, a module above it or one the file
    never defines;
  - a file includes a module its folder may not include (a library's file or header, and any
    file of a folder without a library: the modules its row lists; a test or a test-support
    header: anything below the module), or one its target does not link, directly or through
    the DEPS of what it links;
  - a module library's CMake DEPS differ from its row;
  - a row lists a module that no file of the folder includes;
  - a target links a module library none of its sources includes, or one its folder may not use;
  - a folder holds more than one library, or a source file lies in no module's folder.
Usage: layer_check.py --root <firmware dir> --manifest <manifest> [--layers <layers.txt>]
Exit status 0 when the graph holds, 1 with one line per violation otherwise.
"""

import argparse
import os
import re
import sys

INCLUDE = re.compile(r'^\s*#\s*include\s*"([^"]+)"')
SOURCE_SUFFIXES = (".h", ".hpp", ".cc", ".cpp")
SKIP_DIRS = {"testdata", "corpus"}  # data, not code (the checker's own fixtures live in testdata)
TEST_SUPPORT = "_test_support.h"


def library_of(module):
    return "fg_" + module.replace("/", "_")


class Checker:
    def __init__(self, root, layers_path, manifest_path):
        self.root = os.path.abspath(root)
        self.shown_root = os.path.basename(self.root)
        self.layers_path = layers_path
        self.manifest_path = manifest_path
        self.errors = []
        self.rows = {}  # module -> set of modules it may include
        self.order = []  # modules bottom to top

    def error(self, message):
        self.errors.append(message)

    def show(self, rel):
        return f"{self.shown_root}/{rel}"

    # ---- the matrix ------------------------------------------------------------------------
    def read_layers(self):
        shown = os.path.relpath(self.layers_path, os.path.dirname(self.root))
        with open(self.layers_path, encoding="utf-8") as f:
            for number, raw in enumerate(f, 1):
                line = raw.split("#", 1)[0].strip()
                if not line:
                    continue
                module, sep, deps = line.partition(":")
                module = module.strip()
                if not sep or not module:
                    self.error(f'{shown}:{number}: expected "<module>: <modules it may include>"')
                    continue
                if module in self.rows:
                    self.error(f"{shown}:{number}: {module} is defined twice")
                    continue
                row = set()
                for dep in deps.split():
                    if dep == module:
                        self.error(f"{shown}:{number}: {module} lists itself")
                    elif dep not in self.rows:
                        where = "above it" if self.defined_later(dep) else "never defined"
                        self.error(
                            f"{shown}:{number}: {module} lists {dep}, which is {where}: "
                            "a module may include only modules below it"
                        )
                    else:
                        row.add(dep)
                self.rows[module] = row
                self.order.append(module)
        self.closure = {}
        for module in self.order:  # bottom to top: every row's modules are done already
            below = set(self.rows[module])
            for dep in self.rows[module]:
                below |= self.closure[dep]
            self.closure[module] = below

    def defined_later(self, module):
        with open(self.layers_path, encoding="utf-8") as f:
            return any(line.split("#", 1)[0].split(":", 1)[0].strip() == module for line in f)

    def module_of(self, rel_path):
        """The deepest module whose folder holds rel_path (a path relative to the root)."""
        best = None
        for module in self.rows:
            if rel_path.startswith(module + "/") and (best is None or len(module) > len(best)):
                best = module
        return best

    # ---- the build's targets -----------------------------------------------------------------
    def read_manifest(self):
        self.targets = []
        with open(self.manifest_path, encoding="utf-8") as f:
            for raw in f:
                if not raw.strip() or raw.startswith("#"):
                    continue
                name, kind, folder, deps, sources = (raw.rstrip("\n").split("\t") + [""] * 5)[:5]
                self.targets.append(
                    {
                        "name": name,
                        "kind": kind,
                        "folder": folder,
                        "deps": {d for d in deps.split() if d.startswith("fg_")},
                        "sources": sources.split(),
                    }
                )

    # ---- the sources -----------------------------------------------------------------------
    def scan(self):
        self.includes = {}  # rel path -> [(line, include, module)]
        for dirpath, dirnames, filenames in os.walk(self.root):
            dirnames[:] = sorted(d for d in dirnames if d not in SKIP_DIRS)
            for name in sorted(filenames):
                if not name.endswith(SOURCE_SUFFIXES):
                    continue
                rel = os.path.relpath(os.path.join(dirpath, name), self.root)
                if self.module_of(rel) is None:
                    self.error(f"{self.show(rel)}: lies in no module of layers.txt")
                    continue
                found = []
                with open(os.path.join(dirpath, name), encoding="utf-8", errors="replace") as f:
                    for number, line in enumerate(f, 1):
                        m = INCLUDE.match(line)
                        if not m:
                            continue
                        module = self.module_of(m.group(1))
                        if module is None:
                            self.error(
                                f'{self.show(rel)}:{number}: includes "{m.group(1)}", '
                                "which is in no module (include by path from firmware/)"
                            )
                            continue
                        found.append((number, m.group(1), module))
                self.includes[rel] = found

    def check_includes(self, rel, allowed, why, linked=None, target=None):
        """Every include of `rel` is of its own module or one of `allowed` (the matrix says
        `why` of the folder) and, when `linked` is given, one of those modules (what the target
        links, with their DEPS)."""
        own = self.module_of(rel)
        used = set()
        for number, path, module in self.includes.get(rel, []):
            if module == own:
                continue
            used.add(module)
            if module not in allowed:
                self.error(
                    f'{self.show(rel)}:{number}: includes "{path}": {own} may not include '
                    f"{module} ({why}: {', '.join(sorted(allowed)) or 'nothing'})"
                )
            elif linked is not None and module not in linked:
                self.error(
                    f'{self.show(rel)}:{number}: includes "{path}", but {target} does not '
                    f"depend on {library_of(module)}"
                )
        return used

    def own_headers(self, sources, own):
        """The files of module `own` that `sources` include, directly or through each other (a
        target's code is its sources and the headers of its folder they pull in)."""
        seen, todo = set(), list(sources)
        while todo:
            for _, path, module in self.includes.get(todo.pop(), []):
                if module == own and path in self.includes and path not in seen:
                    seen.add(path)
                    todo.append(path)
        return seen - set(sources)

    def check(self):
        libraries = {}  # module -> its library target
        for t in self.targets:
            module = self.module_of(t["folder"] + "/")
            if module is None or module != t["folder"]:
                self.error(
                    f"target {t['name']}: its folder {t['folder']} is no module of layers.txt"
                )
                continue
            t["module"] = module
            if t["kind"] in ("STATIC_LIBRARY", "INTERFACE_LIBRARY"):
                if module in libraries:
                    self.error(
                        f"{self.show(module)}: one target a folder, but it holds "
                        f"{libraries[module]['name']} and {t['name']}"
                    )
                libraries[module] = t
                if t["name"] != library_of(module):
                    self.error(
                        f"target {t['name']}: the library of {module} is named {library_of(module)}"
                    )
        module_of_library = {library_of(m): m for m in self.rows}
        by_name = {t["name"]: t for t in self.targets}
        compiled = set()
        for t in self.targets:
            if "module" not in t:
                continue
            for dep in sorted(t["deps"] - set(module_of_library)):
                self.error(f"target {t['name']}: links {dep}, which is no module's library")
            for rel in t["sources"]:
                compiled.add(rel)
                if self.module_of(rel) != t["module"]:
                    self.error(
                        f"target {t['name']}: compiles {self.show(rel)}, which is not in "
                        f"its folder {t['folder']}"
                    )

        def reach(deps, seen):
            """The modules of `deps` and of their DEPS, as CMake links them."""
            for dep in deps:
                m = module_of_library.get(dep)
                if m is not None and m not in seen:
                    seen.add(m)
                    if dep in by_name:
                        reach(by_name[dep]["deps"], seen)
            return seen

        used = {}  # module -> modules its library (or, without one, its files) includes
        for t in self.targets:
            if "module" not in t:
                continue
            module = t["module"]
            is_library = libraries.get(module) is t
            if is_library or module not in libraries:
                allowed, why = self.rows[module], "layers.txt"
            else:  # a test or a tool of a module: anything below it
                allowed, why = self.closure[module], "below it in layers.txt"
            direct = {module_of_library[d] for d in t["deps"] if d in module_of_library}
            linked = direct if is_library else reach(t["deps"], set())
            included = set()
            for rel in t["sources"]:
                included |= self.check_includes(rel, allowed, why, linked, t["name"])
            for rel in self.own_headers(t["sources"], module):  # checked below, as the folder's
                included |= {m for _, _, m in self.includes[rel] if m != module}
            if is_library or module not in libraries:
                used.setdefault(module, set()).update(included)
            if is_library:
                for m in sorted(self.rows[module] - direct):
                    self.error(
                        f"target {t['name']}: CMake DEPS lack {library_of(m)} "
                        f"(layers.txt: {module} may include {m})"
                    )
                for m in sorted(direct - self.rows[module]):
                    self.error(
                        f"target {t['name']}: CMake DEPS have {library_of(m)}, but "
                        f"layers.txt does not let {module} include {m}"
                    )
                continue
            for m in sorted(direct - {module}):
                if m not in allowed:
                    self.error(
                        f"target {t['name']}: links {library_of(m)}, but {module} may not "
                        f"use {m} ({why}: {', '.join(sorted(allowed)) or 'nothing'})"
                    )
                elif m not in included:
                    self.error(
                        f"target {t['name']}: links {library_of(m)}, but none of its "
                        f"sources includes {m}"
                    )

        # Headers, and sources of no target configured here: the folder's rules.
        for rel in sorted(set(self.includes) - compiled):
            module = self.module_of(rel)
            if rel.endswith((TEST_SUPPORT, "_test.cc")) and module in libraries:
                self.check_includes(rel, self.closure[module], "below it in layers.txt")
                continue
            included = self.check_includes(rel, self.rows[module], "layers.txt")
            used.setdefault(module, set()).update(included)

        # A row lists only modules the folder's code includes.
        for module in self.order:
            if module not in used:
                continue  # no files, or none configured
            for m in sorted(self.rows[module] - used[module]):
                if module in libraries:
                    self.error(
                        f"{self.show(module)}: layers.txt lets it include {m}, but no file "
                        f"of {libraries[module]['name']} does (drop it from the row and "
                        "the DEPS)"
                    )
                else:
                    self.error(
                        f"{self.show(module)}: layers.txt lets it include {m}, but no file "
                        "of the folder does (drop it from the row)"
                    )

    def run(self):
        self.read_layers()
        self.read_manifest()
        self.scan()
        self.check()
        for e in self.errors:
            print(e)
        if self.errors:
            print(
                f"layer check: {len(self.errors)} violation(s) of the module graph "
                '(docs/architecture.md, "Module graph")'
            )
            return 1
        print(
            f"layer check: {len(self.includes)} files, {len(self.targets)} targets, "
            f"{len(self.order)} modules: the graph is one-way"
        )
        return 0


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    p.add_argument("--root", required=True, help="the firmware folder")
    p.add_argument("--manifest", required=True, help="targets, as CMake wrote them")
    p.add_argument("--layers", help="the matrix (default: <root>/layers.txt)")
    a = p.parse_args()
    layers = a.layers or os.path.join(a.root, "layers.txt")
    return Checker(a.root, layers, a.manifest).run()


if __name__ == "__main__":
    sys.exit(main())
