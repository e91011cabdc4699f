#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "core/allocation_counter_test_support.h"
#include "gpio/fake_lines.h"
#include "gpio/gpio_config.h"
#include "gpio/gpiod_board.h"
#include "gpio/panel.h"
#include "gpio/status_led.h"
#include "gpio/work_switch.h"

namespace fg::gpio {
namespace {

constexpr core::TimeUs kMs = 1000;
constexpr core::TimeUs kCycle = 10 * kMs;

// ---- work switch ------------------------------------------------------------------------------

TEST(WorkSwitch, StartsRaisedAndTakesALoweredSwitchAfterOneDebounceInterval) {
  FakeInputLine line;
  line.set(true);
  WorkSwitch sw(line, 50 * kMs);
  core::TimeUs t = 1'000'000;
  sw.update(t);
  EXPECT_FALSE(sw.lowered());
  for (int k = 1; k < 5; ++k) {  // 10 .. 40 ms: still within the interval
    sw.update(t + k * kCycle);
    EXPECT_FALSE(sw.lowered()) << k;
  }
  sw.update(t + 5 * kCycle);  // 50 ms of agreeing readings
  EXPECT_TRUE(sw.lowered());
  EXPECT_EQ(sw.counters().changes.value(), 1u);
  EXPECT_EQ(line.reads(), 6u);  // one read a cycle
}

TEST(WorkSwitch, BounceShorterThanTheIntervalNeverChangesTheState) {
  FakeInputLine line;
  WorkSwitch sw(line, 50 * kMs);
  core::TimeUs t = 0;
  // Contacts bouncing for 200 ms: never 50 ms of agreement, so the state stays raised.
  for (int k = 0; k < 20; ++k) {
    line.set(k % 4 < 2);  // 20 ms lowered, 20 ms raised
    sw.update(t += kCycle);
    EXPECT_FALSE(sw.lowered()) << k;
  }
  // Then it settles lowered: taken 50 ms after the first reading of the settled run.
  line.set(true);
  const core::TimeUs settled = t + kCycle;
  for (t = settled; t < settled + 50 * kMs; t += kCycle) {
    sw.update(t);
    EXPECT_FALSE(sw.lowered());
  }
  sw.update(t);
  EXPECT_TRUE(sw.lowered());
  // A 30 ms raised glitch while lowered is ignored.
  line.set(false);
  for (int k = 0; k < 3; ++k) sw.update(t += kCycle);
  line.set(true);
  sw.update(t += kCycle);
  for (int k = 0; k < 10; ++k) {
    sw.update(t += kCycle);
    EXPECT_TRUE(sw.lowered());
  }
  EXPECT_EQ(sw.counters().changes.value(), 1u);
}

TEST(WorkSwitch, ARaisedSwitchStopsMappingOneIntervalLater) {
  FakeInputLine line;
  line.set(true);
  WorkSwitch sw(line, 20 * kMs);
  core::TimeUs t = 0;
  for (int k = 0; k < 5; ++k) sw.update(t += kCycle);
  ASSERT_TRUE(sw.lowered());
  line.set(false);
  sw.update(t += kCycle);  // first raised reading
  sw.update(t += kCycle);  // 10 ms
  EXPECT_TRUE(sw.lowered());
  sw.update(t += kCycle);  // 20 ms
  EXPECT_FALSE(sw.lowered());
}

TEST(WorkSwitch, ZeroDebounceFollowsEveryReading) {
  FakeInputLine line;
  WorkSwitch sw(line, 0);
  line.set(true);
  sw.update(1);
  EXPECT_TRUE(sw.lowered());
  line.set(false);
  sw.update(2);
  EXPECT_FALSE(sw.lowered());
}

TEST(WorkSwitch, FailedReadsCountAndReadAsRaised) {
  FakeInputLine line;
  line.set(true);
  WorkSwitch sw(line, 20 * kMs);
  core::TimeUs t = 0;
  for (int k = 0; k < 4; ++k) sw.update(t += kCycle);
  ASSERT_TRUE(sw.lowered());
  line.set_fails(true);
  sw.update(t += kCycle);  // one failure: debounced like a glitch
  EXPECT_TRUE(sw.lowered());
  sw.update(t += kCycle);
  sw.update(t += kCycle);  // failing for 20 ms: raised (nothing mapped that may not be worked)
  EXPECT_FALSE(sw.lowered());
  EXPECT_EQ(sw.counters().read_errors.value(), 3u);
}

// ---- LED patterns -----------------------------------------------------------------------------

/// The pattern's level every 50 ms over `ms` milliseconds, as a string of '#' and '.'.
std::string trace(LedPattern p, int ms) {
  std::string s;
  for (int t = 0; t < ms; t += 50) s += led_lit(p, static_cast<core::TimeUs>(t) * kMs) ? '#' : '.';
  return s;
}

TEST(StatusLedPattern, EachStateHasItsOwnPattern) {
  // 50 ms steps over two seconds.
  EXPECT_EQ(trace(LedPattern::kOff, 2000), std::string(40, '.'));
  EXPECT_EQ(trace(LedPattern::kMapping, 2000), std::string(40, '#'));
  EXPECT_EQ(trace(LedPattern::kClaiming, 1000), "#####.....#####.....");
  EXPECT_EQ(trace(LedPattern::kReady, 2000), "##..................##..................");
  EXPECT_EQ(trace(LedPattern::kFault, 2000), "##..##..............##..##..............");
}

TEST(StatusLedPattern, ChosenByClaimStateMappingAndFaults) {
  EXPECT_EQ(led_pattern(true, false, false, true), LedPattern::kClaiming);
  EXPECT_EQ(led_pattern(false, true, false, false), LedPattern::kFault);   // cannot claim
  EXPECT_EQ(led_pattern(false, false, true, true), LedPattern::kMapping);  // mapping wins a fault
  EXPECT_EQ(led_pattern(false, false, false, true), LedPattern::kFault);
  EXPECT_EQ(led_pattern(false, false, false, false), LedPattern::kReady);
  EXPECT_STREQ(led_pattern_name(LedPattern::kFault), "fault");
}

TEST(StatusLed, WritesOnlyOnLevelChangesAndRestartsAPatternLit) {
  FakeOutputLine line;
  StatusLed led(line);
  core::TimeUs t = 5'000'000;
  for (int k = 0; k < 100; ++k) led.show(LedPattern::kClaiming, t + k * kCycle);  // 1 s at 10 ms
  // 2 Hz: lit at 0, dark at 250, lit at 500, dark at 750 ms: four writes.
  EXPECT_EQ(line.writes(), 4u);
  EXPECT_EQ(line.edges(), 4u);  // the first write lights it from dark
  t += 1'000'000;
  led.show(LedPattern::kFault, t);  // mid-pattern change: the new one starts lit
  EXPECT_TRUE(line.level());
  EXPECT_EQ(led.pattern(), LedPattern::kFault);
  led.show(LedPattern::kMapping, t + kCycle);
  EXPECT_TRUE(line.level());
  EXPECT_EQ(line.writes(), 5u);  // still lit: no write for the change to mapping
}

TEST(StatusLed, AFailedWriteIsCountedAndRetried) {
  FakeOutputLine line;
  StatusLed led(line);
  line.set_fails(true);
  led.show(LedPattern::kMapping, 0);
  EXPECT_EQ(led.counters().write_errors.value(), 1u);
  EXPECT_FALSE(led.lit());
  line.set_fails(false);
  led.show(LedPattern::kMapping, kCycle);
  EXPECT_TRUE(line.level());
  EXPECT_TRUE(led.lit());
}

// ---- panel ------------------------------------------------------------------------------------

TEST(Panel, TogglesTheWatchdogEveryCycleAndReportsTheSwitch) {
  FakeInputLine sw;
  FakeOutputLine led, dog;
  Panel panel(sw, 30 * kMs, led, &dog);
  ASSERT_NE(panel.watchdog(), nullptr);
  sw.set(true);
  core::TimeUs t = 0;
  for (int k = 0; k < 10; ++k) {
    panel.sample(t);
    panel.indicate(LedPattern::kReady, t);
    panel.kick_watchdog();
    t += kCycle;
  }
  EXPECT_TRUE(panel.implement_lowered());
  EXPECT_EQ(dog.writes(), 10u);
  EXPECT_EQ(dog.edges(), 10u);  // low -> high -> low ...: every kick is an edge
  EXPECT_EQ(sw.reads(), 10u);
  Panel without(sw, 0, led, nullptr);
  EXPECT_EQ(without.watchdog(), nullptr);
  without.kick_watchdog();  // no line: nothing to do
}

TEST(Panel, ACycleAllocatesNothing) {
  FakeInputLine sw;
  FakeOutputLine led, dog;
  Panel panel(sw, 50 * kMs, led, &dog);
  fg::testing::allocations_reset();
  fg::testing::allocations_arm(true);
  for (int k = 0; k < 1000; ++k) {
    const core::TimeUs t = static_cast<core::TimeUs>(k) * kCycle;
    sw.set(k % 200 < 100);
    panel.sample(t);
    panel.indicate(k % 300 < 150 ? LedPattern::kFault : LedPattern::kClaiming, t);
    panel.kick_watchdog();
  }
  fg::testing::allocations_arm(false);
  EXPECT_EQ(fg::testing::allocations(), 0);
  EXPECT_GT(led.edges(), 10u);
}

// ---- configuration ----------------------------------------------------------------------------

TEST(GpioConfig, LineReferencesAreNamesOrOffsets) {
  LineRef r;
  ASSERT_TRUE(parse_line_ref("12", r));
  EXPECT_TRUE(r.by_offset);
  EXPECT_EQ(r.offset, 12u);
  ASSERT_TRUE(parse_line_ref("WORK_SW", r));
  EXPECT_FALSE(r.by_offset);
  EXPECT_EQ(r.name, "WORK_SW");
  ASSERT_TRUE(parse_line_ref("12a", r));  // not all digits: a name
  EXPECT_FALSE(r.by_offset);
  EXPECT_FALSE(parse_line_ref("", r));
  EXPECT_FALSE(parse_line_ref("65536", r));
  EXPECT_FALSE(parse_line_ref("1234567", r));
}

TEST(GpioConfig, AnEnabledConfigNeedsAChipASwitchAndAnLedOnDistinctLines) {
  GpioConfig c;
  std::vector<std::string> errors;
  validate(c, errors);  // disabled: nothing checked
  EXPECT_TRUE(errors.empty());
  c.enabled = true;
  validate(c, errors);
  ASSERT_EQ(errors.size(), 3u);
  EXPECT_EQ(errors[0].rfind("gpio.chip: missing", 0), 0u) << errors[0];
  EXPECT_EQ(errors[1].rfind("gpio.work_switch_line: missing", 0), 0u) << errors[1];
  EXPECT_EQ(errors[2].rfind("gpio.led_line: missing", 0), 0u) << errors[2];
  errors.clear();
  c.chip = "gpiochip0";
  c.work_switch_line = "3";
  c.led_line = "LED";
  c.watchdog_line = "3";
  validate(c, errors);
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0], "gpio.watchdog_line = \"3\": the same line as gpio.work_switch_line");
  errors.clear();
  c.watchdog_line = "99999";
  validate(c, errors);
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0], "gpio.watchdog_line = \"99999\": an offset must be 0 .. 65535");
}

TEST(GpioBackend, WithoutLibgpiodAnEnabledConfigIsAClearStartUpError) {
  if (gpiod_available()) GTEST_SKIP() << "this build has libgpiod (fg_gpio_gpiod_test covers it)";
  GpioConfig c;
  c.enabled = true;
  c.chip = "gpiochip0";
  c.work_switch_line = "0";
  c.led_line = "1";
  std::string error;
  EXPECT_EQ(open_gpiod_board(c, error), nullptr);
  EXPECT_NE(error.find("built without libgpiod"), std::string::npos) << error;
}

}  // namespace
}  // namespace fg::gpio
