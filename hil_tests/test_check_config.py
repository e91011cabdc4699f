"""`fieldgridd --check-config` and the daemon agree on bad configuration files, and neither hangs
or grows on one (docs/configuration.md, "The file" and "Limits of the TOML reader")."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

TIMEOUT_S = 10  # both answer within milliseconds; a FIFO used to block open() for ever


def run(argv: list[str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(argv, capture_output=True, text=True, timeout=TIMEOUT_S)


def bad_files(tmp: Path) -> dict[str, tuple[Path, str]]:
    """name -> (path, the error line both must print)."""
    fifo = tmp / "fifo.toml"
    os.mkfifo(fifo)
    big = tmp / "big.toml"
    big.write_bytes(b"#" * (1024 * 1024) + b"\n")
    files = {
        "directory": (tmp, f"{tmp}: is a directory; the configuration must be a regular file"),
        "fifo": (fifo, f"{fifo}: is a FIFO; the configuration must be a regular file"),
        "dev_zero": (Path("/dev/zero"),
                     "/dev/zero: is a character device; the configuration must be a regular file"),
        "too_large": (big, f"{big}: too large (1048577 bytes), a configuration file is at most "
                           "1048576 bytes (1 MiB)"),
        "missing": (tmp / "missing.toml", f"{tmp / 'missing.toml'}: cannot read the "
                                          "configuration file"),
    }
    texts = {
        "quoted_dotted_key": (b'"pose.max_speed_mps" = 1000.0\n',
                              '"pose.max_speed_mps": unknown key; a key is letters, digits'),
        "triple_bracket": (b"[cycle]\n[[[a]]\n", ":2:3: expected a key after '[[', saw '['"),
        "emoji": ("# \U0001F600\n".encode(), ":1:3: a 4-byte UTF-8 sequence"),
        "umlaut_after_key": ("[j1939]\npreferred_address\u00e4 = 3\n".encode(),
                             ":2:18: expected '=' after the key, saw U+00E4"),
        "empty_directory": (b'[storage]\ndirectory = ""\n',
                            'storage.directory = "": empty, allowed a directory path'),
    }
    for name, (data, line) in texts.items():
        path = tmp / f"{name}.toml"
        path.write_bytes(data)
        files[name] = (path, line if not line.startswith(":") else f"{path}{line}")
    return files


def config_errors(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if line.startswith("fieldgridd: config error: ")]


def test_check_config_and_the_daemon_reject_the_same_files_alike(daemon_binary: Path,
                                                                 tmp_path: Path) -> None:
    for name, (path, expected) in bad_files(tmp_path).items():
        check = run([str(daemon_binary), "--check-config", str(path)])
        assert check.returncode == 2, (name, check.stdout, check.stderr)
        errors = config_errors(check.stderr)
        assert len(errors) == 1, (name, check.stderr)
        assert errors[0].startswith(f"fieldgridd: config error: {expected}"), (name, errors[0])
        # The daemon stops before it opens a bus, with the same message.
        daemon = run([str(daemon_binary), "--config", str(path), "--isobus",
                      "udp_multicast:239.74.163.2"])
        assert daemon.returncode == 2, (name, daemon.stderr)
        assert config_errors(daemon.stderr) == errors, name


def test_an_empty_file_is_valid(daemon_binary: Path, tmp_path: Path) -> None:
    empty = tmp_path / "empty.toml"
    empty.write_bytes(b"")
    check = run([str(daemon_binary), "--check-config", str(empty)])
    assert check.returncode == 0, check.stderr
    assert check.stdout == f"{empty}: valid\n"


def test_an_unreadable_path_names_the_reason(daemon_binary: Path, tmp_path: Path) -> None:
    # (Not a mode-000 file: the tiers run as root, who reads it all the same.)
    file = tmp_path / "file.toml"
    file.write_text("[cycle]\n")
    check = run([str(daemon_binary), "--check-config", str(file / "x.toml")])
    assert check.returncode == 2
    assert config_errors(check.stderr) == [
        f"fieldgridd: config error: {file / 'x.toml'}: cannot read the configuration file: "
        "Not a directory"]
