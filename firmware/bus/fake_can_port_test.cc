#include "bus/fake_can_port.h"

#include <gtest/gtest.h>

namespace fg::bus {
namespace {

TEST(CanbusFakePort, InboxIsFifoAndBounded) {
  BasicFakeCanPort<2, 2> port;
  CanFrame a;
  a.id = 1;
  CanFrame b;
  b.id = 2;
  EXPECT_TRUE(port.inject(a));
  EXPECT_TRUE(port.inject(b));
  EXPECT_FALSE(port.inject(a));
  EXPECT_EQ(port.counters().rx_overflow.value(), 1u);
  CanFrame out;
  ASSERT_TRUE(port.receive(out));
  EXPECT_EQ(out.id, 1u);
  EXPECT_TRUE(port.inject(a));  // wraps around
  ASSERT_TRUE(port.receive(out));
  EXPECT_EQ(out.id, 2u);
  ASSERT_TRUE(port.receive(out));
  EXPECT_EQ(out.id, 1u);
  EXPECT_FALSE(port.receive(out));
  EXPECT_EQ(port.counters().rx_frames.value(), 3u);
  EXPECT_EQ(port.fd(), -1);
}

TEST(CanbusFakePort, OutboxRecordsAndFails) {
  BasicFakeCanPort<1, 2> port(/*fd_capable=*/false);
  CanFrame f;
  f.id = 7;
  EXPECT_TRUE(port.send(f));
  EXPECT_EQ(port.sent_count(), 1u);
  EXPECT_EQ(port.last_sent().id, 7u);
  CanFrame fd = f;
  fd.fd = true;
  EXPECT_FALSE(port.send(fd)) << "not FD capable";
  port.set_send_fails(true);
  EXPECT_FALSE(port.send(f));
  port.set_send_fails(false);
  EXPECT_TRUE(port.send(f));
  EXPECT_FALSE(port.send(f)) << "outbox full";
  EXPECT_EQ(port.counters().tx_failed.value(), 3u);
  EXPECT_EQ(port.counters().tx_frames.value(), 2u);
  port.clear_sent();
  EXPECT_EQ(port.sent_count(), 0u);
  EXPECT_TRUE(port.send(f));
}

}  // namespace
}  // namespace fg::bus
