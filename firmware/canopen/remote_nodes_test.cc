#include "canopen/remote_nodes.h"

#include <gtest/gtest.h>

#include "bus/fake_can_port.h"

namespace fg::canopen {
namespace {

bus::CanFrame heartbeat(std::uint8_t node, NmtState state) {
  bus::CanFrame f = make_frame(kHeartbeatBase + node, 1);
  f.data[0] = static_cast<std::uint8_t>(state);
  return f;
}

class RemoteNodesTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(nodes.add({0x20, kTpdo1Base + 0x20, 300'000}));
    ASSERT_TRUE(nodes.add({0x21, kTpdo1Base + 0x21, 0}));  // heartbeat not watched
  }
  bool is_start_for(std::size_t k, std::uint8_t node) const {
    const bus::CanFrame& f = port.sent(k);
    return f.id == kNmtCobId && !f.extended && f.len == 2 && f.data[0] == 0x01 && f.data[1] == node;
  }
  bus::FakeCanPort port;
  RemoteNodes nodes{port};
  int which = -1;
};

TEST_F(RemoteNodesTest, StartsEveryNodeByItsIdNeverAll) {
  nodes.start(0);
  ASSERT_EQ(port.sent_count(), 2u);
  EXPECT_TRUE(is_start_for(0, 0x20));
  EXPECT_TRUE(is_start_for(1, 0x21));
  EXPECT_EQ(nodes.counters().nmt_starts.value(), 2u);
}

TEST_F(RemoteNodesTest, ABootUpIsStartedAtOnceAPreOperationalHeartbeatOnceASecond) {
  nodes.start(0);
  port.clear_sent();
  EXPECT_EQ(nodes.on_frame(heartbeat(0x20, NmtState::kBootUp), 10'000, which),
            RemoteNodes::Frame::kHeartbeat);
  EXPECT_EQ(which, 0);
  ASSERT_EQ(port.sent_count(), 1u);
  EXPECT_TRUE(is_start_for(0, 0x20));
  // Still pre-operational 0.5 s later: the start may be in flight. After 1 s: again.
  port.clear_sent();
  nodes.on_frame(heartbeat(0x20, NmtState::kPreOperational), 510'000, which);
  EXPECT_EQ(port.sent_count(), 0u);
  nodes.on_frame(heartbeat(0x20, NmtState::kPreOperational), 1'010'000, which);
  ASSERT_EQ(port.sent_count(), 1u);
  EXPECT_TRUE(is_start_for(0, 0x20));
  // Operational: left alone. A stopped node was stopped by someone on purpose: left alone too.
  port.clear_sent();
  nodes.on_frame(heartbeat(0x20, NmtState::kOperational), 3'000'000, which);
  nodes.on_frame(heartbeat(0x20, NmtState::kStopped), 5'000'000, which);
  EXPECT_EQ(port.sent_count(), 0u);
  EXPECT_EQ(nodes.state(0), NmtState::kStopped);
  EXPECT_EQ(nodes.counters().boot_ups.value(), 1u);
  EXPECT_EQ(nodes.counters().heartbeats.value(), 4u);
}

TEST_F(RemoteNodesTest, SilencePastTheTimeoutIsALossUntilTheNextHeartbeat) {
  nodes.start(1'000'000);
  nodes.poll(1'300'000);
  EXPECT_FALSE(nodes.lost(0));  // 300 ms since start: not yet
  nodes.poll(1'300'001);
  EXPECT_TRUE(nodes.lost(0));
  EXPECT_TRUE(nodes.any_lost());
  EXPECT_FALSE(nodes.lost(1));  // not watched: never lost
  nodes.poll(2'000'000);
  EXPECT_EQ(nodes.counters().heartbeat_losses.value(), 1u);  // one loss, not one a poll
  nodes.on_frame(heartbeat(0x20, NmtState::kOperational), 2'100'000, which);
  EXPECT_FALSE(nodes.any_lost());
  nodes.poll(2'400'000);
  EXPECT_FALSE(nodes.lost(0));
  nodes.poll(2'400'001);
  EXPECT_TRUE(nodes.lost(0));
  EXPECT_EQ(nodes.counters().heartbeat_losses.value(), 2u);
}

TEST_F(RemoteNodesTest, AFrameThatIsNotAHeartbeatKeepsNoNodeAlive) {
  nodes.start(0);
  bus::CanFrame two = heartbeat(0x20, NmtState::kOperational);
  two.len = 2;
  EXPECT_EQ(nodes.on_frame(two, 200'000, which), RemoteNodes::Frame::kHeartbeat);
  nodes.poll(300'001);
  EXPECT_TRUE(nodes.lost(0));
  bus::CanFrame extended = heartbeat(0x20, NmtState::kOperational);
  extended.extended = true;
  EXPECT_EQ(nodes.on_frame(extended, 310'000, which), RemoteNodes::Frame::kNone);
  EXPECT_TRUE(nodes.lost(0));
}

TEST_F(RemoteNodesTest, TpdosByCobIdOthersNotOurs) {
  bus::CanFrame pdo = make_frame(kTpdo1Base + 0x21, 4);
  EXPECT_EQ(nodes.on_frame(pdo, 0, which), RemoteNodes::Frame::kPdo);
  EXPECT_EQ(which, 1);
  EXPECT_EQ(nodes.on_frame(make_frame(kTpdo1Base + 0x22, 4), 0, which), RemoteNodes::Frame::kNone);
  EXPECT_EQ(nodes.on_frame(make_frame(0x280 + 0x20, 4), 0, which), RemoteNodes::Frame::kNone);
  EXPECT_EQ(nodes.on_frame(heartbeat(0x22, NmtState::kBootUp), 0, which),
            RemoteNodes::Frame::kNone);
  EXPECT_EQ(nodes.counters().pdos.value(), 1u);
}

TEST_F(RemoteNodesTest, AddRefusesARepeatedNodeOrCobIdAndBadIds) {
  EXPECT_FALSE(nodes.add({0x20, 0x1A5, 0}));
  EXPECT_FALSE(nodes.add({0x25, kTpdo1Base + 0x21, 0}));
  EXPECT_FALSE(nodes.add({0, 0x1A6, 0}));
  EXPECT_FALSE(nodes.add({128, 0x1A7, 0}));
  for (std::uint8_t id = 0x30; nodes.count() < RemoteNodes::kMaxNodes; ++id) {
    ASSERT_TRUE(nodes.add({id, kTpdo1Base + id, 0}));
  }
  EXPECT_FALSE(nodes.add({0x40, kTpdo1Base + 0x40, 0}));
}

TEST(PdoMapping, OffsetsOfTheMappedObjectsInOrder) {
  PdoMapping m;
  const std::uint32_t inclinometer[] = {0x60100010, 0x60200010};
  ASSERT_TRUE(m.set(inclinometer, 2));
  int bits = 0;
  EXPECT_EQ(m.offset_of(0x6010, 0, bits), 0);
  EXPECT_EQ(bits, 16);
  EXPECT_EQ(m.offset_of(0x6020, 0, bits), 2);
  EXPECT_EQ(m.offset_of(0x6020, 1, bits), -1);
  EXPECT_EQ(m.bytes(), 4);
  const std::uint32_t mixed[] = {0x20000108, 0x91300120, 0x61100010};
  ASSERT_TRUE(m.set(mixed, 3));
  EXPECT_EQ(m.offset_of(0x9130, 1, bits), 1);
  EXPECT_EQ(bits, 32);
  EXPECT_EQ(m.offset_of(0x6110, 0, bits), 5);
  EXPECT_EQ(m.bytes(), 7);
}

TEST(PdoMapping, RefusesWhatNoPdoCarries) {
  PdoMapping m;
  const std::uint32_t ok[] = {0x60100010};
  ASSERT_TRUE(m.set(ok, 1));
  const std::uint32_t odd[] = {0x6010000C};  // 12 bits: not byte-sized
  EXPECT_FALSE(m.set(odd, 1));
  const std::uint32_t long_[] = {0x60100020, 0x60200020, 0x61100008};  // 72 bits
  EXPECT_FALSE(m.set(long_, 3));
  EXPECT_FALSE(m.set(ok, PdoMapping::kMaxEntries + 1));
  EXPECT_EQ(m.count(), 1);  // unchanged
}

TEST(PdoMapping, ReadsLittleEndianSignExtended) {
  bus::CanFrame f = make_frame(0x1A0, 8);
  const std::uint8_t bytes[] = {0x2C, 0x01, 0x06, 0xFF, 0xFF, 0xFF, 0xFF, 0x7F};
  for (std::size_t k = 0; k < 8; ++k) f.data[k] = bytes[k];
  EXPECT_EQ(read_signed(f, 0, 16), 300);
  EXPECT_EQ(read_signed(f, 2, 16), -250);
  EXPECT_EQ(read_signed(f, 4, 32), 0x7FFFFFFF);
  EXPECT_EQ(read_signed(f, 3, 8), -1);
  EXPECT_EQ(read_signed(f, 2, 32), -250);  // 0xFFFFFF06
}

}  // namespace
}  // namespace fg::canopen
