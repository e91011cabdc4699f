// ISO 11783-7 heartbeat (PGN 0xF0E4): sequence 251 after start, then 0..250 wrapping, 100 ms.
#pragma once

#include <cstdint>

#include "bus/can_frame.h"
#include "core/clock.h"

namespace fg::j1939 {

inline constexpr core::TimeUs kHeartbeatPeriodUs = 100'000;
inline constexpr std::uint8_t kHeartbeatInitial = 251;

class Heartbeat {
 public:
  /// True when a heartbeat is due at `now_us`; fills `out` and schedules the next one on a
  /// fixed grid (no drift: next = previous + period, re-anchored after a gap). Constant time.
  bool due(core::TimeUs now_us, std::uint8_t source, bus::CanFrame& out);

  /// Restarts the sequence at 251 (after an address change or restart).
  void reset() {
    sequence_ = kHeartbeatInitial;
    next_us_ = 0;
  }

 private:
  std::uint8_t sequence_ = kHeartbeatInitial;
  core::TimeUs next_us_ = 0;  ///< 0 = send at the first call
};

}  // namespace fg::j1939
