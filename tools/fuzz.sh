#!/usr/bin/env bash
# Builds the libFuzzer targets (clang 14, ASan + UBSan, asserts on: the `fuzz` preset) and runs
# each one from its seed corpus (docs/testing.md, "Fuzzing").
#
#   tools/fuzz.sh                       every target for 30 s (what CI runs)
#   tools/fuzz.sh --time 3600 transport one target for an hour (the long run)
#   tools/fuzz.sh --merge               afterwards, merge inputs that found new coverage into
#                                       the corpus in the tree (review and commit them)
#   tools/fuzz.sh --list                the targets
#   tools/fuzz.sh --install-only        install clang (root), build nothing
#   tools/fuzz.sh --build-only          install and build, run nothing (CI's background job)
#
# New inputs go to build/fuzz/corpus/<target>/, crashes to build/fuzz/artifacts/. A crash fails
# the run and names the input; fix the parser, then copy the input into
# firmware/fuzz/corpus/<target>/ so the regression test (ctest fuzz_regression.<target>) keeps
# it fixed. Root is needed only while clang is missing (apt-get).
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
source "$ROOT/tools/debian-packages.sh"
cd "$ROOT"

time_s=30
jobs=$(( $(nproc) > 1 ? 2 : 1 ))
merge=0
list=0
install_only=0
build_only=0
targets=()
while (($#)); do
  case "$1" in
    --time) time_s="$2"; shift 2 ;;
    --jobs) jobs="$2"; shift 2 ;;
    --merge) merge=1; shift ;;
    --list) list=1; shift ;;
    --install-only) install_only=1; shift ;;
    --build-only) build_only=1; shift ;;
    -h | --help) sed -n '2,15p' "$0"; exit 0 ;;
    -*) echo "fuzz: unknown option $1" >&2; exit 2 ;;
    *) targets+=("$1"); shift ;;
  esac
done

install_debian_packages "fuzz" clang-14 libclang-rt-14-dev cmake ninja-build \
  libeigen3-dev libtomlplusplus-dev || exit 1
((install_only)) && exit 0

[[ -f build/fuzz/build.ninja ]] || cmake --preset fuzz >/dev/null || exit 1
cmake --build --preset fuzz -j "$(nproc)" || exit 1
((build_only)) && { echo "fuzz: targets built in build/fuzz"; exit 0; }

mapfile -t all < <(find build/fuzz/firmware/fuzz -maxdepth 1 -type f -name 'fuzz_*' -perm -u+x \
  -printf '%f\n' | sed 's/^fuzz_//' | sort)
if ((list)); then
  printf '%s\n' "${all[@]}"
  exit 0
fi
((${#targets[@]})) || targets=("${all[@]}")
((${#targets[@]})) || { echo "fuzz: no targets built" >&2; exit 1; }

mkdir -p build/fuzz/artifacts build/fuzz/logs
run_one() {  # run_one TARGET: exit status of libFuzzer (0 = no finding)
  local t="$1" seeds="firmware/fuzz/corpus/$1" work="build/fuzz/corpus/$1"
  local bin="build/fuzz/firmware/fuzz/fuzz_$t"
  [[ -x "$bin" ]] || { echo "fuzz: no target '$t' (tools/fuzz.sh --list)"; return 2; }
  mkdir -p "$work"
  "$bin" -max_total_time="$time_s" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
    -artifact_prefix="build/fuzz/artifacts/$t-" "$work" "$seeds" >"build/fuzz/logs/$t.log" 2>&1
  local rc=$?
  local runs cov
  runs="$(grep -o 'stat::number_of_executed_units: *[0-9]*' "build/fuzz/logs/$t.log" | grep -o '[0-9]*$')"
  cov="$(grep -o 'cov: [0-9]*' "build/fuzz/logs/$t.log" | tail -1 | grep -o '[0-9]*')"
  if ((rc)); then
    echo "fuzz: $t FAILED after ${runs:-?} runs (log build/fuzz/logs/$t.log):"
    grep -E '^==[0-9]+==ERROR|SUMMARY|Test unit written to|runtime error|FUZZ_CHECK failed' \
      "build/fuzz/logs/$t.log" | head -6
  else
    echo "fuzz: $t ok, ${runs:-?} runs in ${time_s} s ($(( time_s > 0 ? ${runs:-0} / time_s : 0 ))/s), coverage ${cov:-?} edges, corpus $(ls "$work" | wc -l) + $(ls "$seeds" | wc -l) seeds"
  fi
  if ((merge)) && ((rc == 0)); then
    "$bin" -merge=1 "$seeds" "$work" >>"build/fuzz/logs/$t.log" 2>&1
  fi
  return $rc
}

failed=0
running=0
pids=()
names=()
for t in "${targets[@]}"; do
  run_one "$t" &
  pids+=($!)
  names+=("$t")
  running=$((running + 1))
  if ((running >= jobs)); then
    wait "${pids[0]}" || failed=$((failed + 1))
    pids=("${pids[@]:1}")
    running=$((running - 1))
  fi
done
for p in "${pids[@]}"; do
  wait "$p" || failed=$((failed + 1))
done
echo "fuzz: ${#targets[@]} targets, $failed with findings"
exit $((failed != 0))
