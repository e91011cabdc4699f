#include "app/anchor_gate.h"

#include <gtest/gtest.h>

#include <vector>

#include "core/math.h"

namespace fg::app {
namespace {

/// What the gate handed on: sweeps (odom y, transform x) and restarts, in order.
struct Sink {
  struct Call {
    bool restart;
    double odom_y;
    double map_x;
  };
  std::vector<Call> calls;
  std::size_t commit(AnchorGate& g, core::TimeUs now, const pose::Transform2& t, bool valid,
                     std::size_t max = 16) {
    return g.commit(
        now, t, valid, max,
        [this](const pose::Pose2& odom, const pose::Transform2& m, std::uint16_t) {
          calls.push_back({false, odom.y_m, m.x_m});
        },
        [this] {
          calls.push_back({true, 0.0, 0.0});
        });
  }
  int sweeps() const {
    int n = 0;
    for (const Call& c : calls) n += c.restart ? 0 : 1;
    return n;
  }
};

pose::Pose2 at(double y) { return {0.0, y, core::kHalfPi}; }

TEST(AnchorGate, OdomFrameHandsEveryStepOnAtOnceAndEveryGapAsARestart) {
  AnchorGate g({AnchorGate::Frame::kOdom, 2'000'000});
  Sink sink;
  g.on_step(at(0), 0xFF, 0.0, 0);
  g.on_step(at(1), 0xFF, 12.0, 100'000);
  g.on_break({}, false);
  g.on_break({}, false);  // one gap, however many cycles it lasts
  g.on_step(at(9), 0xFF, 0.0, 3'000'000);
  EXPECT_EQ(sink.commit(g, 3'000'000, {}, true), 4u);
  ASSERT_EQ(sink.calls.size(), 4u);
  EXPECT_FALSE(sink.calls[1].restart);
  EXPECT_TRUE(sink.calls[2].restart);
  EXPECT_EQ(sink.calls[3].odom_y, 9.0);
  EXPECT_TRUE(g.anchored(0));
  EXPECT_EQ(g.counters().breaks.value(), 1u);
  EXPECT_EQ(g.counters().held.value(), 0u);
}

TEST(AnchorGate, StepsBeforeTheFirstFixAreHeldThenDrawnWithTheAnchorOfThatMoment) {
  AnchorGate g({});
  Sink sink;
  for (int k = 0; k < 10; ++k) g.on_step(at(k), 0xFF, 12.0, k * 100'000);
  EXPECT_EQ(sink.commit(g, 1'000'000, {}, false), 0u);
  EXPECT_FALSE(g.anchored(1'000'000));
  EXPECT_EQ(g.held_steps(), 10u);
  EXPECT_DOUBLE_EQ(g.held_m2(), 120.0);
  g.on_fix_accepted();
  const pose::Transform2 anchor{250.0, -40.0, 0.0};
  EXPECT_EQ(sink.commit(g, 1'100'000, anchor, true), 10u);
  ASSERT_EQ(sink.sweeps(), 10);
  for (const Sink::Call& c : sink.calls) EXPECT_EQ(c.map_x, 250.0);  // re-projected, not odom
  EXPECT_EQ(g.held_steps(), 0u);
  EXPECT_EQ(g.held_m2(), 0.0);
  EXPECT_EQ(g.counters().held.value(), 10u);
  EXPECT_EQ(g.counters().dead_reckoned.value(), 0u);
  g.on_step(at(11), 0xFF, 12.0, 1'200'000);  // anchored now: straight through
  EXPECT_EQ(sink.commit(g, 1'200'000, anchor, true), 1u);
}

TEST(AnchorGate, AGapBeforeAnyFixDropsWhatCannotBePlaced) {
  AnchorGate g({});
  Sink sink;
  for (int k = 0; k < 5; ++k) g.on_step(at(k), 0xFF, 10.0, k * 100'000);
  g.on_break({}, false);
  g.on_step(at(20), 0xFF, 0.0, 3'000'000);
  g.on_step(at(21), 0xFF, 12.0, 3'100'000);
  g.on_fix_accepted();
  sink.commit(g, 3'200'000, {5.0, 0.0, 0.0}, true);
  EXPECT_EQ(g.counters().dropped.value(), 5u);
  EXPECT_DOUBLE_EQ(g.dropped_m2(), 50.0);
  ASSERT_EQ(sink.sweeps(), 2);  // only the epoch the fix anchored
  EXPECT_EQ(sink.calls.back().odom_y, 21.0);
  EXPECT_TRUE(sink.calls[0].restart);  // nothing is swept from before the dropped steps
}

TEST(AnchorGate, AfterAGapTheOldTransformIsNotUsedForTheNewEpoch) {
  AnchorGate g({});
  Sink sink;
  g.on_fix_accepted();
  const pose::Transform2 before{100.0, 0.0, 0.0};
  g.on_step(at(0), 0xFF, 0.0, 0);
  g.on_step(at(1), 0xFF, 12.0, 100'000);
  sink.commit(g, 100'000, before, true);
  ASSERT_EQ(sink.sweeps(), 2);
  g.on_break(before, true);  // speed lost for 2 s: odom stood still while the machine moved
  g.on_step(at(1), 0xFF, 0.0, 2'200'000);
  g.on_step(at(2), 0xFF, 12.0, 2'300'000);
  sink.commit(g, 2'300'000, before, true);  // the old anchor: wrong for these steps
  EXPECT_EQ(sink.sweeps(), 2);
  EXPECT_FALSE(g.anchored(2'300'000));
  g.on_fix_accepted();  // the first fix after the gap re-anchors map->odom
  const pose::Transform2 after{108.0, 0.0, 0.0};
  sink.commit(g, 2'400'000, after, true);
  ASSERT_EQ(sink.sweeps(), 4);
  EXPECT_EQ(sink.calls.back().map_x, 108.0);
  EXPECT_TRUE(sink.calls[2].restart);
}

TEST(AnchorGate, HeldStepsOfAnEndingAnchoredEpochKeepItsTransform) {
  AnchorGate g({});
  Sink sink;
  g.on_fix_accepted();
  g.on_fix_gated(0);  // a fix rejected: hold
  g.on_step(at(0), 0xFF, 0.0, 50'000);
  g.on_step(at(1), 0xFF, 12.0, 150'000);
  const pose::Transform2 epoch{40.0, 0.0, 0.0};
  g.on_break(epoch, true);
  sink.commit(g, 200'000, {99.0, 0.0, 0.0}, true);
  ASSERT_EQ(sink.sweeps(), 2);
  EXPECT_EQ(sink.calls[0].map_x, 40.0);
  EXPECT_EQ(sink.calls[1].map_x, 40.0);
}

TEST(AnchorGate, RejectedFixesHoldStepsUntilAnAcceptedOneOrTheirRejectionGoesStale) {
  AnchorGate g({AnchorGate::Frame::kMap, 2'000'000});
  Sink sink;
  g.on_fix_accepted();
  g.on_fix_gated(1'000'000);
  g.on_step(at(0), 0xFF, 0.0, 1'000'000);
  g.on_step(at(1), 0xFF, 12.0, 1'100'000);
  EXPECT_EQ(sink.commit(g, 1'100'000, {}, true), 0u);
  EXPECT_FALSE(g.anchored(1'100'000));
  g.on_fix_accepted();  // the gate accepts the next fix: they go on
  EXPECT_EQ(sink.commit(g, 1'200'000, {}, true), 2u);
  g.on_fix_gated(2'000'000);
  g.on_step(at(2), 0xFF, 12.0, 2'050'000);
  EXPECT_EQ(sink.commit(g, 3'900'000, {}, true), 0u);
  // No fix at all for the timeout after the rejection (GNSS lost): dead reckoning.
  EXPECT_EQ(sink.commit(g, 4'000'000, {}, true), 1u);
  EXPECT_EQ(g.counters().dead_reckoned.value(), 1u);
  EXPECT_TRUE(g.anchored(4'000'000));
}

TEST(AnchorGate, OrderIsKeptAndAFullGateDropsTheOldestOfAnUnanchoredEpoch) {
  AnchorGate g({});
  Sink sink;
  core::TimeUs t = 0;
  for (std::size_t k = 0; k < AnchorGate::kCapacity + 500; ++k) {
    g.on_step(at(static_cast<double>(k)), 0xFF, 1.0, t);
    t += 10'000;
    sink.commit(g, t, {}, false);  // the map stage of every cycle
  }
  EXPECT_LE(g.held_steps(), AnchorGate::kCapacity - AnchorGate::kHeadroom);
  EXPECT_GE(g.counters().dropped.value(), 500u);
  EXPECT_EQ(sink.sweeps(), 0);
  g.on_fix_accepted();
  for (int c = 0; c < 300; ++c) sink.commit(g, t, {}, true);
  EXPECT_EQ(g.held_steps(), 0u);
  // The survivors are the newest, handed on oldest first.
  double previous = -1.0;
  for (const Sink::Call& c : sink.calls) {
    if (c.restart) continue;
    EXPECT_GT(c.odom_y, previous);
    previous = c.odom_y;
  }
  EXPECT_EQ(previous, static_cast<double>(AnchorGate::kCapacity + 499));
}

TEST(AnchorGate, CommitIsBoundedPerCycle) {
  AnchorGate g({});
  Sink sink;
  for (int k = 0; k < 100; ++k) g.on_step(at(k), 0xFF, 1.0, k);
  g.on_fix_accepted();
  EXPECT_EQ(sink.commit(g, 200, {}, true, 16), 16u);
  EXPECT_EQ(sink.commit(g, 200, {}, true, 16), 16u);
  EXPECT_EQ(sink.sweeps(), 32);
  // What is left waits for the next cycles (the processed layer's re-entry waits for it too).
  EXPECT_EQ(g.queued(), 68u);
  while (g.queued() != 0) sink.commit(g, 200, {}, true, 16);
  EXPECT_EQ(sink.sweeps(), 100);
}

}  // namespace
}  // namespace fg::app
