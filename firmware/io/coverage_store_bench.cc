// Figures for the coverage store (not pass/fail): writer throughput, snapshot and restore
// time of the default 16 Mi-cell map (clean, and with one journal block damaged: the
// resynchronising scan), and the cost of loading the restored cells into a CoverageMap.
// Usage: fg_io_bench [state_dir]   (default: a fresh directory under $TMPDIR or /tmp)
#include <chrono>
#include <cstdio>
#include <random>
#include <vector>

#include "io/coverage_link.h"
#include "io/store_test_support.h"

using namespace fg;

namespace {

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

int main(int argc, char** argv) {
  io::testing::TempDir tmp;
  const std::string dir = argc > 1 ? argv[1] : tmp.path();
  const grid::CoverageMap::Config mc{0.25, 4096, 4096};  // 16 Mi cells, 104 ha (the default)
  auto c = io::store_config_for(mc, dir);
  c.snapshot_interval_us = ~0ull;
  c.snapshot_journal_bytes = ~0ull;
  core::FakeClock clock;
  io::PosixFileOps ops;
  std::vector<std::uint8_t> live(static_cast<std::size_t>(mc.width_cells) * mc.height_cells, 0);

  double writer_s = 0.0;
  std::uint64_t records = 0;
  io::CoverageStore::Counters after{};
  {
    io::CoverageStore store(c, ops, clock);
    store.restore();
    std::mt19937 rng(1);
    std::uniform_int_distribution<std::uint32_t> cell(0,
                                                      static_cast<std::uint32_t>(live.size() - 1));
    // Writer throughput: the ring filled to capacity between steps (a 50 ms poll), fsync
    // every 500 ms of fake time (a real fsync).
    for (int step = 0; step < 400; ++step) {
      for (std::size_t k = 0; k < c.ring_capacity; ++k) {
        const std::uint32_t i = cell(rng);
        if (live[i] != 255) ++live[i];
        store.record_change(i, live[i]);
      }
      records += c.ring_capacity;
      clock.advance_us(50'000);
      const auto t0 = std::chrono::steady_clock::now();
      store.writer_step(clock.now_us());
      writer_s += seconds_since(t0);
    }
    after = store.counters();
    std::printf(
        "writer: %llu changes in %.3f s = %.2f M changes/s, journal %.1f MB/s "
        "(%u blocks, %u fsyncs, %u overflows)\n",
        static_cast<unsigned long long>(records), writer_s, records / writer_s / 1e6,
        after.bytes_written / writer_s / 1e6, after.blocks_written, after.fsyncs,
        after.ring_overflows);
    for (int k = 0; k < 3; ++k) {
      const auto t0 = std::chrono::steady_clock::now();
      const bool ok = store.snapshot_now(clock.now_us());
      std::printf("snapshot of %zu cells (%.1f MiB): %.1f ms incl. fsync + rename%s\n", live.size(),
                  live.size() / 1048576.0, seconds_since(t0) * 1e3, ok ? "" : " FAILED");
    }
    // A journal after the last snapshot, for the restore figure: ~1 M records.
    for (int step = 0; step < 16; ++step) {
      for (std::size_t k = 0; k < c.ring_capacity; ++k) {
        const std::uint32_t i = cell(rng);
        if (live[i] != 255) ++live[i];
        store.record_change(i, live[i]);
      }
      clock.advance_us(50'000);
      store.writer_step(clock.now_us());
    }
  }
  io::CoverageStore store(c, ops, clock);
  const auto t0 = std::chrono::steady_clock::now();
  const auto rep = store.restore();
  const double restore_s = seconds_since(t0);
  const bool same = std::equal(live.begin(), live.end(), store.cells());
  std::printf("restore: snapshot + %u journal blocks (%u records) in %.1f ms, %s\n",
              rep.blocks_replayed, rep.records_replayed, restore_s * 1e3,
              same ? "equal to the live map" : "MISMATCH");
  grid::CoverageMap map(mc);
  const auto t1 = std::chrono::steady_clock::now();
  io::load_map(map, store);
  std::printf("load_map into CoverageMap (%lld cells covered): %.1f ms\n",
              static_cast<long long>(map.processed_cells()), seconds_since(t1) * 1e3);
  // One bit flipped in the middle of the journal: the scan resynchronises on the next block.
  const std::string journal = dir + "/coverage.journal";
  auto bytes = io::testing::read_bytes(journal);
  bytes[bytes.size() / 2] ^= 0x10;
  io::testing::write_bytes(journal, bytes);
  io::CoverageStore damaged(c, ops, clock);
  const auto t2 = std::chrono::steady_clock::now();
  const auto drep = damaged.restore();
  std::printf(
      "restore with one damaged block: %u blocks replayed, %u lost, %llu bytes skipped "
      "in %.1f ms (including the snapshot that makes them durable)\n",
      drep.blocks_replayed, drep.blocks_lost, static_cast<unsigned long long>(drep.bytes_skipped),
      seconds_since(t2) * 1e3);
  return same ? 0 : 1;
}
