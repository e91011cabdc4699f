// Kernel receive time of a datagram / CAN frame, on the port's monotonic clock.
//
// The cycle drains its ports once per period, so the dequeue time is up to a period late and
// the same for every frame of a cycle; the pose estimator integrates speed over the frames'
// times, so it needs when each frame arrived. The kernel stamps every received skb
// (SO_TIMESTAMPNS, CLOCK_REALTIME; the socket option has no monotonic variant without hardware
// stamping), so a frame's monotonic time is  now_mono - (now_real - stamp_real): only the age
// is taken from the wall clock, which makes a wall-clock offset irrelevant (a wall-clock step
// while a frame waits in the queue is clamped to [0, kMaxAgeUs]). Cost: one vDSO
// clock_gettime per frame.
#pragma once

#include <sys/socket.h>

#include <cstdint>
#include <cstring>
#include <ctime>

#include "core/clock.h"

namespace fg::bus {

inline constexpr core::TimeUs kMaxFrameAgeUs = 1'000'000;

/// Asks the kernel to stamp received frames. False (errno set) if the socket refuses.
inline bool enable_rx_timestamps(int fd) {
  const int on = 1;
  return ::setsockopt(fd, SOL_SOCKET, SO_TIMESTAMPNS, &on, sizeof on) == 0;
}

/// Space a recvmsg control buffer needs for the stamp.
inline constexpr std::size_t kRxTimestampSpace = CMSG_SPACE(sizeof(timespec));

/// The receive time of `c` (a control message of the received datagram) mapped onto `now_us`,
/// the port clock at dequeue; false if `c` is not the kernel stamp.
inline bool rx_time_from_cmsg(const cmsghdr* c, core::TimeUs now_us, core::TimeUs& out_us) {
  if (c->cmsg_level != SOL_SOCKET || c->cmsg_type != SCM_TIMESTAMPNS ||
      c->cmsg_len < CMSG_LEN(sizeof(timespec))) {
    return false;
  }
  timespec stamp{};
  std::memcpy(&stamp, CMSG_DATA(c), sizeof stamp);
  timespec real{};
  ::clock_gettime(CLOCK_REALTIME, &real);
  const std::int64_t age = (static_cast<std::int64_t>(real.tv_sec) - stamp.tv_sec) * 1'000'000 +
                           (static_cast<std::int64_t>(real.tv_nsec) - stamp.tv_nsec) / 1000;
  const core::TimeUs clamped =
      age <= 0
          ? 0
          : (age >= std::int64_t{kMaxFrameAgeUs} ? kMaxFrameAgeUs : static_cast<core::TimeUs>(age));
  out_us = now_us > clamped ? now_us - clamped : 0;
  return true;
}

}  // namespace fg::bus
