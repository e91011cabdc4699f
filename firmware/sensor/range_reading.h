// One reading of an ambiguous range sensor (ultrasonic / IR cone), as the sensor-bus receiver
// (proto/camera_frames.h) hands it to the inverse particle filter ISM.
#pragma once

#include <cstdint>

#include "core/clock.h"

namespace fg::sensor {

/// One reading of an ambiguous range sensor (ultrasonic / IR cone).
struct RangeReading {
  std::uint8_t sensor = 0;  ///< sensor index on the machine (its mount from config)
  bool valid = false;       ///< an echo within the sensor's range
  double range_m = 0.0;
  core::TimeUs stamp_us = 0;
};

}  // namespace fg::sensor
