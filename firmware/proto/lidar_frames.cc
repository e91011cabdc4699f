#include "proto/lidar_frames.h"

#include "j1939/id.h"
#include "sensor/lidar_scan.h"

namespace fg::proto {

Decode decode_lidar_frame(const bus::CanFrame& f, LidarFrame& out) {
  if (f.len != 64 || f.data[0] != kLidarFrameType) return Decode::kMalformed;
  out.sequence = f.data[1];
  out.first_beam = static_cast<std::uint16_t>(f.data[2] | (f.data[3] << 8));
  out.count = f.data[4];
  out.last = (f.data[5] & 0x01u) != 0;
  if (out.count == 0 || out.count > kLidarBeamsPerFrame ||
      static_cast<unsigned>(out.first_beam) + out.count > sensor::kMaxLidarBeams) {
    return Decode::kMalformed;
  }
  for (unsigned k = 0; k < out.count; ++k) {
    const std::size_t at = 6 + 3 * k;
    out.range_mm[k] = static_cast<std::uint16_t>(f.data[at] | (f.data[at + 1] << 8));
    out.class_id[k] = f.data[at + 2];
  }
  return Decode::kOk;
}

bus::CanFrame encode_lidar_frame(const LidarFrame& v, std::uint8_t source) {
  bus::CanFrame f;
  f.id = j1939::encode_id({6, kPgnLidarScan, source, j1939::kGlobalAddress});
  f.fd = true;
  f.brs = true;
  f.len = 64;
  f.data.fill(0xFF);
  f.data[0] = kLidarFrameType;
  f.data[1] = v.sequence;
  f.data[2] = static_cast<std::uint8_t>(v.first_beam & 0xFFu);
  f.data[3] = static_cast<std::uint8_t>(v.first_beam >> 8);
  const unsigned n = v.count > kLidarBeamsPerFrame ? kLidarBeamsPerFrame : v.count;
  f.data[4] = static_cast<std::uint8_t>(n);
  f.data[5] = v.last ? 0x01 : 0x00;
  for (unsigned k = 0; k < n; ++k) {
    const std::size_t at = 6 + 3 * k;
    f.data[at] = static_cast<std::uint8_t>(v.range_mm[k] & 0xFFu);
    f.data[at + 1] = static_cast<std::uint8_t>(v.range_mm[k] >> 8);
    f.data[at + 2] = v.class_id[k];
  }
  return f;
}

LidarScanAssembler::LidarScanAssembler(std::uint16_t beam_count)
    : beam_count_(beam_count < sensor::kMaxLidarBeams ? beam_count : sensor::kMaxLidarBeams) {}

void LidarScanAssembler::begin(std::uint8_t sequence, core::TimeUs now_us) {
  active_ = true;
  sequence_ = sequence;
  received_ = 0;
  scan_.sequence = sequence;
  scan_.first_beam = 0;
  scan_.beam_count = beam_count_;
  scan_.stamp_us = now_us;
  for (std::uint16_t b = 0; b < beam_count_; ++b) scan_.beams[b] = sensor::LidarBeam{};
  received_bits_.fill(0);
}

void LidarScanAssembler::emit(sensor::LidarScan& out) {
  out = scan_;
  counters_.scans.inc();
  if (received_ < beam_count_) counters_.scans_incomplete.inc();
  active_ = false;
}

bool LidarScanAssembler::accept(const LidarFrame& frame, core::TimeUs now_us,
                                sensor::LidarScan& out) {
  counters_.frames.inc();
  bool emitted = false;
  if (active_ && frame.sequence != sequence_) {  // the previous scan lost its last frame(s)
    emit(out);
    emitted = true;
  }
  if (!active_) begin(frame.sequence, now_us);
  for (unsigned k = 0; k < frame.count; ++k) {
    const unsigned b = frame.first_beam + k;
    if (b >= beam_count_) {
      counters_.frames_outside.inc();
      break;
    }
    sensor::LidarBeam& beam = scan_.beams[b];
    const std::uint16_t r = frame.range_mm[k];
    beam.class_id = frame.class_id[k];
    if (r == kRangeNoReturn) {
      beam.status = sensor::BeamStatus::kNoReturn;
    } else if (r == kRangeError || r > kRangeMaxValid) {
      beam.status = sensor::BeamStatus::kMissing;  // no information
      counters_.beams_error.inc();
    } else {
      beam.status = sensor::BeamStatus::kValid;
      beam.range_mm = r;
    }
    const auto bit = static_cast<std::uint8_t>(1u << (b % 8));
    if ((received_bits_[b / 8] & bit) == 0) {
      received_bits_[b / 8] = static_cast<std::uint8_t>(received_bits_[b / 8] | bit);
      ++received_;
    }
  }
  if (frame.last && !emitted) {
    emit(out);
    return true;
  }
  return emitted;
}

}  // namespace fg::proto
