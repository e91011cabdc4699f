#include "canopen/node.h"

#include <gtest/gtest.h>

#include "canopen/test_objects_test_support.h"

namespace fg::canopen {
namespace {

bus::CanFrame nmt(std::uint8_t command, std::uint8_t node) {
  bus::CanFrame f = make_frame(kNmtCobId, 2);
  f.data[0] = command;
  f.data[1] = node;
  return f;
}

class NodeTest : public ::testing::Test {
 protected:
  test::TestObjects objects;
  bus::FakeCanPort port;
  Node node{objects, port, 0x20, 100};
};

TEST_F(NodeTest, BootUpThenPreOperational) {
  node.start(0);
  ASSERT_EQ(port.sent_count(), 1u);
  EXPECT_EQ(port.sent(0).id, 0x720u);
  EXPECT_FALSE(port.sent(0).extended);
  EXPECT_EQ(port.sent(0).len, 1);
  EXPECT_EQ(port.sent(0).data[0], 0x00);
  EXPECT_EQ(node.state(), NmtState::kPreOperational);
}

TEST_F(NodeTest, HeartbeatOnAFixedGridWithTheState) {
  node.start(0);
  port.clear_sent();
  node.poll(99'999);
  EXPECT_EQ(port.sent_count(), 0u);
  node.poll(100'000);
  ASSERT_EQ(port.sent_count(), 1u);
  EXPECT_EQ(port.last_sent().id, 0x720u);
  EXPECT_EQ(port.last_sent().data[0], 0x7F);
  node.poll(150'000);
  EXPECT_EQ(port.sent_count(), 1u);
  node.poll(205'000);  // 5 ms late: the grid stays at 300 ms
  EXPECT_EQ(port.sent_count(), 2u);
  node.poll(299'000);
  EXPECT_EQ(port.sent_count(), 2u);
  node.poll(300'000);
  EXPECT_EQ(port.sent_count(), 3u);
  node.poll(2'000'000);  // far behind: one heartbeat, then re-anchored
  node.poll(2'050'000);
  EXPECT_EQ(port.sent_count(), 4u);
  node.poll(2'100'000);
  EXPECT_EQ(port.sent_count(), 5u);
  EXPECT_EQ(node.counters().heartbeats.value(), 5u);
}

TEST_F(NodeTest, NoHeartbeatWhenItsTimeIsZero) {
  Node silent{objects, port, 3, 0};
  silent.start(0);
  port.clear_sent();
  silent.poll(10'000'000);
  EXPECT_EQ(port.sent_count(), 0u);
}

TEST_F(NodeTest, NmtCommandsChangeTheStateTheHeartbeatShows) {
  node.start(0);
  EXPECT_TRUE(node.on_frame(nmt(0x01, 0x20), 0));
  EXPECT_EQ(node.state(), NmtState::kOperational);
  port.clear_sent();
  node.poll(100'000);
  EXPECT_EQ(port.last_sent().data[0], 0x05);
  node.on_frame(nmt(0x02, 0), 0);  // broadcast stop
  EXPECT_EQ(node.state(), NmtState::kStopped);
  node.poll(200'000);
  EXPECT_EQ(port.last_sent().data[0], 0x04);
  node.on_frame(nmt(0x80, 0x20), 0);
  EXPECT_EQ(node.state(), NmtState::kPreOperational);
  node.on_frame(nmt(0x01, 0x21), 0);  // another node's
  EXPECT_EQ(node.state(), NmtState::kPreOperational);
  node.on_frame(nmt(0x77, 0x20), 0);  // no such command
  EXPECT_EQ(node.state(), NmtState::kPreOperational);
  EXPECT_EQ(node.counters().nmt_commands.value(), 4u);
}

TEST_F(NodeTest, ResetsSendBootUpAgain) {
  node.start(0);
  node.on_frame(nmt(0x01, 0x20), 0);
  for (std::uint8_t reset : {0x81, 0x82}) {
    port.clear_sent();
    node.on_frame(nmt(reset, 0x20), 500'000);
    ASSERT_EQ(port.sent_count(), 1u);
    EXPECT_EQ(port.last_sent().id, 0x720u);
    EXPECT_EQ(port.last_sent().data[0], 0x00);
    EXPECT_EQ(node.state(), NmtState::kPreOperational);
    node.on_frame(nmt(0x01, 0x20), 500'000);
  }
  EXPECT_EQ(node.counters().resets.value(), 2u);
}

TEST_F(NodeTest, SdoServedInPreOperationalAndOperationalNotInStopped) {
  node.start(0);
  port.clear_sent();
  EXPECT_TRUE(node.on_frame(test::request(0x20, {0x40, 0x00, 0x10, 0x00}), 0));
  EXPECT_EQ(port.last_sent().id, 0x5A0u);
  node.on_frame(nmt(0x01, 0x20), 0);
  EXPECT_TRUE(node.on_frame(test::request(0x20, {0x40, 0x00, 0x10, 0x00}), 0));
  EXPECT_EQ(port.sent_count(), 2u);
  node.on_frame(nmt(0x02, 0x20), 0);
  EXPECT_TRUE(node.on_frame(test::request(0x20, {0x40, 0x00, 0x10, 0x00}), 0));
  EXPECT_EQ(port.sent_count(), 2u);
}

TEST_F(NodeTest, OtherFramesAreNotTheNodes) {
  node.start(0);
  EXPECT_FALSE(node.on_frame(test::request(0x21, {0x40, 0x00, 0x10, 0x00}), 0));
  bus::CanFrame extended = test::request(0x20, {0x40, 0x00, 0x10, 0x00});
  extended.extended = true;
  EXPECT_FALSE(node.on_frame(extended, 0));
  EXPECT_FALSE(node.on_frame(make_frame(0x1A0, 8), 0));
}

}  // namespace
}  // namespace fg::canopen
