#!/usr/bin/env bash
# The gateway's unit tests with the oldest dependency versions it supports
# (gateway/constraints-oldest.txt: the lower bounds of gateway/pyproject.toml), in their own
# venv (.venv-oldest: made on first use, brought up to pyproject.toml on every run). The
# newest versions are what tools/setup.sh installs and the gateway tier tests.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv-oldest"
CONSTRAINTS="$ROOT/gateway/constraints-oldest.txt"
if [[ ! -x "$VENV/bin/pip" ]]; then
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install -q --upgrade pip
fi
# every time: a dependency added to pyproject.toml since the venv was made is installed too
# (a few seconds when nothing changed)
"$VENV/bin/pip" install -q -c "$CONSTRAINTS" -e "$ROOT/gateway[dev]"
# every pinned package must be the oldest one, not a newer one pip preferred
"$VENV/bin/python" - "$CONSTRAINTS" <<'PY'
import sys
from importlib.metadata import version
bad = []
for line in open(sys.argv[1], encoding="utf-8"):
    line = line.split("#")[0].strip()
    if line:
        name, wanted = line.split("==")
        if version(name) != wanted:
            bad.append(f"{name} {version(name)} (wanted {wanted})")
if bad:
    sys.exit("test-gateway-oldest: not the oldest versions: " + ", ".join(bad))
print("test-gateway-oldest: " + ", ".join(
    f"{l.split('==')[0]} {l.split('==')[1].strip()}" for l in open(sys.argv[1])
    if "==" in l and not l.startswith("#")))
PY
cd "$ROOT/gateway"
HYPOTHESIS_PROFILE=ci "$VENV/bin/pytest" -q -p no:cacheprovider tests
