// Frames the receive stage owes the bus (an address claim defended, a transport CTS or
// abort): queued here and sent by the publish stage, the one place the daemon transmits.
// Every received frame causes at most one such answer, so a queue as long as the receive
// budget never refuses one. Header-only, constant time per frame.
#pragma once

#include <array>
#include <cstddef>

#include "bus/can_port.h"

namespace fg::app {

template <std::size_t Capacity>
class TxQueue final : public bus::CanPort {
 public:
  bool receive(bus::CanFrame&) override { return false; }
  bool send(const bus::CanFrame& frame) override {
    if (count_ == Capacity) return false;
    frames_[count_++] = frame;
    return true;
  }
  int fd() const override { return -1; }
  const bus::PortCounters& counters() const override { return counters_; }
  bool fd_capable() const override { return false; }

  /// Hands every queued frame to `send`, oldest first, and empties the queue.
  template <typename Send>
  void flush(Send&& send) {
    for (std::size_t k = 0; k < count_; ++k) send(frames_[k]);
    count_ = 0;
  }

 private:
  std::array<bus::CanFrame, Capacity> frames_{};
  std::size_t count_ = 0;
  bus::PortCounters counters_;
};

}  // namespace fg::app
