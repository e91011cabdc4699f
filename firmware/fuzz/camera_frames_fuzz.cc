// Fuzz target: camera and ultrasonic frames (proto/camera_frames.h): the three decoders, the
// LabelImageAssembler, DetectionAssembler and UltrasonicReceiver over frame sequences with
// time steps.
//
// Input: records until the input ends, each ctrl u8 (bits 0-1 what, bits 2-7 a time step in
// 1 ms units) and then:
//   0 a raw label-image frame, 1 a raw detection frame, 2 a raw ultrasonic frame: length u8
//     (mod 65), then the data bytes;
//   3 an episode: sub u8 (bit 0 label image / detection list, bits 1-7 damage rate), the
//     message drawn from the input (label image: width, height, then runs of (class, length);
//     detection list: count, then 12 bytes a detection), encoded by the firmware's encoder and
//     fed frame by frame, each frame dropped / repeated / swapped with the next as the input
//     says.
//
// Checked: every decoder reads nothing past the frame's length; whatever an assembler emits is
// inside the layout (image 1..160 x 1..120, rows not received all kLabelMissing, received rows
// and nothing beyond the width; 0..32 detections with ordered boxes, confidence 0..1, corners
// <= 8191.875 px, distances <= 65 m; ultrasonic sensor < 32, range <= 65 m and only with an
// echo). In an episode: every received row equals the sent image's row and every detection
// received is the sent one, in list order; without damage the message comes out whole and
// equal.
#include <algorithm>
#include <array>
#include <cstdint>
#include <cstring>
#include <new>
#include <type_traits>

#include "fuzz/fuzz_check.h"
#include "proto/camera_frames.h"
#include "sensor/camera_frame.h"
#include "sensor/range_reading.h"

namespace fg::proto {
namespace {

bus::CanFrame with_tail(const bus::CanFrame& f, std::uint8_t fill) {
  bus::CanFrame g = f;
  for (std::size_t i = f.len; i < g.data.size(); ++i) g.data[i] = fill;
  return g;
}

void check_image(const sensor::LabelImage& img) {
  FUZZ_CHECK(img.width >= 1 && img.width <= sensor::kMaxLabelWidth);
  FUZZ_CHECK(img.height >= 1 && img.height <= sensor::kMaxLabelHeight);
  for (std::uint16_t v = 0; v < sensor::kMaxLabelHeight; ++v) {
    FUZZ_CHECK(!img.row_received[v] || v < img.height);
    for (std::uint16_t u = 0; u < sensor::kMaxLabelWidth; ++u) {
      const bool inside = img.row_received[v] && u < img.width;
      FUZZ_CHECK((img.at(u, v) == sensor::kLabelMissing) != inside);
    }
  }
}

void check_detection(const sensor::Detection& d) {
  FUZZ_CHECK(d.class_id != 0xFF);
  FUZZ_CHECK_RANGE(d.confidence, 0.0, 1.0);
  FUZZ_CHECK_RANGE(d.u_min, 0.0, 8191.875);
  FUZZ_CHECK_RANGE(d.v_min, 0.0, 8191.875);
  FUZZ_CHECK_RANGE(d.u_max, d.u_min, 8191.875);
  FUZZ_CHECK_RANGE(d.v_max, d.v_min, 8191.875);
  FUZZ_CHECK(d.has_distance
                 ? (std::isfinite(d.distance_m) && d.distance_m >= 0.0 && d.distance_m <= 65.0)
                 : d.distance_m == 0.0);
}

void check_list(const sensor::DetectionList& list) {
  FUZZ_CHECK(list.count >= 0 && list.count <= sensor::kMaxDetections);
  for (int i = 0; i < list.count; ++i)
    check_detection(list.detections[static_cast<std::size_t>(i)]);
  for (int i = list.count; i < sensor::kMaxDetections; ++i) {
    const sensor::Detection& d = list.detections[static_cast<std::size_t>(i)];
    FUZZ_CHECK(d.class_id == sensor::kLabelBackground && d.confidence == 0.0 && !d.has_distance);
  }
}

void check_reading(const sensor::RangeReading& r, core::TimeUs now) {
  FUZZ_CHECK(r.sensor < kMaxUltrasonicSensors && r.stamp_us == now);
  FUZZ_CHECK(r.valid ? (std::isfinite(r.range_m) && r.range_m >= 0.0 && r.range_m <= 65.0)
                     : r.range_m == 0.0);
}

bool same(const sensor::Detection& a, const sensor::Detection& b) {
  return a.class_id == b.class_id && a.confidence == b.confidence && a.u_min == b.u_min &&
         a.v_min == b.v_min && a.u_max == b.u_max && a.v_max == b.v_max &&
         a.has_distance == b.has_distance && a.distance_m == b.distance_m;
}

// Buffers of the harness, reused by every input (static storage: ~100 KB).
sensor::LabelImage image_out;
sensor::LabelImage image_sent;
sensor::DetectionList list_out;
sensor::DetectionList list_sent;
std::array<bus::CanFrame, 700> frames;

/// The assemblers under test and what the harness knows of them; fresh for every input.
struct Harness {
  LabelImageAssembler labels;
  DetectionAssembler detections;
  UltrasonicReceiver ultrasonic;
  core::TimeUs now = 1'000'000;
  std::uint32_t last_image_sequence = 0x100;  // none yet
  std::uint32_t last_list_sequence = 0x100;

  void emitted_image() {
    check_image(image_out);
    last_image_sequence = image_out.sequence;
  }
  void emitted_list() {
    check_list(list_out);
    last_list_sequence = list_out.sequence;
  }

  void raw(unsigned what, fuzz::Input& in) {
    bus::CanFrame f;
    f.fd = what != 2;
    f.len = static_cast<std::uint8_t>(in.u8() % 65);
    in.bytes(f.data.data(), f.len);
    if (what == 0) {
      LabelFrame a, b;
      const Decode da = decode_label_frame(with_tail(f, 0x00), a);
      FUZZ_CHECK(da == decode_label_frame(with_tail(f, 0xFF), b));
      if (da == Decode::kOk) {
        FUZZ_CHECK(a.run_count >= 1 && a.run_count <= kLabelRunsPerFrame);
        const bus::CanFrame g = encode_label_frame(a, 0x31);  // the same bytes again
        FUZZ_CHECK(g.len == 64 && std::memcmp(g.data.data(), f.data.data(), 64) == 0);
      }
      if (labels.accept(f, now, image_out)) emitted_image();
    } else if (what == 1) {
      DetectionFrame a, b;
      const Decode da = decode_detection_frame(with_tail(f, 0x00), a);
      FUZZ_CHECK(da == decode_detection_frame(with_tail(f, 0xFF), b));
      if (da == Decode::kOk) {
        FUZZ_CHECK(a.count <= sensor::kMaxDetections && a.n <= kDetectionsPerFrame);
        const bus::CanFrame g = encode_detection_frame(a, 0x31);
        FUZZ_CHECK(g.len == 64 && std::memcmp(g.data.data(), f.data.data(), 64) == 0);
      }
      if (detections.accept(f, now, list_out)) emitted_list();
    } else {
      UltrasonicFrame a, b;
      const Decode da = decode_ultrasonic_frame(with_tail(f, 0x00), a);
      FUZZ_CHECK(da == decode_ultrasonic_frame(with_tail(f, 0xFF), b));
      if (da == Decode::kOk) {
        const bus::CanFrame g = encode_ultrasonic_frame(a, 0x32);
        FUZZ_CHECK(g.len == 8 && std::memcmp(g.data.data(), f.data.data(), 8) == 0);
      }
      sensor::RangeReading r;
      if (ultrasonic.accept(f, now, r)) check_reading(r, now);
    }
  }

  /// Feeds frames[0..n) damaged as the input says; calls on_emit after each emission.
  template <class Accept, class OnEmit>
  bool feed(std::size_t n, unsigned damage_rate, fuzz::Input& in, Accept accept, OnEmit on_emit) {
    bool damaged = false;
    for (std::size_t k = 0; k < n; ++k) {
      const unsigned r = in.u8();
      now += 1000;
      if (r < damage_rate) {
        damaged = true;
        switch (r % 3) {
          case 0: continue;  // dropped
          case 1:            // repeated
            if (accept(frames[k])) on_emit();
            break;
          default:  // swapped with the next
            if (k + 1 < n) std::swap(frames[k], frames[k + 1]);
            break;
        }
      }
      if (accept(frames[k])) on_emit();
    }
    return damaged;
  }

  void image_episode(unsigned damage_rate, fuzz::Input& in) {
    sensor::LabelImage& img = image_sent;
    img = sensor::LabelImage{};
    img.width = static_cast<std::uint16_t>(1 + in.u8() % sensor::kMaxLabelWidth);
    img.height = static_cast<std::uint16_t>(1 + in.u8() % sensor::kMaxLabelHeight);
    img.labels.fill(sensor::kLabelMissing);
    std::size_t pixel = 0;
    const std::size_t pixels = static_cast<std::size_t>(img.width) * img.height;
    while (pixel < pixels) {
      const auto cls = static_cast<std::uint8_t>(in.u8() % 0xFF);  // never kLabelMissing
      std::size_t run = in.empty() ? pixels : 1 + in.u8();
      for (; run > 0 && pixel < pixels; --run, ++pixel) {
        img.labels[(pixel / img.width) * sensor::kMaxLabelWidth + pixel % img.width] = cls;
      }
    }
    if (labels.flush(image_out)) emitted_image();  // first: it may emit another sequence
    std::uint8_t sequence = in.u8();
    if (sequence == last_image_sequence) ++sequence;  // a new sequence starts a new image
    LabelImageEncoder enc(img, sequence, 0x31);
    std::size_t n = 0;
    while (n < frames.size() && enc.next(frames[n])) ++n;
    FUZZ_CHECK(n >= 1 && n <= 686);
    unsigned emitted = 0;
    auto on_emit = [&] {
      emitted_image();
      ++emitted;
      FUZZ_CHECK(image_out.sequence == sequence && image_out.width == img.width &&
                 image_out.height == img.height);
      for (std::uint16_t v = 0; v < img.height; ++v) {
        if (!image_out.row_received[v]) continue;
        const std::size_t at = static_cast<std::size_t>(v) * sensor::kMaxLabelWidth;
        FUZZ_CHECK(std::equal(img.labels.begin() + static_cast<std::ptrdiff_t>(at),
                              img.labels.begin() + static_cast<std::ptrdiff_t>(at + img.width),
                              image_out.labels.begin() + static_cast<std::ptrdiff_t>(at)));
      }
    };
    const bool damaged = feed(
        n, damage_rate, in,
        [&](const bus::CanFrame& f) { return labels.accept(f, now, image_out); }, on_emit);
    if (labels.flush(image_out)) on_emit();
    if (!damaged) {
      FUZZ_CHECK(emitted == 1);
      for (std::uint16_t v = 0; v < img.height; ++v) FUZZ_CHECK(image_out.row_received[v]);
    } else {
      FUZZ_CHECK(emitted <= 1);
    }
  }

  void list_episode(unsigned damage_rate, fuzz::Input& in) {
    sensor::DetectionList& list = list_sent;
    list = sensor::DetectionList{};
    list.count = in.u8() % (sensor::kMaxDetections + 1);
    for (int i = 0; i < list.count; ++i) {
      sensor::Detection& d = list.detections[static_cast<std::size_t>(i)];
      d.class_id = static_cast<std::uint8_t>(in.u8() % 0xFF);
      d.confidence = in.u8() / 255.0;
      d.u_min = in.u16() / 8.0;
      d.v_min = in.u16() / 8.0;
      d.u_max = in.u16() / 8.0;
      d.v_max = in.u16() / 8.0;
      const unsigned mm = in.u16();
      d.has_distance = mm <= kDistanceMaxValidMm;
      d.distance_m = d.has_distance ? mm / 1000.0 : 0.0;
    }
    if (detections.flush(list_out)) emitted_list();
    std::uint8_t sequence = in.u8();
    if (sequence == last_list_sequence) ++sequence;
    std::array<bus::CanFrame, kMaxDetectionFrames> out{};
    const std::size_t n = encode_detection_list(list, sequence, 0x31, out);
    FUZZ_CHECK(n >= 1 && n <= kMaxDetectionFrames);
    std::copy_n(out.begin(), n, frames.begin());
    unsigned emitted = 0;
    auto on_emit = [&] {
      emitted_list();
      ++emitted;
      FUZZ_CHECK(list_out.sequence == sequence && list_out.count <= list.count);
      // the received detections are the sent ones (as the wire rounds them), in list order
      int j = 0;
      for (int i = 0; i < list_out.count; ++i) {
        const sensor::Detection& got = list_out.detections[static_cast<std::size_t>(i)];
        while (j < list.count &&
               !same(got, to_detection(to_raw(list.detections[static_cast<std::size_t>(j)])))) {
          ++j;
        }
        FUZZ_CHECK(j < list.count);
        ++j;
      }
    };
    const bool damaged = feed(
        n, damage_rate, in,
        [&](const bus::CanFrame& f) { return detections.accept(f, now, list_out); }, on_emit);
    if (detections.flush(list_out)) on_emit();
    if (!damaged) {
      FUZZ_CHECK(emitted == 1 && list_out.count == list.count);
    } else {
      FUZZ_CHECK(emitted <= 1);
    }
  }
};

}  // namespace
}  // namespace fg::proto

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static fg::proto::Harness* h = nullptr;
  static std::aligned_storage_t<sizeof(fg::proto::Harness), alignof(fg::proto::Harness)> storage;
  if (h != nullptr) h->~Harness();
  h = new (&storage) fg::proto::Harness();  // fresh assemblers for every input
  fg::fuzz::Input in(data, size);
  while (!in.empty()) {
    const std::uint8_t ctrl = in.u8();
    h->now += static_cast<fg::core::TimeUs>(ctrl >> 2) * 1000;
    const unsigned what = ctrl & 0x3u;
    if (what < 3) {
      h->raw(what, in);
    } else {
      const std::uint8_t sub = in.u8();
      const unsigned damage_rate = sub & 0xFEu;  // of 256: how often a frame is damaged
      if ((sub & 1u) == 0) {
        h->image_episode(damage_rate, in);
      } else {
        h->list_episode(damage_rate, in);
      }
    }
  }
  return 0;
}
