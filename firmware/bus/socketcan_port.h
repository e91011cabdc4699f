// SocketCAN backend: one raw PF_CAN/CAN_RAW socket bound to one interface, non-blocking.
//
// - FD: with `fd` the socket sets CAN_RAW_FD_FRAMES and open() checks the interface MTU is
//   CANFD_MTU (72); without it FD frames are refused on send (tx_failed).
// - Filters: CanFilter{id, mask, extended} becomes a kernel CAN_RAW_FILTER entry
//   {id | EFF?, (mask & EFF/SFF mask) | CAN_EFF_FLAG | CAN_RTR_FLAG}, so the id width must
//   match and remote frames never pass. No filters = the kernel default (accept all).
// - Overflow: SO_RXQ_OVFL; the kernel reports the socket's cumulative drop count with every
//   frame queued after the drops; the port adds the increase to counters().rx_overflow.
// - Timestamps: the monotonic `core::Clock` passed to open() is read right after recvmsg()
//   returns a frame (not SO_TIMESTAMP, which is CLOCK_REALTIME).
// - Frames the CanFrame type cannot carry (remote, error, malformed length) are dropped and
//   counted rx_malformed.
// - This file also holds the frame <-> struct canfd_frame conversions as free functions, so
//   they are testable on a kernel without CAN.
#pragma once

#include <linux/can.h>

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>

#include "bus/can_frame.h"
#include "bus/can_port.h"
#include "core/clock.h"

namespace fg::bus {

/// Fills `out` (and zeroes its padding) from `in`. Returns the number of bytes to write():
/// CAN_MTU (16) for a classic frame, CANFD_MTU (72) for an FD frame, or 0 if `in` is not
/// sendable (classic len > 8, FD len not a valid FD length, id out of 11/29-bit range, BRS on a
/// classic frame). Constant time, no allocation.
std::size_t to_kernel_frame(const CanFrame& in, canfd_frame& out);

enum class KernelFrameResult : std::uint8_t {
  kOk,
  kRemote,     ///< CAN_RTR_FLAG set: not representable in CanFrame.
  kError,      ///< CAN_ERR_FLAG set (error frame).
  kBadSize,    ///< nbytes is neither CAN_MTU nor CANFD_MTU.
  kBadLength,  ///< len > 8 on a classic frame, or not a valid FD length.
};

/// Converts `nbytes` read from a CAN_RAW socket into `out` (timestamp_us left 0).
/// Constant time, no allocation.
KernelFrameResult from_kernel_frame(const canfd_frame& in, std::size_t nbytes, CanFrame& out);

/// The kernel's filter entry for `f` (see the file comment). Constant time, no allocation.
can_filter to_kernel_filter(const CanFilter& f);

/// Increment of the cumulative SO_RXQ_OVFL drop counter since `last`; updates `last`. Handles
/// the kernel's 32-bit wrap. Constant time.
std::uint32_t overflow_increment(std::uint32_t& last, std::uint32_t reported);

class SocketCanPort final : public CanPort {
 public:
  static constexpr std::size_t kMaxFilters = 64;
  /// receive() discards at most this many unusable frames per call (bounded work).
  static constexpr int kMaxDiscardsPerReceive = 16;

  /// Opens `interface` ("can0"). Returns nullptr and sets `error` to
  /// "socketcan: interface <name>: <what failed>: <strerror>" on failure (e.g. on a kernel
  /// without CAN: socket() fails with "Address family not supported by protocol").
  /// Start-up only: allocates the port and the error text.
  static std::unique_ptr<SocketCanPort> open(const char* interface, bool fd,
                                             const CanFilter* filters, std::size_t filter_count,
                                             const core::Clock& clock, std::string& error);

  ~SocketCanPort() override;
  SocketCanPort(const SocketCanPort&) = delete;
  SocketCanPort& operator=(const SocketCanPort&) = delete;

  /// One recvmsg() per examined frame, at most kMaxDiscardsPerReceive+1 per call. No allocation.
  bool receive(CanFrame& out) override;
  /// One non-blocking write(). EAGAIN/ENOBUFS (queue full) and every other error: tx_failed.
  /// No allocation.
  bool send(const CanFrame& frame) override;
  /// Accessors: constant time, no allocation.
  int fd() const override { return fd_; }
  const PortCounters& counters() const override { return counters_; }
  bool fd_capable() const override { return fd_enabled_; }

 private:
  SocketCanPort(int fd, bool fd_enabled, const core::Clock& clock)
      : fd_(fd), fd_enabled_(fd_enabled), clock_(clock) {}

  int fd_;
  bool fd_enabled_;
  const core::Clock& clock_;
  std::uint32_t last_drops_ = 0;
  PortCounters counters_;
};

}  // namespace fg::bus
