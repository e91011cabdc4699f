// Kill-9 test of the persistence: a forked child drives a straight pass in real
// time (10 ms cycles, 4 m/s, 12 m implement of 8 sections) with the store's writer thread
// running; the parent SIGKILLs it at a random moment 0.2-1.0 s after it is up, restores from
// the files and checks the map: it restores without rejection and its processed area is
// <= the truth and >= the truth minus 1 s of driving (12 m x 4 m/s x 1 s = 48 m2). 50 runs,
// each continuing the pass from the previous one's restored state.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/mman.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <random>
#include <thread>

#include "app/footprint_test_support.h"
#include "core/sanitizer_scale_test_support.h"
#include "io/coverage_link.h"
#include "io/store_test_support.h"

namespace fg::io {
namespace {

constexpr double kSpeedMps = 4.0;
constexpr double kWidthM = 12.0;
constexpr std::int64_t kCyclePeriodNs = 10'000'000;
constexpr int kRuns = fg::testing::sanitizer_scaled(50, 4);  // 12 under ASan

struct Shared {
  std::atomic<int> state;  // 0 starting, 1 running, -1 child failed
  std::atomic<std::int64_t> truth_cells;
  std::atomic<double> x_m;  // reference point position (continues next run)
  std::atomic<std::uint32_t> snapshots;
  std::atomic<std::uint32_t> blocks;
  std::atomic<std::uint32_t> max_ring_overflows;
};

ism::ImplementGeometry twelve_metres() { return app::testing::twelve_metre_implement(); }

const grid::CoverageMap::Config kMap{0.25, 4096, 256};  // 1024 m x 64 m, 1 Mi cells

CoverageStore::Config store_config(const std::string& dir) {
  auto c = store_config_for(kMap, dir);
  c.snapshot_interval_us = 300'000;  // snapshots inside most runs: kills land on them too
  return c;
}

void add_ns(timespec& t, std::int64_t ns) {
  t.tv_nsec += ns;
  while (t.tv_nsec >= 1'000'000'000) {
    t.tv_nsec -= 1'000'000'000;
    ++t.tv_sec;
  }
}

[[noreturn]] void run_child(const std::string& dir, Shared& sh) {
  core::SteadyClock clock;
  PosixFileOps ops;
  CoverageStore store(store_config(dir), ops, clock);
  const auto report = store.restore();
  grid::CoverageMap map(kMap);
  if (report.snapshot == CoverageStore::SnapshotState::kRejected || report.journal_rejected ||
      !load_map(map, store) || !store.start()) {
    sh.state = -1;
    _exit(1);
  }
  app::testing::FootprintRig rig(twelve_metres());
  StoreChangeSink sink(store);
  map.set_change_sink(&sink);
  double x = sh.x_m.load();
  sh.truth_cells = map.processed_cells();
  sh.state = 1;
  timespec next;
  clock_gettime(CLOCK_MONOTONIC, &next);
  for (;;) {
    add_ns(next, kCyclePeriodNs);
    clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, nullptr);
    x += kSpeedMps * 1e-9 * static_cast<double>(kCyclePeriodNs);
    const pose::Pose2 pose{x, 0.0, 0.0};  // heading east along the field
    // The sweep hands its changes to the store as it makes them and the truth is published
    // right after: a kill between the two lets the files lead the truth by one cycle's sweep.
    rig.sweep(pose, 0xFF, map);
    sh.truth_cells = map.processed_cells();
    sh.x_m = x;
    store.resync_step(cell_reader(map));
    const auto n = store.counters();
    sh.snapshots = n.snapshots;
    sh.blocks = n.blocks_written;
    if (n.ring_overflows > sh.max_ring_overflows) sh.max_ring_overflows = n.ring_overflows;
  }
}

TEST(CoverageStoreKill9, RandomKillsLoseAtMostOneSecondAndNeverCorrupt) {
  testing::TempDir dir;
  auto* sh = static_cast<Shared*>(
      mmap(nullptr, sizeof(Shared), PROT_READ | PROT_WRITE, MAP_SHARED | MAP_ANONYMOUS, -1, 0));
  ASSERT_NE(sh, MAP_FAILED);
  new (sh) Shared{};
  sh->x_m = -500.0;
  std::mt19937 rng(static_cast<unsigned>(getpid()));
  std::uniform_int_distribution<int> kill_after_ms(200, 1000);
  const double cell_m2 = kMap.resolution_m * kMap.resolution_m;
  const double bound_m2 = kWidthM * kSpeedMps * 1.0;
  double worst_loss_m2 = 0.0, total_loss_m2 = 0.0;
  std::uint32_t kills_with_snapshot = 0, torn_tails = 0;
  const auto t0 = std::chrono::steady_clock::now();

  for (int run = 0; run < kRuns; ++run) {
    sh->state = 0;
    sh->snapshots = 0;
    const pid_t pid = fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) run_child(dir.path(), *sh);
    for (int k = 0; k < 5000 && sh->state.load() == 0; ++k) {
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    ASSERT_EQ(sh->state.load(), 1) << "child failed to start in run " << run;
    std::this_thread::sleep_for(std::chrono::milliseconds(kill_after_ms(rng)));
    kill(pid, SIGKILL);
    int status = 0;
    ASSERT_EQ(waitpid(pid, &status, 0), pid);
    ASSERT_TRUE(WIFSIGNALED(status));
    if (sh->snapshots.load() > 0) ++kills_with_snapshot;

    const std::int64_t truth = sh->truth_cells.load();
    core::SteadyClock clock;
    PosixFileOps ops;
    CoverageStore store(store_config(dir.path()), ops, clock);
    const auto rep = store.restore();
    ASSERT_NE(rep.snapshot, CoverageStore::SnapshotState::kRejected) << "run " << run;
    ASSERT_FALSE(rep.journal_rejected) << "run " << run;
    ASSERT_FALSE(rep.journal_corrupt) << "run " << run;
    ASSERT_EQ(store.counters().files_rejected, 0u);
    torn_tails += rep.torn_tail ? 1 : 0;
    const double loss_m2 = static_cast<double>(truth - rep.processed_cells) * cell_m2;
    // One 10 ms sweep of a 12 m implement covers at most (12 / 0.25 + 2) x 2 cells.
    EXPECT_LE(rep.processed_cells, truth + 100) << "run " << run;
    EXPECT_LE(loss_m2, bound_m2) << "run " << run;
    worst_loss_m2 = std::max(worst_loss_m2, loss_m2);
    total_loss_m2 += loss_m2;
  }
  const double elapsed_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf(
      "kill-9: %d kills in %.1f s, pass driven to x = %.1f m; worst loss %.2f m2 = %.3f s of "
      "driving (mean %.2f m2); %u runs had snapshotted, %u restores cut a torn tail, max ring "
      "overflows %u\n",
      kRuns, elapsed_s, sh->x_m.load(), worst_loss_m2, worst_loss_m2 / (kWidthM * kSpeedMps),
      total_loss_m2 / kRuns, kills_with_snapshot, torn_tails, sh->max_ring_overflows.load());
  EXPECT_GT(sh->x_m.load(), -500.0 + 0.2 * kSpeedMps * kRuns * 0.9);  // the pass advanced
  munmap(sh, sizeof(Shared));
}

// ---- kills aimed at snapshot writes -------------------------------------------------------
// The child's FileOps tells the parent when a snapshot's temporary is open (from its open to
// its rename) and, at each successful fsync, how many cells the writer's copy held (what is on
// disk intact by then). The parent kills inside that window, 0-3 ms after it opened, on a
// 16 Mi-cell map whose 16 MiB snapshot takes long enough to be hit mid-write. A kill there
// loses the changes that waited in the ring while the writer wrote the snapshot (the known
// limit in coverage_store.h), never anything that was on disk.

struct SnapShared {
  std::atomic<int> state;
  std::atomic<int> in_snapshot;
  std::atomic<std::int64_t> durable_cells;
  std::atomic<std::int64_t> truth_cells;
  std::atomic<double> x_m;
};

// A quarter of the map under the sanitizers, where a 16 MiB snapshot (and the wrapper's count
// at each fsync) is 10-20x slower; the release tier runs the full one.
const grid::CoverageMap::Config kBigMap{0.25, 4096, fg::testing::kSanitized ? 1024 : 4096};

CoverageStore::Config big_store_config(const std::string& dir) {
  auto c = store_config_for(kBigMap, dir);
  c.snapshot_interval_us = 300'000;
  c.require_datum = true;  // as the daemon runs it
  return c;
}

bool ends_with(const char* s, const char* tail) {
  const std::size_t n = std::strlen(s), t = std::strlen(tail);
  return n >= t && std::strcmp(s + n - t, tail) == 0;
}

class WatchedFileOps final : public PosixFileOps {
 public:
  explicit WatchedFileOps(SnapShared& sh) : sh_(sh) {}
  const CoverageStore* store = nullptr;
  int open(const char* path, int flags, unsigned mode) override {
    const int fd = PosixFileOps::open(path, flags, mode);
    if (fd >= 0 && (flags & O_CREAT) != 0 && ends_with(path, "coverage.snap.tmp"))
      sh_.in_snapshot = 1;
    return fd;
  }
  int rename(const char* from, const char* to) override {
    const int r = PosixFileOps::rename(from, to);
    if (ends_with(from, "coverage.snap.tmp")) sh_.in_snapshot = 0;
    return r;
  }
  int fsync(int fd) override {
    const int r = PosixFileOps::fsync(fd);
    if (r == 0) durable();
    return r;
  }
  int fsync_dir(const char* dir) override {
    const int r = PosixFileOps::fsync_dir(dir);
    if (r == 0) durable();
    return r;
  }

 private:
  void durable() {  // the writer thread calls fsync: its copy is safe to read here
    if (store == nullptr) return;
    const std::uint8_t* c = store->cells();
    std::int64_t n = 0;
    for (std::size_t k = 0; k < store->cell_count(); ++k) n += c[k] != 0;
    sh_.durable_cells = n;
  }
  SnapShared& sh_;
};

[[noreturn]] void run_snapshot_child(const std::string& dir, SnapShared& sh) {
  core::SteadyClock clock;
  WatchedFileOps ops(sh);
  CoverageStore store(big_store_config(dir), ops, clock);
  const auto report = store.restore();
  grid::CoverageMap map(kBigMap);
  if (report.snapshot == CoverageStore::SnapshotState::kRejected || report.journal_rejected ||
      report.journal_corrupt || !load_map(map, store)) {
    sh.state = -1;
    _exit(1);
  }
  ops.store = &store;
  store.set_datum({52.0, 10.0, 100.0});
  if (!store.start()) _exit(1);
  app::testing::FootprintRig rig(twelve_metres());
  StoreChangeSink sink(store);
  map.set_change_sink(&sink);
  double x = sh.x_m.load();
  sh.truth_cells = map.processed_cells();
  sh.state = 1;
  timespec next;
  clock_gettime(CLOCK_MONOTONIC, &next);
  for (;;) {
    add_ns(next, kCyclePeriodNs);
    clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, nullptr);
    x += kSpeedMps * 1e-9 * static_cast<double>(kCyclePeriodNs);
    rig.sweep(pose::Pose2{x, 0.0, 0.0}, 0xFF, map);
    sh.truth_cells = map.processed_cells();
    sh.x_m = x;
    store.resync_step(cell_reader(map));
  }
}

TEST(CoverageStoreKill9, KillsInsideSnapshotWritesLoseNothingThatWasOnDisk) {
  testing::TempDir dir;
  auto* sh = static_cast<SnapShared*>(
      mmap(nullptr, sizeof(SnapShared), PROT_READ | PROT_WRITE, MAP_SHARED | MAP_ANONYMOUS, -1, 0));
  ASSERT_NE(sh, MAP_FAILED);
  new (sh) SnapShared{};
  sh->x_m = -500.0;
  constexpr int kKills = fg::testing::sanitizer_scaled(30, 4);
  std::mt19937 rng(static_cast<unsigned>(getpid()));
  std::uniform_int_distribution<int> delay_us(0, 3000);
  const double cell_m2 = kBigMap.resolution_m * kBigMap.resolution_m;
  int inside = 0;
  double worst_loss_m2 = 0.0;
  std::int64_t last_restored = 0;
  for (int run = 0; run < kKills; ++run) {
    sh->state = 0;
    sh->in_snapshot = 0;
    sh->durable_cells = last_restored;  // on disk at the start: what was restored
    const pid_t pid = fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) run_snapshot_child(dir.path(), *sh);
    for (int k = 0; k < 10000 && sh->state.load() == 0; ++k) {
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    ASSERT_EQ(sh->state.load(), 1) << "child failed to start in run " << run;
    for (int k = 0; k < 40000 && sh->in_snapshot.load() == 0; ++k) {
      std::this_thread::sleep_for(std::chrono::microseconds(50));
    }
    ASSERT_EQ(sh->in_snapshot.load(), 1) << "no snapshot within 2 s in run " << run;
    std::this_thread::sleep_for(std::chrono::microseconds(delay_us(rng)));
    const std::int64_t durable = sh->durable_cells.load();
    const std::int64_t truth = sh->truth_cells.load();
    kill(pid, SIGKILL);
    inside += sh->in_snapshot.load();
    int status = 0;
    ASSERT_EQ(waitpid(pid, &status, 0), pid);

    core::SteadyClock clock;
    PosixFileOps ops;
    CoverageStore store(big_store_config(dir.path()), ops, clock);
    const auto rep = store.restore();
    ASSERT_NE(rep.snapshot, CoverageStore::SnapshotState::kRejected) << "run " << run;
    ASSERT_FALSE(rep.journal_rejected || rep.journal_corrupt || rep.map_without_datum) << run;
    ASSERT_EQ(store.counters().files_rejected, 0u);
    EXPECT_GE(rep.processed_cells, durable) << "run " << run;  // nothing on disk was lost
    EXPECT_LE(rep.processed_cells, truth + 100) << "run " << run;
    const double loss_m2 = static_cast<double>(truth - rep.processed_cells) * cell_m2;
    // The loss is what waited in the ring while the snapshot was written: a timing figure,
    // bounded in the release tier; under the sanitizers (10-20x slower snapshots) only the
    // invariants above are checked.
    if (!fg::testing::kSanitized) {
      EXPECT_LE(loss_m2, kWidthM * kSpeedMps * 1.0) << "run " << run;
    }
    worst_loss_m2 = std::max(worst_loss_m2, loss_m2);
    last_restored = rep.processed_cells;
  }
  std::printf(
      "kill-9 in snapshots: %d kills, %d inside a snapshot's write (before its rename); "
      "worst loss %.2f m2 = %.3f s of driving; restored >= the last fsync every time\n",
      kKills, inside, worst_loss_m2, worst_loss_m2 / (kWidthM * kSpeedMps));
  EXPECT_GE(inside, kKills / 2);
  munmap(sh, sizeof(SnapShared));
}

}  // namespace
}  // namespace fg::io
