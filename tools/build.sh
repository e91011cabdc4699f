#!/usr/bin/env bash
# Configures and builds a CMake preset (default: host). Usage: tools/build.sh [host|debug]
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PRESET="${1:-host}"
cd "$ROOT"
[[ -f "build/$PRESET/build.ninja" ]] || cmake --preset "$PRESET" >/dev/null
cmake --build --preset "$PRESET" -j "$(nproc)"
