// The CanPort contract: one non-blocking CAN channel. Backends: SocketCAN, udp_multicast, fake.
#pragma once

#include <cstdint>

#include "bus/can_frame.h"
#include "core/counter.h"

namespace fg::bus {

/// Monotonic per-port counters (never reset while the port lives).
struct PortCounters {
  core::Counter rx_frames;     ///< Frames handed to the caller.
  core::Counter tx_frames;     ///< Frames accepted by the OS / medium.
  core::Counter rx_overflow;   ///< Frames the OS dropped before we read them (SO_RXQ_OVFL).
  core::Counter rx_malformed;  ///< Datagrams / frames that could not be decoded.
  core::Counter rx_filtered;   ///< Frames dropped by a software acceptance filter.
  core::Counter rx_own_echo;   ///< Our own transmissions seen again (udp_multicast loop).
  core::Counter tx_failed;     ///< Frames the OS refused (queue full, bus-off, too long).
};

class CanPort {
 public:
  virtual ~CanPort() = default;

  /// Takes one pending frame if there is one. Never blocks. Constant time, no allocation.
  /// Returns false when nothing is pending (or on a transient error, which is counted).
  virtual bool receive(CanFrame& out) = 0;

  /// Queues one frame for transmission. Never blocks. Constant time, no allocation.
  /// Returns false (and counts tx_failed) when the frame could not be queued.
  virtual bool send(const CanFrame& frame) = 0;

  /// File descriptor that becomes readable when a frame is pending, for poll(); -1 if none.
  virtual int fd() const = 0;

  virtual const PortCounters& counters() const = 0;

  /// Whether the port carries CAN FD frames (64-byte payloads).
  virtual bool fd_capable() const = 0;
};

}  // namespace fg::bus
