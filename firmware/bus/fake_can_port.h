// In-memory CanPort for unit tests of the modules above the bus. Header-only, no heap.
//
//   fg::bus::FakeCanPort port;            // 64-frame inbox, 64-frame outbox, FD capable
//   port.inject(frame);                   // the next receive() returns it (FIFO)
//   module.poll(port);
//   ASSERT_EQ(port.sent_count(), 1u);     // frames the module sent, oldest first
//   EXPECT_EQ(port.sent(0).id, 0x18EEFF80u);
//   port.clear_sent();
//   port.set_send_fails(true);            // send() now returns false and counts tx_failed
#pragma once

#include <array>
#include <cstddef>

#include "bus/can_frame.h"
#include "bus/can_port.h"

namespace fg::bus {

template <std::size_t kInboxCapacity, std::size_t kOutboxCapacity>
class BasicFakeCanPort final : public CanPort {
 public:
  static_assert(kInboxCapacity > 0 && kOutboxCapacity > 0);

  explicit BasicFakeCanPort(bool fd_capable = true) : fd_capable_(fd_capable) {}

  // ---- CanPort ----------------------------------------------------------------------------

  /// Pops the oldest injected frame (timestamp as injected). Constant time, no allocation.
  bool receive(CanFrame& out) override {
    if (inbox_size_ == 0) return false;
    out = inbox_[inbox_head_];
    inbox_head_ = (inbox_head_ + 1) % kInboxCapacity;
    --inbox_size_;
    counters_.rx_frames.inc();
    return true;
  }

  /// Appends to the outbox. Fails (tx_failed) when set_send_fails(true), when the outbox is
  /// full, or for an FD frame on a port that is not FD capable. Constant time, no allocation.
  bool send(const CanFrame& frame) override {
    if (send_fails_ || outbox_size_ == kOutboxCapacity || (frame.fd && !fd_capable_)) {
      counters_.tx_failed.inc();
      return false;
    }
    outbox_[outbox_size_++] = frame;
    counters_.tx_frames.inc();
    return true;
  }

  int fd() const override { return -1; }
  const PortCounters& counters() const override { return counters_; }
  bool fd_capable() const override { return fd_capable_; }

  // ---- test side --------------------------------------------------------------------------

  /// Queues a frame for receive(). Returns false (and counts rx_overflow, like a full kernel
  /// queue) when the inbox is full. Constant time.
  bool inject(const CanFrame& frame) {
    if (inbox_size_ == kInboxCapacity) {
      counters_.rx_overflow.inc();
      return false;
    }
    inbox_[(inbox_head_ + inbox_size_) % kInboxCapacity] = frame;
    ++inbox_size_;
    return true;
  }
  std::size_t pending() const { return inbox_size_; }
  void clear_inbox() { inbox_head_ = inbox_size_ = 0; }

  /// Frames accepted by send(), oldest first. sent(i) requires i < sent_count().
  std::size_t sent_count() const { return outbox_size_; }
  const CanFrame& sent(std::size_t i) const { return outbox_[i]; }
  const CanFrame& last_sent() const { return outbox_[outbox_size_ - 1]; }
  void clear_sent() { outbox_size_ = 0; }

  void set_send_fails(bool fails) { send_fails_ = fails; }
  void set_fd_capable(bool fd_capable) { fd_capable_ = fd_capable; }
  /// Writable counters, so a test can simulate e.g. rx_overflow or rx_malformed.
  PortCounters& mutable_counters() { return counters_; }

 private:
  std::array<CanFrame, kInboxCapacity> inbox_{};
  std::size_t inbox_head_ = 0;
  std::size_t inbox_size_ = 0;
  std::array<CanFrame, kOutboxCapacity> outbox_{};
  std::size_t outbox_size_ = 0;
  bool send_fails_ = false;
  bool fd_capable_;
  PortCounters counters_;
};

using FakeCanPort = BasicFakeCanPort<64, 64>;

}  // namespace fg::bus
