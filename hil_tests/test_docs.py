"""Generated reference docs must match their sources (the DBC and the daemon's config schema)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from conftest import REPO


def test_reference_docs_are_current(daemon_binary: Path) -> None:
    result = subprocess.run([sys.executable, str(REPO / "tools" / "gen_docs.py"), "--check",
                             "--daemon", str(daemon_binary)], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


def test_shipped_config_validates(daemon_binary: Path) -> None:
    result = subprocess.run([str(daemon_binary), "--check-config",
                             str(REPO / "firmware" / "app" / "fieldgridd.toml")],
                            capture_output=True, text=True)
    assert result.returncode == 0, result.stderr


def test_bad_config_names_key_value_and_range(daemon_binary: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[implement]\nsection_widths_m = [1.5, 99]\n[cycle]\nperiod_ms = 0\n")
    result = subprocess.run([str(daemon_binary), "--config", str(bad), "--isobus",
                             "udp_multicast:239.74.163.2"], capture_output=True, text=True)
    assert result.returncode == 2
    assert "cycle.period_ms = 0: out of range, allowed 2 .. 100 ms" in result.stderr
    assert "implement.section_widths_m = [ 1.5, 99 ]: out of range, allowed 0.05 .. 50 m" \
        in result.stderr
