// When a received frame was measured, for the stages that order inputs in time.
#pragma once

#include "bus/can_port.h"
#include "core/clock.h"

namespace fg::app {

/// A frame's kernel receive time, or `now_us` when unstamped (fake ports) or stamped after the
/// drain began.
inline core::TimeUs received_at(const bus::CanFrame& frame, core::TimeUs now_us) {
  const core::TimeUs t = frame.timestamp_us;
  return (t == 0 || t > now_us) ? now_us : t;
}

}  // namespace fg::app
