// Which node a sensor-bus input (LiDAR, camera, ultrasonic frames) is accepted from: a
// configured source address, or the first node heard (released again when it falls silent).
// The sensor bus is the implement's own; the shared ISOBUS inputs are chosen by
// SourceSelector (claims, plausibility, conflicts: source_selector.h).
#pragma once

#include <cstdint>

#include "core/clock.h"

namespace fg::app {

class SourceLatch {
 public:
  static constexpr int kAny = -1;

  /// `fixed` = a source address 0..253, or kAny to latch onto the first node heard;
  /// a latched node silent for `release_us` is forgotten.
  SourceLatch(int fixed, core::TimeUs release_us) : fixed_(fixed), release_us_(release_us) {}

  /// True when a frame from `source` at `now_us` is to be used. Constant time.
  bool accept(std::uint8_t source, core::TimeUs now_us) {
    if (fixed_ != kAny) return source == fixed_;
    if (latched_ < 0 || now_us - heard_us_ > release_us_) latched_ = source;
    if (source != latched_) return false;
    heard_us_ = now_us;
    return true;
  }
  int latched() const { return fixed_ != kAny ? fixed_ : latched_; }

 private:
  int fixed_;
  core::TimeUs release_us_;
  int latched_ = -1;
  core::TimeUs heard_us_ = 0;
};

}  // namespace fg::app
