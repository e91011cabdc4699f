// LiDAR scan frames on the sensor bus (CAN FD, 64 bytes, self-describing) and the assembler that
// turns them back into scans. Layout (docs/sensor-frames.md; the gateway's simulator follows it
// and hil_tests/test_sensor_frames.py proves both sides agree):
//   29-bit id: priority 6, PGN 0xFF20 (Proprietary B), source = the LiDAR
//   byte 0  frame type 0x4C ('L', version 1)     byte 1  scan sequence (wraps)
//   bytes 2-3 first beam index (LE)              byte 4  beams in this frame, 1..19
//   byte 5  flags, bit 0 = last frame of the scan
//   then 3 bytes a beam: range mm (LE; 0xFFFF no return, 0xFFFE error, <= 65000 valid) + class
//   padding 0xFF to 64 bytes
// A lost frame loses only its own beams: they stay kMissing in the assembled scan.
#pragma once

#include <array>
#include <cstdint>

#include "bus/can_frame.h"
#include "core/clock.h"
#include "core/counter.h"
#include "proto/messages.h"
#include "sensor/lidar_scan.h"

namespace fg::proto {

inline constexpr std::uint32_t kPgnLidarScan = 0xFF20;
inline constexpr std::uint8_t kLidarFrameType = 0x4C;
inline constexpr unsigned kLidarBeamsPerFrame = 19;
inline constexpr std::uint16_t kRangeNoReturn = 0xFFFF;
inline constexpr std::uint16_t kRangeError = 0xFFFE;
inline constexpr std::uint16_t kRangeMaxValid = 65000;

struct LidarFrame {
  std::uint8_t sequence = 0;
  std::uint16_t first_beam = 0;
  std::uint8_t count = 0;
  bool last = false;
  std::array<std::uint16_t, kLidarBeamsPerFrame> range_mm{};
  std::array<std::uint8_t, kLidarBeamsPerFrame> class_id{};
};

/// kMalformed: not 64 bytes, wrong type, 0 or more than 19 beams, or beams past the scan
/// capacity. Constant time, no allocation.
Decode decode_lidar_frame(const bus::CanFrame& f, LidarFrame& out);
/// An FD frame with bit-rate switch. Constant time.
bus::CanFrame encode_lidar_frame(const LidarFrame& v, std::uint8_t source);

/// Reassembles scans from frames in fixed memory (one scan in progress). A scan is complete at
/// its last frame, or when a frame of the next sequence arrives (the lost tail stays missing).
class LidarScanAssembler {
 public:
  struct Counters {
    core::Counter frames;
    core::Counter scans;
    core::Counter scans_incomplete;  ///< emitted with a beam never received (a frame lost)
    core::Counter beams_error;       ///< beams the sensor flagged as measurement errors
    core::Counter frames_outside;    ///< beams beyond the configured beam count
  };

  /// `beam_count`: beams of the configured geometry (<= sensor::kMaxLidarBeams).
  explicit LidarScanAssembler(std::uint16_t beam_count);

  /// Feeds one decoded frame received at `now_us`. Returns true when a scan is complete and
  /// copies it into `out` (beam_count beams from index 0, stamp = first frame's time).
  /// Cost: O(beams in the frame), plus one scan copy (~4 KiB) when one completes.
  bool accept(const LidarFrame& frame, core::TimeUs now_us, sensor::LidarScan& out);
  const Counters& counters() const { return counters_; }

 private:
  void begin(std::uint8_t sequence, core::TimeUs now_us);
  void emit(sensor::LidarScan& out);

  std::uint16_t beam_count_;
  bool active_ = false;
  std::uint8_t sequence_ = 0;
  /// Distinct beams received (a repeated frame does not hide a lost one), one bit a beam.
  std::uint16_t received_ = 0;
  std::array<std::uint8_t, (sensor::kMaxLidarBeams + 7) / 8> received_bits_{};
  sensor::LidarScan scan_{};
  Counters counters_;
};

}  // namespace fg::proto
