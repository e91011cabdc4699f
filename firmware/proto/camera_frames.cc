#include "proto/camera_frames.h"

#include <algorithm>
#include <cmath>

#include "j1939/id.h"
#include "sensor/camera_frame.h"
#include "sensor/range_reading.h"

namespace fg::proto {
namespace {

constexpr std::uint8_t kPadding = 0xFF;
constexpr std::uint8_t kFlagLast = 0x01;

std::uint16_t le16(const bus::CanFrame& f, std::size_t at) {
  return static_cast<std::uint16_t>(f.data[at] | (f.data[at + 1] << 8));
}

void put16(bus::CanFrame& f, std::size_t at, std::uint16_t v) {
  f.data[at] = static_cast<std::uint8_t>(v & 0xFFu);
  f.data[at + 1] = static_cast<std::uint8_t>(v >> 8);
}

bool padding_from(const bus::CanFrame& f, std::size_t from) {
  for (std::size_t i = from; i < f.len; ++i) {
    if (f.data[i] != kPadding) return false;
  }
  return true;
}

bus::CanFrame fd_frame(std::uint8_t priority, std::uint32_t pgn, std::uint8_t source) {
  bus::CanFrame f;
  f.id = j1939::encode_id({priority, pgn, source, j1939::kGlobalAddress});
  f.fd = true;
  f.brs = true;
  f.len = 64;
  f.data.fill(kPadding);
  return f;
}

/// The label frame's geometry and runs are inside the layout (decoder and assembler agree).
bool valid_label_frame(const LabelFrame& v) {
  if (v.width == 0 || v.width > sensor::kMaxLabelWidth || v.height == 0 ||
      v.height > sensor::kMaxLabelHeight || v.row >= v.height || v.column >= v.width ||
      v.run_count == 0 || v.run_count > kLabelRunsPerFrame) {
    return false;
  }
  unsigned row = v.row;
  unsigned column = v.column;
  for (unsigned k = 0; k < v.run_count; ++k) {
    const LabelRun& run = v.runs[k];
    if (run.class_id == sensor::kLabelMissing || run.length == 0 || row >= v.height ||
        column + run.length > v.width) {
      return false;
    }
    column += run.length;
    if (column == v.width) {
      column = 0;
      ++row;
    }
  }
  return true;
}

bool valid_detection(const DetectionRaw& d) {
  return d.class_id != 0xFF && d.u_min <= d.u_max && d.v_min <= d.v_max &&
         (d.distance_mm <= kDistanceMaxValidMm || d.distance_mm == kDistanceNotAvailable);
}

unsigned detections_in_frame(unsigned count, unsigned first) {
  return count > first ? std::min(kDetectionsPerFrame, count - first) : 0u;
}

bool valid_detection_frame(const DetectionFrame& v) {
  if (v.count > sensor::kMaxDetections) return false;
  if (v.count == 0 ? v.first != 0 : v.first >= v.count) return false;
  if (v.n != detections_in_frame(v.count, v.first)) return false;
  for (unsigned k = 0; k < v.n; ++k) {
    if (!valid_detection(v.detections[k])) return false;
  }
  return true;
}

bool valid_ultrasonic(const UltrasonicFrame& v) {
  if (v.sensor >= kMaxUltrasonicSensors) return false;
  switch (v.status) {
    case UltrasonicStatus::kEcho: return v.range_mm <= kUltrasonicMaxValidMm;
    case UltrasonicStatus::kNoEcho:
    case UltrasonicStatus::kFault: return v.range_mm == kUltrasonicNoRange;
  }
  return false;
}

std::uint16_t eighths(double px) {
  if (!(px > 0.0)) return 0;  // also NaN
  const double raw = std::round(px * 8.0);
  return raw >= 65535.0 ? std::uint16_t{65535} : static_cast<std::uint16_t>(raw);
}

}  // namespace

// ---- label image ------------------------------------------------------------------------

Decode decode_label_frame(const bus::CanFrame& f, LabelFrame& out) {
  if (f.len != 64 || f.data[0] != kLabelFrameType) return Decode::kMalformed;
  LabelFrame v;
  v.sequence = f.data[1];
  v.width = f.data[2];
  v.height = f.data[3];
  v.row = f.data[4];
  v.column = f.data[5];
  v.run_count = f.data[6];
  const std::uint8_t flags = f.data[7];
  v.last = (flags & kFlagLast) != 0;
  if ((flags & ~kFlagLast) != 0 || v.run_count == 0 || v.run_count > kLabelRunsPerFrame) {
    return Decode::kMalformed;
  }
  for (unsigned k = 0; k < v.run_count; ++k) {
    v.runs[k].class_id = f.data[kLabelHeaderBytes + 2 * k];
    v.runs[k].length = f.data[kLabelHeaderBytes + 2 * k + 1];
  }
  if (!valid_label_frame(v) || !padding_from(f, kLabelHeaderBytes + 2u * v.run_count)) {
    return Decode::kMalformed;
  }
  out = v;
  return Decode::kOk;
}

bus::CanFrame encode_label_frame(const LabelFrame& v, std::uint8_t source) {
  bus::CanFrame f = fd_frame(kPriorityLabelImage, kPgnLabelImage, source);
  const unsigned n = std::min<unsigned>(v.run_count, kLabelRunsPerFrame);
  f.data[0] = kLabelFrameType;
  f.data[1] = v.sequence;
  f.data[2] = v.width;
  f.data[3] = v.height;
  f.data[4] = v.row;
  f.data[5] = v.column;
  f.data[6] = static_cast<std::uint8_t>(n);
  f.data[7] = v.last ? kFlagLast : 0;
  for (unsigned k = 0; k < n; ++k) {
    f.data[kLabelHeaderBytes + 2 * k] = v.runs[k].class_id;
    f.data[kLabelHeaderBytes + 2 * k + 1] = v.runs[k].length;
  }
  return f;
}

LabelImageEncoder::LabelImageEncoder(const sensor::LabelImage& image, std::uint8_t sequence,
                                     std::uint8_t source)
    : image_(image), sequence_(sequence), source_(source), done_(false) {
  if (image.width == 0 || image.width > sensor::kMaxLabelWidth || image.height == 0 ||
      image.height > sensor::kMaxLabelHeight) {
    done_ = true;
    return;
  }
  for (std::uint16_t v = 0; v < image.height && !done_; ++v) {
    for (std::uint16_t u = 0; u < image.width; ++u) {
      if (image.at(u, v) == sensor::kLabelMissing) {
        done_ = true;
        break;
      }
    }
  }
}

bool LabelImageEncoder::next(bus::CanFrame& out) {
  if (done_) return false;
  LabelFrame frame;
  frame.sequence = sequence_;
  frame.width = static_cast<std::uint8_t>(image_.width);
  frame.height = static_cast<std::uint8_t>(image_.height);
  frame.row = static_cast<std::uint8_t>(row_);
  frame.column = static_cast<std::uint8_t>(column_);
  unsigned n = 0;
  while (n < kLabelRunsPerFrame && row_ < image_.height) {
    const std::uint8_t cls = image_.at(column_, row_);
    std::uint16_t end = static_cast<std::uint16_t>(column_ + 1);
    while (end < image_.width && image_.at(end, row_) == cls) ++end;
    frame.runs[n++] = {cls, static_cast<std::uint8_t>(end - column_)};
    column_ = end;
    if (column_ == image_.width) {
      column_ = 0;
      ++row_;
    }
  }
  frame.run_count = static_cast<std::uint8_t>(n);
  frame.last = row_ >= image_.height;
  done_ = frame.last;
  out = encode_label_frame(frame, source_);
  return true;
}

// ---- sequenced assembly -----------------------------------------------------------------

template <class Derived, class Frame, class Out, class Counters>
bool SequencedAssembler<Derived, Frame, Out, Counters>::accept(const bus::CanFrame& f,
                                                               core::TimeUs now_us, Out& out) {
  Frame frame;
  if (Derived::decode(f, frame) != Decode::kOk) {
    counters_.frames.inc();
    counters_.malformed.inc();
    return false;
  }
  return accept(frame, now_us, out);
}

template <class Derived, class Frame, class Out, class Counters>
bool SequencedAssembler<Derived, Frame, Out, Counters>::accept(const Frame& frame,
                                                               core::TimeUs now_us, Out& out) {
  counters_.frames.inc();
  if (!Derived::valid(frame)) {
    counters_.malformed.inc();
    return false;
  }
  bool emitted = false;
  if (pending_ || (active_ && frame.sequence != sequence_)) {
    emit(out);  // the pending message, or the previous one that lost its last frame(s)
    emitted = true;
  }
  if (active_ && !self().same_shape(frame)) {
    counters_.malformed.inc();
    return emitted;
  }
  if (!active_) {
    if (have_emitted_ && frame.sequence == last_emitted_) {  // late frame of an emitted one
      counters_.out_of_order.inc();
      return emitted;
    }
    active_ = true;
    sequence_ = frame.sequence;
    stamp_us_ = now_us;
    self().begin(frame);
  }
  if (!self().add(frame)) counters_.out_of_order.inc();
  if (self().complete(frame)) {
    if (emitted) {
      pending_ = true;
    } else {
      emit(out);
      emitted = true;
    }
  }
  return emitted;
}

template <class Derived, class Frame, class Out, class Counters>
bool SequencedAssembler<Derived, Frame, Out, Counters>::flush(Out& out) {
  if (!active_ && !pending_) return false;
  emit(out);
  return true;
}

template <class Derived, class Frame, class Out, class Counters>
void SequencedAssembler<Derived, Frame, Out, Counters>::emit(Out& out) {
  self().fill(out);
  active_ = false;
  pending_ = false;
  have_emitted_ = true;
  last_emitted_ = sequence_;
}

// ---- label image assembly ---------------------------------------------------------------

Decode LabelImageAssembler::decode(const bus::CanFrame& f, LabelFrame& out) {
  return decode_label_frame(f, out);
}

bool LabelImageAssembler::valid(const LabelFrame& frame) { return valid_label_frame(frame); }

bool LabelImageAssembler::same_shape(const LabelFrame& frame) const {
  return frame.width == width_ && frame.height == height_;
}

void LabelImageAssembler::begin(const LabelFrame& frame) {
  width_ = frame.width;
  height_ = frame.height;
  rows_done_ = 0;
  next_column_.fill(0);
}

bool LabelImageAssembler::add(const LabelFrame& frame) {
  bool in_order = true;
  unsigned row = frame.row;
  unsigned column = frame.column;
  for (unsigned k = 0; k < frame.run_count; ++k) {
    const LabelRun& run = frame.runs[k];
    if (next_column_[row] == column) {  // continues its row
      const std::size_t at = static_cast<std::size_t>(row) * sensor::kMaxLabelWidth + column;
      std::fill_n(labels_.begin() + static_cast<std::ptrdiff_t>(at), run.length, run.class_id);
      next_column_[row] = static_cast<std::uint8_t>(column + run.length);
      if (next_column_[row] == width_) ++rows_done_;
    } else {
      in_order = false;  // the piece before was lost (or this one repeats): the row is lost
    }
    column += run.length;
    if (column == width_) {
      column = 0;
      ++row;
    }
  }
  return in_order;
}

bool LabelImageAssembler::complete(const LabelFrame& frame) const {
  return frame.last || rows_done_ == height_;
}

void LabelImageAssembler::fill(sensor::LabelImage& out) {
  out.sequence = sequence_;
  out.width = width_;
  out.height = height_;
  out.stamp_us = stamp_us_;
  out.labels.fill(sensor::kLabelMissing);
  out.row_received.fill(false);
  std::uint32_t lost = 0;
  for (std::size_t v = 0; v < height_; ++v) {
    if (next_column_[v] == width_) {
      const std::size_t at = v * sensor::kMaxLabelWidth;
      std::copy_n(labels_.begin() + static_cast<std::ptrdiff_t>(at), width_,
                  out.labels.begin() + static_cast<std::ptrdiff_t>(at));
      out.row_received[v] = true;
    } else {
      ++lost;
    }
  }
  counters_.images.inc();
  if (lost > 0) {
    counters_.images_incomplete.inc();
    counters_.lost_rows.inc(lost);
  }
}

template class SequencedAssembler<LabelImageAssembler, LabelFrame, sensor::LabelImage,
                                  LabelImageCounters>;

// ---- detection list ---------------------------------------------------------------------

Decode decode_detection_frame(const bus::CanFrame& f, DetectionFrame& out) {
  if (f.len != 64 || f.data[0] != kDetectionFrameType) return Decode::kMalformed;
  DetectionFrame v;
  v.sequence = f.data[1];
  v.count = f.data[2];
  v.first = f.data[3];
  v.n = static_cast<std::uint8_t>(detections_in_frame(v.count, v.first));
  for (unsigned k = 0; k < v.n; ++k) {
    const std::size_t at = 4 + kDetectionSlotBytes * k;
    DetectionRaw& d = v.detections[k];
    d.class_id = f.data[at];
    d.confidence = f.data[at + 1];
    d.u_min = le16(f, at + 2);
    d.v_min = le16(f, at + 4);
    d.u_max = le16(f, at + 6);
    d.v_max = le16(f, at + 8);
    d.distance_mm = le16(f, at + 10);
  }
  if (!valid_detection_frame(v) || !padding_from(f, 4 + kDetectionSlotBytes * v.n)) {
    return Decode::kMalformed;
  }
  out = v;
  return Decode::kOk;
}

bus::CanFrame encode_detection_frame(const DetectionFrame& v, std::uint8_t source) {
  bus::CanFrame f = fd_frame(kPriorityDetections, kPgnDetections, source);
  f.data[0] = kDetectionFrameType;
  f.data[1] = v.sequence;
  f.data[2] = v.count;
  f.data[3] = v.first;
  const unsigned n = detections_in_frame(v.count, v.first);
  for (unsigned k = 0; k < n; ++k) {
    const std::size_t at = 4 + kDetectionSlotBytes * k;
    const DetectionRaw& d = v.detections[k];
    f.data[at] = d.class_id;
    f.data[at + 1] = d.confidence;
    put16(f, at + 2, d.u_min);
    put16(f, at + 4, d.v_min);
    put16(f, at + 6, d.u_max);
    put16(f, at + 8, d.v_max);
    put16(f, at + 10, d.distance_mm);
  }
  return f;
}

sensor::Detection to_detection(const DetectionRaw& raw) {
  sensor::Detection d;
  d.class_id = raw.class_id;
  d.confidence = raw.confidence / 255.0;
  d.u_min = raw.u_min / 8.0;
  d.v_min = raw.v_min / 8.0;
  d.u_max = raw.u_max / 8.0;
  d.v_max = raw.v_max / 8.0;
  d.has_distance = raw.distance_mm != kDistanceNotAvailable;
  d.distance_m = d.has_distance ? raw.distance_mm / 1000.0 : 0.0;
  return d;
}

DetectionRaw to_raw(const sensor::Detection& d) {
  DetectionRaw r;
  r.class_id = d.class_id;
  const double c = d.confidence > 0.0 ? std::min(d.confidence, 1.0) : 0.0;  // NaN -> 0
  r.confidence = static_cast<std::uint8_t>(std::round(c * 255.0));
  const std::uint16_t u0 = eighths(d.u_min), u1 = eighths(d.u_max);
  const std::uint16_t v0 = eighths(d.v_min), v1 = eighths(d.v_max);
  r.u_min = std::min(u0, u1);
  r.u_max = std::max(u0, u1);
  r.v_min = std::min(v0, v1);
  r.v_max = std::max(v0, v1);
  r.distance_mm = kDistanceNotAvailable;
  if (d.has_distance && std::isfinite(d.distance_m) && d.distance_m >= 0.0) {
    const double mm = std::round(d.distance_m * 1000.0);
    if (mm <= kDistanceMaxValidMm) r.distance_mm = static_cast<std::uint16_t>(mm);
  }
  return r;
}

std::size_t encode_detection_list(const sensor::DetectionList& list, std::uint8_t sequence,
                                  std::uint8_t source,
                                  std::array<bus::CanFrame, kMaxDetectionFrames>& out) {
  const unsigned count =
      static_cast<unsigned>(std::clamp(list.count, 0, static_cast<int>(sensor::kMaxDetections)));
  for (unsigned i = 0; i < count; ++i) {
    if (list.detections[i].class_id == 0xFF) return 0;  // reserved: not sendable
  }
  std::size_t frames = 0;
  unsigned first = 0;
  do {
    DetectionFrame v;
    v.sequence = sequence;
    v.count = static_cast<std::uint8_t>(count);
    v.first = static_cast<std::uint8_t>(first);
    v.n = static_cast<std::uint8_t>(detections_in_frame(count, first));
    for (unsigned k = 0; k < v.n; ++k) v.detections[k] = to_raw(list.detections[first + k]);
    out[frames++] = encode_detection_frame(v, source);
    first += kDetectionsPerFrame;
  } while (first < count);
  return frames;
}

// ---- detection list assembly -----------------------------------------------------------

Decode DetectionAssembler::decode(const bus::CanFrame& f, DetectionFrame& out) {
  return decode_detection_frame(f, out);
}

bool DetectionAssembler::valid(const DetectionFrame& frame) { return valid_detection_frame(frame); }

void DetectionAssembler::begin(const DetectionFrame& frame) {
  count_ = frame.count;
  received_ = 0;
}

bool DetectionAssembler::add(const DetectionFrame& frame) {
  bool repeated = false;
  for (unsigned k = 0; k < frame.n; ++k) {
    const unsigned i = frame.first + k;
    const std::uint32_t bit = 1u << i;
    if ((received_ & bit) != 0) {
      repeated = true;
    } else {
      slots_[i] = frame.detections[k];
      received_ |= bit;
    }
  }
  return !repeated;
}

bool DetectionAssembler::complete(const DetectionFrame& /*frame*/) const {
  const std::uint32_t all = count_ >= 32 ? 0xFFFFFFFFu : ((1u << count_) - 1u);
  return received_ == all;
}

void DetectionAssembler::fill(sensor::DetectionList& out) {
  out.sequence = sequence_;
  out.stamp_us = stamp_us_;
  out.count = 0;
  for (unsigned i = 0; i < count_; ++i) {
    if (((received_ >> i) & 1u) != 0) {
      out.detections[static_cast<std::size_t>(out.count++)] = to_detection(slots_[i]);
    }
  }
  for (std::size_t i = static_cast<std::size_t>(out.count); i < out.detections.size(); ++i) {
    out.detections[i] = sensor::Detection{};
  }
  const auto lost = static_cast<std::uint32_t>(count_ - out.count);
  counters_.lists.inc();
  if (lost > 0) {
    counters_.lists_incomplete.inc();
    counters_.detections_lost.inc(lost);
  }
}

template class SequencedAssembler<DetectionAssembler, DetectionFrame, sensor::DetectionList,
                                  DetectionCounters>;

// ---- ultrasonic -------------------------------------------------------------------------

Decode decode_ultrasonic_frame(const bus::CanFrame& f, UltrasonicFrame& out) {
  if (f.len != 8 || f.data[0] != kUltrasonicFrameType || f.data[3] > 2 || f.data[6] != kPadding ||
      f.data[7] != kPadding) {
    return Decode::kMalformed;
  }
  UltrasonicFrame v;
  v.sensor = f.data[1];
  v.sequence = f.data[2];
  v.status = static_cast<UltrasonicStatus>(f.data[3]);
  v.range_mm = le16(f, 4);
  if (!valid_ultrasonic(v)) return Decode::kMalformed;
  out = v;
  return Decode::kOk;
}

bus::CanFrame encode_ultrasonic_frame(const UltrasonicFrame& v, std::uint8_t source) {
  bus::CanFrame f;
  f.id = j1939::encode_id({kPriorityUltrasonic, kPgnUltrasonic, source, j1939::kGlobalAddress});
  f.len = 8;
  f.data.fill(kPadding);
  f.data[0] = kUltrasonicFrameType;
  f.data[1] = v.sensor;
  f.data[2] = v.sequence;
  f.data[3] = static_cast<std::uint8_t>(v.status);
  put16(f, 4, v.range_mm);
  return f;
}

bool to_range_reading(const UltrasonicFrame& v, core::TimeUs now_us, sensor::RangeReading& out) {
  if (v.status == UltrasonicStatus::kFault) return false;
  out.sensor = v.sensor;
  out.valid = v.status == UltrasonicStatus::kEcho;
  out.range_m = out.valid ? v.range_mm / 1000.0 : 0.0;
  out.stamp_us = now_us;
  return true;
}

bool UltrasonicReceiver::accept(const bus::CanFrame& f, core::TimeUs now_us,
                                sensor::RangeReading& out) {
  UltrasonicFrame frame;
  if (decode_ultrasonic_frame(f, frame) != Decode::kOk) {
    counters_.frames.inc();
    counters_.malformed.inc();
    return false;
  }
  return accept(frame, now_us, out);
}

bool UltrasonicReceiver::accept(const UltrasonicFrame& frame, core::TimeUs now_us,
                                sensor::RangeReading& out) {
  counters_.frames.inc();
  if (!valid_ultrasonic(frame)) {
    counters_.malformed.inc();
    return false;
  }
  const std::size_t s = frame.sensor;
  if (seen_[s]) {
    if (frame.sequence == last_sequence_[s]) {
      counters_.repeated.inc();
      return false;
    }
    counters_.lost.inc(static_cast<std::uint8_t>(frame.sequence - last_sequence_[s] - 1));
  }
  seen_[s] = true;
  last_sequence_[s] = frame.sequence;
  if (frame.status == UltrasonicStatus::kFault) {
    counters_.faults.inc();
    return false;
  }
  if (frame.status == UltrasonicStatus::kNoEcho) counters_.no_echo.inc();
  counters_.readings.inc();
  return to_range_reading(frame, now_us, out);
}

}  // namespace fg::proto
