#!/usr/bin/env bash
# Builds the Release host preset and runs the grid benchmarks (docs/performance.md).
# Usage: tools/bench.sh [--memory] [Google Benchmark flags, e.g. --benchmark_filter=scroll]
# Needs Google Benchmark (Debian: libbenchmark-dev, installed by tools/setup.sh).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
[[ -f build/host/build.ninja ]] || cmake --preset host >/dev/null
cmake --build build/host --target fg_bench -j "$(nproc)"
BIN=build/host/firmware/bench/fg_bench
if [[ ! -x "$BIN" ]]; then
  echo "bench: $BIN was not built (Google Benchmark missing? see cmake --preset host output)" >&2
  exit 1
fi
exec "$BIN" "$@"
