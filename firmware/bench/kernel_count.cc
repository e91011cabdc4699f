// kernel_count: fg_bench's --kernel and --check (kernel_runs.h) without Google Benchmark, for a
// target where it is not built (aarch64 under qemu-user); tools/insn_count.sh builds and runs it.
#include <cstdio>

#include "bench/kernel_runs.h"

int main(int argc, char** argv) {
  const int rc = fg::bench::kernel_main(argc, argv);
  if (rc >= 0) return rc;
  std::fprintf(stderr, "usage: kernel_count --kernel=NAME [--iterations=N] | --check\n");
  return 2;
}
