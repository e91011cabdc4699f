// Camera measurement types shared by the sensor-bus assemblers (proto/camera_frames.h) and the
// camera ISMs: the segmentation network's label image and the detector's bounding boxes.
//
// Fixed-capacity values (no heap). A label image is the segmentation network's output at low
// resolution: one class id per pixel, row-major; rows not received (a lost frame) are marked
// missing and are skipped by the ISMs (no information, neither free nor class).
#pragma once

#include <array>
#include <cstdint>

#include "core/clock.h"

namespace fg::sensor {

/// Label image capacity: 160 x 120 pixels (a segmentation net's output, downsampled).
inline constexpr std::uint16_t kMaxLabelWidth = 160;
inline constexpr std::uint16_t kMaxLabelHeight = 120;
/// Class id "no class / background" in a label image.
inline constexpr std::uint8_t kLabelBackground = 0;
/// Class id of a pixel whose row was not received.
inline constexpr std::uint8_t kLabelMissing = 0xFF;

struct LabelImage {
  std::uint32_t sequence = 0;
  std::uint16_t width = 0;   ///< <= kMaxLabelWidth
  std::uint16_t height = 0;  ///< <= kMaxLabelHeight
  core::TimeUs stamp_us = 0;
  /// labels[v * kMaxLabelWidth + u]: class id of pixel (u, v); u right, v down, (0, 0) top left.
  std::array<std::uint8_t, static_cast<std::size_t>(kMaxLabelWidth) * kMaxLabelHeight> labels{};
  std::array<bool, kMaxLabelHeight> row_received{};

  std::uint8_t at(std::uint16_t u, std::uint16_t v) const {
    return labels[static_cast<std::size_t>(v) * kMaxLabelWidth + u];
  }
};

/// Detections per list, capacity.
inline constexpr int kMaxDetections = 32;

/// One bounding-box detection in label-image (or full-image) pixel coordinates.
struct Detection {
  std::uint8_t class_id = kLabelBackground;
  double confidence = 0.0;                                    ///< 0..1
  double u_min = 0.0, v_min = 0.0, u_max = 0.0, v_max = 0.0;  ///< pixels, v down
  bool has_distance = false;
  double distance_m = 0.0;  ///< range to the object from the camera, when the sensor gives it
};

struct DetectionList {
  std::uint32_t sequence = 0;
  core::TimeUs stamp_us = 0;
  int count = 0;
  std::array<Detection, kMaxDetections> detections{};
};

}  // namespace fg::sensor
