#include "proto/camera_frames.h"

#include <gtest/gtest.h>

#include <memory>
#include <vector>

#include "core/allocation_counter_test_support.h"
#include "j1939/id.h"
#include "sensor/camera_frame.h"
#include "sensor/range_reading.h"

namespace fg::proto {
namespace {

/// A synthetic label image: `stripes` class changes a row (a row of 1 run when 0).
std::unique_ptr<sensor::LabelImage> image_of(std::uint16_t width, std::uint16_t height,
                                             unsigned stripes) {
  auto img = std::make_unique<sensor::LabelImage>();
  img->width = width;
  img->height = height;
  for (std::uint16_t v = 0; v < height; ++v) {
    for (std::uint16_t u = 0; u < width; ++u) {
      const unsigned band = stripes == 0 ? 0 : (u * (stripes + 1u)) / width;
      img->labels[static_cast<std::size_t>(v) * sensor::kMaxLabelWidth + u] =
          static_cast<std::uint8_t>((band + v) % 4);
    }
  }
  return img;
}

std::vector<bus::CanFrame> frames_of(const sensor::LabelImage& img, std::uint8_t sequence) {
  std::vector<bus::CanFrame> out;
  LabelImageEncoder enc(img, sequence, kDefaultCameraAddress);
  bus::CanFrame f;
  while (enc.next(f)) out.push_back(f);
  return out;
}

void expect_rows_equal(const sensor::LabelImage& a, const sensor::LabelImage& b, std::uint16_t v) {
  for (std::uint16_t u = 0; u < a.width; ++u) ASSERT_EQ(a.at(u, v), b.at(u, v)) << u << "," << v;
}

TEST(LabelFrames, LayoutAndRoundTrip) {
  LabelFrame in;
  in.sequence = 9;
  in.width = 160;
  in.height = 120;
  in.row = 4;
  in.column = 150;
  in.run_count = 3;
  in.runs[0] = {2, 10};   // ends row 4
  in.runs[1] = {1, 100};  // row 5
  in.runs[2] = {0, 60};   // ends row 5
  in.last = true;
  const bus::CanFrame f = encode_label_frame(in, 0x31);
  EXPECT_TRUE(f.fd);
  EXPECT_TRUE(f.brs);
  EXPECT_EQ(f.len, 64);
  EXPECT_EQ(f.id, 0x18FF2131u);
  const std::uint8_t head[] = {0x53, 9, 160, 120, 4, 150, 3, 1, 2, 10, 1, 100, 0, 60, 0xFF};
  for (std::size_t i = 0; i < sizeof head; ++i) EXPECT_EQ(f.data[i], head[i]) << i;
  EXPECT_EQ(f.data[63], 0xFF);
  LabelFrame out;
  ASSERT_EQ(decode_label_frame(f, out), Decode::kOk);
  EXPECT_EQ(out.sequence, 9);
  EXPECT_EQ(out.row, 4);
  EXPECT_EQ(out.column, 150);
  EXPECT_TRUE(out.last);
  ASSERT_EQ(out.run_count, 3);
  EXPECT_EQ(out.runs[1].class_id, 1);
  EXPECT_EQ(out.runs[1].length, 100);
}

TEST(LabelFrames, MalformedFramesAreRejected) {
  LabelFrame in;
  in.width = 8;
  in.height = 2;
  in.run_count = 2;
  in.runs[0] = {1, 8};
  in.runs[1] = {2, 8};
  const bus::CanFrame f = encode_label_frame(in, 0x31);
  LabelFrame out;
  ASSERT_EQ(decode_label_frame(f, out), Decode::kOk);
  auto bad = [&](auto change) {
    bus::CanFrame g = f;
    change(g);
    return decode_label_frame(g, out) == Decode::kMalformed;
  };
  EXPECT_TRUE(bad([](bus::CanFrame& g) { g.len = 48; }));
  EXPECT_TRUE(bad([](bus::CanFrame& g) { g.data[0] = 0x4C; }));
  EXPECT_TRUE(bad([](bus::CanFrame& g) { g.data[2] = 0; }));     // width 0
  EXPECT_TRUE(bad([](bus::CanFrame& g) { g.data[2] = 161; }));   // width > 160
  EXPECT_TRUE(bad([](bus::CanFrame& g) { g.data[3] = 121; }));   // height > 120
  EXPECT_TRUE(bad([](bus::CanFrame& g) { g.data[4] = 2; }));     // row outside
  EXPECT_TRUE(bad([](bus::CanFrame& g) { g.data[5] = 8; }));     // column outside
  EXPECT_TRUE(bad([](bus::CanFrame& g) { g.data[6] = 0; }));     // no run
  EXPECT_TRUE(bad([](bus::CanFrame& g) { g.data[6] = 29; }));    // too many runs
  EXPECT_TRUE(bad([](bus::CanFrame& g) { g.data[7] = 0x02; }));  // reserved flag
  EXPECT_TRUE(bad([](bus::CanFrame& g) { g.data[8] = 0xFF; }));  // class "missing"
  EXPECT_TRUE(bad([](bus::CanFrame& g) { g.data[9] = 0; }));     // empty run
  EXPECT_TRUE(bad([](bus::CanFrame& g) { g.data[9] = 9; }));     // run overflows the width
  // A third run after the last row:
  EXPECT_TRUE(bad([](bus::CanFrame& g) {
    g.data[6] = 3;
    g.data[12] = 1;
    g.data[13] = 1;
  }));
  EXPECT_TRUE(bad([](bus::CanFrame& g) { g.data[20] = 0; }));  // padding
  EXPECT_TRUE(bad([](bus::CanFrame& g) { g.data[5] = 4; }));   // first run crosses the row end
}

TEST(LabelImageEncoder, ShortRowsShareFramesLongRowsContinue) {
  auto flat = image_of(160, 120, 0);  // one run a row: 28 rows a frame
  const auto frames = frames_of(*flat, 1);
  EXPECT_EQ(frames.size(), 5u);  // ceil(120 / 28)
  LabelFrame f;
  ASSERT_EQ(decode_label_frame(frames[1], f), Decode::kOk);
  EXPECT_EQ(f.row, 28);
  EXPECT_EQ(f.column, 0);
  ASSERT_EQ(decode_label_frame(frames.back(), f), Decode::kOk);
  EXPECT_TRUE(f.last);
  EXPECT_EQ(f.run_count, 120 - 4 * 28);

  auto busy = image_of(160, 4, 39);  // 40 runs a row: a row spans two frames
  const auto busy_frames = frames_of(*busy, 2);
  ASSERT_EQ(decode_label_frame(busy_frames[1], f), Decode::kOk);
  EXPECT_EQ(f.row, 0);
  EXPECT_EQ(f.column, 28 * 4);        // 28 runs of 4 pixels sent in frame 0
  EXPECT_EQ(busy_frames.size(), 6u);  // 160 runs / 28

  auto bad = image_of(8, 2, 0);
  bad->labels[3] = sensor::kLabelMissing;
  EXPECT_TRUE(frames_of(*bad, 0).empty());
  auto empty = image_of(0, 2, 0);
  EXPECT_TRUE(frames_of(*empty, 0).empty());
}

TEST(LabelImageAssembler, ReassemblesAnImage) {
  auto img = image_of(160, 120, 13);
  LabelImageAssembler a;
  auto out = std::make_unique<sensor::LabelImage>();
  int done = 0;
  for (const auto& f : frames_of(*img, 42)) done += a.accept(f, 5000, *out);
  ASSERT_EQ(done, 1);
  EXPECT_EQ(out->sequence, 42u);
  EXPECT_EQ(out->width, 160);
  EXPECT_EQ(out->height, 120);
  EXPECT_EQ(out->stamp_us, 5000);
  for (std::uint16_t v = 0; v < 120; ++v) {
    EXPECT_TRUE(out->row_received[v]);
    expect_rows_equal(*img, *out, v);
  }
  EXPECT_EQ(a.counters().images.value(), 1u);
  EXPECT_EQ(a.counters().images_incomplete.value(), 0u);
  EXPECT_EQ(a.counters().lost_rows.value(), 0u);
}

TEST(LabelImageAssembler, ALostFrameLosesOnlyItsRows) {
  auto img = image_of(160, 30, 39);  // 40 runs a row: frame k covers runs 28k .. 28k + 27
  const auto frames = frames_of(*img, 3);
  LabelImageAssembler a;
  auto out = std::make_unique<sensor::LabelImage>();
  int done = 0;
  for (std::size_t k = 0; k < frames.size(); ++k) {
    if (k != 2) done += a.accept(frames[k], 0, *out);  // runs 56..83: rows 1 (end) and 2 (start)
  }
  ASSERT_EQ(done, 1);
  EXPECT_TRUE(out->row_received[0]);
  EXPECT_FALSE(out->row_received[1]);
  EXPECT_FALSE(out->row_received[2]);
  EXPECT_TRUE(out->row_received[3]);
  for (std::uint16_t u = 0; u < 160; ++u) {
    EXPECT_EQ(out->at(u, 1), sensor::kLabelMissing);
    EXPECT_EQ(out->at(u, 2), sensor::kLabelMissing);
  }
  expect_rows_equal(*img, *out, 3);
  EXPECT_EQ(a.counters().lost_rows.value(), 2u);
  EXPECT_EQ(a.counters().images_incomplete.value(), 1u);
  EXPECT_EQ(a.counters().out_of_order.value(), 2u);  // frames 3 and 4 held the rest of row 2
}

TEST(LabelImageAssembler, ALostLastFrameIsClosedByTheNextImage) {
  auto img = image_of(160, 120, 0);
  auto first = frames_of(*img, 250);
  first.pop_back();
  LabelImageAssembler a;
  auto out = std::make_unique<sensor::LabelImage>();
  for (const auto& f : first) EXPECT_FALSE(a.accept(f, 0, *out));
  const auto second = frames_of(*img, 251);
  ASSERT_TRUE(a.accept(second[0], 0, *out));
  EXPECT_EQ(out->sequence, 250u);
  EXPECT_TRUE(out->row_received[111]);
  EXPECT_FALSE(out->row_received[112]);
  EXPECT_EQ(a.counters().lost_rows.value(), 8u);
  int done = 0;
  for (std::size_t k = 1; k < second.size(); ++k) done += a.accept(second[k], 0, *out);
  EXPECT_EQ(done, 1);
  EXPECT_EQ(out->sequence, 251u);
  EXPECT_TRUE(out->row_received[119]);
  // A late repeat of the emitted image's frame is dropped, not a new image.
  EXPECT_FALSE(a.accept(second.back(), 0, *out));
  EXPECT_EQ(a.counters().out_of_order.value(), 1u);
  EXPECT_FALSE(a.flush(*out));
}

TEST(LabelImageAssembler, ASingleFrameImageAfterALostTailWaitsForFlush) {
  auto big = image_of(160, 120, 0);
  auto tiny = image_of(8, 4, 1);
  auto frames = frames_of(*big, 1);
  frames.pop_back();
  LabelImageAssembler a;
  auto out = std::make_unique<sensor::LabelImage>();
  for (const auto& f : frames) a.accept(f, 0, *out);
  const auto one = frames_of(*tiny, 2);
  ASSERT_EQ(one.size(), 1u);
  ASSERT_TRUE(a.accept(one[0], 0, *out));
  EXPECT_EQ(out->sequence, 1u);
  EXPECT_TRUE(a.pending());
  ASSERT_TRUE(a.flush(*out));
  EXPECT_EQ(out->sequence, 2u);
  EXPECT_EQ(out->width, 8);
  for (std::uint16_t v = 0; v < 4; ++v) expect_rows_equal(*tiny, *out, v);
  EXPECT_FALSE(a.pending());
}

TEST(LabelImageAssembler, MalformedAndInconsistentFramesNeverTouchTheImage) {
  auto img = image_of(16, 3, 1);
  auto frames = frames_of(*img, 5);
  ASSERT_EQ(frames.size(), 1u);
  LabelImageAssembler a;
  auto out = std::make_unique<sensor::LabelImage>();
  bus::CanFrame broken = frames[0];
  broken.data[9] = 17;  // run beyond the width
  EXPECT_FALSE(a.accept(broken, 0, *out));
  EXPECT_EQ(a.counters().malformed.value(), 1u);
  // A frame of the same image with another size is inconsistent.
  LabelFrame first;
  ASSERT_EQ(decode_label_frame(frames[0], first), Decode::kOk);
  first.last = false;
  first.run_count = 2;  // row 0 only
  EXPECT_FALSE(a.accept(first, 0, *out));
  LabelFrame other = first;
  other.width = 15;
  other.runs[1].length = 7;
  EXPECT_FALSE(a.accept(other, 0, *out));
  EXPECT_EQ(a.counters().malformed.value(), 2u);
  ASSERT_TRUE(a.flush(*out));
  EXPECT_TRUE(out->row_received[0]);
  EXPECT_FALSE(out->row_received[1]);
  expect_rows_equal(*img, *out, 0);
}

std::unique_ptr<sensor::DetectionList> list_of(int n) {
  auto list = std::make_unique<sensor::DetectionList>();
  list->count = n;
  for (int i = 0; i < n; ++i) {
    sensor::Detection& d = list->detections[static_cast<std::size_t>(i)];
    d.class_id = static_cast<std::uint8_t>(1 + i % 5);
    d.confidence = (i * 7 % 256) / 255.0;
    d.u_min = i * 10.125;
    d.v_min = 20.5;
    d.u_max = i * 10.125 + 33.875;
    d.v_max = 100.0;
    d.has_distance = i % 3 != 0;
    d.distance_m = d.has_distance ? 1.5 + i * 0.25 : 0.0;
  }
  return list;
}

TEST(DetectionFrames, LayoutAndRoundTrip) {
  auto list = list_of(7);
  std::array<bus::CanFrame, kMaxDetectionFrames> frames{};
  ASSERT_EQ(encode_detection_list(*list, 4, 0x31, frames), 2u);
  EXPECT_EQ(frames[0].id, 0x14FF2231u);
  EXPECT_TRUE(frames[0].fd);
  EXPECT_EQ(frames[0].len, 64);
  const std::uint8_t head[] = {0x44, 4, 7, 0, 1, 0, 0, 0, 164, 0, 15, 1, 32, 3, 0xFF, 0xFF};
  for (std::size_t i = 0; i < sizeof head; ++i) EXPECT_EQ(frames[0].data[i], head[i]) << i;
  EXPECT_EQ(frames[1].data[3], 5);
  EXPECT_EQ(frames[1].data[4 + 24], 0xFF);  // two detections, then padding
  DetectionFrame f;
  ASSERT_EQ(decode_detection_frame(frames[1], f), Decode::kOk);
  EXPECT_EQ(f.count, 7);
  EXPECT_EQ(f.first, 5);
  EXPECT_EQ(f.n, 2);
  const sensor::Detection d = to_detection(f.detections[0]);  // detection 5
  EXPECT_EQ(d.class_id, 1);
  EXPECT_DOUBLE_EQ(d.confidence, 35 / 255.0);
  EXPECT_DOUBLE_EQ(d.u_min, 50.625);
  EXPECT_DOUBLE_EQ(d.u_max, 84.5);
  EXPECT_DOUBLE_EQ(d.v_max, 100.0);
  EXPECT_TRUE(d.has_distance);
  EXPECT_DOUBLE_EQ(d.distance_m, 2.75);
  EXPECT_FALSE(to_detection(f.detections[1]).has_distance);  // detection 6
}

TEST(DetectionFrames, MalformedFramesAreRejected) {
  auto list = list_of(3);
  std::array<bus::CanFrame, kMaxDetectionFrames> frames{};
  ASSERT_EQ(encode_detection_list(*list, 0, 0x31, frames), 1u);
  const bus::CanFrame f = frames[0];
  DetectionFrame out;
  ASSERT_EQ(decode_detection_frame(f, out), Decode::kOk);
  auto bad = [&](auto change) {
    bus::CanFrame g = f;
    change(g);
    return decode_detection_frame(g, out) == Decode::kMalformed;
  };
  EXPECT_TRUE(bad([](bus::CanFrame& g) { g.len = 32; }));
  EXPECT_TRUE(bad([](bus::CanFrame& g) { g.data[0] = 0x53; }));
  EXPECT_TRUE(bad([](bus::CanFrame& g) { g.data[2] = 33; }));    // count > 32
  EXPECT_TRUE(bad([](bus::CanFrame& g) { g.data[3] = 3; }));     // first >= count
  EXPECT_TRUE(bad([](bus::CanFrame& g) { g.data[2] = 2; }));     // slot 2 is no padding
  EXPECT_TRUE(bad([](bus::CanFrame& g) { g.data[4] = 0xFF; }));  // class reserved
  EXPECT_TRUE(bad([](bus::CanFrame& g) {
    g.data[6] = 0xFF;
    g.data[7] = 0xFF;
  }));  // u_min > u_max
  EXPECT_TRUE(bad([](bus::CanFrame& g) {
    g.data[8] = 0xFF;
    g.data[9] = 0xFF;
  }));  // v_min > v_max
  // A reserved distance:
  EXPECT_TRUE(bad([](bus::CanFrame& g) {
    g.data[14] = 0xFE;
    g.data[15] = 0xFF;
  }));
  EXPECT_TRUE(bad([](bus::CanFrame& g) { g.data[63] = 0; }));  // padding
  // An empty list is one frame with count 0, first 0 and only padding.
  auto none = list_of(0);
  ASSERT_EQ(encode_detection_list(*none, 1, 0x31, frames), 1u);
  ASSERT_EQ(decode_detection_frame(frames[0], out), Decode::kOk);
  EXPECT_EQ(out.n, 0);
  bus::CanFrame g = frames[0];
  g.data[3] = 1;
  EXPECT_EQ(decode_detection_frame(g, out), Decode::kMalformed);
}

TEST(DetectionAssembler, ReassemblesAndLosesOnlyTheLostFramesDetections) {
  auto list = list_of(32);
  std::array<bus::CanFrame, kMaxDetectionFrames> frames{};
  ASSERT_EQ(encode_detection_list(*list, 10, 0x31, frames), 7u);
  DetectionAssembler a;
  auto out = std::make_unique<sensor::DetectionList>();
  int done = 0;
  for (const auto& f : frames) done += a.accept(f, 77, *out);
  ASSERT_EQ(done, 1);
  EXPECT_EQ(out->count, 32);
  EXPECT_EQ(out->sequence, 10u);
  EXPECT_EQ(out->stamp_us, 77);
  EXPECT_DOUBLE_EQ(out->detections[31].u_min, 31 * 10.125);
  EXPECT_FALSE(out->detections[30].has_distance);  // 30 % 3 == 0

  std::array<bus::CanFrame, kMaxDetectionFrames> next{};
  ASSERT_EQ(encode_detection_list(*list, 11, 0x31, next), 7u);
  for (std::size_t k = 0; k < 7; ++k) {
    if (k != 1) {
      EXPECT_FALSE(a.accept(next[k], 0, *out));  // frame 1, detections 5..9, lost
    }
  }
  std::array<bus::CanFrame, kMaxDetectionFrames> empty{};
  auto none = list_of(0);
  ASSERT_EQ(encode_detection_list(*none, 12, 0x31, empty), 1u);
  ASSERT_TRUE(a.accept(empty[0], 0, *out));  // closes list 11, completes list 12
  EXPECT_EQ(out->sequence, 11u);
  EXPECT_EQ(out->count, 27);
  EXPECT_DOUBLE_EQ(out->detections[4].u_min, 4 * 10.125);
  EXPECT_DOUBLE_EQ(out->detections[5].u_min, 10 * 10.125);
  EXPECT_EQ(a.counters().detections_lost.value(), 5u);
  EXPECT_EQ(a.counters().lists_incomplete.value(), 1u);
  ASSERT_TRUE(a.pending());
  ASSERT_TRUE(a.flush(*out));
  EXPECT_EQ(out->sequence, 12u);
  EXPECT_EQ(out->count, 0);
  EXPECT_EQ(a.counters().lists.value(), 3u);
}

TEST(DetectionAssembler, CountMismatchAndRepeatsAreCounted) {
  auto list = list_of(8);
  std::array<bus::CanFrame, kMaxDetectionFrames> frames{};
  ASSERT_EQ(encode_detection_list(*list, 1, 0x31, frames), 2u);
  DetectionAssembler a;
  auto out = std::make_unique<sensor::DetectionList>();
  EXPECT_FALSE(a.accept(frames[0], 0, *out));
  EXPECT_FALSE(a.accept(frames[0], 0, *out));  // repeat
  EXPECT_EQ(a.counters().out_of_order.value(), 1u);
  DetectionFrame f;
  ASSERT_EQ(decode_detection_frame(frames[1], f), Decode::kOk);
  f.count = 9;
  f.n = 4;
  EXPECT_FALSE(a.accept(f, 0, *out));
  EXPECT_EQ(a.counters().malformed.value(), 1u);
  EXPECT_TRUE(a.accept(frames[1], 0, *out));
  EXPECT_EQ(out->count, 8);
}

TEST(DetectionFrames, ConversionClampsAndRounds) {
  sensor::Detection d;
  d.class_id = 3;
  d.confidence = 1.7;
  d.u_min = 50.06;  // -> 400.48 eighths -> 400
  d.u_max = 10.0;   // swapped: corners are ordered
  d.v_min = -3.0;
  d.v_max = 1e9;
  d.has_distance = true;
  d.distance_m = 70.0;  // beyond 65 m: not available
  const DetectionRaw r = to_raw(d);
  EXPECT_EQ(r.confidence, 255);
  EXPECT_EQ(r.u_min, 80);
  EXPECT_EQ(r.u_max, 400);
  EXPECT_EQ(r.v_min, 0);
  EXPECT_EQ(r.v_max, 65535);
  EXPECT_EQ(r.distance_mm, kDistanceNotAvailable);
  auto list = list_of(2);
  list->detections[1].class_id = 0xFF;
  std::array<bus::CanFrame, kMaxDetectionFrames> frames{};
  EXPECT_EQ(encode_detection_list(*list, 0, 0x31, frames), 0u);
}

TEST(UltrasonicFrames, LayoutRoundTripAndStrictness) {
  const bus::CanFrame f = encode_ultrasonic_frame({3, 200, UltrasonicStatus::kEcho, 1234}, 0x32);
  EXPECT_FALSE(f.fd);
  EXPECT_EQ(f.len, 8);
  EXPECT_EQ(f.id, 0x14FF2332u);
  const std::uint8_t bytes[] = {0x55, 3, 200, 0, 0xD2, 0x04, 0xFF, 0xFF};
  for (std::size_t i = 0; i < 8; ++i) EXPECT_EQ(f.data[i], bytes[i]) << i;
  UltrasonicFrame out;
  ASSERT_EQ(decode_ultrasonic_frame(f, out), Decode::kOk);
  EXPECT_EQ(out.sensor, 3);
  EXPECT_EQ(out.sequence, 200);
  EXPECT_EQ(out.status, UltrasonicStatus::kEcho);
  EXPECT_EQ(out.range_mm, 1234);
  bus::CanFrame fd = f;
  fd.fd = true;  // the same 8 bytes in an FD frame
  EXPECT_EQ(decode_ultrasonic_frame(fd, out), Decode::kOk);
  auto bad = [&](auto change) {
    bus::CanFrame g = f;
    change(g);
    return decode_ultrasonic_frame(g, out) == Decode::kMalformed;
  };
  EXPECT_TRUE(bad([](bus::CanFrame& g) { g.len = 7; }));
  EXPECT_TRUE(bad([](bus::CanFrame& g) { g.len = 12; }));
  EXPECT_TRUE(bad([](bus::CanFrame& g) { g.data[0] = 0x44; }));
  EXPECT_TRUE(bad([](bus::CanFrame& g) { g.data[1] = 32; }));  // sensor index
  EXPECT_TRUE(bad([](bus::CanFrame& g) { g.data[3] = 3; }));   // status reserved
  EXPECT_TRUE(bad([](bus::CanFrame& g) {
    g.data[4] = 0xFF;
    g.data[5] = 0xFF;
  }));                                                        // echo, no range
  EXPECT_TRUE(bad([](bus::CanFrame& g) { g.data[3] = 1; }));  // no echo with a range
  EXPECT_TRUE(bad([](bus::CanFrame& g) { g.data[7] = 0; }));  // reserved byte
}

TEST(UltrasonicReceiver, ReadingsStatusesAndLosses) {
  UltrasonicReceiver r;
  sensor::RangeReading out;
  ASSERT_TRUE(
      r.accept(encode_ultrasonic_frame({0, 10, UltrasonicStatus::kEcho, 850}, 0x32), 9, out));
  EXPECT_EQ(out.sensor, 0);
  EXPECT_TRUE(out.valid);
  EXPECT_DOUBLE_EQ(out.range_m, 0.85);
  EXPECT_EQ(out.stamp_us, 9);
  ASSERT_TRUE(
      r.accept(encode_ultrasonic_frame({1, 0, UltrasonicStatus::kNoEcho, 0xFFFF}, 0x32), 10, out));
  EXPECT_EQ(out.sensor, 1);
  EXPECT_FALSE(out.valid);
  EXPECT_FALSE(
      r.accept(encode_ultrasonic_frame({0, 13, UltrasonicStatus::kFault, 0xFFFF}, 0x32), 11, out));
  EXPECT_FALSE(
      r.accept(encode_ultrasonic_frame({0, 13, UltrasonicStatus::kFault, 0xFFFF}, 0x32), 12, out));
  ASSERT_TRUE(
      r.accept(encode_ultrasonic_frame({1, 255, UltrasonicStatus::kEcho, 0}, 0x32), 13, out));
  EXPECT_TRUE(out.valid);
  EXPECT_DOUBLE_EQ(out.range_m, 0.0);
  bus::CanFrame broken = encode_ultrasonic_frame({2, 0, UltrasonicStatus::kEcho, 5}, 0x32);
  broken.data[3] = 7;
  EXPECT_FALSE(r.accept(broken, 14, out));
  const auto& c = r.counters();
  EXPECT_EQ(c.frames.value(), 6u);
  EXPECT_EQ(c.readings.value(), 3u);
  EXPECT_EQ(c.no_echo.value(), 1u);
  EXPECT_EQ(c.faults.value(), 1u);
  EXPECT_EQ(c.repeated.value(), 1u);
  EXPECT_EQ(c.lost.value(), 2u + 254u);  // sensor 0: 11, 12; sensor 1: 1 .. 254
  EXPECT_EQ(c.malformed.value(), 1u);
}

TEST(CameraFrames, AssemblersAndEncodersNeverAllocate) {
  auto img = image_of(160, 120, 39);
  const auto frames = frames_of(*img, 1);  // allocates (the vector), before arming
  auto list = list_of(32);
  auto out = std::make_unique<sensor::LabelImage>();
  auto lists = std::make_unique<sensor::DetectionList>();
  auto a = std::make_unique<LabelImageAssembler>();
  DetectionAssembler d;
  UltrasonicReceiver u;
  std::array<bus::CanFrame, kMaxDetectionFrames> det_frames{};
  sensor::RangeReading reading;
  fg::testing::allocations_reset();
  fg::testing::allocations_arm(true);
  int images = 0, done = 0;
  for (int round = 0; round < 3; ++round) {
    LabelImageEncoder enc(*img, static_cast<std::uint8_t>(round), kDefaultCameraAddress);
    bus::CanFrame f;
    for (std::size_t k = 0; enc.next(f); ++k) {
      if (k % 7 != 3) images += a->accept(f, 0, *out);  // with lost frames
    }
    const std::size_t n = encode_detection_list(*list, static_cast<std::uint8_t>(round),
                                                kDefaultCameraAddress, det_frames);
    for (std::size_t k = 0; k < n; ++k) {
      if (k != 2) done += d.accept(det_frames[k], 0, *lists);
    }
    done += u.accept(encode_ultrasonic_frame(
                         {1, static_cast<std::uint8_t>(round), UltrasonicStatus::kEcho, 500}, 0x32),
                     0, reading);
  }
  images += a->flush(*out);
  done += d.flush(*lists);
  for (const auto& f : frames) images += a->accept(f, 0, *out);
  fg::testing::allocations_arm(false);
  EXPECT_EQ(fg::testing::allocations(), 0);
  EXPECT_EQ(images, 4);
  EXPECT_EQ(done, 3 + 3);
  EXPECT_GT(a->counters().lost_rows.value(), 0u);
}

}  // namespace
}  // namespace fg::proto
