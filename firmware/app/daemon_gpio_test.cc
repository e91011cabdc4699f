// The daemon with GPIO injected on fakes: the work switch gates the sections, the LED follows
// the state, the watchdog toggles once a cycle.
#include <gtest/gtest.h>

#include "app/daemon.h"
#include "app/daemon_test_support.h"
#include "bus/fake_can_port.h"
#include "gpio/fake_lines.h"
#include "gpio/panel.h"

namespace fg::gpio {
namespace {

class DaemonGpio : public ::testing::Test {
 protected:
  DaemonGpio()
      : panel_(switch_, 50'000, led_, &watchdog_),
        daemon_(app::testing::no_gnss_config(), port_, nullptr, clock_) {
    daemon_.attach_gpio(&panel_);
    daemon_.start(clock_.now_us());
  }

  /// Cycles every 10 ms for `duration_us`, the tractor every 100 ms when `feed`.
  void run(core::TimeUs duration_us, bool feed = true) {
    const core::TimeUs end = clock_.now_us() + duration_us;
    while (clock_.now_us() < end) {
      clock_.advance_us(10'000);
      if (feed && (clock_.now_us() / 10'000) % 10 == 0)
        tractor_.tick(port_, 100'000, clock_.now_us());
      daemon_.cycle(clock_.now_us());
      ++cycles_;
      port_.clear_sent();
    }
  }

  FakeInputLine switch_;
  FakeOutputLine led_;
  FakeOutputLine watchdog_;
  Panel panel_;
  core::FakeClock clock_{10'000'000};
  bus::FakeCanPort port_;
  app::Daemon daemon_;
  app::testing::Tractor tractor_;
  int cycles_ = 0;
};

TEST_F(DaemonGpio, SectionsMapOnlyWhileTheWorkSwitchReadsLowered) {
  switch_.set(false);  // raised, while the process data says all 8 sections work
  run(10'000'000);
  EXPECT_EQ(daemon_.coverage().processed_cells(), 0);
  EXPECT_FALSE(daemon_.mapping_active());
  EXPECT_EQ(daemon_.sections_on(clock_.now_us()), 0u);
  EXPECT_NE(panel_.led().pattern(), LedPattern::kMapping);

  switch_.set(true);  // lowered: 10 s at 4 m/s with the 12 m implement, less the 50 ms debounce
  run(10'000'000);
  EXPECT_TRUE(daemon_.mapping_active());
  EXPECT_EQ(daemon_.sections_on(clock_.now_us()), 0xFFu);
  EXPECT_NEAR(daemon_.coverage().processed_area_m2(), 12.0 * 40.0, 6.0);
  EXPECT_EQ(panel_.led().pattern(), LedPattern::kMapping);
  EXPECT_TRUE(led_.level());

  switch_.set(false);  // raised again: the area stops growing one debounce interval later
  run(200'000);
  const double area = daemon_.coverage().processed_area_m2();
  run(5'000'000);
  EXPECT_EQ(daemon_.coverage().processed_area_m2(), area);
  EXPECT_FALSE(daemon_.mapping_active());
  EXPECT_EQ(panel_.work_switch().counters().changes.value(), 2u);
}

TEST_F(DaemonGpio, ABouncingSwitchDoesNotMap) {
  // 20 ms lowered, 20 ms raised for 5 s: never 50 ms of agreement.
  const core::TimeUs end = clock_.now_us() + 5'000'000;
  while (clock_.now_us() < end) {
    switch_.set((clock_.now_us() / 20'000) % 2 == 0);
    run(10'000);
  }
  EXPECT_EQ(daemon_.coverage().processed_cells(), 0);
  EXPECT_EQ(panel_.work_switch().counters().changes.value(), 0u);
}

TEST_F(DaemonGpio, LedShowsClaimingThenFaultThenMapping) {
  run(100'000, false);
  EXPECT_EQ(panel_.led().pattern(), LedPattern::kClaiming);
  run(400'000, false);  // claimed; no tractor: pose lost, speed and heading missing
  ASSERT_TRUE(daemon_.claimer().claimed());
  EXPECT_GE(daemon_.faults().active_count(), 1u);
  EXPECT_EQ(panel_.led().pattern(), LedPattern::kFault);
  const std::uint32_t edges = led_.edges();
  run(2'000'000, false);  // double flash: 4 edges a second
  EXPECT_EQ(led_.edges() - edges, 8u);
  switch_.set(true);
  run(2'000'000);
  EXPECT_EQ(panel_.led().pattern(), LedPattern::kMapping);
  const std::uint32_t lit_edges = led_.edges();
  run(2'000'000);
  EXPECT_EQ(led_.edges(), lit_edges);  // steady on
  EXPECT_TRUE(led_.level());
}

TEST_F(DaemonGpio, WatchdogTogglesOnceEveryCycle) {
  run(1'000'000);
  EXPECT_EQ(cycles_, 100);
  EXPECT_EQ(watchdog_.writes(), 100u);
  EXPECT_EQ(watchdog_.edges(), 100u);
  EXPECT_EQ(switch_.reads(), 100u);  // one read a cycle
}

}  // namespace
}  // namespace fg::gpio
