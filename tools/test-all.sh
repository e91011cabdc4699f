#!/usr/bin/env bash
# Runs every test tier this machine can run; exits non-zero if any tier fails.
#   1 firmware unit tests, release build        (ctest)
#   2 firmware unit tests, ASan + UBSan build   (ctest)
#  2b fuzz: every libFuzzer target (clang, ASan + UBSan) ~30 s from its corpus, two at a time
#     (tools/fuzz.sh; it installs clang itself); a finding fails the tier. Built in the
#     background; run after the HIL tiers
#   3 gateway: ruff (also hil_tests, tools), mypy --strict, unit tests (pytest)
#  3b gateway with the oldest dependency versions it supports (tools/test-gateway-oldest.sh)
#   4 HIL on the host: real daemon + Python peers over udp_multicast in a private
#     network namespace the test run creates for itself (pytest); hil_tests/isobus against
#     AgIsoStack++'s VT / TC servers (tools/build-isobus-peer.sh, built in the background).
#     Two pytest processes, each with its own namespace: one half (HIL_A) runs beside the
#     other and beside 4b, and is collected after 4b
#  4b fault injection: hil_tests/faults, the same bus: foreign floods, dropouts, late GNSS, wheel
#     slip; state-dir removal, journal and datum damage, kill -9 in snapshots, a full disk
#   5 HIL soak: ten minutes of tile traffic (pytest -m soak), started right after the release
#     build and run beside tiers 2-4 (it mostly waits on the bus); its result is collected last
#   6 aarch64: the firmware cross-built and its unit tests under qemu-user (ctest), static
#     memory; the arm64 package checked in a throw-away root
#   7 real kernel: Debian's kernel in a QEMU VM (vcan0/vcan1, kernel J1939, gpio-sim) running
#     hil_tests/kernel with the daemon's SocketCAN and libgpiod backends
# The packages of tiers 2b, 6 and 7 are installed, and the fuzz build, the VM's boot files and
# the aarch64 cross build made, in the background from the start (see background_start).
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
start=$SECONDS
bash tools/setup.sh || exit 1
echo "set-up: $((SECONDS - start)) s"
PY="$ROOT/.venv/bin"

passed=0
failed=0
failed_names=()
tier() {
  local name="$1"
  shift
  echo
  echo "=== tier: $name ==="
  local t0=$SECONDS
  if "$@"; then
    passed=$((passed + 1))
    echo "--- tier passed in $((SECONDS - t0)) s (${SECONDS} s since start): $name"
  else
    failed=$((failed + 1))
    failed_names+=("$name")
    echo "--- tier FAILED in $((SECONDS - t0)) s (${SECONDS} s since start): $name"
  fi
}

unit() {  # unit PRESET; multicast tests must isolate themselves, never skip
  bash tools/build.sh "$1" && FIELDGRID_REQUIRE_NETNS=1 ctest --preset "$1" -j "$(nproc)"
}
gateway() {
  "$PY/ruff" check hil_tests tools &&
    (cd gateway && "$PY/ruff" check . && "$PY/mypy" && HYPOTHESIS_PROFILE=ci "$PY/pytest" -q tests)
}
# The HIL tests mostly wait on the bus (87 % of the CPU idle), so they run as two pytest
# processes, each in its own private network namespace (its own bus): HIL_A from the start of
# the hil tier in the background, collected after the fault injection (which runs beside it),
# the rest in the foreground. HIL_A is about half the time (481 of 1000 s, with the faults).
HIL_A=(hil_tests/test_summaries.py hil_tests/test_ultrasonic_filter.py
       hil_tests/test_record_replay.py hil_tests/test_foundation.py hil_tests/test_prior_maps.py
       hil_tests/isobus)
HIL_A_LOG="$ROOT/build/hil-a.log"
hil() {  # hil_tests/kernel runs in tier 7, hil_tests/faults in 4b; every other test must run
  # hil_tests/isobus needs the AgIsoStack++ peers (built in the background; quick when done)
  background_wait isobus-peer "$PEER_LOG"
  bash tools/build-isobus-peer.sh || return 1
  "$PY/pytest" -q "${HIL_A[@]}" --build-dir build/host --no-skips \
    --basetemp build/hil-a.tmp >"$HIL_A_LOG" 2>&1 &
  HIL_A_PID=$!
  local others=(--ignore hil_tests/kernel --ignore hil_tests/faults) f
  for f in "${HIL_A[@]}"; do others+=(--ignore "$f"); done
  "$PY/pytest" -q hil_tests "${others[@]}" --build-dir build/host --no-skips \
    --basetemp build/hil-b.tmp
}
hil_a_wait() {
  [[ -n "${HIL_A_PID:-}" ]] || return 1  # the hil tier failed before it started
  local rc=0
  wait "$HIL_A_PID" || rc=$?
  if ((rc)); then cat "$HIL_A_LOG"; else tail -3 "$HIL_A_LOG"; fi
  return $rc
}
faults() {  # as root (CI): the full-disk tests mount a small tmpfs in a private namespace
  "$PY/pytest" -q hil_tests/faults --build-dir build/host --no-skips
}
SOAK_LOG="$ROOT/build/soak.log"
soak_start() {  # in its own private namespace (its own bus), output to build/soak.log
  mkdir -p "$ROOT/build"
  "$PY/pytest" -q -s -m soak hil_tests --build-dir build/host >"$SOAK_LOG" 2>&1 &
  SOAK_PID=$!
}
soak_wait() {
  local rc=0
  wait "$SOAK_PID" || rc=$?
  grep -E "^soak:|passed|failed|Error" "$SOAK_LOG" | tail -5
  return $rc
}

# Background work: the apt installs of tiers 2b, 6 and 7 one after the other (one dpkg lock;
# mostly download and unpacking, so at normal priority), then, at idle CPU priority (SCHED_IDLE:
# it runs only on cores the foreground tiers leave idle, so their timing is not disturbed), the
# VM's boot files, the aarch64 cross build, the AgIsoStack++ test peers and the clang fuzz build
# side by side. The HIL tiers
# leave most of the CPU idle (87 % measured), which is where they get done.
BG_DIR="$ROOT/build/background"
VM_LOG="$BG_DIR/vm-prepare.log"
A64_LOG="$BG_DIR/aarch64-build.log"
FUZZ_LOG="$BG_DIR/fuzz-build.log"
PEER_LOG="$BG_DIR/isobus-peer-build.log"
background_start() {
  rm -rf "$BG_DIR"
  mkdir -p "$BG_DIR"
  (
    bash tools/vm/run.sh --install >"$VM_LOG" 2>&1
    local vm_installed=$?
    bash tools/test-aarch64.sh --install-only >"$A64_LOG" 2>&1
    local a64_installed=$?
    bash tools/fuzz.sh --install-only >"$FUZZ_LOG" 2>&1
    local fuzz_installed=$?
    chrt --idle -p 0 "$BASHPID" >/dev/null 2>&1 || renice -n 19 -p "$BASHPID" >/dev/null
    # a first boot at idle priority took 438 s: a generous timeout
    background_part vm "$VM_LOG" "$vm_installed" bash tools/vm/run.sh --timeout 1800 true &
    background_part aarch64 "$A64_LOG" "$a64_installed" bash tools/test-aarch64.sh --build-only &
    background_part isobus-peer "$PEER_LOG" 0 bash tools/build-isobus-peer.sh &
    background_part fuzz "$FUZZ_LOG" "$fuzz_installed" bash tools/fuzz.sh --build-only
    wait
  ) &
  BG_PID=$!
}
# background_part NAME LOG INSTALLED CMD...: runs CMD (output to LOG) if the install went well
# (INSTALLED = 0), and records its status in NAME.rc, written whole so it is never read half-way.
background_part() {
  local name="$1" log="$2" rc="$3"
  shift 3
  ((rc)) || { "$@" >>"$log" 2>&1; rc=$?; }
  echo "$rc" >"$BG_DIR/$name.rc.tmp" && mv "$BG_DIR/$name.rc.tmp" "$BG_DIR/$name.rc"
}
# background_wait NAME LOG: waits for NAME's background part. A failure is reported (LOG's
# tail) but does not fail the tier: the tier's own command installs and builds what is missing
# in the foreground and fails there with its own message if it cannot.
background_wait() {
  local rc_file="$BG_DIR/$1.rc"
  while [[ ! -f "$rc_file" ]] && kill -0 "$BG_PID" 2>/dev/null; do sleep 2; done
  local rc
  rc="$(cat "$rc_file" 2>/dev/null || echo 1)"
  if ((rc)); then
    tail -20 "$2"
    echo "test-all: the background part of $1 failed (log: ${2#"$ROOT"/}); redoing it here"
  else
    grep -E "^(test-aarch64|vm|fuzz|isobus-peer):" "$2" | tail -3 || true
  fi
}
vm_tier() {
  background_wait vm "$VM_LOG"
  bash tools/vm/run.sh hil -- --no-skips
}
fuzz_tier() {
  background_wait fuzz "$FUZZ_LOG"
  bash tools/fuzz.sh --time 30
}
aarch64_tier() {
  background_wait aarch64 "$A64_LOG"
  bash tools/test-aarch64.sh && bash tools/test-package.sh --arch arm64
}

background_start
tier "firmware unit (release)" unit host
SOAK_PID=""
[[ -x build/host/firmware/app/fieldgridd ]] && soak_start
tier "firmware unit (asan+ubsan)" unit debug
tier "gateway" gateway
tier "gateway (oldest supported dependencies)" bash tools/test-gateway-oldest.sh
tier "hil (udp_multicast, private netns)" hil
tier "fault injection (bus and storage faults, private netns)" faults
tier "hil, half A (HIL_A: beside the hil tier and the fault injection)" hil_a_wait
tier "fuzz (libFuzzer, 30 s a target)" fuzz_tier
if [[ -n "$SOAK_PID" ]]; then
  tier "hil soak (10 min of tile traffic)" soak_wait
else
  tier "hil soak (10 min of tile traffic)" false  # no daemon was built
fi
tier "aarch64 (cross build, unit tests under qemu-user, arm64 package)" aarch64_tier
tier "real kernel (VM: vcan, kernel J1939, gpio-sim)" vm_tier

echo
if ((failed)); then
  echo "failed tiers: ${failed_names[*]}"
fi
echo "tiers: $passed passed, $failed failed"
exit $((failed != 0))
