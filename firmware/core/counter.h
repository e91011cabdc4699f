// Monotonic fault/event counters: the hot path's error channel instead of logs.
#pragma once

#include <cstdint>
#include <limits>

namespace fg::core {

/// A 32-bit counter that only goes up and saturates instead of wrapping. Constant time.
class Counter {
 public:
  void inc(std::uint32_t by = 1) {
    const std::uint32_t room = std::numeric_limits<std::uint32_t>::max() - value_;
    value_ += by < room ? by : room;
  }
  std::uint32_t value() const { return value_; }

 private:
  std::uint32_t value_ = 0;
};

/// Saturating narrow view of a counter for a bus field of `bits` width.
constexpr std::uint32_t saturate_to_bits(std::uint32_t value, unsigned bits) {
  const std::uint32_t max = bits >= 32 ? 0xFFFFFFFFu : ((1u << bits) - 1u);
  return value < max ? value : max;
}

}  // namespace fg::core
