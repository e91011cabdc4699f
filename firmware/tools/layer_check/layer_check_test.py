#!/usr/bin/env python3
"""Tests of layer_check.py on the fixture trees in testdata/ (ctest layer_check_selftest): a
clean graph passes, and each kind of break fails with the line that names it. Plain python3
(pytest need not be where ctest runs): `python3 layer_check_test.py` runs every test_*."""

import shutil
import subprocess
import sys
import tempfile
import traceback
from pathlib import Path

HERE = Path(__file__).resolve().parent
CHECKER = HERE / "layer_check.py"
TESTDATA = HERE / "testdata"


def check(root: Path) -> tuple[int, list[str]]:
    r = subprocess.run(
        [
            sys.executable,
            str(CHECKER),
            "--root",
            str(root),
            "--manifest",
            str(root / "manifest.txt"),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    return r.returncode, r.stdout.splitlines()


def assert_fails_with(root: Path, *lines: str) -> None:
    code, out = check(root)
    assert code == 1, out
    assert out[:-1] == list(lines), out
    assert out[-1].startswith(f"layer check: {len(lines)} violation(s)"), out


def good_copy(tmp: Path) -> Path:
    """A copy of testdata/good to break."""
    root = tmp / "good"
    shutil.copytree(TESTDATA / "good", root)
    return root


def edit(root: Path, rel: str, old: str, new: str) -> None:
    path = root / rel
    text = path.read_text(encoding="utf-8")
    assert old in text, (rel, old)
    path.write_text(text.replace(old, new), encoding="utf-8")


def test_the_clean_graph_passes(tmp: Path) -> None:
    code, out = check(TESTDATA / "good")
    assert code == 0, out


def test_a_wrong_include_names_file_and_line(tmp: Path) -> None:
    assert_fails_with(
        TESTDATA / "wrong_include",
        'wrong_include/mid/mid.h:4: includes "top/top.h": mid may not include top '
        "(layers.txt: base)",
    )


def test_an_include_the_target_does_not_link(tmp: Path) -> None:
    root = good_copy(tmp)
    edit(
        root,
        "manifest.txt",
        "fg_mid_test\tEXECUTABLE\tmid\tfg_base fg_mid",
        "fg_mid_test\tEXECUTABLE\tmid\t",
    )
    assert_fails_with(
        root,
        'good/mid/mid_test.cc:1: includes "base/base.h", but fg_mid_test does not depend on '
        "fg_base",
    )


def test_deps_that_disagree_with_the_matrix(tmp: Path) -> None:
    root = good_copy(tmp)
    edit(
        root,
        "manifest.txt",
        "fg_mid\tSTATIC_LIBRARY\tmid\tfg_base\t",
        "fg_mid\tSTATIC_LIBRARY\tmid\tfg_top\t",
    )
    assert_fails_with(
        root,
        "target fg_mid: CMake DEPS lack fg_base (layers.txt: mid may include base)",
        "target fg_mid: CMake DEPS have fg_top, but layers.txt does not let mid include top",
    )


def test_a_row_that_points_up(tmp: Path) -> None:
    root = good_copy(tmp)
    edit(root, "layers.txt", "base:\n", "base: top\n")
    assert_fails_with(
        root,
        "good/layers.txt:2: base lists top, which is above it: a module may include only "
        "modules below it",
    )


def test_a_row_the_files_do_not_use(tmp: Path) -> None:
    root = good_copy(tmp)
    edit(root, "top/top.cc", '#include "base/base.h"\n', "")
    edit(root, "top/top.cc", "base() + mid()", "mid()")
    assert_fails_with(
        root,
        "good/top: layers.txt lets it include base, but no file of fg_top does (drop it from "
        "the row and the DEPS)",
    )


def test_a_test_that_links_a_module_above(tmp: Path) -> None:
    root = good_copy(tmp)
    edit(
        root,
        "manifest.txt",
        "fg_mid_test\tEXECUTABLE\tmid\tfg_base fg_mid",
        "fg_mid_test\tEXECUTABLE\tmid\tfg_base fg_mid fg_top",
    )
    assert_fails_with(
        root,
        "target fg_mid_test: links fg_top, but mid may not use top (below it in layers.txt: base)",
    )


def test_a_source_outside_every_module(tmp: Path) -> None:
    root = good_copy(tmp)
    (root / "stray").mkdir()
    (root / "stray" / "stray.cc").write_text("int stray() { return 0; }\n", encoding="utf-8")
    assert_fails_with(root, "good/stray/stray.cc: lies in no module of layers.txt")


def main() -> int:
    tests = [(name, f) for name, f in sorted(globals().items()) if name.startswith("test_")]
    failed = 0
    for name, test in tests:
        with tempfile.TemporaryDirectory() as tmp:
            try:
                test(Path(tmp))
                print(f"ok      {name}")
            except AssertionError:
                failed += 1
                print(f"FAILED  {name}")
                traceback.print_exc(file=sys.stdout)
    print(f"{len(tests) - failed} of {len(tests)} passed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
