#include "bus/socketcan_port.h"

#include <linux/can.h>
#include <linux/can/error.h>

#include <gtest/gtest.h>

#include <cstdio>
#include <cstring>
#include <string>

namespace fg::bus {
namespace {

CanFrame make_frame(std::uint32_t id, bool extended, bool fd, std::uint8_t len, bool brs = false) {
  CanFrame f;
  f.id = id;
  f.extended = extended;
  f.fd = fd;
  f.brs = brs;
  f.len = len;
  for (std::uint8_t i = 0; i < len && i < kFdMaxLen; ++i) {
    f.data[i] = static_cast<std::uint8_t>(0xA0u + i);
  }
  return f;
}

TEST(CanbusSocketCan, ClassicExtendedToKernelAndBack) {
  const CanFrame f = make_frame(0x18FEF100u, true, false, 8);
  canfd_frame k;
  ASSERT_EQ(to_kernel_frame(f, k), CAN_MTU);
  EXPECT_EQ(k.can_id, 0x18FEF100u | CAN_EFF_FLAG);
  EXPECT_EQ(k.len, 8);
  EXPECT_EQ(k.flags, 0);
  EXPECT_EQ(std::memcmp(k.data, f.data.data(), 8), 0);
  // struct can_frame is the first CAN_MTU bytes of canfd_frame.
  static_assert(offsetof(can_frame, data) == offsetof(canfd_frame, data));

  CanFrame back;
  ASSERT_EQ(from_kernel_frame(k, CAN_MTU, back), KernelFrameResult::kOk);
  EXPECT_EQ(back.id, f.id);
  EXPECT_TRUE(back.extended);
  EXPECT_FALSE(back.fd);
  EXPECT_EQ(back.len, 8);
  EXPECT_EQ(back.data, f.data);
}

TEST(CanbusSocketCan, StandardAndFdToKernelAndBack) {
  const CanFrame s = make_frame(0x7FFu, false, false, 3);
  canfd_frame k;
  ASSERT_EQ(to_kernel_frame(s, k), CAN_MTU);
  EXPECT_EQ(k.can_id, 0x7FFu);
  CanFrame back;
  ASSERT_EQ(from_kernel_frame(k, CAN_MTU, back), KernelFrameResult::kOk);
  EXPECT_FALSE(back.extended);
  EXPECT_EQ(back.id, 0x7FFu);
  EXPECT_EQ(back.len, 3);
  EXPECT_EQ(back.data[3], 0) << "bytes beyond len are zero";

  const CanFrame fd = make_frame(0x0CF00400u, true, true, 64, true);
  ASSERT_EQ(to_kernel_frame(fd, k), CANFD_MTU);
  EXPECT_NE(k.flags & CANFD_BRS, 0);
  EXPECT_EQ(k.len, 64);
  ASSERT_EQ(from_kernel_frame(k, CANFD_MTU, back), KernelFrameResult::kOk);
  EXPECT_TRUE(back.fd);
  EXPECT_TRUE(back.brs);
  EXPECT_EQ(back.len, 64);
  EXPECT_EQ(back.data, fd.data);

  // A short FD frame (FD format, 8 bytes) stays FD.
  const CanFrame fd8 = make_frame(0x123u, false, true, 8);
  ASSERT_EQ(to_kernel_frame(fd8, k), CANFD_MTU);
  EXPECT_EQ(k.flags & CANFD_BRS, 0);
  ASSERT_EQ(from_kernel_frame(k, CANFD_MTU, back), KernelFrameResult::kOk);
  EXPECT_TRUE(back.fd);
  EXPECT_FALSE(back.brs);
}

TEST(CanbusSocketCan, RejectsUnsendableFrames) {
  canfd_frame k;
  EXPECT_EQ(to_kernel_frame(make_frame(0x800u, false, false, 0), k), 0u);
  EXPECT_EQ(to_kernel_frame(make_frame(0x20000000u, true, false, 0), k), 0u);
  EXPECT_EQ(to_kernel_frame(make_frame(1, true, false, 9), k), 0u);
  EXPECT_EQ(to_kernel_frame(make_frame(1, true, false, 8, true), k), 0u) << "BRS needs FD";
  EXPECT_EQ(to_kernel_frame(make_frame(1, true, true, 9), k), 0u);
  EXPECT_EQ(to_kernel_frame(make_frame(1, true, true, 65), k), 0u);
  EXPECT_EQ(to_kernel_frame(make_frame(1, true, true, 48), k), CANFD_MTU);
}

TEST(CanbusSocketCan, RejectsUnrepresentableKernelFrames) {
  canfd_frame k{};
  CanFrame out;
  k.can_id = 0x123u | CAN_RTR_FLAG;
  EXPECT_EQ(from_kernel_frame(k, CAN_MTU, out), KernelFrameResult::kRemote);
  k.can_id = CAN_ERR_FLAG | CAN_ERR_BUSOFF;
  EXPECT_EQ(from_kernel_frame(k, CAN_MTU, out), KernelFrameResult::kError);
  k.can_id = 0x123u;
  EXPECT_EQ(from_kernel_frame(k, 8, out), KernelFrameResult::kBadSize);
  EXPECT_EQ(from_kernel_frame(k, sizeof k + 1, out), KernelFrameResult::kBadSize);
  k.len = 9;
  EXPECT_EQ(from_kernel_frame(k, CAN_MTU, out), KernelFrameResult::kBadLength);
  EXPECT_EQ(from_kernel_frame(k, CANFD_MTU, out), KernelFrameResult::kBadLength);
  k.len = 12;
  EXPECT_EQ(from_kernel_frame(k, CANFD_MTU, out), KernelFrameResult::kOk);
}

TEST(CanbusSocketCan, KernelFilters) {
  const can_filter e = to_kernel_filter(CanFilter{0x18FEF100u, 0x00FFFF00u, true});
  EXPECT_EQ(e.can_id, 0x18FEF100u | CAN_EFF_FLAG);
  EXPECT_EQ(e.can_mask, 0x00FFFF00u | CAN_EFF_FLAG | CAN_RTR_FLAG);
  const can_filter s = to_kernel_filter(CanFilter{0x7E8u, 0xFFFFFFFFu, false});
  EXPECT_EQ(s.can_id, 0x7E8u) << "no EFF flag: only 11-bit ids match";
  EXPECT_EQ(s.can_mask, CAN_SFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG);
  const can_filter all_ext = to_kernel_filter(CanFilter{0, 0, true});
  EXPECT_EQ(all_ext.can_id, CAN_EFF_FLAG);
  EXPECT_EQ(all_ext.can_mask, CAN_EFF_FLAG | CAN_RTR_FLAG);
}

TEST(CanbusSocketCan, OverflowIncrements) {
  std::uint32_t last = 0;
  EXPECT_EQ(overflow_increment(last, 0), 0u);
  EXPECT_EQ(overflow_increment(last, 5), 5u);
  EXPECT_EQ(overflow_increment(last, 5), 0u);
  EXPECT_EQ(overflow_increment(last, 7), 2u);
  last = 0xFFFFFFFEu;
  EXPECT_EQ(overflow_increment(last, 1), 3u) << "the kernel counter wraps";
}

TEST(CanbusSocketCan, OpenFailsWithClearError) {
  core::FakeClock clock;
  std::string error;
  auto port = SocketCanPort::open("can0", false, nullptr, 0, clock, error);
  if (port != nullptr) GTEST_SKIP() << "this machine has a can0";
  EXPECT_EQ(error.rfind("socketcan: interface can0: ", 0), 0u) << error;
  // On this project's host (no CONFIG_CAN) the reason is the missing address family.
  std::printf("open error: %s\n", error.c_str());

  error.clear();
  EXPECT_EQ(SocketCanPort::open("", false, nullptr, 0, clock, error), nullptr);
  EXPECT_EQ(error.rfind("socketcan: interface : invalid interface name", 0), 0u) << error;
  CanFilter many[SocketCanPort::kMaxFilters + 1] = {};
  EXPECT_EQ(SocketCanPort::open("can0", false, many, SocketCanPort::kMaxFilters + 1, clock, error),
            nullptr);
  EXPECT_NE(error.find("too many filters"), std::string::npos) << error;
}

}  // namespace
}  // namespace fg::bus
