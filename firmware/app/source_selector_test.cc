#include "app/source_selector.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

namespace fg::app {
namespace {

using V = SourceSelector::Verdict;
constexpr std::uint64_t kTractor = 0xA00086000C0001F0ull;
constexpr std::uint64_t kForeign = 0xA00086000C000777ull;

bool speed_ok(const SourceSelector::Sample& ref, const SourceSelector::Sample& s, double dt) {
  return std::fabs(s.a) <= 25.0 && std::fabs(s.a - ref.a) <= 10.0 * dt + 0.3;
}

struct Feed {
  SourceSelector sel{SourceSelector::Config{}};
  V offer(std::uint8_t sa, std::uint64_t name, double v, core::TimeUs t, bool key = true,
          std::size_t slot = 0) {
    const SourceSelector::Sample s{v, 0.0};
    return sel.offer(sa, name, slot, key, &s, t, speed_ok);
  }
};

TEST(SourceSelector, LearnsTheOnlyClaimedNodeAfterItsKeyFramesAndTakesNoOtherNode) {
  Feed f;
  core::TimeUs t = 0;
  for (int k = 0; k < SourceSelector::kLearnFrames - 1; ++k) {
    EXPECT_EQ(f.offer(0xF0, kTractor, 4.0, t += 100'000), V::kLearning);
  }
  EXPECT_EQ(f.offer(0xF0, kTractor, 4.0, t += 100'000), V::kUse);
  EXPECT_EQ(f.sel.source_address(t), 0xF0);
  EXPECT_EQ(f.sel.counters().learned.value(), 1u);
  // A GBSD (not the key) from another node is never used, even a plausible one.
  EXPECT_EQ(f.offer(0x2A, kForeign, 4.0, t + 10, false), V::kForeign);
  // An unclaimed address is not a source.
  EXPECT_EQ(f.offer(0x33, 0, 4.0, t + 20), V::kUnclaimed);
}

TEST(SourceSelector, ARandomFloodNeverQualifiesAndDoesNotDisturbTheSource) {
  Feed f;
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> any_speed(0.0, 64.255);
  core::TimeUs t = 0;
  int used = 0, foreign_used = 0;
  for (int k = 0; k < 2000; ++k) {  // 20 frames/s of random speeds for 100 s beside the tractor
    t += 50'000;
    if (f.offer(0x2A, kForeign, any_speed(rng), t) == V::kUse) ++foreign_used;
    if (k % 2 == 0 && f.offer(0xF0, kTractor, 4.0, t + 1) == V::kUse) ++used;
  }
  EXPECT_EQ(foreign_used, 0);
  EXPECT_GE(used, 1000 - SourceSelector::kLearnFrames);
  EXPECT_EQ(f.sel.source_address(t), 0xF0);
  EXPECT_EQ(f.sel.counters().conflicts.value(), 0u);
}

TEST(SourceSelector, TwoPlausibleNodesAreAConflictAndNeitherIsUsed) {
  Feed f;
  core::TimeUs t = 0;
  for (int k = 0; k < 10; ++k) f.offer(0xF0, kTractor, 4.0, t += 100'000);
  ASSERT_EQ(f.sel.source_address(t), 0xF0);
  // A second node sending the same, plausible messages (a second receiver, a replay).
  V last = V::kUse;
  for (int k = 0; k < 10; ++k) {
    t += 100'000;
    f.offer(0xF0, kTractor, 4.0, t);
    last = f.offer(0x2A, kForeign, 4.1, t + 1);
  }
  EXPECT_EQ(last, V::kConflict);
  EXPECT_EQ(f.offer(0xF0, kTractor, 4.0, t += 100'000), V::kConflict);
  EXPECT_EQ(f.sel.source_address(t), -1);
  EXPECT_TRUE(f.sel.conflict(t));
  EXPECT_EQ(f.sel.counters().conflicts.value(), 1u);
  // The second one falls silent: after the release time the tractor is the source again.
  V v = V::kConflict;
  for (int k = 0; k < 20; ++k) v = f.offer(0xF0, kTractor, 4.0, t += 100'000);
  EXPECT_EQ(v, V::kUse);
  EXPECT_FALSE(f.sel.conflict(t));
}

TEST(SourceSelector, ALearnedNodeBackFromADropoutIsTheSourceAtOnce) {
  Feed f;
  core::TimeUs t = 0;
  for (int k = 0; k < 10; ++k) f.offer(0xF0, kTractor, 4.0, t += 100'000);
  t += 2'000'000;  // silent beyond the release time: forgotten
  EXPECT_EQ(f.sel.source_address(t), -1);
  EXPECT_EQ(f.offer(0xF0, kTractor, 4.0, t), V::kUse);
  EXPECT_EQ(f.sel.counters().learned.value(), 1u);
}

TEST(SourceSelector, ImplausibleFramesOfTheSourceAreDroppedAndItStaysTheSource) {
  Feed f;
  core::TimeUs t = 0;
  for (int k = 0; k < 10; ++k) f.offer(0xF0, kTractor, 4.0, t += 100'000);
  // A spike costs two frames: it, and the one after it, which is judged against it.
  EXPECT_EQ(f.offer(0xF0, kTractor, 17.0, t += 50'000), V::kImplausible);
  EXPECT_EQ(f.offer(0xF0, kTractor, 4.0, t += 50'000), V::kImplausible);
  EXPECT_FALSE(f.sel.erratic(t));                                 // one spike is no erratic source
  EXPECT_EQ(f.offer(0xF0, kTractor, 4.0, t += 50'000), V::kUse);  // still the source
  EXPECT_EQ(f.sel.counters().implausible.value(), 2u);
  EXPECT_EQ(f.sel.source_address(t), 0xF0);
  EXPECT_EQ(f.offer(0xF0, kTractor, 14.0, t += 50'000), V::kImplausible);  // the third: erratic
  EXPECT_TRUE(f.sel.erratic(t));
}

TEST(SourceSelector, WhereDroppingDoesHarmTheSourcesImplausibleFramesAreKeptAndCounted) {
  Feed f;
  core::TimeUs t = 0;
  for (int k = 0; k < 10; ++k) f.offer(0xF0, kTractor, 4.0, t += 100'000);
  const SourceSelector::Sample stop{0.0, 0.0};  // an instant stop, as the simulator makes one
  EXPECT_EQ(f.sel.offer(0xF0, kTractor, 0, true, &stop, t += 100'000, speed_ok, false), V::kUse);
  EXPECT_EQ(f.sel.counters().implausible.value(), 1u);
  // A foreign candidate's implausible frame is never used, whatever the flag.
  const SourceSelector::Sample wild{19.0, 0.0};
  f.sel.offer(0x2A, kForeign, 0, true, &stop, t += 10, speed_ok, false);
  EXPECT_NE(f.sel.offer(0x2A, kForeign, 0, true, &wild, t += 10, speed_ok, false), V::kUse);
}

TEST(SourceSelector, AConfiguredNameIsFollowedToANewAddressAndNothingElseIsUsed) {
  SourceSelector::Config c;
  c.name = kTractor;
  SourceSelector sel(c);
  const SourceSelector::Sample s{4.0, 0.0};
  EXPECT_EQ(sel.offer(0xF0, kTractor, 0, true, &s, 100, speed_ok), V::kUse);  // no learning
  EXPECT_EQ(sel.offer(0x2A, kForeign, 0, true, &s, 200, speed_ok), V::kForeign);
  EXPECT_EQ(sel.offer(0x2A, 0, 0, true, &s, 300, speed_ok), V::kForeign);
  EXPECT_EQ(sel.offer(0xF3, kTractor, 0, true, &s, 400, speed_ok), V::kUse);  // it moved
  EXPECT_EQ(sel.source_address(400), 0xF3);
}

TEST(SourceSelector, AConfiguredAddressNeedsNoClaim) {
  SourceSelector::Config c;
  c.address = 0xF0;
  SourceSelector sel(c);
  const SourceSelector::Sample s{4.0, 0.0};
  EXPECT_EQ(sel.offer(0xF0, 0, 0, true, &s, 100, speed_ok), V::kUse);
  EXPECT_EQ(sel.offer(0xF1, kForeign, 0, true, &s, 200, speed_ok), V::kForeign);
}

TEST(SourceSelector, AFrameWithoutAValueIsJudgedBySenderOnlyAndDoesNotTeach) {
  Feed f;
  for (int k = 0; k < 10; ++k) {
    EXPECT_EQ(f.sel.offer(0xF0, kTractor, 0, true, nullptr, (k + 1) * 100'000, speed_ok),
              V::kLearning);
  }
}

}  // namespace
}  // namespace fg::app
