#!/usr/bin/env bash
# Builds the ISOBUS test peers (hil_tests/isobus_peer): AgIsoStack++ VT / TC servers and a client.
#
#   tools/build-isobus-peer.sh [BUILD_DIR]      (default: build/isobus-peer)
#
# The pristine AgIsoStack++ archive is looked for in $FIELDGRID_VENDOR_DIR, else in
# <repo>/../shared/vendor. Without it this prints "isobus-peer: skipped: ..." and exits 0 (the
# HIL tests in hil_tests/isobus then skip). The archive is unpacked into BUILD_DIR/src (again
# only when the archive changed) and built from there; no AgIsoStack++ code enters the tree and
# nothing is downloaded. Pass extra make flags with ISOBUS_PEER_JOBS (default 1 job).
set -euo pipefail

repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
build=${1:-$repo/build/isobus-peer}
mkdir -p "$build"
build=$(cd "$build" && pwd)
vendor=${FIELDGRID_VENDOR_DIR:-$repo/../shared/vendor}
jobs=${ISOBUS_PEER_JOBS:-1}

shopt -s nullglob
archives=("$vendor"/AgIsoStack-plus-plus-*.tar.gz)
shopt -u nullglob
if [ ${#archives[@]} -eq 0 ]; then
  echo "isobus-peer: skipped: no AgIsoStack++ archive at $vendor/AgIsoStack-plus-plus-*.tar.gz"
  exit 0
fi
archive=${archives[-1]}
start=$(date +%s%N)

# Unpack once per archive (its checksum is remembered beside the tree).
sum=$(sha256sum "$archive" | cut -d' ' -f1)
src=$build/src
if [ "$(cat "$build/.archive-sha256" 2>/dev/null)" != "$sum" ]; then
  echo "isobus-peer: unpacking $(basename "$archive") into $src"
  rm -rf "$src"
  mkdir -p "$src"
  tar -xzf "$archive" -C "$src" --strip-components=1
  echo "$sum" >"$build/.archive-sha256"
fi

if [ ! -f "$build/build.ninja" ]; then
  cmake -S "$repo/hil_tests/isobus_peer" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=Release \
    -DAGISOSTACK_DIR="$src" -Wno-dev
fi
cmake --build "$build" -j "$jobs"

end=$(date +%s%N)
ms=$(( (end - start) / 1000000 ))
printf 'isobus-peer: built %s/{isobus_vt_peer,isobus_tc_peer,isobus_client_peer} in %d.%01d s\n' \
  "$build" $((ms / 1000)) $((ms % 1000 / 100))
