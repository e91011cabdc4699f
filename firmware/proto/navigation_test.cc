#include "proto/navigation.h"

#include <gtest/gtest.h>

#include <cmath>

#include "j1939/id.h"
#include "proto/fast_packet.h"

namespace fg::proto {
namespace {

TEST(Gbsd, RoundTripsAndCarriesPgn) {
  GroundBasedSpeedDistance in;
  in.speed_valid = in.distance_valid = true;
  in.speed_mps = 3.217;
  in.distance_m = 98765.432;
  in.direction = Direction::kReverse;
  const bus::CanFrame f = encode_gbsd(in, 0xF0);
  EXPECT_EQ(f.id, 0x0CFE49F0u);
  GroundBasedSpeedDistance out;
  ASSERT_EQ(decode_gbsd(f, out), Decode::kOk);
  EXPECT_NEAR(out.speed_mps, 3.217, 1e-9);
  EXPECT_NEAR(out.distance_m, 98765.432, 1e-9);
  EXPECT_EQ(out.direction, Direction::kReverse);
  EXPECT_EQ(f.data[6], 0xFF);  // reserved
}

TEST(Gbsd, ClassifiesBadFrames) {
  GroundBasedSpeedDistance in;
  in.speed_valid = true;  // distance n.a.
  bus::CanFrame f = encode_gbsd(in, 0xF0);
  GroundBasedSpeedDistance out;
  EXPECT_EQ(decode_gbsd(f, out), Decode::kNotAvailable);
  EXPECT_TRUE(out.speed_valid);
  EXPECT_FALSE(out.distance_valid);
  f.data[5] = 0xFB;  // distance raw 0xFBxxxxxx: reserved
  EXPECT_EQ(decode_gbsd(f, out), Decode::kMalformed);
  EXPECT_FALSE(out.speed_valid);
  f = encode_gbsd(in, 0xF0);
  f.len = 6;
  EXPECT_EQ(decode_gbsd(f, out), Decode::kMalformed);
}

TEST(Mss, RoundTripsEveryField) {
  MachineSelectedSpeed in;
  in.speed_valid = in.distance_valid = true;
  in.speed_mps = 12.5;
  in.distance_m = 4211081.215;
  in.exit_reason_code = 0x15;
  in.direction = Direction::kForward;
  in.source = SpeedSource::kNavigationBased;
  in.limit_status = 5;
  const bus::CanFrame f = encode_mss(in, 0xF0);
  EXPECT_EQ(j1939::decode_id(f.id).pgn, 0xF022u);
  EXPECT_EQ(j1939::decode_id(f.id).priority, 3);
  MachineSelectedSpeed out;
  ASSERT_EQ(decode_mss(f, out), Decode::kOk);
  EXPECT_NEAR(out.speed_mps, 12.5, 1e-9);
  EXPECT_NEAR(out.distance_m, 4211081.215, 1e-6);
  EXPECT_EQ(out.exit_reason_code, 0x15);
  EXPECT_EQ(out.direction, Direction::kForward);
  EXPECT_EQ(out.source, SpeedSource::kNavigationBased);
  EXPECT_EQ(out.limit_status, 5);
}

TEST(Mss, NotAvailableAndMalformed) {
  MachineSelectedSpeed in;  // nothing valid
  bus::CanFrame f = encode_mss(in, 0xF0);
  MachineSelectedSpeed out;
  EXPECT_EQ(decode_mss(f, out), Decode::kNotAvailable);
  EXPECT_FALSE(out.speed_valid);
  f.data[1] = 0xFC;
  EXPECT_EQ(decode_mss(f, out), Decode::kMalformed);
  f.len = 9;
  EXPECT_EQ(decode_mss(f, out), Decode::kMalformed);
}

TEST(RateOfTurn, RoundTripsSignAndScale) {
  RateOfTurn in;
  in.sid = 7;
  in.rate_valid = true;
  for (double r : {0.0, 0.3, -1.25, 3.125e-8, -4.99, 5.0}) {
    in.rate_rad_s = r;
    const bus::CanFrame f = encode_rate_of_turn(in, 0x1C);
    EXPECT_EQ(j1939::decode_id(f.id).pgn, 127251u);
    RateOfTurn out;
    ASSERT_EQ(decode_rate_of_turn(f, out), Decode::kOk);
    EXPECT_EQ(out.sid, 7);
    EXPECT_NEAR(out.rate_rad_s, r, 1.6e-8);
  }
}

TEST(RateOfTurn, Markers) {
  RateOfTurn in;  // n.a.
  bus::CanFrame f = encode_rate_of_turn(in, 0x1C);
  RateOfTurn out;
  EXPECT_EQ(decode_rate_of_turn(f, out), Decode::kNotAvailable);
  f.data[1] = 0xFE;  // 0x7FFFFFFE error
  EXPECT_EQ(decode_rate_of_turn(f, out), Decode::kNotAvailable);
  f.data[1] = 0xFD;  // reserved
  EXPECT_EQ(decode_rate_of_turn(f, out), Decode::kMalformed);
  f.len = 5;
  EXPECT_EQ(decode_rate_of_turn(f, out), Decode::kMalformed);
  in.rate_valid = true;
  in.rate_rad_s = 1e9;  // clamps to the field's largest value, 67 rad/s: beyond any machine
  f = encode_rate_of_turn(in, 0x1C);
  EXPECT_EQ(decode_rate_of_turn(f, out), Decode::kMalformed);
  EXPECT_FALSE(out.rate_valid);
}

TEST(RateOfTurn, BeyondWhatAMachineTurnsIsMalformed) {
  RateOfTurn in;
  in.rate_valid = true;
  RateOfTurn out;
  for (double r : {kRateOfTurnMaxRadS, -kRateOfTurnMaxRadS}) {
    in.rate_rad_s = r;
    ASSERT_EQ(decode_rate_of_turn(encode_rate_of_turn(in, 0x1C), out), Decode::kOk) << r;
    EXPECT_EQ(out.rate_rad_s, r);
  }
  for (double r : {kRateOfTurnMaxRadS + kRateOfTurnScale, -kRateOfTurnMaxRadS - kRateOfTurnScale,
                   10.0, -67.0}) {
    in.rate_rad_s = r;
    EXPECT_EQ(decode_rate_of_turn(encode_rate_of_turn(in, 0x1C), out), Decode::kMalformed) << r;
    EXPECT_FALSE(out.rate_valid);
  }
}

TEST(Attitude, RoundTripsAndNeedsPitchRoll) {
  Attitude in;
  in.sid = 3;
  in.yaw_valid = in.pitch_valid = in.roll_valid = true;
  in.yaw_rad = -2.5;
  in.pitch_rad = 0.1234;
  in.roll_rad = -0.0567;
  bus::CanFrame f = encode_attitude(in, 0x1C);
  EXPECT_EQ(j1939::decode_id(f.id).pgn, 127257u);
  Attitude out;
  ASSERT_EQ(decode_attitude(f, out), Decode::kOk);
  EXPECT_NEAR(out.yaw_rad, -2.5, 1e-9);
  EXPECT_NEAR(out.pitch_rad, 0.1234, 1e-9);
  EXPECT_NEAR(out.roll_rad, -0.0567, 1e-9);
  in.yaw_valid = false;  // yaw not used: still ok
  f = encode_attitude(in, 0x1C);
  EXPECT_EQ(decode_attitude(f, out), Decode::kOk);
  EXPECT_FALSE(out.yaw_valid);
  in.roll_valid = false;
  f = encode_attitude(in, 0x1C);
  EXPECT_EQ(decode_attitude(f, out), Decode::kNotAvailable);
  f.data[3] = 0x00;  // pitch raw 0x7F00 > pi
  f.data[4] = 0x7F;
  EXPECT_EQ(decode_attitude(f, out), Decode::kMalformed);
}

TEST(Attitude, PitchBeyondHalfPiIsMalformed) {
  Attitude in;
  in.yaw_valid = in.pitch_valid = in.roll_valid = true;
  in.roll_rad = 3.1416;  // roll and yaw may be anything in +-pi
  in.yaw_rad = -3.1416;
  Attitude out;
  for (double p : {1.5708, -1.5708, 0.0}) {
    in.pitch_rad = p;
    ASSERT_EQ(decode_attitude(encode_attitude(in, 0x1C), out), Decode::kOk) << p;
    EXPECT_NEAR(out.pitch_rad, p, 1e-12);
  }
  for (double p : {1.5709, -1.5709, 3.0}) {
    in.pitch_rad = p;
    EXPECT_EQ(decode_attitude(encode_attitude(in, 0x1C), out), Decode::kMalformed) << p;
    EXPECT_FALSE(out.pitch_valid);
  }
  in.pitch_valid = false;  // a pitch n.a. is not checked: n.a. as before
  in.pitch_rad = 3.0;
  EXPECT_EQ(decode_attitude(encode_attitude(in, 0x1C), out), Decode::kNotAvailable);
}

TEST(PositionRapid, RoundTripsAndRanges) {
  PositionRapid in;
  in.valid = true;
  in.latitude_deg = 52.2345678;
  in.longitude_deg = -179.9999999;
  bus::CanFrame f = encode_position_rapid(in, 0x1C);
  EXPECT_EQ(j1939::decode_id(f.id).pgn, 129025u);
  PositionRapid out;
  ASSERT_EQ(decode_position_rapid(f, out), Decode::kOk);
  EXPECT_NEAR(out.latitude_deg, 52.2345678, 1e-12);
  EXPECT_NEAR(out.longitude_deg, -179.9999999, 1e-12);
  f.data[0] = 0x01;  // latitude raw 0x7FFFFF01: beyond 90 deg
  f.data[1] = f.data[2] = 0xFF;
  f.data[3] = 0x7F;
  EXPECT_EQ(decode_position_rapid(f, out), Decode::kMalformed);
  in.valid = false;
  f = encode_position_rapid(in, 0x1C);
  EXPECT_EQ(decode_position_rapid(f, out), Decode::kNotAvailable);
  f.len = 4;
  EXPECT_EQ(decode_position_rapid(f, out), Decode::kMalformed);
}

GnssPosition sample_fix() {
  GnssPosition v;
  v.sid = 9;
  v.date_time_valid = true;
  v.days_since_1970 = 20000;
  v.seconds_since_midnight = 45296.1234;
  v.position_valid = true;
  v.latitude_deg = 48.123456789012345;
  v.longitude_deg = -11.987654321098765;
  v.altitude_valid = true;
  v.altitude_m = 512.345678;
  v.gnss_type = 2;
  v.method = GnssMethod::kRtkFixed;
  v.integrity = 1;
  v.satellites = 17;
  v.hdop_valid = true;
  v.hdop = 0.71;
  v.pdop_valid = true;
  v.pdop = 1.32;
  v.geoidal_separation_valid = true;
  v.geoidal_separation_m = 47.53;
  v.correction_age_valid = true;
  v.correction_age_s = 1.4;
  return v;
}

TEST(GnssPosition, RoundTripsEveryField) {
  std::array<std::uint8_t, kFastPacketMaxLen> buf{};
  const GnssPosition in = sample_fix();
  const std::size_t len = encode_gnss_position(in, buf);
  EXPECT_EQ(len, 47u);
  GnssPosition out;
  ASSERT_EQ(decode_gnss_position(buf.data(), len, out), Decode::kOk);
  EXPECT_EQ(out.sid, 9);
  EXPECT_EQ(out.days_since_1970, 20000);
  EXPECT_NEAR(out.seconds_since_midnight, 45296.1234, 1e-9);
  EXPECT_NEAR(out.latitude_deg, in.latitude_deg, 1e-14);
  EXPECT_NEAR(out.longitude_deg, in.longitude_deg, 1e-14);
  EXPECT_NEAR(out.altitude_m, 512.345678, 1e-9);
  EXPECT_EQ(out.gnss_type, 2);
  EXPECT_EQ(out.method, GnssMethod::kRtkFixed);
  EXPECT_EQ(out.integrity, 1);
  EXPECT_EQ(out.satellites, 17);
  EXPECT_NEAR(out.hdop, 0.71, 1e-12);
  EXPECT_NEAR(out.pdop, 1.32, 1e-12);
  EXPECT_NEAR(out.geoidal_separation_m, 47.53, 1e-12);
  EXPECT_EQ(out.reference_stations, 1);
  EXPECT_NEAR(out.correction_age_s, 1.4, 1e-12);
  EXPECT_EQ(gnss_method_rank(out.method), 5);
}

TEST(GnssPosition, ThroughFastPacketFrames) {
  std::array<std::uint8_t, kFastPacketMaxLen> buf{};
  const std::size_t len = encode_gnss_position(sample_fix(), buf);
  bus::CanFrame frames[kFastPacketMaxFrames];
  const std::size_t n =
      encode_fast_packet(kPgnGnssPositionData, 3, 0x1C, 2, buf.data(), len, frames, 32);
  ASSERT_EQ(n, 7u);  // 6 + 6 x 7 >= 47
  FastPacketAssembler fp;
  FastPacketMessage msg;
  for (std::size_t i = 0; i + 1 < n; ++i) EXPECT_FALSE(fp.accept(frames[i], 1000 + i, msg));
  ASSERT_TRUE(fp.accept(frames[n - 1], 2000, msg));
  EXPECT_EQ(msg.pgn, 129029u);
  EXPECT_EQ(msg.source, 0x1C);
  GnssPosition out;
  ASSERT_EQ(decode_gnss_position(msg.data.data(), msg.len, out), Decode::kOk);
  EXPECT_EQ(out.satellites, 17);
}

TEST(GnssPosition, NotAvailableAndMalformed) {
  std::array<std::uint8_t, kFastPacketMaxLen> buf{};
  GnssPosition in = sample_fix();
  in.position_valid = false;
  in.correction_age_valid = false;
  std::size_t len = encode_gnss_position(in, buf);
  EXPECT_EQ(len, 43u);
  GnssPosition out;
  EXPECT_EQ(decode_gnss_position(buf.data(), len, out), Decode::kNotAvailable);
  EXPECT_FALSE(out.position_valid);
  EXPECT_EQ(out.satellites, 17);  // the rest is still decoded
  EXPECT_EQ(decode_gnss_position(buf.data(), 42, out), Decode::kMalformed);
  EXPECT_EQ(decode_gnss_position(nullptr, 43, out), Decode::kMalformed);

  in = sample_fix();
  len = encode_gnss_position(in, buf);
  buf[42] = 2;  // declares two stations, carries one
  EXPECT_EQ(decode_gnss_position(buf.data(), len, out), Decode::kMalformed);
  buf[42] = 1;
  buf[31] = static_cast<std::uint8_t>((buf[31] & 0x0F) | (10u << 4));  // method 10: undefined
  EXPECT_EQ(decode_gnss_position(buf.data(), len, out), Decode::kMalformed);
  buf[31] = static_cast<std::uint8_t>((buf[31] & 0x0F) | (15u << 4));  // method n.a.
  EXPECT_EQ(decode_gnss_position(buf.data(), len, out), Decode::kNotAvailable);
  in.latitude_deg = 89.9;
  len = encode_gnss_position(in, buf);
  buf[14] = 0x0D;  // latitude raw ~ 9.4e17: beyond 90 deg
  EXPECT_EQ(decode_gnss_position(buf.data(), len, out), Decode::kMalformed);
  in = sample_fix();
  in.hdop_valid = in.pdop_valid = in.altitude_valid = in.geoidal_separation_valid = false;
  in.satellites = 0xFF;
  len = encode_gnss_position(in, buf);
  ASSERT_EQ(decode_gnss_position(buf.data(), len, out), Decode::kOk);
  EXPECT_FALSE(out.hdop_valid);
  EXPECT_FALSE(out.pdop_valid);
  EXPECT_FALSE(out.altitude_valid);
  EXPECT_FALSE(out.geoidal_separation_valid);
}

/// Decode status of sample_fix() with `change` applied to the physical values.
template <class Change>
Decode decode_changed(Change change, GnssPosition& out) {
  GnssPosition in = sample_fix();
  change(in);
  std::array<std::uint8_t, kFastPacketMaxLen> buf{};
  const std::size_t len = encode_gnss_position(in, buf);
  return decode_gnss_position(buf.data(), len, out);
}

TEST(GnssPosition, AltitudeOutsidePhysicalRangeIsMalformed) {
  GnssPosition out;
  for (double alt : {kGnssAltitudeMinM, kGnssAltitudeMaxM, 0.0, -430.0}) {
    ASSERT_EQ(decode_changed([&](GnssPosition& v) { v.altitude_m = alt; }, out), Decode::kOk)
        << alt;
    EXPECT_EQ(out.altitude_m, alt);
  }
  for (double alt : {kGnssAltitudeMinM - 1e-6, kGnssAltitudeMaxM + 1e-6, 1e12, -1e12}) {
    EXPECT_EQ(decode_changed([&](GnssPosition& v) { v.altitude_m = alt; }, out), Decode::kMalformed)
        << alt;
    EXPECT_FALSE(out.position_valid);  // nothing filled: the datum never sees it
  }
  // n.a. altitude (raw int64 max) stays n.a.
  ASSERT_EQ(decode_changed([](GnssPosition& v) { v.altitude_valid = false; }, out), Decode::kOk);
  EXPECT_FALSE(out.altitude_valid);
}

TEST(GnssPosition, DopOutsideZeroTo99IsMalformed) {
  GnssPosition out;
  for (double dop : {0.0, 99.99, 1.0}) {
    ASSERT_EQ(decode_changed([&](GnssPosition& v) { v.hdop = v.pdop = dop; }, out), Decode::kOk);
    EXPECT_NEAR(out.hdop, dop, 1e-12);
    EXPECT_NEAR(out.pdop, dop, 1e-12);
  }
  for (double dop : {-0.01, 100.0, -327.68, 327.65}) {
    EXPECT_EQ(decode_changed([&](GnssPosition& v) { v.hdop = dop; }, out), Decode::kMalformed)
        << dop;
    EXPECT_EQ(decode_changed([&](GnssPosition& v) { v.pdop = dop; }, out), Decode::kMalformed)
        << dop;
  }
  std::array<std::uint8_t, kFastPacketMaxLen> buf{};
  const std::size_t len = encode_gnss_position(sample_fix(), buf);
  for (std::uint16_t raw : {0x7FFF, 0x7FFE}) {  // n.a., error: not valid, the fix stands
    buf[34] = static_cast<std::uint8_t>(raw & 0xFF);
    buf[35] = static_cast<std::uint8_t>(raw >> 8);
    ASSERT_EQ(decode_gnss_position(buf.data(), len, out), Decode::kOk);
    EXPECT_FALSE(out.hdop_valid);
  }
  buf[34] = 0xFD;  // 0x7FFD: reserved
  EXPECT_EQ(decode_gnss_position(buf.data(), len, out), Decode::kMalformed);
}

TEST(GnssPosition, SatellitesBeyondWhatAReceiverTracksIsMalformed) {
  GnssPosition out;
  for (int n : {0, 12, static_cast<int>(kGnssMaxSatellites), 0xFE, 0xFF}) {
    ASSERT_EQ(
        decode_changed([&](GnssPosition& v) { v.satellites = static_cast<std::uint8_t>(n); }, out),
        Decode::kOk)
        << n;
    EXPECT_EQ(out.satellites, n);
  }
  for (int n : {kGnssMaxSatellites + 1, 200, 0xFD}) {
    EXPECT_EQ(
        decode_changed([&](GnssPosition& v) { v.satellites = static_cast<std::uint8_t>(n); }, out),
        Decode::kMalformed)
        << n;
  }
}

TEST(GnssPosition, GeoidalSeparationBeyond200mIsMalformed) {
  GnssPosition out;
  for (double sep : {200.0, -200.0, -106.0}) {
    ASSERT_EQ(decode_changed([&](GnssPosition& v) { v.geoidal_separation_m = sep; }, out),
              Decode::kOk);
    EXPECT_NEAR(out.geoidal_separation_m, sep, 1e-9);
  }
  for (double sep : {200.01, -200.01, 2e7}) {
    EXPECT_EQ(decode_changed([&](GnssPosition& v) { v.geoidal_separation_m = sep; }, out),
              Decode::kMalformed)
        << sep;
  }
}

TEST(GnssPosition, LatitudeLongitudeBounds) {
  GnssPosition out;
  for (double lat : {90.0, -90.0}) {
    ASSERT_EQ(decode_changed([&](GnssPosition& v) { v.latitude_deg = lat; }, out), Decode::kOk);
    EXPECT_EQ(out.latitude_deg, lat);
  }
  for (double lon : {180.0, -180.0}) {
    ASSERT_EQ(decode_changed([&](GnssPosition& v) { v.longitude_deg = lon; }, out), Decode::kOk);
    EXPECT_EQ(out.longitude_deg, lon);
  }
  // beyond: the encoder clamps, so write the raw values
  std::array<std::uint8_t, kFastPacketMaxLen> good{};
  const std::size_t len = encode_gnss_position(sample_fix(), good);
  const auto with_i64 = [&](std::size_t at, std::int64_t v) {
    auto buf = good;
    for (std::size_t i = 0; i < 8; ++i) {
      buf[at + i] = static_cast<std::uint8_t>(static_cast<std::uint64_t>(v) >> (8 * i));
    }
    return buf;
  };
  EXPECT_EQ(decode_gnss_position(with_i64(7, 900000000000000001LL).data(), len, out),
            Decode::kMalformed);
  EXPECT_EQ(decode_gnss_position(with_i64(7, -900000000000000000LL).data(), len, out), Decode::kOk);
  EXPECT_EQ(decode_gnss_position(with_i64(15, -1800000000000000001LL).data(), len, out),
            Decode::kMalformed);
}

TEST(GnssPosition, EveryDecodedValueIsFinite) {
  // The largest raw magnitudes every field can carry, as a decoder that does not check
  // would pass them on.
  std::array<std::uint8_t, kFastPacketMaxLen> buf{};
  for (std::uint8_t fill : {0x00, 0x7F, 0x80, 0xFE}) {
    buf.fill(fill);
    buf[31] = 0x14;  // GLONASS, GNSS fix
    buf[42] = 0;
    GnssPosition out;
    const Decode d = decode_gnss_position(buf.data(), kGnssPositionMinLen, out);
    for (double v :
         {out.seconds_since_midnight, out.latitude_deg, out.longitude_deg, out.altitude_m, out.hdop,
          out.pdop, out.geoidal_separation_m, out.correction_age_s}) {
      EXPECT_TRUE(std::isfinite(v)) << static_cast<int>(fill);
    }
    if (d != Decode::kMalformed) {
      EXPECT_LE(out.altitude_m, kGnssAltitudeMaxM);
      EXPECT_LE(out.hdop, 99.99);
    }
  }
}

TEST(Gbsd, DirectionErrorMakesTheSpeedNotAvailable) {
  GroundBasedSpeedDistance in;
  in.speed_valid = in.distance_valid = true;
  in.speed_mps = 2.5;
  in.direction = Direction::kError;
  GroundBasedSpeedDistance out;
  EXPECT_EQ(decode_gbsd(encode_gbsd(in, 0xF0), out), Decode::kNotAvailable);
  EXPECT_FALSE(out.speed_valid);  // the sign is unknown: never integrated as forward
  EXPECT_TRUE(out.distance_valid);
  in.direction = Direction::kNotAvailable;  // many tractors send none: taken as forward
  EXPECT_EQ(decode_gbsd(encode_gbsd(in, 0xF0), out), Decode::kOk);
  EXPECT_TRUE(out.speed_valid);
}

TEST(Mss, DirectionErrorAndReservedSourceAreRejected) {
  MachineSelectedSpeed in;
  in.speed_valid = in.distance_valid = true;
  in.speed_mps = 2.5;
  in.direction = Direction::kError;
  in.source = SpeedSource::kGroundBased;
  MachineSelectedSpeed out;
  EXPECT_EQ(decode_mss(encode_mss(in, 0xF0), out), Decode::kNotAvailable);
  EXPECT_FALSE(out.speed_valid);
  in.direction = Direction::kReverse;
  for (int source : {5, 6}) {
    in.source = static_cast<SpeedSource>(source);
    EXPECT_EQ(decode_mss(encode_mss(in, 0xF0), out), Decode::kMalformed) << source;
    EXPECT_FALSE(out.speed_valid);
  }
  for (int source : {0, 1, 2, 3, 4, 7}) {
    in.source = static_cast<SpeedSource>(source);
    EXPECT_EQ(decode_mss(encode_mss(in, 0xF0), out), Decode::kOk) << source;
    EXPECT_EQ(out.source, in.source);
  }
}

TEST(GnssPosition, MethodRankOrdersFixQuality) {
  EXPECT_LT(gnss_method_rank(GnssMethod::kNoGnss), gnss_method_rank(GnssMethod::kGnssFix));
  EXPECT_LT(gnss_method_rank(GnssMethod::kGnssFix), gnss_method_rank(GnssMethod::kDgnssFix));
  EXPECT_LT(gnss_method_rank(GnssMethod::kRtkFloat), gnss_method_rank(GnssMethod::kRtkFixed));
  EXPECT_EQ(gnss_method_rank(GnssMethod::kEstimated), 0);
  EXPECT_EQ(gnss_method_rank(GnssMethod::kSimulated), 0);
}

}  // namespace
}  // namespace fg::proto
