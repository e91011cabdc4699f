// Zero heap allocations in the steady state of the coverage store: record_change and
// resync_step (the cycle thread's calls) and writer_step including journal blocks, fsyncs and
// snapshots. This binary replaces the allocator entry points (or, under ASan, installs its
// hooks), like firmware/app/alloc_test.cc.
#include <gtest/gtest.h>

#include <atomic>
#include <cerrno>
#include <cstdlib>
#include <new>
#include <vector>

#include "io/coverage_store.h"
#include "io/test_support.h"

namespace {

std::atomic<bool> g_counting{false};
std::atomic<long> g_allocations{0};

void note_allocation() {
  if (g_counting.load(std::memory_order_relaxed)) g_allocations.fetch_add(1);
}

}  // namespace

#if defined(__SANITIZE_ADDRESS__)
extern "C" void __sanitizer_install_malloc_and_free_hooks(void (*)(const volatile void*, std::size_t),
                                                          void (*)(const volatile void*));
namespace {
void on_malloc(const volatile void*, std::size_t) { note_allocation(); }
void on_free(const volatile void*) {}
const bool g_hooks_installed = [] {
  __sanitizer_install_malloc_and_free_hooks(on_malloc, on_free);
  return true;
}();
}  // namespace
#else
extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void* __libc_memalign(std::size_t, std::size_t);

void* malloc(std::size_t n) {
  note_allocation();
  return __libc_malloc(n);
}
void* calloc(std::size_t n, std::size_t m) {
  note_allocation();
  return __libc_calloc(n, m);
}
void* realloc(void* p, std::size_t n) {
  note_allocation();
  return __libc_realloc(p, n);
}
void* aligned_alloc(std::size_t a, std::size_t n) {
  note_allocation();
  return __libc_memalign(a, n);
}
int posix_memalign(void** out, std::size_t a, std::size_t n) {
  note_allocation();
  *out = __libc_memalign(a, n);
  return *out != nullptr ? 0 : ENOMEM;
}
}
#endif

namespace fg::io {
namespace {

TEST(CoverageStoreAllocation, CounterSeesAnAllocation) {
  g_allocations = 0;
  g_counting = true;
  int* volatile p = new int(3);
  g_counting = false;
  delete p;
  EXPECT_GE(g_allocations.load(), 1);
}

TEST(CoverageStoreAllocation, SteadyStateAllocatesNothing) {
  testing::TempDir dir;
  CoverageStore::Config c;
  c.state_dir = dir.path();
  c.width_cells = 1024;
  c.height_cells = 1024;
  c.ring_capacity = 1u << 12;
  c.snapshot_journal_bytes = 64u << 10;  // several snapshots during the measurement
  c.resync_cells_per_cycle = 4096;
  core::FakeClock clock;
  PosixFileOps ops;
  CoverageStore store(c, ops, clock);
  store.restore();
  std::vector<std::uint8_t> live(store.cell_count(), 0);
  const auto read = [&live](std::int64_t i, std::int64_t j) {
    return live[static_cast<std::size_t>(j * 1024 + i)];
  };
  std::uint32_t x = 12345;
  auto cycle = [&](int changes) {
    for (int k = 0; k < changes; ++k) {
      x = x * 1664525u + 1013904223u;
      const std::uint32_t i = x >> 12;
      if (live[i] != 255) ++live[i];
      store.record_change(i, live[i]);
    }
    store.resync_step(read);
  };

  g_allocations = 0;
  g_counting = true;
  for (int k = 0; k < 20'000; ++k) {
    cycle(k % 1000 == 0 ? 6000 : 20);  // now and then more than the ring holds: overflow
    if (k % 5 == 0) {
      clock.advance_us(50'000);
      store.writer_step(clock.now_us());
    }
  }
  g_counting = false;

  EXPECT_EQ(g_allocations.load(), 0);
  const auto n = store.counters();
  EXPECT_GT(n.ring_overflows, 0u);
  EXPECT_GT(n.resync_cells, 1'000'000u);
  EXPECT_GT(n.blocks_written, 1000u);
  EXPECT_GT(n.fsyncs, 100u);
  EXPECT_GE(n.snapshots, 3u);
  EXPECT_EQ(n.write_errors, 0u);
}

}  // namespace
}  // namespace fg::io
