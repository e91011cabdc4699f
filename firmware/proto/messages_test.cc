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

TEST(Wbsd, DirectionErrorMakesTheSpeedNotAvailable) {
  WheelBasedSpeedDistance in;
  in.speed_valid = in.distance_valid = true;
  in.speed_mps = 3.0;
  in.direction = Direction::kError;
  WheelBasedSpeedDistance out;
  EXPECT_EQ(decode_wbsd(encode_wbsd(in, 0xF0), out), Decode::kNotAvailable);
  EXPECT_FALSE(out.speed_valid);  // its sign is unknown
  EXPECT_EQ(out.speed_mps, 0.0);
  EXPECT_TRUE(out.distance_valid);
  in.direction = Direction::kNotAvailable;  // taken as forward
  ASSERT_EQ(decode_wbsd(encode_wbsd(in, 0xF0), out), Decode::kOk);
  EXPECT_EQ(out.speed_mps, 3.0);
}

TEST(VehicleHeading, ReservedHeadingIsMalformed) {
  VehicleHeading in;
  in.heading_valid = true;
  in.reference = HeadingReference::kTrue;
  bus::CanFrame f = encode_vehicle_heading(in, 0x1C);
  VehicleHeading out;
  const auto with_heading = [&](std::uint16_t raw) {
    f.data[1] = static_cast<std::uint8_t>(raw & 0xFF);
    f.data[2] = static_cast<std::uint8_t>(raw >> 8);
    return decode_vehicle_heading(f, out);
  };
  EXPECT_EQ(with_heading(62831), Decode::kOk);
  EXPECT_EQ(with_heading(62832), Decode::kMalformed);      // 2 pi
  EXPECT_EQ(with_heading(0xFFFD), Decode::kMalformed);     // reserved
  EXPECT_EQ(with_heading(0xFFFE), Decode::kNotAvailable);  // error
  EXPECT_FALSE(out.heading_valid);
  EXPECT_EQ(with_heading(0xFFFF), Decode::kNotAvailable);
}

TEST(Status, ReservedAndNotAvailableAreas) {
  ProcessedAreaStatus in;
  in.processed_area_m2 = 10.0;
  bus::CanFrame f = encode_processed_area_status(in, 0x80);
  ProcessedAreaStatus out;
  f.data[2] = 0xFB;  // processed 0xFB000A: reserved
  EXPECT_EQ(decode_processed_area_status(f, out), Decode::kMalformed);
  f.data[0] = f.data[1] = f.data[2] = 0xFF;  // n.a.
  EXPECT_EQ(decode_processed_area_status(f, out), Decode::kNotAvailable);
  EXPECT_EQ(out.processed_area_m2, 0.0);
}

TEST(Diagnostics, SectionCountBeyondSixteenIsMalformed) {
  Diagnostics in;
  in.section_count = 16;
  bus::CanFrame f = encode_diagnostics(in, 0x80);
  Diagnostics out;
  ASSERT_EQ(decode_diagnostics(f, out), Decode::kOk);
  f.data[7] = static_cast<std::uint8_t>((f.data[7] & 0xE0u) | 17u);
  EXPECT_EQ(decode_diagnostics(f, out), Decode::kMalformed);
}

TEST(MachinePose, PositionsBelowTheEncodersClampAreMalformed) {
  MachinePose in;
  in.valid = true;
  in.x_m = -1e9;  // clamps to -83886.06 m
  in.y_m = 12.5;
  MachinePose out;
  bus::CanFrame f = encode_machine_pose(in, 0x80);
  ASSERT_EQ(decode_machine_pose(f, out), Decode::kOk);
  EXPECT_NEAR(out.x_m, -83886.06, 1e-9);
  f.data[0] = 0x00;  // x raw 0x800000 = -83886.08 m
  f.data[1] = 0x00;
  f.data[2] = 0x80;
  EXPECT_EQ(decode_machine_pose(f, out), Decode::kMalformed);
  EXPECT_FALSE(out.valid);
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

TEST(LayerRefused, RoundTripsAndSaturates) {
  LayerRefused v;
  v.layer_index = 5;
  v.refused_cells = 0xFFFFFFFEu;
  v.patches_refused = 70000;  // beyond 16 bits: saturates
  const bus::CanFrame f = encode_layer_refused(v, 0x80);
  EXPECT_EQ(f.id & 0x3FFFF00u, kPgnLayerRefused << 8);
  EXPECT_EQ(f.data[7], 0xFF);  // reserved
  LayerRefused out;
  ASSERT_EQ(decode_layer_refused(f, out), Decode::kOk);
  EXPECT_EQ(out.layer_index, 5);
  EXPECT_EQ(out.refused_cells, 0xFFFFFFFEu);
  EXPECT_EQ(out.patches_refused, 0xFFFFu);
  bus::CanFrame short_frame = f;
  short_frame.len = 7;
  EXPECT_EQ(decode_layer_refused(short_frame, out), Decode::kMalformed);
}

TEST(MapSchedule, RoundTripsWrapsCountsAndMarksNoLatency) {
  MapSchedule v;
  v.deferred_cycles = 70000;  // counts wrap modulo 2^16: receivers take differences
  v.late_steps = 3;
  v.dropped = 65535;
  v.latency_available = true;
  v.latency_max_ms = 41.26;
  const bus::CanFrame f = encode_map_schedule(v, 0x80);
  EXPECT_EQ(f.id & 0x3FFFF00u, kPgnMapSchedule << 8);
  MapSchedule out;
  ASSERT_EQ(decode_map_schedule(f, out), Decode::kOk);
  EXPECT_EQ(out.deferred_cycles, 70000u - 65536u);
  EXPECT_EQ(out.late_steps, 3u);
  EXPECT_EQ(out.dropped, 65535u);
  EXPECT_TRUE(out.latency_available);
  EXPECT_NEAR(out.latency_max_ms, 41.3, 1e-9);
  v.latency_max_ms = 1e6;  // saturates below "nothing mapped"
  ASSERT_EQ(decode_map_schedule(encode_map_schedule(v, 0x80), out), Decode::kOk);
  EXPECT_NEAR(out.latency_max_ms, 6553.4, 1e-9);
  v.latency_available = false;
  const bus::CanFrame none = encode_map_schedule(v, 0x80);
  EXPECT_EQ(none.data[6], 0xFF);
  EXPECT_EQ(none.data[7], 0xFF);
  ASSERT_EQ(decode_map_schedule(none, out), Decode::kOk);
  EXPECT_FALSE(out.latency_available);
  bus::CanFrame short_frame = f;
  short_frame.len = 7;
  EXPECT_EQ(decode_map_schedule(short_frame, out), Decode::kMalformed);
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
