#include "proto/messages.h"

#include <gtest/gtest.h>

#include "j1939/id.h"

namespace fg::proto {
namespace {

TEST(Wbsd, RoundTripsPhysicalValues) {
  WheelBasedSpeedDistance in;
  in.speed_valid = in.distance_valid = true;
  in.speed_mps = 4.123;
  in.distance_m = 12345.678;
  in.direction = Direction::kForward;
  const bus::CanFrame f = encode_wbsd(in, 0xF0);
  EXPECT_EQ(f.id, 0x0CFE48F0u);
  WheelBasedSpeedDistance out;
  ASSERT_EQ(decode_wbsd(f, out), Decode::kOk);
  EXPECT_NEAR(out.speed_mps, 4.123, 1e-9);
  EXPECT_NEAR(out.distance_m, 12345.678, 1e-9);
  EXPECT_EQ(out.direction, Direction::kForward);
}

TEST(Wbsd, ClassifiesBadFrames) {
  WheelBasedSpeedDistance in;
  in.speed_valid = in.distance_valid = true;
  bus::CanFrame f = encode_wbsd(in, 0xF0);
  WheelBasedSpeedDistance out;
  f.len = 7;
  EXPECT_EQ(decode_wbsd(f, out), Decode::kMalformed);
  f.len = 8;
  f.data[1] = 0xFC;  // speed raw 0xFCxx: reserved range
  EXPECT_EQ(decode_wbsd(f, out), Decode::kMalformed);
  f.data[0] = 0xFF;
  f.data[1] = 0xFF;  // not available
  EXPECT_EQ(decode_wbsd(f, out), Decode::kNotAvailable);
  EXPECT_FALSE(out.speed_valid);
  EXPECT_TRUE(out.distance_valid);
}

TEST(VehicleHeading, RoundTripsAndWrapsNorth) {
  VehicleHeading in;
  in.heading_valid = true;
  in.heading_rad = 3.0;
  in.reference = HeadingReference::kTrue;
  VehicleHeading out;
  bus::CanFrame f = encode_vehicle_heading(in, 0x1C);
  EXPECT_EQ(j1939::decode_id(f.id).pgn, 127250u);
  ASSERT_EQ(decode_vehicle_heading(f, out), Decode::kOk);
  EXPECT_NEAR(true_heading_rad(out), 3.0, 1e-4);
  EXPECT_FALSE(out.variation_valid);
  in.heading_rad = 6.28317;  // rounds to 2*pi: encoded as north
  f = encode_vehicle_heading(in, 0x1C);
  ASSERT_EQ(decode_vehicle_heading(f, out), Decode::kOk);
  EXPECT_NEAR(out.heading_rad, 0.0, 1e-9);
}

TEST(VehicleHeading, MagneticNeedsVariation) {
  VehicleHeading in;
  in.heading_valid = true;
  in.heading_rad = 1.0;
  in.reference = HeadingReference::kMagnetic;
  VehicleHeading out;
  EXPECT_EQ(decode_vehicle_heading(encode_vehicle_heading(in, 0x1C), out), Decode::kNotAvailable);
  in.variation_valid = true;
  in.variation_rad = -0.1;
  ASSERT_EQ(decode_vehicle_heading(encode_vehicle_heading(in, 0x1C), out), Decode::kOk);
  EXPECT_NEAR(true_heading_rad(out), 0.9, 1e-4);
}

TEST(VehicleHeading, OutOfRangeIsMalformed) {
  VehicleHeading in;
  in.heading_valid = true;
  bus::CanFrame f = encode_vehicle_heading(in, 0x1C);
  f.data[1] = 0x80;
  f.data[2] = 0xF5;  // 62848 > 2*pi
  VehicleHeading out;
  EXPECT_EQ(decode_vehicle_heading(f, out), Decode::kMalformed);
  f.data[1] = 0xFF;
  f.data[2] = 0xFF;
  EXPECT_EQ(decode_vehicle_heading(f, out), Decode::kNotAvailable);
}

TEST(ProcessData, CondensedWorkStateTwoBitsPerSection) {
  ProcessData in;
  in.element_number = 0x123;
  in.ddi = kDdiActualCondensedWorkState1To16;
  in.value = static_cast<std::int32_t>(0xFFFF0000u | 0b0100'0001u);  // sections 1 and 4 on
  const bus::CanFrame f = encode_process_data(in, 0x86, 0xF7);
  EXPECT_EQ(f.id, 0x0CCBF786u);
  EXPECT_EQ(f.data[0], 0x33);  // command 3, element low nibble 3
  EXPECT_EQ(f.data[1], 0x12);
  ProcessData out;
  ASSERT_EQ(decode_process_data(f, out), Decode::kOk);
  EXPECT_EQ(out.element_number, 0x123);
  EXPECT_EQ(out.ddi, 161);
  EXPECT_EQ(condensed_section(out.value, 0), SectionState::kOn);
  EXPECT_EQ(condensed_section(out.value, 1), SectionState::kOff);
  EXPECT_EQ(condensed_section(out.value, 3), SectionState::kOn);
  EXPECT_EQ(condensed_section(out.value, 15), SectionState::kNotInstalled);
}

TEST(Status, EncodesAreasAndSections) {
  ProcessedAreaStatus in;
  in.processed_area_m2 = 1200.4;
  in.overlap_area_m2 = 200.6;
  in.sections_on = 0x00FF;
  const bus::CanFrame f = encode_processed_area_status(in, 0x80);
  EXPECT_EQ(f.id, 0x18FF1080u);
  ProcessedAreaStatus out;
  ASSERT_EQ(decode_processed_area_status(f, out), Decode::kOk);
  EXPECT_EQ(out.processed_area_m2, 1200.0);
  EXPECT_EQ(out.overlap_area_m2, 201.0);
  EXPECT_EQ(out.sections_on, 0x00FF);
  in.processed_area_m2 = 1e9;  // saturates below the error range
  ASSERT_EQ(decode_processed_area_status(encode_processed_area_status(in, 0x80), out), Decode::kOk);
  EXPECT_EQ(out.processed_area_m2, kAreaFieldMax);
}

TEST(Diagnostics, SaturatesCounters) {
  Diagnostics in;
  in.rx_malformed = 70000;
  in.rx_unknown_pgn = 5;
  in.deadline_overruns = 999;
  in.section_count = 16;
  in.pose_valid = true;
  Diagnostics out;
  ASSERT_EQ(decode_diagnostics(encode_diagnostics(in, 0x80), out), Decode::kOk);
  EXPECT_EQ(out.rx_malformed, 65535u);
  EXPECT_EQ(out.rx_unknown_pgn, 5u);
  EXPECT_EQ(out.deadline_overruns, 255u);
  EXPECT_EQ(out.section_count, 16);
  EXPECT_TRUE(out.pose_valid);
  EXPECT_FALSE(out.mapping_active);
}

}  // namespace
}  // namespace fg::proto
