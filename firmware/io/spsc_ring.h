// Lock-free single-producer / single-consumer ring of fixed capacity (the cycle thread's
// non-blocking hand-off to a background thread).
#pragma once

#include <atomic>
#include <cstddef>
#include <memory>

namespace fg::io {

template <typename T>
class SpscRing {
 public:
  /// Allocates `capacity` slots once (start-up only). capacity must be a power of two >= 2.
  explicit SpscRing(std::size_t capacity) : slots_(new T[capacity]()), mask_(capacity - 1) {}

  /// Producer only. Constant time, no allocation, never blocks; false when full.
  bool push(const T& v) {
    const std::size_t head = head_.load(std::memory_order_relaxed);
    if (head - tail_cache_ > mask_) {
      tail_cache_ = tail_.load(std::memory_order_acquire);
      if (head - tail_cache_ > mask_) return false;
    }
    slots_[head & mask_] = v;
    head_.store(head + 1, std::memory_order_release);
    return true;
  }

  /// Producer only: free slots (a lower bound; the consumer may free more). Constant time.
  std::size_t free_slots() {
    tail_cache_ = tail_.load(std::memory_order_acquire);
    return capacity() - (head_.load(std::memory_order_relaxed) - tail_cache_);
  }

  /// Consumer only. Constant time, no allocation, never blocks; false when empty.
  bool pop(T& out) {
    const std::size_t tail = tail_.load(std::memory_order_relaxed);
    if (tail == head_cache_) {
      head_cache_ = head_.load(std::memory_order_acquire);
      if (tail == head_cache_) return false;
    }
    out = slots_[tail & mask_];
    tail_.store(tail + 1, std::memory_order_release);
    return true;
  }

  std::size_t capacity() const { return mask_ + 1; }

 private:
  std::unique_ptr<T[]> slots_;
  std::size_t mask_;
  alignas(64) std::atomic<std::size_t> head_{0};  ///< written by the producer
  std::size_t tail_cache_ = 0;                    ///< producer's view of tail_
  alignas(64) std::atomic<std::size_t> tail_{0};  ///< written by the consumer
  std::size_t head_cache_ = 0;                    ///< consumer's view of head_
};

}  // namespace fg::io
