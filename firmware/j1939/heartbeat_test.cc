#include "j1939/heartbeat.h"

#include <gtest/gtest.h>

#include "j1939/id.h"

namespace fg::j1939 {
namespace {

TEST(Heartbeat, SequenceStartsAt251ThenWrapsAt250) {
  Heartbeat hb;
  bus::CanFrame f;
  core::TimeUs t = 1'000;
  ASSERT_TRUE(hb.due(t, 0x80, f));
  EXPECT_EQ(f.data[0], 251);
  EXPECT_EQ(decode_id(f.id).pgn, kPgnHeartbeat);
  EXPECT_EQ(decode_id(f.id).source, 0x80);
  EXPECT_EQ(f.len, 8);
  for (int expected = 0; expected <= 250; ++expected) {
    t += kHeartbeatPeriodUs;
    ASSERT_TRUE(hb.due(t, 0x80, f));
    EXPECT_EQ(f.data[0], expected);
  }
  t += kHeartbeatPeriodUs;
  ASSERT_TRUE(hb.due(t, 0x80, f));
  EXPECT_EQ(f.data[0], 0);
}

TEST(Heartbeat, FixedGridWithoutDrift) {
  Heartbeat hb;
  bus::CanFrame f;
  ASSERT_TRUE(hb.due(0 + 1, 0x80, f));
  EXPECT_FALSE(hb.due(99'999, 0x80, f));
  // Called 7 ms late: the next one is still due on the 100 ms grid, not 100 ms after this.
  ASSERT_TRUE(hb.due(100'001 + 7'000, 0x80, f));
  EXPECT_FALSE(hb.due(199'999, 0x80, f));
  EXPECT_TRUE(hb.due(200'001, 0x80, f));
}

TEST(Heartbeat, ResetRestartsSequence) {
  Heartbeat hb;
  bus::CanFrame f;
  hb.due(1, 0x80, f);
  hb.due(100'001, 0x80, f);
  EXPECT_EQ(f.data[0], 0);
  hb.reset();
  ASSERT_TRUE(hb.due(100'002, 0x81, f));
  EXPECT_EQ(f.data[0], 251);
}

}  // namespace
}  // namespace fg::j1939
