#!/usr/bin/env bash
# The main job: builds what it needs, then runs fieldgridd + simulator + monitor on a private
# loopback bus (a network namespace holding only lo) and ends with the processed-area summary.
# Extra arguments go to `fieldgrid demo` (e.g. --time-scale 1 for real time).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash tools/setup.sh
bash tools/build.sh host >/dev/null
exec "$ROOT/.venv/bin/fieldgrid" demo --max-error 2 "$@"
