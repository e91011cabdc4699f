// Camera and ultrasonic frames on the sensor bus, and the assemblers that turn them back into
// measurement types (sensor/camera_frame.h, sensor/range_reading.h). Layouts in
// docs/sensor-frames.md; the gateway (fieldgrid/protocol/camera_frames.py) follows them and
// hil_tests/test_camera_frames_agreement.py encodes on each side and decodes on the other.
//
// Label image, PGN 0xFF21, CAN FD 64 bytes, every frame self-describing:
//   byte 0 type 0x53 ('S', version 1)  1 image sequence (wraps)  2 width 1..160  3 height 1..120
//   4 row of the first run (< height)  5 column of the first run (< width)  6 runs n, 1..28
//   7 flags, bit 0 = last frame of the image (other bits 0)
//   8.. n x (class 0..254, length 1..width), in raster order from (row, column); a run never
//   crosses a row end, a run ending at the row end makes the next start at column 0 of the next
//   row (short rows share a frame, a long row continues in the next frame at its column);
//   padding 0xFF to 64 bytes.
// Detection list, PGN 0xFF22, CAN FD 64 bytes: byte 0 type 0x44 ('D', version 1), 1 list
//   sequence, 2 detections in the list 0..32, 3 index of the first detection in this frame;
//   then 5 slots of 12 bytes (min(5, count - first) used, the rest 0xFF): class 0..254,
//   confidence /255, u_min v_min u_max v_max (uint16 LE, 1/8 px), distance mm (uint16 LE,
//   0..65000, 0xFFFF not available).
// Ultrasonic reading, PGN 0xFF23, 8 bytes (classic or FD): byte 0 type 0x55 ('U', version 1),
//   1 sensor index 0..31, 2 sequence (per sensor, wraps), 3 status (0 echo, 1 no echo, 2 fault),
//   4-5 range mm (uint16 LE: 0..65000 with an echo, 0xFFFF otherwise), 6-7 0xFF.
// Decoding is strict: any length, reserved value, padding byte or run outside the layout makes
// the frame kMalformed (counted, dropped), so a damaged frame never writes into an image.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>

#include "bus/can_frame.h"
#include "core/clock.h"
#include "core/counter.h"
#include "proto/messages.h"
#include "sensor/camera_frame.h"
#include "sensor/range_reading.h"

namespace fg::proto {

// ---- label image ------------------------------------------------------------------------

inline constexpr std::uint32_t kPgnLabelImage = 0xFF21;
inline constexpr std::uint8_t kPriorityLabelImage = 6;
inline constexpr std::uint8_t kLabelFrameType = 0x53;
inline constexpr std::uint8_t kDefaultCameraAddress = 0x31;
inline constexpr unsigned kLabelRunsPerFrame = 28;
inline constexpr unsigned kLabelHeaderBytes = 8;

struct LabelRun {
  std::uint8_t class_id = sensor::kLabelBackground;
  std::uint8_t length = 0;
};

struct LabelFrame {
  std::uint8_t sequence = 0;
  std::uint8_t width = 0;
  std::uint8_t height = 0;
  std::uint8_t row = 0;     ///< row of the first run
  std::uint8_t column = 0;  ///< column of the first run
  bool last = false;        ///< last frame of the image
  std::uint8_t run_count = 0;
  std::array<LabelRun, kLabelRunsPerFrame> runs{};
};

/// kMalformed: not 64 bytes, wrong type, size beyond 160 x 120 or 0, start outside the image,
/// 0 or more than 28 runs, reserved flag bits, class 0xFF, a run of length 0, a run crossing
/// its row's end or runs past the last row, padding other than 0xFF. Constant time.
Decode decode_label_frame(const bus::CanFrame& f, LabelFrame& out);
/// An FD frame with bit-rate switch (run_count clamped to 28; the caller keeps the layout).
bus::CanFrame encode_label_frame(const LabelFrame& v, std::uint8_t source);

/// Cuts an image into frames, greedily: 28 runs a frame in raster order, runs split at row ends
/// (the gateway's encoder does the same, byte for byte). Holds a reference to the image; no
/// allocation. An image of size 0 or beyond 160 x 120, or with a kLabelMissing pixel, yields no
/// frame. At most 686 frames an image (19 200 single-pixel runs).
class LabelImageEncoder {
 public:
  LabelImageEncoder(const sensor::LabelImage& image, std::uint8_t sequence, std::uint8_t source);
  /// The next frame; false when the image is sent. O(pixels in the frame's runs) <= 28 x 160.
  bool next(bus::CanFrame& out);

 private:
  const sensor::LabelImage& image_;
  std::uint8_t sequence_;
  std::uint8_t source_;
  bool done_;
  std::uint16_t row_ = 0;
  std::uint16_t column_ = 0;
};

/// The counters every sequenced assembler keeps.
struct SequencedFrameCounters {
  core::Counter frames;     ///< frames offered (decoded or not)
  core::Counter malformed;  ///< failed decoding, or the message's size changed within it
  /// frames with a piece that repeats or does not follow the one before (lost), or late
  /// frames of the message just emitted
  core::Counter out_of_order;
};

/// What the label-image and detection assemblers share: one message of a sequence in progress,
/// emitted when complete or, as it stands, when a frame of another sequence arrives. A message
/// completed by the very frame that closed the one before waits for flush() (pending); a late
/// frame of the message just emitted does not start a new one. `Derived` supplies the steps of
/// its message: decode(), valid(), same_shape(), begin(), add() (false when a piece repeats or
/// one before it was lost), complete() and fill(out), which copies the message out and counts
/// what it lost. Defined and instantiated for the two assemblers in camera_frames.cc.
template <class Derived, class Frame, class Out, class Counters>
class SequencedAssembler {
 public:
  /// Decodes and feeds one frame received at `now_us` (malformed frames are counted, dropped).
  /// Returns true when a message was copied into `out` (stamp = its first frame's time).
  bool accept(const bus::CanFrame& f, core::TimeUs now_us, Out& out);
  bool accept(const Frame& frame, core::TimeUs now_us, Out& out);
  /// True when the last accept() both closed the previous message and completed a new one (a
  /// single-frame message after a lost last frame): the new one waits for flush().
  bool pending() const { return pending_; }
  /// Emits the message in progress (or the pending one), as it stands. False if there is none.
  bool flush(Out& out);
  const Counters& counters() const { return counters_; }

 protected:
  std::uint8_t sequence_ = 0;  ///< of the message in progress
  core::TimeUs stamp_us_ = 0;  ///< its first frame's receive time
  Counters counters_;

 private:
  void emit(Out& out);
  Derived& self() { return static_cast<Derived&>(*this); }

  bool active_ = false;
  bool pending_ = false;
  bool have_emitted_ = false;
  std::uint8_t last_emitted_ = 0;
};

struct LabelImageCounters : SequencedFrameCounters {
  core::Counter images;             ///< images emitted
  core::Counter images_incomplete;  ///< emitted with rows missing
  core::Counter lost_rows;          ///< rows emitted as missing
};

/// Reassembles label images in fixed memory (one image in progress, ~19.5 KiB). Runs are placed
/// by (row, column); a row is received when its pieces arrived contiguously from column 0 to
/// the width. An image is emitted at its last frame, when all its rows are received, or when a
/// frame of another sequence arrives; rows not received are marked missing (row_received false,
/// labels kLabelMissing). Cost per frame: O(pixels in its runs) <= 28 x 160 writes, plus one
/// image copy (19.2 KB) when one is emitted.
class LabelImageAssembler : public SequencedAssembler<LabelImageAssembler, LabelFrame,
                                                      sensor::LabelImage, LabelImageCounters> {
 public:
  using Counters = LabelImageCounters;

 private:
  friend SequencedAssembler;
  static Decode decode(const bus::CanFrame& f, LabelFrame& out);
  static bool valid(const LabelFrame& frame);
  bool same_shape(const LabelFrame& frame) const;
  void begin(const LabelFrame& frame);
  bool add(const LabelFrame& frame);
  bool complete(const LabelFrame& frame) const;
  void fill(sensor::LabelImage& out);

  std::uint8_t width_ = 0;
  std::uint8_t height_ = 0;
  std::uint8_t rows_done_ = 0;
  std::array<std::uint8_t, sensor::kMaxLabelHeight> next_column_{};  ///< received from 0 up to
  std::array<std::uint8_t,
             static_cast<std::size_t>(sensor::kMaxLabelWidth) * sensor::kMaxLabelHeight>
      labels_{};
};

// ---- detection list ---------------------------------------------------------------------

inline constexpr std::uint32_t kPgnDetections = 0xFF22;
inline constexpr std::uint8_t kPriorityDetections = 5;
inline constexpr std::uint8_t kDetectionFrameType = 0x44;
inline constexpr unsigned kDetectionsPerFrame = 5;
inline constexpr unsigned kDetectionSlotBytes = 12;
inline constexpr unsigned kMaxDetectionFrames = 7;  ///< ceil(32 / 5)
inline constexpr std::uint16_t kDistanceNotAvailable = 0xFFFF;
inline constexpr std::uint16_t kDistanceMaxValidMm = 65000;

/// One detection as sent: confidence in 1/255, corners in 1/8 px, distance in mm.
struct DetectionRaw {
  std::uint8_t class_id = 0;
  std::uint8_t confidence = 0;
  std::uint16_t u_min = 0, v_min = 0, u_max = 0, v_max = 0;
  std::uint16_t distance_mm = kDistanceNotAvailable;
};

struct DetectionFrame {
  std::uint8_t sequence = 0;
  std::uint8_t count = 0;  ///< detections in the whole list, 0..32
  std::uint8_t first = 0;  ///< index of detections[0] in the list
  std::uint8_t n = 0;      ///< detections in this frame = min(5, count - first)
  std::array<DetectionRaw, kDetectionsPerFrame> detections{};
};

/// kMalformed: not 64 bytes, wrong type, count > 32, first >= count (but 0 for an empty list),
/// class 0xFF, u_min > u_max or v_min > v_max, distance 65001..65534, unused slots not 0xFF.
Decode decode_detection_frame(const bus::CanFrame& f, DetectionFrame& out);
/// An FD frame with bit-rate switch; n is recomputed from count and first.
bus::CanFrame encode_detection_frame(const DetectionFrame& v, std::uint8_t source);

sensor::Detection to_detection(const DetectionRaw& raw);
/// Rounds to the wire's resolution; clamps confidence to 0..1 and corners to 0..8191.875 px
/// (ordered), a distance that is unset, not finite, negative or beyond 65 m is not available.
DetectionRaw to_raw(const sensor::Detection& d);
/// Frames of one list (count clamped to 32): ceil(count / 5) frames, one for an empty list.
std::size_t encode_detection_list(const sensor::DetectionList& list, std::uint8_t sequence,
                                  std::uint8_t source,
                                  std::array<bus::CanFrame, kMaxDetectionFrames>& out);

struct DetectionCounters : SequencedFrameCounters {
  core::Counter lists;  ///< lists emitted
  core::Counter lists_incomplete;
  core::Counter detections_lost;  ///< detections of emitted lists that never arrived
};

/// Reassembles detection lists in fixed memory. A list is emitted when all of its detections
/// arrived, or when a frame of another sequence arrives (then with only the detections
/// received, in list order: a lost frame loses only its own detections). Constant time per
/// frame, plus one list copy when one is emitted.
class DetectionAssembler : public SequencedAssembler<DetectionAssembler, DetectionFrame,
                                                     sensor::DetectionList, DetectionCounters> {
 public:
  using Counters = DetectionCounters;

 private:
  friend SequencedAssembler;
  static Decode decode(const bus::CanFrame& f, DetectionFrame& out);
  static bool valid(const DetectionFrame& frame);
  bool same_shape(const DetectionFrame& frame) const { return frame.count == count_; }
  void begin(const DetectionFrame& frame);
  bool add(const DetectionFrame& frame);
  bool complete(const DetectionFrame& frame) const;
  void fill(sensor::DetectionList& out);

  std::uint8_t count_ = 0;
  std::uint32_t received_ = 0;  ///< bit i: detection i arrived
  std::array<DetectionRaw, sensor::kMaxDetections> slots_{};
};

// ---- ultrasonic -------------------------------------------------------------------------

inline constexpr std::uint32_t kPgnUltrasonic = 0xFF23;
inline constexpr std::uint8_t kPriorityUltrasonic = 5;
inline constexpr std::uint8_t kUltrasonicFrameType = 0x55;
inline constexpr std::uint8_t kDefaultUltrasonicAddress = 0x32;
inline constexpr unsigned kMaxUltrasonicSensors = 32;
inline constexpr std::uint16_t kUltrasonicNoRange = 0xFFFF;
inline constexpr std::uint16_t kUltrasonicMaxValidMm = 65000;

enum class UltrasonicStatus : std::uint8_t { kEcho = 0, kNoEcho = 1, kFault = 2 };

struct UltrasonicFrame {
  std::uint8_t sensor = 0;
  std::uint8_t sequence = 0;
  UltrasonicStatus status = UltrasonicStatus::kNoEcho;
  std::uint16_t range_mm = kUltrasonicNoRange;
};

/// kMalformed: not 8 bytes, wrong type, sensor >= 32, status > 2, an echo without a valid range
/// (> 65000), no echo / fault with a range other than 0xFFFF, bytes 6-7 not 0xFF.
Decode decode_ultrasonic_frame(const bus::CanFrame& f, UltrasonicFrame& out);
/// A classic 8-byte frame.
bus::CanFrame encode_ultrasonic_frame(const UltrasonicFrame& v, std::uint8_t source);
/// The ISMs' reading: an echo (valid, range) or no echo (not valid: nothing within range).
/// False for a fault (no information: no reading).
bool to_range_reading(const UltrasonicFrame& v, core::TimeUs now_us, sensor::RangeReading& out);

/// Decodes the readings of the ultrasonic nodes; counts faults and readings lost (sequence
/// gaps per sensor index). Fixed memory, constant time.
class UltrasonicReceiver {
 public:
  struct Counters {
    core::Counter frames;
    core::Counter malformed;
    core::Counter readings;  ///< readings handed out (echo or no echo)
    core::Counter no_echo;
    core::Counter faults;
    core::Counter lost;      ///< sequence numbers skipped, per sensor
    core::Counter repeated;  ///< the same sequence twice in a row from one sensor: dropped
  };

  /// True when `out` holds a reading for the ISMs.
  bool accept(const bus::CanFrame& f, core::TimeUs now_us, sensor::RangeReading& out);
  bool accept(const UltrasonicFrame& frame, core::TimeUs now_us, sensor::RangeReading& out);
  const Counters& counters() const { return counters_; }

 private:
  std::array<bool, kMaxUltrasonicSensors> seen_{};
  std::array<std::uint8_t, kMaxUltrasonicSensors> last_sequence_{};
  Counters counters_;
};

}  // namespace fg::proto
