#include "proto/lidar_frames.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <memory>
#include <vector>

#include "j1939/id.h"
#include "sensor/lidar_scan.h"

namespace fg::proto {
namespace {

/// Splits a synthetic scan of `beams` beams into frames, as the sensor sends them.
std::vector<LidarFrame> frames_of(std::uint8_t sequence, unsigned beams) {
  std::vector<LidarFrame> out;
  for (unsigned first = 0; first < beams; first += kLidarBeamsPerFrame) {
    LidarFrame f;
    f.sequence = sequence;
    f.first_beam = static_cast<std::uint16_t>(first);
    f.count = static_cast<std::uint8_t>(std::min(kLidarBeamsPerFrame, beams - first));
    for (unsigned k = 0; k < f.count; ++k) {
      const unsigned b = first + k;
      f.range_mm[k] = static_cast<std::uint16_t>(b % 97 == 0 ? kRangeNoReturn : 2000 + b);
      f.class_id[k] = static_cast<std::uint8_t>(1 + b % 3);
    }
    f.last = first + f.count >= beams;
    out.push_back(f);
  }
  return out;
}

TEST(LidarFrames, RoundTripAndLayout) {
  const LidarFrame in = frames_of(7, 541)[3];
  const bus::CanFrame f = encode_lidar_frame(in, 0x30);
  EXPECT_TRUE(f.fd);
  EXPECT_TRUE(f.brs);
  EXPECT_EQ(f.len, 64);
  EXPECT_EQ(j1939::decode_id(f.id).pgn, kPgnLidarScan);
  EXPECT_EQ(j1939::decode_id(f.id).source, 0x30);
  EXPECT_EQ(f.data[0], 0x4C);
  EXPECT_EQ(f.data[2] | (f.data[3] << 8), 57);
  EXPECT_EQ(f.data[63], 0xFF);  // 6 + 19 x 3 = 63 bytes used
  LidarFrame out;
  ASSERT_EQ(decode_lidar_frame(f, out), Decode::kOk);
  EXPECT_EQ(out.sequence, 7);
  EXPECT_EQ(out.first_beam, 57);
  EXPECT_EQ(out.count, 19);
  EXPECT_FALSE(out.last);
  for (unsigned k = 0; k < 19; ++k) {
    EXPECT_EQ(out.range_mm[k], in.range_mm[k]);
    EXPECT_EQ(out.class_id[k], in.class_id[k]);
  }
}

TEST(LidarFrames, MalformedFramesAreRejected) {
  bus::CanFrame f = encode_lidar_frame(frames_of(1, 19)[0], 0x30);
  LidarFrame out;
  bus::CanFrame g = f;
  g.len = 48;
  EXPECT_EQ(decode_lidar_frame(g, out), Decode::kMalformed);
  g = f;
  g.data[0] = 0x43;
  EXPECT_EQ(decode_lidar_frame(g, out), Decode::kMalformed);
  g = f;
  g.data[4] = 0;
  EXPECT_EQ(decode_lidar_frame(g, out), Decode::kMalformed);
  g = f;
  g.data[4] = 20;
  EXPECT_EQ(decode_lidar_frame(g, out), Decode::kMalformed);
  g = f;
  g.data[2] = 0x40;  // first beam 1088: beyond any scan
  g.data[3] = 0x04;
  EXPECT_EQ(decode_lidar_frame(g, out), Decode::kMalformed);
}

TEST(LidarScanAssembler, ReassemblesA541BeamScanFrom29Frames) {
  LidarScanAssembler a(541);
  const auto frames = frames_of(5, 541);
  ASSERT_EQ(frames.size(), 29u);
  auto scan = std::make_unique<sensor::LidarScan>();
  int done = 0;
  for (const auto& f : frames) done += a.accept(f, 1000, *scan);
  ASSERT_EQ(done, 1);
  EXPECT_EQ(scan->beam_count, 541);
  EXPECT_EQ(scan->sequence, 5u);
  EXPECT_EQ(scan->beams[0].status, sensor::BeamStatus::kNoReturn);  // 0 % 97 == 0
  EXPECT_EQ(scan->beams[1].range_mm, 2001);
  EXPECT_EQ(scan->beams[1].class_id, 2);
  EXPECT_EQ(scan->beams[540].range_mm, 2540);
  EXPECT_EQ(a.counters().scans_incomplete.value(), 0u);
}

TEST(LidarScanAssembler, ALostFrameLosesOnlyItsBeams) {
  LidarScanAssembler a(541);
  auto scan = std::make_unique<sensor::LidarScan>();
  const auto frames = frames_of(9, 541);
  for (std::size_t k = 0; k < frames.size(); ++k) {
    if (k != 10) a.accept(frames[k], 0, *scan);  // frame 10 (beams 190..208) lost
  }
  EXPECT_EQ(scan->beams[189].status, sensor::BeamStatus::kValid);
  EXPECT_EQ(scan->beams[190].status, sensor::BeamStatus::kMissing);
  EXPECT_EQ(scan->beams[208].status, sensor::BeamStatus::kMissing);
  EXPECT_EQ(scan->beams[209].status, sensor::BeamStatus::kValid);
  EXPECT_EQ(a.counters().scans_incomplete.value(), 1u);
}

TEST(LidarScanAssembler, ALostLastFrameIsClosedByTheNextScan) {
  LidarScanAssembler a(541);
  auto scan = std::make_unique<sensor::LidarScan>();
  auto first = frames_of(1, 541);
  first.pop_back();  // the last frame of scan 1 is lost
  for (const auto& f : first) EXPECT_FALSE(a.accept(f, 0, *scan));
  const auto second = frames_of(2, 541);
  EXPECT_TRUE(a.accept(second[0], 0, *scan));  // scan 1 completes, beams 532.. missing
  EXPECT_EQ(scan->sequence, 1u);
  EXPECT_EQ(scan->beams[531].status, sensor::BeamStatus::kValid);
  EXPECT_EQ(scan->beams[532].status, sensor::BeamStatus::kMissing);
  int done = 0;
  for (std::size_t k = 1; k < second.size(); ++k) done += a.accept(second[k], 0, *scan);
  EXPECT_EQ(done, 1);
  EXPECT_EQ(scan->sequence, 2u);
  EXPECT_EQ(scan->beams[532].status, sensor::BeamStatus::kValid);
}

// Found by fuzz_lidar_frames (corpus/lidar_frames/repeated_frame_hides_lost_tail): the scan
// counted beams, not distinct beams, so a repeated frame made up for a lost one.
TEST(LidarScanAssembler, ARepeatedFrameDoesNotHideALostOne) {
  LidarScanAssembler a(40);
  auto scan = std::make_unique<sensor::LidarScan>();
  const auto frames = frames_of(7, 40);  // beams 0-18, 19-37, 38-39
  ASSERT_EQ(frames.size(), 3u);
  a.accept(frames[0], 0, *scan);
  a.accept(frames[1], 0, *scan);
  a.accept(frames[1], 0, *scan);  // repeated; the last frame is lost
  ASSERT_TRUE(a.accept(frames_of(8, 40)[0], 0, *scan));
  EXPECT_EQ(scan->sequence, 7u);
  EXPECT_EQ(scan->beams[39].status, sensor::BeamStatus::kMissing);
  EXPECT_EQ(a.counters().scans_incomplete.value(), 1u);
}

TEST(LidarScanAssembler, ErrorRangesCarryNoInformation) {
  LidarScanAssembler a(19);
  LidarFrame f = frames_of(3, 19)[0];
  f.range_mm[4] = kRangeError;
  f.range_mm[5] = 65001;  // reserved
  auto scan = std::make_unique<sensor::LidarScan>();
  ASSERT_TRUE(a.accept(f, 0, *scan));
  EXPECT_EQ(scan->beams[4].status, sensor::BeamStatus::kMissing);
  EXPECT_EQ(scan->beams[5].status, sensor::BeamStatus::kMissing);
  EXPECT_EQ(a.counters().beams_error.value(), 2u);
}

}  // namespace
}  // namespace fg::proto
