// A LiDAR scan as the sensor bus delivers it: proto/lidar_frames.h assembles it, the LiDAR ISMs
// map it.
//
// A scan is a fixed-capacity value (no heap): up to kMaxLidarBeams beams of 4 bytes each. The
// sensor bus assembles it from CAN FD frames (scan sequence, first beam index, beam count, ranges
// in mm, one class/intensity byte per beam); beams of a lost frame are marked kMissing and are
// skipped by the ISMs (they are neither free nor occupied).
#pragma once

#include <array>
#include <cstdint>

#include "core/clock.h"

namespace fg::sensor {

/// Beams per scan, capacity: a 270 deg scanner at 0.25 deg (1081 beams) fits.
inline constexpr std::uint16_t kMaxLidarBeams = 1081;
/// Class byte meaning "the sensor sent no class": the ISM may classify by height instead.
inline constexpr std::uint8_t kNoClass = 0;

enum class BeamStatus : std::uint8_t {
  kValid = 0,     ///< range_mm is a return
  kNoReturn = 1,  ///< nothing within the sensor's range (max-range reading)
  kMissing = 2,   ///< beam not received (lost frame): no information at all
};

struct LidarBeam {
  std::uint16_t range_mm = 0;        ///< valid only when status == kValid (0.001 .. 65.535 m)
  std::uint8_t class_id = kNoClass;  ///< class or intensity byte, kNoClass = none sent
  BeamStatus status = BeamStatus::kMissing;

  double range_m() const { return static_cast<double>(range_mm) * 1e-3; }
};
static_assert(sizeof(LidarBeam) == 4, "a beam is 4 bytes");

/// One scan. beams[k] is geometry beam index first_beam + k, k < beam_count, so a scan fragment
/// (some frames of a scan) is a scan too. ~4.3 KiB.
struct LidarScan {
  std::uint32_t sequence = 0;
  std::uint16_t first_beam = 0;
  std::uint16_t beam_count = 0;  ///< <= kMaxLidarBeams; larger values are clamped by the ISMs
  core::TimeUs stamp_us = 0;
  std::array<LidarBeam, kMaxLidarBeams> beams{};
};

}  // namespace fg::sensor
