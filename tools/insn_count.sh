#!/usr/bin/env bash
# Instruction counts per operation of the fusion and scroll kernels, a machine-independent figure
# (docs/performance.md, "Instruction counts"): x86-64 under callgrind (fg_bench --kernel, host
# preset) and aarch64 under qemu-user (kernel_count.cc, cross-built here against the aarch64
# preset's libraries: Google Benchmark has no aarch64 build). Each kernel runs N times and 0
# times in a fresh process; (count(N) - count(0)) / N is one operation (the mean: a fusion's
# count moves by a few instructions with the cells' states), start-up removed exactly (both
# counts are deterministic: repeated runs give the same number).
#
# qemu 7.2 user mode has no TCG plugins. `-d nochain,exec,in_asm` logs every executed
# translation block (nochain: none is skipped by chaining) and, once per translation, its
# instructions; the sum over the executions is the instruction count, the same as counting the
# lines of `-singlestep -d nochain,exec` (checked: 1 605 461 both ways for a start-up), with
# far fewer log lines (one per block, not per instruction). The log goes through a pipe to awk,
# never to disk.
#
#   tools/insn_count.sh [--iterations=N] [--x86-only | --aarch64-only] [KERNEL...]
#
# Also runs kernel_count --check under qemu (the dense run path against the entry path on
# aarch64) and stops if it fails. Takes ~10 min on a 2-core host (the callgrind and qemu runs).
set -euo pipefail
cd "$(dirname "$0")/.."

iterations=4
x86=1
arm=1
kernels=()
for a in "$@"; do
  case "$a" in
    --iterations=*) iterations=${a#*=} ;;
    --x86-only) arm=0 ;;
    --aarch64-only) x86=0 ;;
    -*) echo "unknown option $a" >&2; exit 2 ;;
    *) kernels+=("$a") ;;
  esac
done
# Kernel, cells one operation covers (the "per cell" divisor), what a cell is.
table=(
  "fuse_dense_rows/256 65536 patch cell"
  "fuse_dense_rows/512 65536 patch cell"
  "fuse_dense_spans/256 65536 patch cell"
  "fuse_dense_spans/512 65536 patch cell"
  "limit_rows 65536 patch cell"
  "limit_spans 65536 patch cell"
  "scroll8_1row/512 512 entering cell (8 layers)"
  "scroll8_10row/512 5120 entering cell (8 layers)"
  "scroll8_50row/512 25600 entering cell (8 layers)"
  "full_copy/512 262144 window cell (8 layers, 20 B)"
)

if ((x86)); then
  nice -n 19 cmake --preset host >/dev/null
  nice -n 19 cmake --build build/host -j1 --target fg_bench >/dev/null
fi
qemu=(qemu-aarch64-static -L /usr/aarch64-linux-gnu
  -E LD_LIBRARY_PATH=/lib:/usr/lib/aarch64-linux-gnu)
if ((arm)); then
  nice -n 19 cmake --preset aarch64 >/dev/null
  nice -n 19 cmake --build build/aarch64 -j1 --target fg_ism_lidar >/dev/null
  lib=build/aarch64/firmware
  # The flags of the aarch64 preset's Release build (firmware/bench/CMakeLists.txt's fg_bench).
  nice -n 19 aarch64-linux-gnu-g++ -std=c++17 -O3 -DNDEBUG -ffp-contract=off -Wall -Wextra \
    -Wshadow -Werror -Ifirmware -isystem /usr/include/eigen3 \
    firmware/bench/kernel_count.cc firmware/bench/workloads.cc \
    $lib/ism/lidar/libfg_ism_lidar.a $lib/ism/libfg_ism.a $lib/pose/libfg_pose.a \
    $lib/grid/libfg_grid.a $lib/core/libfg_core.a -o build/aarch64/kernel_count
  "${qemu[@]}" build/aarch64/kernel_count --check
fi

x86_count() {  # kernel iterations -> instructions of the whole process
  valgrind --tool=callgrind --callgrind-out-file=/dev/null build/host/firmware/bench/fg_bench \
    --kernel="$1" --iterations="$2" 2>&1 >/dev/null | sed -n 's/.*Collected : \([0-9]*\).*/\1/p'
}
arm_count() {
  "${qemu[@]}" -d nochain,exec,in_asm -D /dev/fd/3 build/aarch64/kernel_count \
    --kernel="$1" --iterations="$2" 3>&1 >/dev/null 2>&1 | awk '
      /^IN:/ { inb = 1; first = ""; n = 0; next }
      inb && /^0x/ { if (first == "") { first = $1; sub(/^0x0*/, "", first); sub(/:$/, "", first) }
                     n++; next }
      inb && /^$/ { if (first != "") len[first] = n; inb = 0; next }
      /^Trace/ { split($0, f, "/"); pc = f[2]; sub(/^0*/, "", pc)
                 if (!(pc in len)) { print "untranslated block " pc > "/dev/stderr"; exit 1 }
                 total += len[pc] }
      END { print total }'
}
per_op() {  # count function, kernel -> instructions per operation (mean over the iterations)
  local n0 nn
  nn=$("$1" "$2" "$iterations")
  n0=$("$1" "$2" 0)
  echo $(((nn - n0) / iterations))
}

echo
echo "| kernel | x86-64 instr / op | x86-64 per cell | aarch64 instr / op | aarch64 per cell" \
  "| cell |"
echo "|---|---:|---:|---:|---:|---|"
for row in "${table[@]}"; do
  read -r name cells unit <<<"$row"
  if ((${#kernels[@]})) && [[ ! " ${kernels[*]} " == *" $name "* ]]; then continue; fi
  x="-"; xc="-"; r="-"; rc="-"
  if ((x86)); then
    x=$(per_op x86_count "$name")
    xc=$(awk -v a="$x" -v c="$cells" 'BEGIN { printf "%.2f", a / c }')
  fi
  if ((arm)); then
    r=$(per_op arm_count "$name")
    rc=$(awk -v a="$r" -v c="$cells" 'BEGIN { printf "%.2f", a / c }')
  fi
  echo "| $name | $x | $xc | $r | $rc | $unit |"
done
echo
echo "($iterations iterations minus 0; fusions alternate the patch and its mirror, scrolls go" \
  "back and forth, as in fg_bench)"
