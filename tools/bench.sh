#!/usr/bin/env bash
# Builds the Release host preset and runs the grid benchmarks (docs/performance.md).
# Usage: tools/bench.sh [--with-mrpt] [--memory] [Google Benchmark flags,
#        e.g. --benchmark_filter=scroll]
# Needs Google Benchmark (Debian: libbenchmark-dev, installed by tools/setup.sh). --with-mrpt
# first installs MRPT (libmrpt-maps-dev, libmrpt-obs-dev; as root) and reconfigures, so fg_bench
# is built with its MRPT peer (docs/performance.md, "MRPT side by side").
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
args=()
with_mrpt=0
for a in "$@"; do
  if [[ "$a" == --with-mrpt ]]; then with_mrpt=1; else args+=("$a"); fi
done
if ((with_mrpt)); then
  source tools/debian-packages.sh
  install_debian_packages bench libmrpt-maps-dev libmrpt-obs-dev || exit
  cmake --preset host >/dev/null  # find_package(mrpt-maps) runs at configure time
fi
[[ -f build/host/build.ninja ]] || cmake --preset host >/dev/null
cmake --build build/host --target fg_bench -j "$(nproc)"
BIN=build/host/firmware/bench/fg_bench
if [[ ! -x "$BIN" ]]; then
  echo "bench: $BIN was not built (Google Benchmark missing? see cmake --preset host output)" >&2
  exit 1
fi
exec "$BIN" "${args[@]}"
