#include "app/executive.h"

#include <gtest/gtest.h>

#include <vector>

namespace fg::app {
namespace {

/// A cycle target whose cycles "take" a scripted time on the fake clock.
struct ScriptedTarget {
  core::FakeClock& clock;
  std::vector<core::TimeUs> durations_us;
  std::vector<core::TimeUs> starts_us;
  int overruns = 0;
  void cycle(core::TimeUs now_us) {
    starts_us.push_back(now_us);
    const std::size_t k = starts_us.size() - 1;
    clock.advance_us(k < durations_us.size() ? durations_us[k] : 100);
  }
  void count_overrun() { ++overruns; }
};

TEST(Executive, KeepsAFixedGridAndCountsOverruns) {
  core::FakeClock clock{1'000'000};
  ScriptedTarget t{clock, {100, 100, 25'000, 100, 100, 100}, {}, 0};
  volatile std::sig_atomic_t stop = 0;
  const CycleStats stats = run_executive(t, clock, 10'000, stop, [&] {
    if (t.starts_us.size() == 6) stop = 1;
  });
  ASSERT_EQ(t.starts_us.size(), 6u);
  EXPECT_EQ(t.starts_us[1] - t.starts_us[0], 10'000u);  // grid, not "10 ms after the end"
  EXPECT_EQ(t.starts_us[2] - t.starts_us[1], 10'000u);
  // Cycle 3 took 25 ms: one overrun, the next cycle starts at once and the grid re-anchors.
  EXPECT_EQ(t.overruns, 1);
  EXPECT_EQ(t.starts_us[3] - t.starts_us[2], 25'000u);
  EXPECT_EQ(t.starts_us[4] - t.starts_us[3], 10'000u);
  EXPECT_EQ(stats.cycle.max_us, 25'000u);
  EXPECT_EQ(stats.interval.max_us, 25'000u);
  EXPECT_EQ(stats.cycle.runs, 6u);
}

}  // namespace
}  // namespace fg::app
