// Monotonic microsecond time, injected everywhere a timeout is measured.
#pragma once

#include <cstdint>

namespace fg::core {

/// Monotonic time in microseconds since an arbitrary epoch. Never goes backwards.
using TimeUs = std::uint64_t;

/// Time source interface. Protocol state machines take a `const Clock&` (or a TimeUs argument)
/// so unit tests advance a FakeClock by hand instead of sleeping.
class Clock {
 public:
  virtual ~Clock() = default;
  /// Constant time, no allocation.
  virtual TimeUs now_us() const = 0;
};

/// CLOCK_MONOTONIC. Constant time (vDSO), no allocation.
class SteadyClock final : public Clock {
 public:
  TimeUs now_us() const override;
  /// Sleeps until the absolute time `t_us` (clock_nanosleep TIMER_ABSTIME: no drift).
  /// Returns false when a signal interrupted the sleep, true otherwise (also on an error,
  /// so that a caller retrying on false can never spin).
  bool sleep_until_us(TimeUs t_us) const;
};

/// Test clock: time moves only when the test says so.
class FakeClock final : public Clock {
 public:
  explicit FakeClock(TimeUs start_us = 1'000'000) : now_(start_us) {}
  TimeUs now_us() const override { return now_; }
  void advance_us(TimeUs delta_us) { now_ += delta_us; }
  void set_us(TimeUs t_us) { now_ = t_us; }
  /// Jumps to `t_us` (never backwards): the test's stand-in for sleeping.
  bool sleep_until_us(TimeUs t_us) {
    if (t_us > now_) now_ = t_us;
    return true;
  }

 private:
  TimeUs now_;
};

}  // namespace fg::core
